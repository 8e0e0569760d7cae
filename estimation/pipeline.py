"""One trial from its bundle to its result document, by a method of the registry."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .io import TrialData, load_bundle
from .io.trial_json import Region
from .kinematics import Kinematics, frame_gaps, knee_angles, trial_window
from .machine import Machine
from .machine_fit import with_fit
from .methods import get_method
from .result import build_result


def estimate_kinematics(data: TrialData, *, method: str = "default") -> Kinematics:
    """Camera-only sled displacement, velocity and acceleration of one trial.

    Parameters
    ----------
    data : TrialData
        A loaded bundle (:func:`estimation.load_bundle`).
    method : {'paper', 'default'}

    Raises
    ------
    InputError
        Too few usable frames, or no two views seeing the joint.
    ValueError
        An unknown method.
    """
    chosen = get_method(method)
    window = trial_window(data)
    estimate = chosen.track(data, window)
    times = data.keypoints.times
    inside = (times >= window[0]) & (times <= window[1])
    return Kinematics(
        method=chosen.name,
        track=estimate.track,
        frames=int(inside.sum()),
        frames_used=int(np.sum(estimate.used & inside)),
        reprojection_rmse_px=estimate.reprojection_rmse_px,
        knee_angle_deg=knee_angles(data),
        frame_times=times,
        geometry=estimate.geometry,
        shared_motion_px=estimate.shared_motion_px,
        shared_motion_joints=estimate.still_joints,
        mirrored_frames=estimate.mirrored_frames,
        rail_depth=estimate.rail_depth,
        frame_gaps_s=frame_gaps(times, estimate.used, window),
    )


def run_trial(
    bundle: Path | str,
    *,
    method: str = "default",
    machine: Machine | None = None,
    calibration: Path | None = None,
    pose_regions: dict[str, Region] | None = None,
    overlay_dir: Path | None = None,
    progress: Callable[[float], None] | None = None,
    fit: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Estimate one trial bundle and score it where it has sensors: the worker's entry point.

    Parameters
    ----------
    bundle : path
        Trial bundle folder or zip (``docs/formats.md``).
    method : {'paper', 'default'}
    machine : Machine, optional
        Stored machine profile; trial.json's ``machine`` block overrides it field by field.
    calibration : path, optional
        Calibration to use when the bundle has none.
    pose_regions : dict, optional
        The machine's region of interest per camera for pose estimation (video bundles),
        when trial.json gives none.
    overlay_dir : path, optional
        Where pose estimation writes a few frames with the skeleton drawn (video bundles).
    progress : callable, optional
        Called with the fraction of video frames through pose estimation (video bundles).
    fit : dict, optional
        A machine calibration's fitted fields for this trial's patient (:func:`calibrate_machine`,
        :meth:`MachineFit.machine_for`), set over the machine after trial.json's block, as the
        cohort command does.

    Returns
    -------
    dict
        The result document (JSON-ready, no NaN).

    Raises
    ------
    InputError
        Malformed or unusable input, with a message naming the file, row and field.
    """
    get_method(method)  # an unknown method fails before any file is read
    data = load_bundle(
        bundle,
        machine=machine,
        calibration=calibration,
        pose_regions=pose_regions,
        overlay_dir=overlay_dir,
        progress=progress,
    )
    machine = with_fit(data.trial.machine, fit) if fit is not None else None
    return build_result(data, estimate_kinematics(data, method=method), machine=machine)
