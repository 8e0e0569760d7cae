"""Camera calibrations: ZED ``.conf`` files and camera TOML files.

Both become a list of :class:`Camera` in one world frame. For a ZED file the world
frame is the left camera's; for a TOML file it is the file's own world frame.

ZED convention (as the manufacturer's OpenCV sample reads it): the rotation vector
``(RX_<RES>, CV_<RES>, RZ_<RES>)`` is a Rodrigues vector and, with the translation
``(-Baseline, TY, TZ)`` in millimetres, maps left-camera coordinates to right-camera
coordinates, ``X_right = R X_left + T`` (OpenCV's ``stereoCalibrate`` convention).
"""

from __future__ import annotations

import configparser
import math
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError

ZED_RESOLUTIONS: dict[str, tuple[int, int]] = {
    "2K": (2208, 1242),
    "FHD": (1920, 1080),
    "HD": (1280, 720),
    "VGA": (672, 376),
}


@dataclass(frozen=True)
class Camera:
    """A calibrated pinhole camera with Brown-Conrady distortion.

    ``rotation`` and ``translation`` map world to camera coordinates,
    ``X_cam = rotation @ X_world + translation`` (metres).
    """

    name: str
    matrix: np.ndarray
    distortion: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    size: tuple[int, int]

    @property
    def extrinsic(self) -> np.ndarray:
        """The 3x4 matrix ``[R | t]`` acting on normalised image coordinates."""
        return np.hstack([self.rotation, self.translation.reshape(3, 1)])

    @property
    def centre(self) -> np.ndarray:
        """Camera centre in world coordinates."""
        return -self.rotation.T @ self.translation


def load_calibration(path: Path, *, image_size: tuple[int, int] | None = None) -> list[Camera]:
    """Read a calibration file from disk; see :func:`parse_calibration`."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise InputError(f"cannot be read ({exc.strerror})", file=Path(path).name) from exc
    return parse_calibration(data, name=Path(path).name, image_size=image_size)


def parse_calibration(data: bytes, *, name: str, image_size: tuple[int, int] | None = None) -> list[Camera]:
    """Parse a calibration, choosing the format by the file name's extension.

    Parameters
    ----------
    data : bytes
        A ZED ``.conf``, a camera ``.toml`` or a Qualisys ``.qca.txt`` file's content.
    name : str
        The file's name (its extension selects the format; it is named in errors).
    image_size : (width, height), optional
        Size of each view; selects the ZED resolution section and is checked against
        a TOML camera's ``size``.
    """
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"is not UTF-8 text (byte {exc.start})", file=name) from exc
    suffix = Path(name).suffix.lower()
    if suffix == ".conf":
        return read_zed_conf(text, image_size=image_size, file=name)
    if suffix == ".toml":
        return read_camera_toml(text, image_size=image_size, file=name)
    if name.lower().endswith(".qca.txt"):
        return read_qca(text, file=name)
    raise InputError(
        "unknown calibration format: use a ZED .conf, a camera .toml or a Qualisys .qca.txt file", file=name
    )


def _qca_number(attributes: dict[str, str], key: str, file: str, camera: str) -> float:
    try:
        value = float(attributes[key])
    except KeyError:
        raise InputError("is missing", file=file, field=f"camera {camera}: {key}") from None
    except ValueError:
        raise InputError(f"is not a number ({attributes[key]!r})", file=file, field=f"camera {camera}: {key}") from None
    if not math.isfinite(value):
        raise InputError("is not finite", file=file, field=f"camera {camera}: {key}")
    return value


def read_qca(text: str, *, file: str = "calibration.qca.txt") -> list[Camera]:
    """Cameras of a Qualisys Track Manager calibration export (``.qca.txt``, XML), as Pose2Sim ships it.

    Each ``<camera serial=...>`` gives ``fov_video`` (the sensor window in pixels), ``intrinsic``
    (focal lengths and principal point in 1/64 pixel, two radial and two tangential terms) and
    ``transform`` (the camera's position in mm and its orientation, ``r11``..``r33``). Qualisys' camera
    axes differ from OpenCV's by a half turn about x; this is the one of the four candidate
    conventions that puts the subject in front of every camera of Pose2Sim's demo.

    Raises
    ------
    InputError
        Malformed XML, no camera, or a missing or non-numeric attribute, naming the camera.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise InputError(f"is not a Qualisys calibration (XML: {exc})", file=file) from exc
    cameras = []
    for node in root.iter("camera"):
        serial = node.attrib.get("serial", str(len(cameras) + 1))
        parts = {k: node.find(k) for k in ("fov_video", "transform", "intrinsic")}
        missing = [k for k, v in parts.items() if v is None]
        if missing:
            raise InputError(f"lacks <{', '.join(missing)}>", file=file, field=f"camera {serial}")
        fov, pose, lens = (parts[k].attrib for k in ("fov_video", "transform", "intrinsic"))
        value = partial(_qca_number, file=file, camera=serial)
        left, top = value(fov, "left"), value(fov, "top")
        size = (int(value(fov, "right") - left + 1), int(value(fov, "bottom") - top + 1))
        matrix = np.array(
            [
                [value(lens, "focalLengthU") / 64, 0, value(lens, "centerPointU") / 64 - left],
                [0, value(lens, "focalLengthV") / 64, value(lens, "centerPointV") / 64 - top],
                [0, 0, 1],
            ]
        )
        terms = ("radialDistortion1", "radialDistortion2", "tangentalDistortion1", "tangentalDistortion2")
        distortion = np.array([value(lens, k) for k in terms] + [0.0])
        orientation = np.array([[value(pose, f"r{a}{b}") for b in "123"] for a in "123"])
        rotation = np.diag([1.0, -1.0, -1.0]) @ orientation
        centre = np.array([value(pose, k) for k in "xyz"]) / 1000.0
        cameras.append(Camera(serial, matrix, distortion, rotation, -rotation @ centre, size))
    if not cameras:
        raise InputError("holds no <camera>", file=file)
    return cameras


def _number(section: configparser.SectionProxy, key: str, file: str, default: float | None = None) -> float:
    raw = section.get(key)
    if raw is None:
        if default is not None:
            return default
        raise InputError("is missing", file=file, field=f"[{section.name}] {key}")
    try:
        value = float(raw)
    except ValueError as exc:
        raise InputError(f"is not a number ({raw!r})", file=file, field=f"[{section.name}] {key}") from exc
    if not math.isfinite(value):
        raise InputError("is not finite", file=file, field=f"[{section.name}] {key}")
    return value


def _intrinsics(section: configparser.SectionProxy, file: str) -> tuple[np.ndarray, np.ndarray]:
    fx, fy, cx, cy = (_number(section, k, file) for k in ("fx", "fy", "cx", "cy"))
    if fx <= 0 or fy <= 0:
        raise InputError("focal lengths must be positive", file=file, field=f"[{section.name}] fx/fy")
    dist = np.array([_number(section, k, file, 0.0) for k in ("k1", "k2", "p1", "p2", "k3")])
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]), dist


def _zed_resolution(available: list[str], image_size: tuple[int, int] | None, file: str) -> str:
    """The resolution section to read: the only one, or the one of ``image_size``."""
    if image_size is None:
        if len(available) > 1:
            raise InputError(
                f"holds several resolutions ({', '.join(available)}): give image_size in trial.json", file=file
            )
        return available[0]
    matches = [r for r in available if ZED_RESOLUTIONS[r] == tuple(image_size)]
    if not matches:
        offered = ", ".join(f"{r} {w}x{h}" for r in available for (w, h) in [ZED_RESOLUTIONS[r]])
        raise InputError(f"does not cover the image size {image_size[0]}x{image_size[1]} (it has {offered})", file=file)
    return matches[0]


def read_zed_conf(
    text: str, *, image_size: tuple[int, int] | None = None, file: str = "calibration.conf"
) -> list[Camera]:
    """Parse a ZED calibration file into left and right :class:`Camera` objects."""
    parser = configparser.ConfigParser()
    parser.optionxform = str  # keys are case-sensitive in ZED files (CV_HD, RX_HD)
    try:
        parser.read_string(text)
    except configparser.Error as exc:
        raise InputError(f"is not a valid ZED calibration file ({exc.message.splitlines()[0]})", file=file) from exc
    available = [
        res
        for res in ZED_RESOLUTIONS
        if parser.has_section(f"LEFT_CAM_{res}") and parser.has_section(f"RIGHT_CAM_{res}")
    ]
    if not available:
        raise InputError("has no [LEFT_CAM_<RES>] and [RIGHT_CAM_<RES>] sections", file=file)
    if not parser.has_section("STEREO"):
        raise InputError("has no [STEREO] section", file=file)
    res = _zed_resolution(available, image_size, file)
    stereo = parser["STEREO"]
    baseline_mm = _number(stereo, "Baseline", file)
    if baseline_mm <= 0:
        raise InputError("must be positive", file=file, field="[STEREO] Baseline")
    ty, tz = _number(stereo, "TY", file, 0.0), _number(stereo, "TZ", file, 0.0)
    rvec = np.array([_number(stereo, f"{k}_{res}", file, 0.0) for k in ("RX", "CV", "RZ")])
    rotation, _ = cv2.Rodrigues(rvec)
    translation = np.array([-baseline_mm, ty, tz]) / 1000.0
    size = ZED_RESOLUTIONS[res]
    k_left, d_left = _intrinsics(parser[f"LEFT_CAM_{res}"], file)
    k_right, d_right = _intrinsics(parser[f"RIGHT_CAM_{res}"], file)
    return [
        Camera("left", k_left, d_left, np.eye(3), np.zeros(3), size),
        Camera("right", k_right, d_right, rotation, translation, size),
    ]


def _matrix(value: object, shape: tuple[int, ...], file: str, field: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"must be numbers of shape {shape}", file=file, field=field) from exc
    if array.shape != shape or not np.all(np.isfinite(array)):
        raise InputError(f"must be finite numbers of shape {shape}, got shape {array.shape}", file=file, field=field)
    return array


def read_camera_toml(
    text: str, *, image_size: tuple[int, int] | None = None, file: str = "calibration.toml"
) -> list[Camera]:
    """Parse a camera TOML file (one table per camera, OpenCV/Pose2Sim convention)."""
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"is not valid TOML ({exc})", file=file) from exc
    cameras = []
    for key, table in document.items():
        if not isinstance(table, dict) or "matrix" not in table:
            continue
        name = str(table.get("name", key))
        size_arr = _matrix(table.get("size"), (2,), file, f"[{key}] size")
        size = (round(size_arr[0]), round(size_arr[1]))
        if image_size is not None and tuple(image_size) != size:
            raise InputError(
                f"camera size {size[0]}x{size[1]} does not match the image size {image_size[0]}x{image_size[1]}",
                file=file,
                field=f"[{key}] size",
            )
        if table.get("fisheye", False):
            raise InputError("fisheye cameras are not supported", file=file, field=f"[{key}] fisheye")
        matrix = _matrix(table.get("matrix"), (3, 3), file, f"[{key}] matrix")
        raw_dist = np.asarray(table.get("distortions", [0, 0, 0, 0]), dtype=float).ravel()
        if raw_dist.size not in (4, 5) or not np.all(np.isfinite(raw_dist)):
            raise InputError("must hold 4 or 5 finite numbers", file=file, field=f"[{key}] distortions")
        dist = np.zeros(5)
        dist[: raw_dist.size] = raw_dist
        rvec = _matrix(table.get("rotation"), (3,), file, f"[{key}] rotation")
        translation = _matrix(table.get("translation"), (3,), file, f"[{key}] translation")
        rotation, _ = cv2.Rodrigues(rvec)
        cameras.append(Camera(name, matrix, dist, rotation, translation, size))
    if len(cameras) < 2:
        raise InputError(f"needs at least two cameras, found {len(cameras)}", file=file)
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        raise InputError("camera names must be unique", file=file)
    return cameras


def camera_to_toml_table(camera: Camera) -> dict[str, object]:
    """The TOML table of one camera (inverse of :func:`read_camera_toml`)."""
    rvec, _ = cv2.Rodrigues(camera.rotation)
    return {
        "name": camera.name,
        "size": [int(camera.size[0]), int(camera.size[1])],
        "matrix": camera.matrix.tolist(),
        "distortions": camera.distortion[:4].tolist(),
        "rotation": rvec.ravel().tolist(),
        "translation": camera.translation.tolist(),
        "fisheye": False,
    }
