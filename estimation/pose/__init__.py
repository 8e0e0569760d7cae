"""Markerless 2-D pose from video: BlazePose on ONNX Runtime, or a clinic's own top-down model.

``video_keypoints`` decodes each view and tracks the patient frame by frame; the models come
from ``make models`` (``docs/pose.md``). Importing this package loads no model: onnxruntime is
imported when a :class:`ModelStore` is made.
"""

from .blazepose import BlazePose
from .models import ModelStore, default_model_dir
from .roi import Roi, crop_transform
from .topdown import TopDownConfig, TopDownOnnx, make_estimator
from .video import video_keypoints, write_overlay

__all__ = [
    "BlazePose",
    "ModelStore",
    "Roi",
    "TopDownConfig",
    "TopDownOnnx",
    "crop_transform",
    "default_model_dir",
    "make_estimator",
    "video_keypoints",
    "write_overlay",
]
