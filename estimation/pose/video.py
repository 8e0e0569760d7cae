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
from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError
from ..io.calibration import Camera
from ..io.tables import JOINTS, Keypoints
from .models import ModelStore
from .topdown import make_estimator


def _frames(path: Path, name: str) -> tuple[cv2.VideoCapture, int, float, tuple[int, int]]:
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise InputError("is not a video that OpenCV can read (unknown container or codec)", file=name)
    count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
    fps = float(capture.get(cv2.CAP_PROP_FPS))
    size = (int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)), int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    return capture, count, fps, size


def _read(capture: cv2.VideoCapture) -> Iterator[np.ndarray]:
    while True:
        ok, frame = capture.read()
        if not ok:
            return
        yield cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)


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
    """Run pose estimation on every view and return :class:`~estimation.tables.Keypoints`.

    Parameters
    ----------
    videos : dict of camera name to path, or one path
        One video per calibrated camera, or a single side-by-side stereo file (two cameras).
    cameras : list of Camera
        The calibration; each view's frame size must be its camera's.
    frame_times : ndarray, optional
        Time of each frame (``frames.csv``); default frame index / container fps.
    regions : dict, optional
        Per camera, the machine's region of interest ``(x0, y0, x1, y1)`` for the detector.
    progress : callable, optional
        Called with the fraction of frames done.
    names : dict, optional
        Bundle file name per camera (or ``"stereo"``) for error messages.
    overlay_dir : Path, optional
        Where to write ``overlay_<camera>_<frame>.png``: ``overlay_count`` frames per view,
        evenly spaced, with the detected skeleton drawn (for the trial page).
    """
    models = models or ModelStore()
    names = names or {}
    side_by_side = not isinstance(videos, dict)
    if side_by_side and len(cameras) != 2:
        raise InputError("a side-by-side stereo video needs a two-camera calibration", field="stereo_video")
    paths = {"stereo": Path(videos)} if side_by_side else {c.name: Path(videos[c.name]) for c in cameras}
    opened = {view: _frames(path, names.get(view, path.name)) for view, path in paths.items()}
    try:
        counts = {view: o[1] for view, o in opened.items()}
        if len(set(counts.values())) > 1:
            detail = ", ".join(f"{names.get(v, paths[v].name)} {n}" for v, n in counts.items())
            raise InputError(f"the views have different numbers of frames ({detail})", field="views")
        for view, (_, _, _, size) in opened.items():
            expected = cameras[0].size if view == "stereo" else next(c.size for c in cameras if c.name == view)
            got = (size[0] // 2, size[1]) if view == "stereo" else size
            if got != tuple(expected):
                raise InputError(
                    f"frames are {got[0]}x{got[1]} per view but the calibration is for {expected[0]}x{expected[1]}",
                    file=names.get(view, paths[view].name),
                )
        total = next(iter(counts.values()))
        trackers = {c.name: make_estimator(models, region=(regions or {}).get(c.name)) for c in cameras}
        streams = {view: _read(o[0]) for view, o in opened.items()}
        done = [0]

        def track(view: str) -> dict[str, list[np.ndarray]]:
            """One decoded stream through its tracker(s); decode and inference release the GIL."""
            names_here = [c.name for c in cameras] if view == "stereo" else [view]
            found = {name: [] for name in names_here}
            keep = set(np.linspace(0, max(total - 1, 0), overlay_count).round().astype(int)) if overlay_dir else set()
            for index, frame in enumerate(streams[view]):
                parts = (
                    [frame[:, : frame.shape[1] // 2], frame[:, frame.shape[1] // 2 :]] if view == "stereo" else [frame]
                )
                for name, part in zip(names_here, parts, strict=True):
                    found[name].append(trackers[name](np.ascontiguousarray(part)))
                    if index in keep:
                        write_overlay(part, found[name][-1], Path(overlay_dir) / f"overlay_{name}_{index:05d}.png")
                done[0] += 1
                if progress is not None and total > 0 and done[0] % 25 == 0:
                    progress(min(done[0] / (total * len(streams)), 1.0))
            return found

        # One thread per video file: views are independent trackers, so two cameras use two cores.
        with ThreadPoolExecutor(max_workers=len(streams)) as pool:
            results = list(pool.map(track, list(streams)))
        arrays = {name: frames for result in results for name, frames in result.items()}
        shortest = min(len(frames) for frames in arrays.values())
        arrays = {name: frames[:shortest] for name, frames in arrays.items()}
    finally:
        for capture, *_ in opened.values():
            capture.release()
    decoded = len(next(iter(arrays.values())))
    if decoded == 0:
        raise InputError("holds no frame that could be decoded", field="views")
    if total > 0 and decoded < total - 1:
        # Containers may over-count by one; more missing frames is a truncated or damaged file.
        raise InputError(f"decoding stopped after {decoded} of {total} frames: the file looks truncated", field="views")
    views = {name: np.asarray(frames).reshape(decoded, len(JOINTS), 3) for name, frames in arrays.items()}
    for name, array in views.items():
        if not np.isfinite(array[..., 0]).any():
            raise InputError("no person was found in this view", file=names.get(name, name))
    if frame_times is None:
        fps = next(iter(opened.values()))[2]
        if not fps > 0:
            raise InputError("the video gives no frame rate: add frame_times (frames.csv)", field="frame_times")
        times = np.arange(decoded) / fps
    else:
        if frame_times.size < decoded:
            raise InputError(f"has {frame_times.size} frames but the videos have {decoded}", field="frame_times")
        times = frame_times[:decoded]
    return Keypoints(times=times, views=views)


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
