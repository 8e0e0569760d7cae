"""A clinic's own top-down ONNX pose model (SimCC outputs, e.g. an RTMPose export), on BlazePose's person regions."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError
from ..io.tables import JOINTS
from .blazepose import BlazePose
from .models import ModelStore
from .roi import Roi, crop_transform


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

    def keypoints_in(self, image: np.ndarray, roi: Roi) -> np.ndarray:
        width, height = self.config.input_size
        matrix = crop_transform(roi, width, height)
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
