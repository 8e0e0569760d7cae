"""Trial bundles: a folder, or a zip of that folder, holding ``trial.json`` and its files.

:func:`load_bundle` validates ``trial.json`` field by field and reads every file it
names into a :class:`TrialData`, ready for :func:`estimation.run_trial`.
"""

from __future__ import annotations

import json
import math
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

import cv2
import numpy as np

from .calibration import Camera, load_calibration, parse_calibration
from .errors import InputError
from .machine import Machine, machine_from_dict
from .tables import Keypoints, read_frame_times, read_keypoints_csv, read_openpose_frames, read_time_series

TRIAL_FORMAT = "aclpress-trial/1"
JOINT_CHOICES = ("hip_mid", "hip_left", "hip_right")
#: Cap on what a zip may decompress to (a 35-s stereo recording is far below it).
MAX_UNZIPPED_BYTES = 8 * 1024**3


class BundleSource:
    """Read access to the members of a bundle folder or zip, by relative name."""

    def __init__(self, path: Path, *, max_bytes: int = MAX_UNZIPPED_BYTES) -> None:
        self.path = Path(path)
        self.max_bytes = max_bytes
        self._zip: zipfile.ZipFile | None = None
        self._prefix = ""
        self._extracted = 0
        if self.path.is_dir():
            return
        if not self.path.is_file():
            raise InputError("does not exist", file=str(path))
        try:
            self._zip = zipfile.ZipFile(self.path)
        except zipfile.BadZipFile as exc:
            raise InputError("is neither a folder nor a zip file", file=self.path.name) from exc
        infos = self._zip.infolist()
        total = 0
        for info in infos:
            _check_member_name(info.filename, self.path.name)
            if (info.external_attr >> 16) & 0o170000 == 0o120000:
                raise InputError(f"member {info.filename!r} is a symbolic link", file=self.path.name)
            total += info.file_size
        if total > max_bytes:
            raise InputError(f"decompresses to {total} bytes, over the {max_bytes}-byte limit", file=self.path.name)
        names = {info.filename for info in infos}
        if "trial.json" not in names:
            nested = [n for n in names if PurePosixPath(n).name == "trial.json" and n.count("/") == 1]
            if len(nested) != 1:
                raise InputError("holds no trial.json at its top level", file=self.path.name)
            self._prefix = nested[0][: -len("trial.json")]

    @property
    def is_zip(self) -> bool:
        return self._zip is not None

    def close(self) -> None:
        if self._zip is not None:
            self._zip.close()

    def __enter__(self) -> BundleSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def read(self, name: str) -> bytes:
        _check_member_name(name, "trial.json")
        if self._zip is None:
            target = self.path / name
            if target.is_symlink():
                raise InputError("is a symbolic link", file=name)
            try:
                return target.read_bytes()
            except FileNotFoundError:
                raise InputError("is named in trial.json but not in the bundle", file=name) from None
            except OSError as exc:
                raise InputError(f"cannot be read ({exc.strerror})", file=name) from exc
        try:
            return self._zip.read(self._prefix + name)
        except KeyError:
            raise InputError("is named in trial.json but not in the bundle", file=name) from None

    def read_check(self, name: str) -> None:
        """That ``name`` exists in the bundle (without reading it: videos are large)."""
        _check_member_name(name, "trial.json")
        exists = (self.path / name).is_file() if self._zip is None else (self._prefix + name) in self._zip.namelist()
        if not exists:
            raise InputError("is named in trial.json but not in the bundle", file=name)

    def member_names(self) -> list[str]:
        """Every regular file of a zip bundle, relative to its trial.json."""
        if self._zip is None:
            raise ValueError("member_names is for zip bundles")
        return [
            n[len(self._prefix) :] for n in self._zip.namelist() if n.startswith(self._prefix) and not n.endswith("/")
        ]

    def extract_to(self, name: str, target: Path, chunk: int = 1024 * 1024) -> None:
        """Stream one zip member to ``target``, stopping at the size cap whatever the header claims."""
        with self._zip.open(self._prefix + name) as src, open(target, "wb") as dst:
            while block := src.read(chunk):
                self._extracted += len(block)
                if self._extracted > self.max_bytes:
                    raise InputError(f"decompresses beyond the {self.max_bytes}-byte limit", file=self.path.name)
                dst.write(block)

    def list_folder(self, folder: str) -> list[str]:
        """Names of the files directly inside ``folder`` (a relative bundle path), sorted."""
        _check_member_name(folder, "trial.json")
        folder = folder.rstrip("/")
        if self._zip is None:
            base = self.path / folder
            if not base.is_dir():
                raise InputError("is named in trial.json but is not a folder of the bundle", file=folder + "/")
            return sorted(f"{folder}/{p.name}" for p in base.iterdir() if p.is_file())
        prefix = f"{self._prefix}{folder}/"
        names = sorted(
            n[len(self._prefix) :]
            for n in self._zip.namelist()
            if n.startswith(prefix) and "/" not in n[len(prefix) :] and not n.endswith("/")
        )
        if not names:
            raise InputError("is named in trial.json but is not a folder of the bundle", file=folder + "/")
        return names


def _check_member_name(name: str, file: str) -> None:
    pure = PurePosixPath(name.replace("\\", "/"))
    if pure.is_absolute() or ".." in pure.parts or (name[1:2] == ":"):
        raise InputError(f"path {name!r} leaves the bundle", file=file)


@dataclass(frozen=True)
class Trial:
    """The validated content of ``trial.json``."""

    leg: str
    patient_mass_kg: float | None = None
    load_fraction_bw: float | None = None
    weight_mass_kg: float | None = None
    window_s: tuple[float, float] | None = None
    joint: str = "hip_mid"
    machine: Machine = field(default_factory=Machine)
    calibration: str | None = None
    views: dict[str, str] | None = None
    stereo_video: str | None = None
    frame_times: str | None = None
    keypoints: str | dict[str, str] | None = None
    encoder: str | None = None
    force_plate: str | None = None
    align_clocks: bool = False
    image_size: tuple[int, int] | None = None
    patient_id: str | None = None
    week: int | None = None
    pose_regions: dict[str, tuple[int, int, int, int]] | None = None


@dataclass(frozen=True)
class TrialData:
    """Everything a trial's estimation and scoring read, in arrays."""

    trial: Trial
    cameras: list[Camera]
    keypoints: Keypoints
    encoder: tuple[np.ndarray, np.ndarray] | None
    force_plate: tuple[np.ndarray, np.ndarray] | None


def _positive(doc: dict[str, Any], key: str, *, required: bool = False, upper: float | None = None) -> float | None:
    if key not in doc or doc[key] is None:
        if required:
            raise InputError("is required", file="trial.json", field=key)
        return None
    value = doc[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise InputError(f"must be a positive number, got {value!r}", file="trial.json", field=key)
    if upper is not None and value > upper:
        raise InputError(f"must be at most {upper}, got {value}", file="trial.json", field=key)
    return float(value)


def _name(doc: dict[str, Any], key: str) -> str | None:
    value = doc.get(key)
    if value is None:
        return None
    if not isinstance(value, str) or not value.strip():
        raise InputError("must be a file name", file="trial.json", field=key)
    _check_member_name(value, "trial.json")
    return value


def parse_pose_regions(value: Any, *, file: str) -> dict[str, tuple[int, int, int, int]] | None:
    """``{"camera": [x0, y0, x1, y1], ...}``: where on each view the patient's machine is (pixels)."""
    if value is None:
        return None
    if not isinstance(value, dict):
        raise InputError("must map camera names to [x0, y0, x1, y1]", file=file, field="pose_regions")
    regions = {}
    for camera, box in value.items():
        if (
            not isinstance(box, list)
            or len(box) != 4
            or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in box)
            or box[0] >= box[2]
            or box[1] >= box[3]
        ):
            raise InputError(
                "must be [x0, y0, x1, y1] in whole pixels with x0 < x1 and y0 < y1",
                file=file,
                field=f"pose_regions.{camera}",
            )
        regions[str(camera)] = (box[0], box[1], box[2], box[3])
    return regions


def parse_trial_json(data: bytes, *, machine: Machine | None = None) -> Trial:
    """Validate ``trial.json`` field by field.

    Parameters
    ----------
    data : bytes
        The file's content.
    machine : Machine, optional
        Stored machine profile whose values fill fields the ``machine`` block leaves out.
    """
    try:
        doc = json.loads(data.decode("utf-8-sig"))
    except UnicodeDecodeError as exc:
        raise InputError(f"is not UTF-8 text (byte {exc.start})", file="trial.json") from exc
    except json.JSONDecodeError as exc:
        raise InputError(
            f"is not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})", file="trial.json"
        ) from exc
    if not isinstance(doc, dict):
        raise InputError("must hold a JSON object", file="trial.json")
    if doc.get("format") != TRIAL_FORMAT:
        raise InputError(f"must be {TRIAL_FORMAT!r}, got {doc.get('format')!r}", file="trial.json", field="format")
    leg = doc.get("leg")
    if leg not in ("left", "right"):
        raise InputError(f"must be 'left' or 'right', got {leg!r}", file="trial.json", field="leg")
    window = doc.get("window_s")
    if window is not None:
        if (
            not isinstance(window, list)
            or len(window) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in window)
            or window[0] >= window[1]
        ):
            raise InputError("must be [start, end] in seconds with start < end", file="trial.json", field="window_s")
        window = (float(window[0]), float(window[1]))
    joint = doc.get("joint", "hip_mid")
    if joint not in JOINT_CHOICES:
        raise InputError(f"must be one of {', '.join(JOINT_CHOICES)}, got {joint!r}", file="trial.json", field="joint")
    views = doc.get("views")
    if views is not None:
        if not isinstance(views, dict) or len(views) < 2:
            raise InputError("must map two or more camera names to video files", file="trial.json", field="views")
        for cam, video in views.items():
            if not isinstance(video, str):
                raise InputError("must be a file name", file="trial.json", field=f"views.{cam}")
            _check_member_name(video, "trial.json")
    keypoints = doc.get("keypoints")
    if isinstance(keypoints, dict):
        for cam, folder in keypoints.items():
            if not isinstance(folder, str):
                raise InputError("must be a folder name", file="trial.json", field=f"keypoints.{cam}")
            _check_member_name(folder, "trial.json")
    elif keypoints is not None:
        keypoints = _name(doc, "keypoints")
    align = doc.get("align_clocks", False)
    if not isinstance(align, bool):
        raise InputError("must be true or false", file="trial.json", field="align_clocks")
    size = doc.get("image_size")
    if size is not None:
        if (
            not isinstance(size, list)
            or len(size) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in size)
        ):
            raise InputError("must be [width, height] in pixels", file="trial.json", field="image_size")
        size = (size[0], size[1])
    week = doc.get("week")
    if week is not None and (isinstance(week, bool) or not isinstance(week, int) or week < 1):
        raise InputError("must be a whole number from 1", file="trial.json", field="week")
    pose_regions = parse_pose_regions(doc.get("pose_regions"), file="trial.json")
    patient_id = doc.get("patient_id")
    if patient_id is not None and not isinstance(patient_id, str):
        raise InputError("must be a string", file="trial.json", field="patient_id")
    return Trial(
        leg=leg,
        patient_mass_kg=_positive(doc, "patient_mass_kg", upper=400.0),
        load_fraction_bw=_positive(doc, "load_fraction_bw", upper=3.0),
        weight_mass_kg=_positive(doc, "weight_mass_kg", upper=500.0),
        window_s=window,
        joint=joint,
        machine=machine_from_dict(doc.get("machine"), base=machine),
        calibration=_name(doc, "calibration"),
        views=views,
        stereo_video=_name(doc, "stereo_video"),
        frame_times=_name(doc, "frame_times"),
        keypoints=keypoints,
        encoder=_name(doc, "encoder"),
        force_plate=_name(doc, "force_plate"),
        align_clocks=align,
        image_size=size,
        patient_id=patient_id,
        week=week,
        pose_regions=pose_regions,
    )


def load_bundle(
    path: Path | str,
    *,
    machine: Machine | None = None,
    calibration: Path | None = None,
    pose_regions: dict[str, tuple[int, int, int, int]] | None = None,
    overlay_dir: Path | None = None,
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

    Raises
    ------
    InputError
        Anything malformed, naming the file, row and field.
    """
    with BundleSource(Path(path)) as source:
        trial = parse_trial_json(source.read("trial.json"), machine=machine)
        cameras = _read_calibration(source, trial, calibration)
        if source.is_zip and trial.keypoints is None and (trial.views or trial.stereo_video):
            with tempfile.TemporaryDirectory(prefix="aclpress-video-") as tmp:
                return load_bundle(
                    extract_bundle(Path(path), Path(tmp)),
                    machine=machine,
                    calibration=calibration,
                    pose_regions=pose_regions,
                    overlay_dir=overlay_dir,
                )
        keypoints = _read_keypoints(
            source, trial, cameras, pose_regions=trial.pose_regions or pose_regions, overlay_dir=overlay_dir
        )
        encoder = force = None
        if trial.encoder:
            encoder = read_time_series(source.read(trial.encoder), file=trial.encoder, value_column="counts")
        if trial.force_plate:
            force = read_time_series(source.read(trial.force_plate), file=trial.force_plate, value_column="force_n")
    return TrialData(trial=trial, cameras=cameras, keypoints=keypoints, encoder=encoder, force_plate=force)


def video_bundle_keypoints(path: Path | str, *, calibration: Path | None = None) -> Keypoints:
    """Keypoints of a bundle's videos by pose estimation, whether or not it also has keypoints."""
    path = Path(path)
    with BundleSource(path) as source:
        if source.is_zip:
            with tempfile.TemporaryDirectory(prefix="aclpress-video-") as tmp:
                return video_bundle_keypoints(extract_bundle(path, Path(tmp)), calibration=calibration)
        trial = parse_trial_json(source.read("trial.json"))
        if not (trial.views or trial.stereo_video):
            raise InputError("names no video (views or stereo_video)", file="trial.json", field="views")
        cameras = _read_calibration(source, trial, calibration)
        frame_times = (
            read_frame_times(source.read(trial.frame_times), file=trial.frame_times) if trial.frame_times else None
        )
        return _keypoints_from_video(source, trial, cameras, frame_times, pose_regions=trial.pose_regions)


def video_frame_count(path: Path, *, name: str) -> int:
    """Frames of a video file as OpenCV's FFmpeg backend reads it; an error if it cannot."""
    capture = cv2.VideoCapture(str(path))
    try:
        count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) if capture.isOpened() else 0
        if count <= 0 and capture.isOpened():
            ok, _ = capture.read()
            count = 1 if ok else 0
    finally:
        capture.release()
    if count <= 0:
        raise InputError("is not a video that OpenCV can read (unknown container or codec, or no frames)", file=name)
    return count


def validate_bundle(folder: Path, *, machine: Machine | None = None, calibration: Path | None = None) -> Trial:
    """Check every file of an unpacked bundle before anything is stored.

    Like :func:`load_bundle`, and also accepts video without keypoints (videos must open
    with a frame count), since pose estimation runs later in the worker.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("is not a bundle folder", file=str(folder))
    with BundleSource(folder) as source:
        trial = parse_trial_json(source.read("trial.json"), machine=machine)
        cameras = _read_calibration(source, trial, calibration)
        names = {c.name for c in cameras}
        videos = dict(trial.views or {})
        if trial.stereo_video:
            videos["stereo"] = trial.stereo_video
        for view, video in videos.items():
            if view != "stereo" and view not in names:
                raise InputError(f"{view!r} is not a camera of the calibration", file="trial.json", field="views")
            source.read_check(video)
            video_frame_count(folder / video, name=video)
        if trial.keypoints is not None or not videos:
            _read_keypoints(source, trial, cameras)
        elif trial.frame_times:
            read_frame_times(source.read(trial.frame_times), file=trial.frame_times)
        if trial.encoder:
            read_time_series(source.read(trial.encoder), file=trial.encoder, value_column="counts")
        if trial.force_plate:
            read_time_series(source.read(trial.force_plate), file=trial.force_plate, value_column="force_n")
    return trial


def extract_bundle(archive: Path, destination: Path, *, max_bytes: int = MAX_UNZIPPED_BYTES) -> Path:
    """Unpack a bundle zip into ``destination`` safely; returns the folder holding trial.json.

    Member names may not leave the bundle, links are refused, and the declared and the
    actually written sizes are both capped at ``max_bytes``.
    """
    destination = Path(destination)
    with BundleSource(Path(archive), max_bytes=max_bytes) as source:
        for name in source.member_names():
            target = destination / name
            target.parent.mkdir(parents=True, exist_ok=True)
            source.extract_to(name, target)
    return destination


def _read_calibration(source: BundleSource, trial: Trial, fallback: Path | None) -> list[Camera]:
    if trial.calibration:
        data = source.read(trial.calibration)
        return parse_calibration(data, name=trial.calibration, image_size=trial.image_size)
    if fallback is None:
        raise InputError("names no calibration and the machine has none stored", file="trial.json", field="calibration")
    return load_calibration(Path(fallback), image_size=trial.image_size)


def _keypoints_from_video(
    source: BundleSource,
    trial: Trial,
    cameras: list[Camera],
    frame_times: np.ndarray | None,
    *,
    pose_regions: dict[str, tuple[int, int, int, int]] | None = None,
    overlay_dir: Path | None = None,
) -> Keypoints:
    """Pose estimation on the bundle's videos (folder bundles; a zip is unpacked first by load_bundle)."""
    from .video import video_keypoints  # noqa: PLC0415 - onnxruntime only when there is video

    if trial.stereo_video:
        source.read_check(trial.stereo_video)
        return video_keypoints(
            source.path / trial.stereo_video,
            cameras,
            frame_times=frame_times,
            names={"stereo": trial.stereo_video},
            regions=pose_regions,
            overlay_dir=overlay_dir,
        )
    missing = [c.name for c in cameras if c.name not in trial.views]
    if missing:
        raise InputError(f"names no video for camera {', '.join(missing)}", file="trial.json", field="views")
    for video in trial.views.values():
        source.read_check(video)
    return video_keypoints(
        {c.name: source.path / trial.views[c.name] for c in cameras},
        cameras,
        frame_times=frame_times,
        names=dict(trial.views),
        regions=pose_regions,
        overlay_dir=overlay_dir,
    )


def _read_keypoints(
    source: BundleSource,
    trial: Trial,
    cameras: list[Camera],
    *,
    pose_regions: dict[str, tuple[int, int, int, int]] | None = None,
    overlay_dir: Path | None = None,
) -> Keypoints:
    views = tuple(c.name for c in cameras)
    frame_times = None
    if trial.frame_times:
        frame_times = read_frame_times(source.read(trial.frame_times), file=trial.frame_times)
    if trial.keypoints is None:
        if trial.views or trial.stereo_video:
            return _keypoints_from_video(
                source, trial, cameras, frame_times, pose_regions=pose_regions, overlay_dir=overlay_dir
            )
        raise InputError("names neither keypoints nor video", file="trial.json", field="keypoints")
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
    unknown = [v for v in trial.keypoints if v not in views]
    if unknown:
        raise InputError(
            f"{unknown[0]!r} is not a camera of the calibration ({', '.join(views)})",
            file="trial.json",
            field="keypoints",
        )
    if len(trial.keypoints) < 2:
        raise InputError("needs OpenPose folders for at least two views", file="trial.json", field="keypoints")
    if frame_times is None:
        raise InputError("is required to time OpenPose keypoint files", file="trial.json", field="frame_times")
    arrays = {}
    for view, folder in trial.keypoints.items():
        names = [n for n in source.list_folder(folder) if n.endswith("_keypoints.json")]
        if len(names) != frame_times.size:
            raise InputError(
                f"holds {len(names)} *_keypoints.json files but frame_times has {frame_times.size} frames",
                file=folder + "/",
            )
        arrays[view] = read_openpose_frames([(n, source.read(n)) for n in names])
    for view in views:
        arrays.setdefault(view, np.full_like(next(iter(arrays.values())), np.nan))
    return Keypoints(times=frame_times, views=arrays)
