"""Trial bundles: a folder, or a zip of that folder, holding ``trial.json`` and the files it names.

One path reads every bundle (:func:`_opened`): the archive is opened safely, trial.json
validated, the calibration read, and a zip whose keypoints must come from video is unpacked
to a scratch folder first. On it, :func:`load_bundle` reads everything into a
:class:`TrialData`, :func:`validate_bundle` checks an upload before it is stored, and
:func:`video_bundle_keypoints` runs pose estimation only.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..machine import Machine
from ..view_sync import MAX_LAG_S, estimate_view_lags, shift_views
from .archive import BundleSource, extract_bundle
from .calibration import Camera, load_calibration, parse_calibration
from .openpose import read_openpose_frames
from .tables import Keypoints, read_frame_times, read_keypoints_csv, read_time_series
from .trial_json import Region, TrialSpec, parse_trial_json
from .video import video_frame_count


@dataclass(frozen=True)
class TrialData:
    """Everything a trial's estimation and scoring read, in arrays."""

    trial: TrialSpec
    cameras: list[Camera]
    keypoints: Keypoints
    encoder: tuple[np.ndarray, np.ndarray] | None
    force_plate: tuple[np.ndarray, np.ndarray] | None


@dataclass(frozen=True)
class _Opened:
    source: BundleSource
    trial: TrialSpec
    cameras: list[Camera]


def _decodes_video(trial: TrialSpec) -> bool:
    """Whether the trial's keypoints come from its videos."""
    return trial.keypoints is None and bool(trial.videos)


@contextmanager
def _opened(
    path: Path, *, machine: Machine | None, calibration: Path | None, unpack: Callable[[TrialSpec], bool]
) -> Iterator[_Opened]:
    """The bundle's source, trial.json and calibration; a zip is unpacked first where ``unpack(trial)``."""
    with BundleSource(Path(path)) as source:
        trial = parse_trial_json(source.read("trial.json"), machine=machine)
        cameras = _read_calibration(source, trial, calibration)
        if not (source.is_zip and unpack(trial)):
            yield _Opened(source, trial, cameras)
            return
    with (
        tempfile.TemporaryDirectory(prefix="aclpress-video-") as tmp,
        BundleSource(extract_bundle(Path(path), Path(tmp))) as unpacked,
    ):
        yield _Opened(unpacked, trial, cameras)


def load_bundle(
    path: Path | str,
    *,
    machine: Machine | None = None,
    calibration: Path | None = None,
    pose_regions: dict[str, Region] | None = None,
    overlay_dir: Path | None = None,
    progress: Callable[[float], None] | None = None,
) -> TrialData:
    """Read and validate a trial bundle (folder or zip).

    Parameters
    ----------
    path : Path
        The bundle folder or zip file.
    machine : Machine, optional
        Stored machine profile (the web app's); trial.json's ``machine`` block overrides it field by field.
    calibration : Path, optional
        Calibration file to use when trial.json names none (the machine's current calibration).
    pose_regions : dict, optional
        The machine's regions of interest per camera, when trial.json gives none (video only).
    overlay_dir : Path, optional
        Where pose estimation writes a few frames with the skeleton drawn (video only).
    progress : callable, optional
        Called with the fraction of video frames through pose estimation (video only).

    Raises
    ------
    InputError
        Anything malformed, naming the file, row and field.
    """
    with _opened(Path(path), machine=machine, calibration=calibration, unpack=_decodes_video) as b:
        trial = b.trial
        if _decodes_video(trial):
            regions = trial.pose_regions or pose_regions
            keypoints = _keypoints_from_video(b, pose_regions=regions, overlay_dir=overlay_dir, progress=progress)
        else:
            keypoints = _read_keypoints(b)  # names the missing keypoints when there is no video either
        keypoints = _synchronized(keypoints, trial, b.cameras)
        encoder, force = _read_sensors(b)
    return TrialData(trial=trial, cameras=b.cameras, keypoints=keypoints, encoder=encoder, force_plate=force)


def validate_bundle(folder: Path, *, machine: Machine | None = None, calibration: Path | None = None) -> TrialSpec:
    """Check every file of an unpacked bundle before anything is stored.

    Like :func:`load_bundle`, and also accepts video without keypoints (each video must
    open with a frame count), since pose estimation runs later in the worker.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("is not a bundle folder", file=str(folder))
    with _opened(folder, machine=machine, calibration=calibration, unpack=lambda _: False) as b:
        names = {c.name for c in b.cameras}
        for view, video in b.trial.videos.items():
            if view != "stereo" and view not in names:
                raise InputError(f"{view!r} is not a camera of the calibration", file="trial.json", field="views")
            b.source.require(video)
            video_frame_count(folder / video, name=video)
        if b.trial.keypoints is not None or not b.trial.videos:
            _read_keypoints(b)
        # Every file trial.json names is read, whether or not this trial's estimate uses it.
        if b.trial.frame_times:
            read_frame_times(b.source.read(b.trial.frame_times), file=b.trial.frame_times)
        _read_sensors(b)
    return b.trial


def video_bundle_keypoints(path: Path | str, *, calibration: Path | None = None) -> Keypoints:
    """Keypoints of a bundle's videos by pose estimation, whether or not it also has keypoints."""
    with _opened(Path(path), machine=None, calibration=calibration, unpack=lambda t: bool(t.videos)) as b:
        if not b.trial.videos:
            raise InputError("names no video (views or stereo_video)", file="trial.json", field="views")
        return _synchronized(_keypoints_from_video(b, pose_regions=b.trial.pose_regions), b.trial, b.cameras)


def _synchronized(keypoints: Keypoints, trial: TrialSpec, cameras: list[Camera]) -> Keypoints:
    """The views moved onto the first camera's frame times where trial.json says they were not started together."""
    if trial.synchronize_views is False:
        return keypoints
    max_lag_s = MAX_LAG_S if trial.synchronize_views is True else float(trial.synchronize_views)
    try:
        lags = estimate_view_lags(keypoints.times, keypoints.views, cameras, max_lag_s=max_lag_s)
    except ValueError as exc:
        raise InputError(f"cannot synchronise the views: {exc}", file="trial.json", field="synchronize_views") from exc
    described = ", ".join(f"{name} {1000 * lag:+.0f} ms" for name, lag in lags.lags_s.items())
    note = (
        f"views synchronised from the keypoints (lag behind {cameras[0].name}: {described}); their median "
        f"reprojection residual went from {lags.residual_before_px:.1f} to {lags.residual_after_px:.1f} px"
    )
    return replace(
        keypoints,
        views=shift_views(keypoints.times, keypoints.views, lags.lags_s),
        notes=(*keypoints.notes, note),
        view_lags_s=lags.lags_s,
    )


def _read_calibration(source: BundleSource, trial: TrialSpec, fallback: Path | None) -> list[Camera]:
    if trial.calibration:
        return parse_calibration(source.read(trial.calibration), name=trial.calibration, image_size=trial.image_size)
    if fallback is None:
        raise InputError("names no calibration and the machine has none stored", file="trial.json", field="calibration")
    return load_calibration(Path(fallback), image_size=trial.image_size)


def _read_sensors(b: _Opened) -> tuple[tuple[np.ndarray, np.ndarray] | None, tuple[np.ndarray, np.ndarray] | None]:
    trial, source = b.trial, b.source
    encoder = force = None
    if trial.encoder:
        encoder = read_time_series(source.read(trial.encoder), file=trial.encoder, value_column="counts")
    if trial.force_plate:
        force = read_time_series(source.read(trial.force_plate), file=trial.force_plate, value_column="force_n")
    return encoder, force


def _frame_times(b: _Opened) -> np.ndarray | None:
    name = b.trial.frame_times
    return read_frame_times(b.source.read(name), file=name) if name else None


def _keypoints_from_video(
    b: _Opened,
    *,
    pose_regions: dict[str, Region] | None = None,
    overlay_dir: Path | None = None,
    progress: Callable[[float], None] | None = None,
) -> Keypoints:
    """Pose estimation on the bundle's videos (a folder: ``_opened`` unpacks a zip first)."""
    from ..pose.video import video_keypoints  # noqa: PLC0415 - onnxruntime only when there is video

    trial, source, cameras = b.trial, b.source, b.cameras
    if trial.stereo_video:
        videos: dict[str, Path] | Path = source.path / trial.stereo_video
    else:
        missing = [c.name for c in cameras if c.name not in trial.views]
        if missing:
            raise InputError(f"names no video for camera {', '.join(missing)}", file="trial.json", field="views")
        videos = {c.name: source.path / trial.views[c.name] for c in cameras}
    for video in trial.videos.values():
        source.require(video)
    return video_keypoints(
        videos,
        cameras,
        frame_times=_frame_times(b),
        names=trial.videos,
        regions=pose_regions,
        overlay_dir=overlay_dir,
        progress=progress,
    )


def _read_keypoints(b: _Opened) -> Keypoints:
    trial, source = b.trial, b.source
    views = tuple(c.name for c in b.cameras)
    if isinstance(trial.keypoints, str):
        kp = read_keypoints_csv(source.read(trial.keypoints), file=trial.keypoints, views=views)
        present = [v for v in views if np.isfinite(kp.views[v][..., 0]).any()]
        if len(present) < 2:
            raise InputError(
                f"has detections in {len(present)} view(s); at least two views are needed",
                file=trial.keypoints,
                field="view",
            )
        return kp
    if trial.keypoints is None:
        raise InputError("names neither keypoints nor video", file="trial.json", field="keypoints")
    return _read_openpose(b, views)


def _read_openpose(b: _Opened, views: tuple[str, ...]) -> Keypoints:
    folders = b.trial.keypoints
    unknown = [v for v in folders if v not in views]
    if unknown:
        raise InputError(
            f"{unknown[0]!r} is not a camera of the calibration ({', '.join(views)})",
            file="trial.json",
            field="keypoints",
        )
    if len(folders) < 2:
        raise InputError("needs OpenPose folders for at least two views", file="trial.json", field="keypoints")
    frame_times = _frame_times(b)
    if frame_times is None:
        raise InputError("is required to time OpenPose keypoint files", file="trial.json", field="frame_times")
    arrays = {}
    for view, folder in folders.items():
        names = [n for n in b.source.list_folder(folder) if n.endswith("_keypoints.json")]
        if len(names) != frame_times.size:
            raise InputError(
                f"holds {len(names)} *_keypoints.json files but frame_times has {frame_times.size} frames",
                file=folder + "/",
            )
        arrays[view] = read_openpose_frames([(n, b.source.read(n)) for n in names])
    for view in views:
        arrays.setdefault(view, np.full_like(next(iter(arrays.values())), np.nan))
    return Keypoints(times=frame_times, views=arrays)
