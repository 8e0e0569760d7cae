"""Markerless 2-D pose on ONNX Runtime: BlazePose (detector + landmark model) with ROI tracking.

The models are MediaPipe's BlazePose (Bazarevsky et al., "BlazePose: On-device Real-time Body
Pose tracking", 2020), converted by ``make models`` (``scripts/build_models.py``) from the
``mediapipe==0.10.14`` wheel. The decoding parameters below are those of MediaPipe's pose
graphs (``pose_detection_cpu``: SSD anchors and box decoding; ``pose_detection_to_roi`` and
``pose_landmarks_to_roi``: the rotated region of interest; ``pose_landmark_by_roi_cpu``: the
landmark tensor layout).

Per frame: if the previous frame's landmarks were confident, the next region of interest is
derived from them (tracking); otherwise the detector runs on the frame (or the machine's
region of interest in it) and the best detection's keypoints give the region.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.special import expit

from .errors import InputError
from .tables import JOINTS

#: BlazePose's 33 landmarks that the pipeline uses, by name of :data:`estimation.tables.JOINTS`.
BLAZEPOSE_INDEX = {
    "shoulder_left": 11,
    "shoulder_right": 12,
    "hip_left": 23,
    "hip_right": 24,
    "knee_left": 25,
    "knee_right": 26,
    "ankle_left": 27,
    "ankle_right": 28,
}
DETECTOR_SIZE = 224
LANDMARK_SIZE = 256
DETECTION_THRESHOLD = 0.5
PRESENCE_THRESHOLD = 0.5
ROI_SCALE = 1.25


def default_model_dir() -> Path:
    """``ACLPRESS_MODEL_DIR``, else ``build/models`` of the checkout (where ``make models`` puts them)."""
    return Path(os.environ.get("ACLPRESS_MODEL_DIR", Path(__file__).resolve().parent.parent / "build" / "models"))


def _anchors() -> np.ndarray:
    """SSD anchor centres of the pose detector (224 px input; strides 8, 16, 32, 32, 32; 2 per layer)."""
    strides = [8, 16, 32, 32, 32]
    centres = []
    layer = 0
    while layer < len(strides):
        stride = strides[layer]
        repeats = 0
        while layer < len(strides) and strides[layer] == stride:
            repeats += 2  # aspect ratio 1 plus the interpolated scale: two anchors per layer
            layer += 1
        cells = math.ceil(DETECTOR_SIZE / stride)
        for y in range(cells):
            for x in range(cells):
                centres += [((x + 0.5) / cells, (y + 0.5) / cells)] * repeats
    return np.asarray(centres)


@dataclass(frozen=True)
class Roi:
    """A rotated square region: centre and side in pixels, rotation in radians."""

    cx: float
    cy: float
    size: float
    rotation: float

    def transform(self) -> np.ndarray:
        """Affine map from image pixels to the 256-px landmark crop."""
        scale = LANDMARK_SIZE / self.size
        cos, sin = math.cos(self.rotation) * scale, math.sin(self.rotation) * scale
        # Rotate the image by -rotation about the centre so the body stands upright in the crop.
        return np.array(
            [
                [cos, sin, LANDMARK_SIZE / 2 - cos * self.cx - sin * self.cy],
                [-sin, cos, LANDMARK_SIZE / 2 + sin * self.cx - cos * self.cy],
            ]
        )


def _roi_from_points(centre: np.ndarray, scale_point: np.ndarray, *, extent: float) -> Roi:
    """MediaPipe's AlignmentPointsRects + RectTransformation: upright along centre->scale point, x1.25."""
    dx, dy = scale_point - centre
    rotation = math.pi / 2 - math.atan2(-dy, dx)
    rotation = (rotation + math.pi) % (2 * math.pi) - math.pi
    return Roi(float(centre[0]), float(centre[1]), float(extent * ROI_SCALE), rotation)


class ModelStore:
    """The converted models, checked against their manifest before use."""

    def __init__(self, folder: Path | None = None) -> None:
        import onnxruntime  # noqa: PLC0415 - only pose estimation needs it

        self.folder = Path(folder) if folder else default_model_dir()
        manifest_path = self.folder / "manifest.json"
        if not manifest_path.is_file():
            raise InputError(f"pose models are missing in {self.folder}: run `make models`", field="models")
        manifest = json.loads(manifest_path.read_text())
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = int(os.environ.get("ACLPRESS_POSE_THREADS", "1"))
        self.sessions = {}
        for name, entry in manifest["models"].items():
            path = self.folder / entry["file"]
            if not path.is_file() or hashlib.sha256(path.read_bytes()).hexdigest() != entry["sha256"]:
                raise InputError(f"pose model {entry['file']} is missing or corrupt: run `make models`", field="models")
            self.sessions[name] = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


class BlazePose:
    """BlazePose on one view: detect, then track the region of interest from frame to frame.

    Parameters
    ----------
    models : ModelStore
    region : (x0, y0, x1, y1), optional
        The machine's region of interest in pixels: the detector looks only there, so the
        patient on the machine is tracked, not a bystander.
    """

    def __init__(self, models: ModelStore, *, region: tuple[int, int, int, int] | None = None) -> None:
        self.detector = models.sessions["pose_detection"]
        self.landmarker = models.sessions["pose_landmark_full"]
        self.region = region
        self.anchors = _anchors()
        self.roi: Roi | None = None

    def detect(self, image: np.ndarray) -> Roi | None:
        """The best detection's region of interest in ``image`` (RGB), or ``None``."""
        x0, y0 = (self.region[0], self.region[1]) if self.region else (0, 0)
        view = image[self.region[1] : self.region[3], self.region[0] : self.region[2]] if self.region else image
        h, w = view.shape[:2]
        side = max(h, w)
        # Letterbox to a square, as the detector was trained.
        pad_x, pad_y = (side - w) / 2, (side - h) / 2
        square = cv2.copyMakeBorder(
            view, int(pad_y), side - h - int(pad_y), int(pad_x), side - w - int(pad_x), cv2.BORDER_CONSTANT, value=0
        )
        tensor = cv2.resize(square, (DETECTOR_SIZE, DETECTOR_SIZE), interpolation=cv2.INTER_AREA)
        tensor = (tensor.astype(np.float32) / 127.5 - 1.0)[None]
        raw_boxes, raw_scores = self._outputs(self.detector, tensor)
        scores = expit(raw_scores.reshape(-1))
        best = int(np.argmax(scores))
        if scores[best] < DETECTION_THRESHOLD:
            return None
        box = raw_boxes.reshape(-1, 12)[best]
        anchor = self.anchors[best]
        keypoints = box[4:].reshape(4, 2) / DETECTOR_SIZE + anchor  # normalised in the square
        points = keypoints * side - np.array([int(pad_x), int(pad_y)]) + np.array([x0, y0])
        extent = 2.0 * float(np.linalg.norm(points[1] - points[0]))
        return _roi_from_points(points[0], points[1], extent=extent)

    @staticmethod
    def _outputs(session, tensor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        outputs = session.run(None, {session.get_inputs()[0].name: tensor})
        boxes = next(o for o in outputs if o.shape[-1] == 12)
        scores = next(o for o in outputs if o.shape[-1] == 1)
        return boxes, scores

    def landmarks(self, image: np.ndarray, roi: Roi) -> tuple[np.ndarray, float]:
        """The 39 landmarks ``(x, y, visibility)`` in image pixels from ``roi``, and the pose presence."""
        matrix = roi.transform()
        crop = cv2.warpAffine(
            image,
            matrix,
            (LANDMARK_SIZE, LANDMARK_SIZE),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        tensor = (crop.astype(np.float32) / 255.0)[None]
        outputs = {
            o.name: v
            for o, v in zip(
                self.landmarker.get_outputs(),
                self.landmarker.run(None, {self.landmarker.get_inputs()[0].name: tensor}),
                strict=True,
            )
        }
        raw = next(v for v in outputs.values() if v.shape == (1, 195)).reshape(39, 5)
        presence = float(next(v for v in outputs.values() if v.shape == (1, 1)).reshape(()))
        inverse = cv2.invertAffineTransform(matrix)
        xy = raw[:, :2] @ inverse[:, :2].T + inverse[:, 2]
        visibility = expit(raw[:, 3])
        return np.column_stack([xy, visibility]), presence

    def __call__(self, image: np.ndarray) -> np.ndarray:
        """One frame (RGB) to ``(len(JOINTS), 3)``: x, y, confidence (``nan`` where no person)."""
        out = np.full((len(JOINTS), 3), np.nan)
        roi = self.roi or self.detect(image)
        if roi is None:
            return out
        points, presence = self.landmarks(image, roi)
        if presence < PRESENCE_THRESHOLD and self.roi is not None:
            # The track was lost: detect again on this frame.
            self.roi = None
            roi = self.detect(image)
            if roi is None:
                return out
            points, presence = self.landmarks(image, roi)
        if presence < PRESENCE_THRESHOLD:
            self.roi = None
            return out
        # Auxiliary landmarks 33 (hip centre) and 34 (scale point) give the next frame's region.
        extent = 2.0 * float(np.linalg.norm(points[34, :2] - points[33, :2]))
        self.roi = _roi_from_points(points[33, :2], points[34, :2], extent=extent)
        for j, name in enumerate(JOINTS):
            out[j] = points[BLAZEPOSE_INDEX[name]]
            out[j, 2] *= presence
        return out


@dataclass(frozen=True)
class TopDownConfig:
    """A clinic's own top-down ONNX pose model, described by a JSON file (``docs/pose.md``)."""

    model: Path
    input_size: tuple[int, int]
    mean: tuple[float, float, float]
    std: tuple[float, float, float]
    simcc_split_ratio: float
    keypoints: dict[str, int]
    min_score: float = 0.3

    @classmethod
    def read(cls, path: Path) -> TopDownConfig:
        path = Path(path)
        label = path.name
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"cannot be read as JSON ({exc})", file=label) from exc
        if not isinstance(doc, dict) or doc.get("format") != "aclpress-pose-model/1":
            raise InputError("must be 'aclpress-pose-model/1'", file=label, field="format")
        if doc.get("output") != "simcc":
            raise InputError("only SimCC outputs (RTMPose exports) are supported", file=label, field="output")
        keypoints = doc.get("keypoints")
        if not isinstance(keypoints, dict) or set(keypoints) != set(JOINTS):
            raise InputError(
                f"must give the model's index of each of {', '.join(JOINTS)}", file=label, field="keypoints"
            )
        try:
            size = tuple(int(v) for v in doc["input_size"])
            config = cls(
                model=(path.parent / doc["model"]).resolve(),
                input_size=(size[0], size[1]),
                mean=tuple(float(v) for v in doc.get("mean", (123.675, 116.28, 103.53))),
                std=tuple(float(v) for v in doc.get("std", (58.395, 57.12, 57.375))),
                simcc_split_ratio=float(doc.get("simcc_split_ratio", 2.0)),
                keypoints={k: int(v) for k, v in keypoints.items()},
                min_score=float(doc.get("min_score", 0.3)),
            )
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise InputError(f"is incomplete or malformed ({exc})", file=label) from exc
        if not config.model.is_file():
            raise InputError(f"names a model file that does not exist ({doc['model']})", file=label, field="model")
        return config


class TopDownOnnx:
    """A top-down ONNX model with SimCC outputs (e.g. an RTMPose export), on BlazePose's person regions.

    The person region comes from BlazePose's detector (or, once tracking, from the previous
    frame's region), rotated upright and cropped to the model's input size; the two SimCC
    vectors per keypoint give x and y by their argmax divided by the split ratio (Li et al.,
    "SimCC", ECCV 2022), mapped back through the inverse crop. Confidence is the smaller of the
    two vectors' maxima.
    """

    def __init__(self, models: ModelStore, config: TopDownConfig, *, region=None) -> None:
        import onnxruntime  # noqa: PLC0415

        self.config = config
        self.person = BlazePose(models, region=region)
        self.session = onnxruntime.InferenceSession(str(config.model), providers=["CPUExecutionProvider"])

    def crop_transform(self, roi: Roi) -> np.ndarray:
        """Affine map from image pixels to the model's input (upright, aspect kept, ROI's long side fits)."""
        width, height = self.config.input_size
        scale = min(width, height) / roi.size
        cos, sin = math.cos(roi.rotation) * scale, math.sin(roi.rotation) * scale
        return np.array(
            [
                [cos, sin, width / 2 - cos * roi.cx - sin * roi.cy],
                [-sin, cos, height / 2 + sin * roi.cx - cos * roi.cy],
            ]
        )

    def keypoints_in(self, image: np.ndarray, roi: Roi) -> np.ndarray:
        width, height = self.config.input_size
        matrix = self.crop_transform(roi)
        crop = cv2.warpAffine(image, matrix, (width, height), flags=cv2.INTER_LINEAR, borderValue=0)
        tensor = (
            (crop.astype(np.float32) - np.array(self.config.mean, np.float32)) / np.array(self.config.std, np.float32)
        ).transpose(2, 0, 1)[None]
        simcc_x, simcc_y = self.session.run(None, {self.session.get_inputs()[0].name: tensor})[:2]
        xs, ys = simcc_x[0], simcc_y[0]
        crop_xy = np.column_stack([xs.argmax(axis=1), ys.argmax(axis=1)]) / self.config.simcc_split_ratio
        score = np.minimum(xs.max(axis=1), ys.max(axis=1))
        inverse = cv2.invertAffineTransform(matrix)
        xy = crop_xy @ inverse[:, :2].T + inverse[:, 2]
        return np.column_stack([xy, score])

    def __call__(self, image: np.ndarray) -> np.ndarray:
        out = np.full((len(JOINTS), 3), np.nan)
        self.person(image)  # keeps BlazePose's region track up to date
        roi = self.person.roi
        if roi is None:
            return out
        points = self.keypoints_in(image, roi)
        for j, name in enumerate(JOINTS):
            x, y, score = points[self.config.keypoints[name]]
            if score >= self.config.min_score:
                out[j] = (x, y, min(float(score), 1.0))
        return out


def make_estimator(models: ModelStore, *, region=None, config: Path | None = None):
    """BlazePose, or the top-down model of ``config`` (default: ``ACLPRESS_POSE_MODEL`` if set)."""
    config = config or (Path(os.environ["ACLPRESS_POSE_MODEL"]) if os.environ.get("ACLPRESS_POSE_MODEL") else None)
    if config is None:
        return BlazePose(models, region=region)
    return TopDownOnnx(models, TopDownConfig.read(config), region=region)
