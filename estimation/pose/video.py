"""Stereo (or multi-camera) video to the keypoints the estimation core reads.

Frames are decoded one at a time with OpenCV's FFmpeg backend, so memory stays bounded
whatever the recording's length; every view runs its own :class:`~estimation.pose.BlazePose`
tracker, each video file on its own thread (OpenCV's decoder and ONNX Runtime release the
GIL, so a stereo pair uses two cores). A ZED side-by-side stream is split down the middle
(left half = left camera).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError
from ..io.calibration import Camera
from ..io.tables import JOINTS, Keypoints
from .models import ModelStore
from .topdown import make_estimator


@dataclass
class _Stream:
    """One opened video file: its capture, what the container says, and the cameras it holds."""

    label: str
    capture: cv2.VideoCapture
    count: int
    fps: float
    size: tuple[int, int]
    cameras: list[str]

    @classmethod
    def open(cls, path: Path, label: str, cameras: list[str]) -> _Stream:
        capture = cv2.VideoCapture(str(path))
        if not capture.isOpened():
            raise InputError("is not a video that OpenCV can read (unknown container or codec)", file=label)
        size = (int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)), int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        count, fps = int(capture.get(cv2.CAP_PROP_FRAME_COUNT)), float(capture.get(cv2.CAP_PROP_FPS))
        return cls(label, capture, count, fps, size, cameras)

    @property
    def view_size(self) -> tuple[int, int]:
        """Pixels of one camera's view: a side-by-side stream holds two, left half first."""
        return (self.size[0] // len(self.cameras), self.size[1])

    def frames(self) -> Iterator[list[np.ndarray]]:
        """Each decoded frame (RGB), split into one image per camera."""
        while True:
            ok, frame = self.capture.read()
            if not ok:
                return
            rgb = cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
            width = rgb.shape[1] // len(self.cameras)
            yield [np.ascontiguousarray(rgb[:, k * width : (k + 1) * width]) for k in range(len(self.cameras))]


def _open_streams(videos: dict[str, Path] | Path, cameras: list[Camera], names: dict[str, str]) -> list[_Stream]:
    if not isinstance(videos, dict):
        if len(cameras) != 2:
            raise InputError("a side-by-side stereo video needs a two-camera calibration", field="stereo_video")
        path = Path(videos)
        return [_Stream.open(path, names.get("stereo", path.name), [c.name for c in cameras])]
    streams = []
    try:
        for camera in cameras:
            path = Path(videos[camera.name])
            streams.append(_Stream.open(path, names.get(camera.name, path.name), [camera.name]))
    except InputError:
        _release(streams)
        raise
    return streams


def _release(streams: list[_Stream]) -> None:
    for stream in streams:
        stream.capture.release()


#: A video may differ from its calibration's image size by this much per dimension: H.264 encoders
#: pad or crop to macroblock multiples at the right or bottom edge (Qualisys' 1088 rows are 1080 in
#: Pose2Sim's demo), which leaves every pixel the video holds where the calibration has it.
SIZE_TOLERANCE_PX = 16


def _check_streams(streams: list[_Stream], cameras: list[Camera]) -> tuple[int, list[str]]:
    """Every stream has the same frame count and (within the tolerance) its cameras' calibrated size.

    Returns the frame count and a warning for each view whose size is off within the tolerance.
    """
    counts = {s.label: s.count for s in streams}
    if len(set(counts.values())) > 1:
        detail = ", ".join(f"{label} {n}" for label, n in counts.items())
        raise InputError(f"the views have different numbers of frames ({detail})", field="views")
    sizes = {c.name: tuple(c.size) for c in cameras}
    notes = []
    for stream in streams:
        expected, got = sizes[stream.cameras[0]], stream.view_size
        if got == expected:
            continue
        sentence = f"frames are {got[0]}x{got[1]} per view but the calibration is for {expected[0]}x{expected[1]}"
        if max(abs(got[0] - expected[0]), abs(got[1] - expected[1])) > SIZE_TOLERANCE_PX:
            raise InputError(sentence, file=stream.label)
        notes.append(
            f"{stream.label}: {sentence}; used as is (within {SIZE_TOLERANCE_PX} px: codec padding or "
            "cropping at the right or bottom edge)"
        )
    return streams[0].count, notes


def _checked_views(
    arrays: dict[str, list[np.ndarray]], total: int, names: dict[str, str]
) -> tuple[int, dict[str, np.ndarray]]:
    """Decoded frames per camera as arrays, cut to the shortest view; errors for a truncated file or no person."""
    decoded = min(len(frames) for frames in arrays.values())
    if decoded == 0:
        raise InputError("holds no frame that could be decoded", field="views")
    if total > 0 and decoded < total - 1:
        # Containers may over-count by one; more missing frames is a truncated or damaged file.
        raise InputError(f"decoding stopped after {decoded} of {total} frames: the file looks truncated", field="views")
    views = {name: np.asarray(f[:decoded]).reshape(decoded, len(JOINTS), 3) for name, f in arrays.items()}
    for name, array in views.items():
        if not np.isfinite(array[..., 0]).any():
            raise InputError("no person was found in this view", file=names.get(name, name))
    return decoded, views


def _frame_times(frame_times: np.ndarray | None, decoded: int, fps: float) -> np.ndarray:
    if frame_times is None:
        if not fps > 0:
            raise InputError("the video gives no frame rate: add frame_times (frames.csv)", field="frame_times")
        return np.arange(decoded) / fps
    if frame_times.size < decoded:
        raise InputError(f"has {frame_times.size} frames but the videos have {decoded}", field="frame_times")
    return frame_times[:decoded]


def video_keypoints(
    videos: dict[str, Path] | Path,
    cameras: list[Camera],
    *,
    frame_times: np.ndarray | None = None,
    models: ModelStore | None = None,
    regions: dict[str, tuple[int, int, int, int]] | None = None,
    progress: Callable[[float], None] | None = None,
    names: dict[str, str] | None = None,
    overlay_dir: Path | None = None,
    overlay_count: int = 3,
) -> Keypoints:
    """Run pose estimation on every view and return :class:`~estimation.io.Keypoints`.

    Parameters
    ----------
    videos : dict of camera name to path, or one path
        One video per calibrated camera, or a single side-by-side stereo file (two cameras).
    cameras : list of Camera
        The calibration; each view's frame size must be its camera's, within ``SIZE_TOLERANCE_PX``.
    frame_times : ndarray, optional
        Time of each frame (``frames.csv``); default frame index / container fps.
    regions : dict, optional
        Per camera, the machine's region of interest ``(x0, y0, x1, y1)`` for the detector.
    progress : callable, optional
        Called with the fraction of frames done, about 50 times and once at the end.
    names : dict, optional
        Bundle file name per camera (or ``"stereo"``) for error messages.
    overlay_dir : Path, optional
        Where to write ``overlay_<camera>_<frame>.png``: ``overlay_count`` frames per view,
        evenly spaced, with the detected skeleton drawn (for the trial page).
    """
    models = models or ModelStore()
    names = names or {}
    streams = _open_streams(videos, cameras, names)
    try:
        total, notes = _check_streams(streams, cameras)
        trackers = {c.name: make_estimator(models, region=(regions or {}).get(c.name)) for c in cameras}
        keep = set(np.linspace(0, max(total - 1, 0), overlay_count).round().astype(int)) if overlay_dir else set()
        done, every = [0], max(1, total * len(streams) // 50)  # about 50 reports, however long the video

        def track(stream: _Stream) -> dict[str, list[np.ndarray]]:
            """One decoded stream through its tracker(s); decode and inference release the GIL."""
            found: dict[str, list[np.ndarray]] = {name: [] for name in stream.cameras}
            for index, parts in enumerate(stream.frames()):
                for name, part in zip(stream.cameras, parts, strict=True):
                    found[name].append(trackers[name](part))
                    if index in keep:
                        write_overlay(part, found[name][-1], Path(overlay_dir) / f"overlay_{name}_{index:05d}.png")
                done[0] += 1
                if progress is not None and total > 0 and done[0] % every == 0:
                    progress(min(done[0] / (total * len(streams)), 1.0))
            return found

        # One thread per video file: views are independent trackers, so two cameras use two cores.
        # OpenCV's own worker threads (resize, colour conversion, warps) would only compete with
        # them: one thread each measured 16 % more views per second on two cores (docs/pose.md).
        opencv_threads = cv2.getNumThreads()
        cv2.setNumThreads(1)
        try:
            with ThreadPoolExecutor(max_workers=len(streams)) as pool:
                arrays = {name: frames for result in pool.map(track, streams) for name, frames in result.items()}
        finally:
            cv2.setNumThreads(opencv_threads)
    finally:
        _release(streams)
    decoded, views = _checked_views(arrays, total, names)
    if progress is not None:
        progress(1.0)
    return Keypoints(times=_frame_times(frame_times, decoded, streams[0].fps), views=views, notes=tuple(notes))


_BONES = [("shoulder_left", "shoulder_right"), ("hip_left", "hip_right")] + [
    (f"{a}_{side}", f"{b}_{side}")
    for side in ("left", "right")
    for a, b in (("shoulder", "hip"), ("hip", "knee"), ("knee", "ankle"))
]


def write_overlay(image: np.ndarray, joints: np.ndarray, path: Path, *, width: int = 640) -> None:
    """A downscaled PNG of one RGB frame with the detected skeleton (left side red, right side blue)."""
    scale = width / image.shape[1]
    canvas = cv2.cvtColor(cv2.resize(image, (width, round(image.shape[0] * scale))), cv2.COLOR_RGB2BGR)
    index = {name: j for j, name in enumerate(JOINTS)}
    for a, b in _BONES:
        pa, pb = joints[index[a], :2] * scale, joints[index[b], :2] * scale
        if np.all(np.isfinite(pa)) and np.all(np.isfinite(pb)):
            cv2.line(canvas, tuple(int(v) for v in pa), tuple(int(v) for v in pb), (255, 255, 255), 2, cv2.LINE_AA)
    for j, name in enumerate(JOINTS):
        if np.all(np.isfinite(joints[j, :2])):
            colour = (0, 0, 255) if name.endswith("left") else (255, 0, 0)
            cv2.circle(canvas, tuple(int(v) for v in joints[j, :2] * scale), 4, colour, -1, cv2.LINE_AA)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), canvas)
