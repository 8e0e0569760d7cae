"""Writing a trial bundle as a clinic sends it, and the truth beside the cohort where the pipeline never looks."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from .capture import JOINT_NAMES, Lens


def write_csv(path: Path, header: Sequence[str], columns: Sequence[Sequence[object]], formats: Sequence[str]) -> None:
    template = ",".join(formats)
    lines = [",".join(header), *(template % row for row in zip(*columns, strict=True))]
    Path(path).write_text("\n".join(lines) + "\n")


def write_keypoints(path: Path, times: np.ndarray, views: dict[str, np.ndarray]) -> None:
    """``keypoints.csv`` of the data-formats contract, frame by frame, view by view; missed joints left out."""
    names = list(views)
    stacked = np.stack([views[v] for v in names], axis=1)
    frame, view, joint = np.nonzero(np.isfinite(stacked[..., 0]))
    values = stacked[frame, view, joint]
    write_csv(
        path,
        ("time_s", "view", "joint", "x_px", "y_px", "confidence"),
        [times[frame], [names[v] for v in view], [JOINT_NAMES[j] for j in joint], *values.T],
        ["%.3f", "%s", "%s", "%.2f", "%.2f", "%.3f"],
    )


def zed_conf(left: Lens, right: Lens) -> str:
    """A ZED ``.conf`` calibration at HD: the left camera is the world frame."""
    rvec, _ = cv2.Rodrigues(right.rotation)
    lines = []
    for label, cam in (("LEFT", left), ("RIGHT", right)):
        k, d = cam.matrix, cam.distortion
        lines += [
            f"[{label}_CAM_HD]",
            f"fx={k[0, 0]:.6f}",
            f"fy={k[1, 1]:.6f}",
            f"cx={k[0, 2]:.6f}",
            f"cy={k[1, 2]:.6f}",
        ]
        lines += [f"k1={d[0]:.8f}", f"k2={d[1]:.8f}", f"p1={d[2]:.8f}", f"p2={d[3]:.8f}", f"k3={d[4]:.8f}", ""]
    t_mm = right.translation * 1000.0
    lines += ["[STEREO]", f"Baseline={-t_mm[0]:.6f}", f"TY={t_mm[1]:.6f}", f"TZ={t_mm[2]:.6f}"]
    lines += [f"CV_HD={rvec[1, 0]:.8f}", f"RX_HD={rvec[0, 0]:.8f}", f"RZ_HD={rvec[2, 0]:.8f}", ""]
    return "\n".join(lines)


def write_truth_series(path: Path, t: np.ndarray, x: np.ndarray, force: np.ndarray, *, rate_hz: float = 50.0) -> None:
    """The true sled displacement and plate force (camera clock), resampled to ``rate_hz``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    grid = np.arange(t[0], t[-1], 1.0 / rate_hz)
    write_csv(
        path,
        ("time_s", "displacement_m", "force_n"),
        [grid, np.interp(grid, t, x), np.interp(grid, t, force)],
        ["%.3f", "%.5f", "%.2f"],
    )
