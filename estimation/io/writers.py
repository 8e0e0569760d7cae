"""The one CSV writer of the core: sensor logs and ``keypoints.csv`` as the readers take them."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .tables import JOINTS


def write_csv(path: Path, header: Sequence[str], columns: Sequence[Sequence[object]], formats: Sequence[str]) -> None:
    """Write equal-length ``columns`` under ``header``, each cell by its ``%``-format (``"%.4f"``, ``"%s"``)."""
    template = ",".join(formats)
    lines = [",".join(header), *(template % row for row in zip(*columns, strict=True))]
    Path(path).write_text("\n".join(lines) + "\n")


def write_keypoints_csv(
    path: Path, times: np.ndarray, views: dict[str, np.ndarray], *, time_format: str = "%.4f"
) -> None:
    """The contract's ``keypoints.csv``: frame by frame, view by view, joint by joint; missing detections left out.

    Parameters
    ----------
    times : ndarray, shape (n_frames,)
    views : dict of str to ndarray, shape (n_frames, len(JOINTS), 3)
        ``x, y, confidence`` per joint (``nan`` x where not detected).
    """
    names = list(views)
    stacked = np.stack([views[v] for v in names], axis=1)  # (frames, views, joints, 3)
    frame, view, joint = np.nonzero(np.isfinite(stacked[..., 0]))
    values = stacked[frame, view, joint]
    write_csv(
        path,
        ("time_s", "view", "joint", "x_px", "y_px", "confidence"),
        [times[frame], [names[v] for v in view], [JOINTS[j] for j in joint], *values.T],
        [time_format, "%s", "%s", "%.2f", "%.2f", "%.3f"],
    )
