"""Probing a video file before anything is stored: can OpenCV's FFmpeg backend read its frames?"""

from __future__ import annotations

from pathlib import Path

import cv2

from ..errors import InputError


def video_frame_count(path: Path, *, name: str) -> int:
    """Frames of a video file as OpenCV reads it; an error naming ``name`` if it cannot."""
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
