"""Helpers on the pose tests' real footage (the `footage` fixture in conftest reads it out of the wheels)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from estimation.io.calibration import Camera, camera_to_toml_table, read_qca


def qca(footage: Path) -> list[Camera]:
    """Pose2Sim's shipped calibration."""
    return read_qca((footage / "Calib.qca.txt").read_text(), file="Calib.qca.txt")


def stereo_bundle(footage: Path, folder: Path) -> Path:
    cameras = [c for c in qca(footage) if c.name in ("cam03", "cam04")]
    folder.mkdir()
    lines = []
    for cam in cameras:
        lines.append(f"[{cam.name}]")
        for key, value in camera_to_toml_table(cam).items():
            lines.append(f"{key} = {str(value).lower() if isinstance(value, bool) else json.dumps(value)}")
        shutil.copy(footage / f"{cam.name}.mp4", folder / f"{cam.name}.mp4")
    (folder / "calibration.toml").write_text("\n".join(lines) + "\n")
    trial = {
        "format": "aclpress-trial/1",
        "leg": "left",
        "calibration": "calibration.toml",
        "views": {c.name: f"{c.name}.mp4" for c in cameras},
    }
    (folder / "trial.json").write_text(json.dumps(trial))
    return folder
