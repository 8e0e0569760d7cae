"""OpenPose's per-frame ``*_keypoints.json`` files (BODY_25 or COCO-18), one folder per view."""

from __future__ import annotations

import json

import numpy as np

from ..errors import InputError
from .tables import JOINTS, text_of

# OpenPose keypoint indices of our joints (BODY_25 and COCO-18 layouts).
_OPENPOSE_LAYOUTS = {
    25: {
        "hip_left": 12,
        "hip_right": 9,
        "knee_left": 13,
        "knee_right": 10,
        "ankle_left": 14,
        "ankle_right": 11,
        "shoulder_left": 5,
        "shoulder_right": 2,
    },
    18: {
        "hip_left": 11,
        "hip_right": 8,
        "knee_left": 12,
        "knee_right": 9,
        "ankle_left": 13,
        "ankle_right": 10,
        "shoulder_left": 5,
        "shoulder_right": 2,
    },
}


def read_openpose_frames(frames: list[tuple[str, bytes]]) -> np.ndarray:
    """Read one view's OpenPose ``*_keypoints.json`` files, in frame order.

    Each file may hold several people; the person with the highest summed
    confidence over :data:`JOINTS` is taken (the patient fills the frame).

    Returns
    -------
    ndarray, shape (n_frames, len(JOINTS), 3)
    """
    out = np.full((len(frames), len(JOINTS), 3), np.nan)
    for frame, (name, data) in enumerate(frames):
        try:
            document = json.loads(text_of(data, name))
        except json.JSONDecodeError as exc:
            raise InputError(f"is not valid JSON (line {exc.lineno})", file=name) from exc
        except RecursionError:
            raise InputError("nests arrays or objects too deeply to be read", file=name) from None
        people = document.get("people", []) if isinstance(document, dict) else None
        if not isinstance(people, list):
            raise InputError("must hold a 'people' list", file=name, field="people")
        best, best_score = None, -1.0
        for person_number, person in enumerate(people):
            flat = person.get("pose_keypoints_2d") if isinstance(person, dict) else None
            if not isinstance(flat, list) or len(flat) // 3 not in _OPENPOSE_LAYOUTS or len(flat) % 3:
                raise InputError(
                    "pose_keypoints_2d must hold 25 (BODY_25) or 18 (COCO) triplets",
                    file=name,
                    field=f"people[{person_number}].pose_keypoints_2d",
                )
            try:
                points = np.asarray(flat, dtype=float).reshape(-1, 3)
            except (TypeError, ValueError):
                raise InputError(
                    "must hold numbers", file=name, field=f"people[{person_number}].pose_keypoints_2d"
                ) from None
            layout = _OPENPOSE_LAYOUTS[points.shape[0]]
            ours = points[[layout[j] for j in JOINTS]]
            score = float(np.nansum(ours[:, 2]))
            if score > best_score:
                best, best_score = ours, score
        if best is not None:
            best = best.copy()
            best[best[:, 2] <= 0] = np.nan
            out[frame] = best
    return out
