"""One trial from keypoints to the result document, by either method.

``paper``   the reference paper as written (rectify, y-regulate, DLT, PCA plane,
            distance from the start, moving average, eq. 3, plain zero crossings).
``default`` the project's best (confidence-weighted robust rail-line fit in image
            space, robust GCV P-spline, complete machine model, peak-prominence count).

A trial's own encoder and force plate never enter its estimate: they are read only by
:func:`build_result`'s scoring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .bundle import TrialData, load_bundle
from .calibration import Camera
from .displacement import first_principal_axis, merge_rail_fits, plane_displacement, rail_displacement
from .errors import InputError
from .force import machine_force, paper_force
from .geometry import project_points, rectify_stereo, regulate_y, triangulate_dlt, undistort_points
from .machine import Machine
from .repetitions import count_repetitions, repetition_table
from .scoring import count_error, encoder_displacement, estimate_clock_offset, nrmse, rmse, sample_at
from .smoothing import Track, moving_average_track, spline_track
from .tables import JOINT_INDEX

METHODS = ("paper", "default")
RESULT_FORMAT = "aclpress-result/1"
#: Prominence a peak needs to count as a repetition in the default method (fraction of the
#: set's 5-95 % range): a catch-and-push of a few centimetres is not a repetition, an
#: incomplete one (half the range or more) is. 0.25 counted every trial of the seed-1, seed-7
#: and seed-2018 small cohorts right; 0.33 and 0.45 each missed one to three.
MIN_PROMINENCE_FRACTION = 0.25
#: ... and at least this much sled travel (m): jitter of a motionless sled is no repetition.
MIN_PROMINENCE_M = 0.05
MIN_FRAMES = 8
#: Knee angle at full extension beyond which a repetition is flagged: any extension past straight.
#: On the seed-2018 cohort, normal trials peak at 157-165 degrees and hyper-extended ones at 183-187.
HYPEREXTENSION_DEG = 180.0


@dataclass(frozen=True)
class Kinematics:
    """A trial's camera-only estimate of the sled's motion."""

    method: str
    track: Track
    frames: int
    frames_used: int
    reprojection_rmse_px: float | None
    knee_angle_deg: np.ndarray | None
    frame_times: np.ndarray
    #: The joint's 3-D cloud and the fitted PCA plane (paper) or rail line (default), for the trial page.
    geometry: dict[str, Any] | None = None


def _joint_track(data: TrialData, joint: str) -> tuple[np.ndarray, np.ndarray]:
    """Pixels ``(n_views, n, 2)`` and confidence ``(n_views, n)`` of the chosen joint."""
    pixels, conf = [], []
    for cam in data.cameras:
        view = data.keypoints.views[cam.name]
        if joint == "hip_mid":
            left, right = view[:, JOINT_INDEX["hip_left"]], view[:, JOINT_INDEX["hip_right"]]
            pixels.append(0.5 * (left[:, :2] + right[:, :2]))
            conf.append(np.fmin(left[:, 2], right[:, 2]) * (np.isfinite(left[:, 2]) & np.isfinite(right[:, 2])))
        else:
            point = view[:, JOINT_INDEX[joint]]
            pixels.append(point[:, :2])
            conf.append(point[:, 2])
    conf_arr = np.nan_to_num(np.asarray(conf), nan=0.0)
    return np.asarray(pixels), conf_arr


def _window(data: TrialData) -> tuple[float, float]:
    times = data.keypoints.times
    start, end = float(times[0]), float(times[-1])
    if data.trial.window_s is not None:
        start, end = max(start, data.trial.window_s[0]), min(end, data.trial.window_s[1])
    inside = int(np.sum((times >= start) & (times <= end)))
    if end <= start or inside < MIN_FRAMES:
        raise InputError(
            f"holds {inside} camera frames; at least {MIN_FRAMES} are needed", file="trial.json", field="window_s"
        )
    return start, end


def _reprojection_rmse(
    cameras: list[Camera], world: np.ndarray, pixels: np.ndarray, usable: np.ndarray
) -> float | None:
    errors = []
    for v, cam in enumerate(cameras):
        ok = usable[v] & np.all(np.isfinite(world), axis=1)
        if ok.any():
            errors.append(np.sum((project_points(cam, world[ok]) - pixels[v, ok]) ** 2, axis=1))
    if not errors:
        return None
    return float(np.sqrt(np.mean(np.concatenate(errors))))


def _knee_angles(data: TrialData) -> np.ndarray | None:
    """Knee angle of the trial's leg in the first view (degrees; above 180 is hyper-extension).

    The camera looks at the machine from the side, so the sagittal plane is close to the
    image plane and the 2-D angle needs no depth (which a stereo pair 4 m away resolves
    poorly). The sign is fixed by the flexed start of the trial.
    """
    view = data.keypoints.views[data.cameras[0].name]
    leg = data.trial.leg
    pts = [undistort_points(data.cameras[0], view[:, JOINT_INDEX[f"{j}_{leg}"], :2]) for j in ("hip", "knee", "ankle")]
    hip, knee, ankle = pts
    thigh, shank = hip - knee, ankle - knee
    cross = thigh[:, 0] * shank[:, 1] - thigh[:, 1] * shank[:, 0]
    dot = np.sum(thigh * shank, axis=1)
    interior = np.degrees(np.abs(np.arctan2(cross, dot)))
    ok = np.isfinite(interior)
    if ok.sum() < MIN_FRAMES:
        return None
    first = np.flatnonzero(ok)[:MIN_FRAMES]
    reference = np.sign(np.median(cross[first]))
    return np.where(np.sign(cross) == reference, interior, 360.0 - interior)


def estimate_kinematics(data: TrialData, *, method: str = "default") -> Kinematics:
    """Camera-only sled displacement, velocity and acceleration of one trial.

    Parameters
    ----------
    data : TrialData
        A loaded bundle (:func:`estimation.bundle.load_bundle`).
    method : {'paper', 'default'}

    Raises
    ------
    InputError
        Too few usable frames, or no two views seeing the joint.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    window = _window(data)
    times = data.keypoints.times
    if method == "paper":
        track, used, rms, geometry = _paper_track(data, window)
    else:
        track, used, rms, geometry = _default_track(data, window)
    inside = (times >= window[0]) & (times <= window[1])
    return Kinematics(
        method=method,
        track=track,
        frames=int(inside.sum()),
        frames_used=int(np.sum(used & inside)),
        reprojection_rmse_px=rms,
        knee_angle_deg=_knee_angles(data),
        frame_times=times,
        geometry=geometry,
    )


def _stereo_frames(pixels: np.ndarray, conf: np.ndarray) -> int:
    usable = np.all(np.isfinite(pixels), axis=2) & (conf > 0)
    return int(np.sum(usable.sum(axis=0) >= 2))


def _too_few_frames(data: TrialData, count: int) -> InputError:
    return InputError(
        f"the joint {data.trial.joint} is seen by two views in {count} frames; at least {MIN_FRAMES} are needed",
        file=data.trial.keypoints if isinstance(data.trial.keypoints, str) else "keypoints",
        field="joint",
    )


def _cloud(points: np.ndarray, limit: int = 400) -> list[list[float]]:
    """At most ``limit`` finite points, evenly taken, rounded to 0.1 mm (for the result document)."""
    finite = points[np.all(np.isfinite(points), axis=1)]
    step = max(1, int(np.ceil(finite.shape[0] / limit)))
    return np.round(finite[::step], 4).tolist()


def _paper_track(
    data: TrialData, window: tuple[float, float]
) -> tuple[Track, np.ndarray, float | None, dict[str, Any] | None]:
    """Rectify, y-regulate, DLT, PCA plane, distance from the start, moving average."""
    cameras = data.cameras
    pixels, conf = _joint_track(data, data.trial.joint)
    count = _stereo_frames(pixels, conf)
    if count < MIN_FRAMES:
        raise _too_few_frames(data, count)
    if len(cameras) == 2:
        rect = rectify_stereo(cameras[0], cameras[1])
        left = undistort_points(cameras[0], pixels[0], rotation=rect.rotation_left, projection=rect.projection_left)
        right = undistort_points(cameras[1], pixels[1], rotation=rect.rotation_right, projection=rect.projection_right)
        left, right = regulate_y(left, right)
        world = triangulate_dlt(rect.projections_world(), np.stack([left, right]))
    else:
        normalised = np.stack([undistort_points(c, pixels[v]) for v, c in enumerate(cameras)])
        world = triangulate_dlt(np.stack([c.extrinsic for c in cameras]), normalised)
    displacement = plane_displacement(world)
    track = moving_average_track(data.keypoints.times, displacement, window=window)
    usable = np.all(np.isfinite(pixels), axis=2) & (conf > 0)
    finite = world[np.all(np.isfinite(world), axis=1)]
    centre, normal = first_principal_axis(finite)
    geometry = {
        "points_m": _cloud(world),
        "plane": {"centre_m": centre.round(4).tolist(), "normal": normal.round(6).tolist()},
    }
    return track, np.isfinite(displacement), _reprojection_rmse(cameras, world, pixels, usable), geometry


def _default_track(
    data: TrialData, window: tuple[float, float]
) -> tuple[Track, np.ndarray, float | None, dict[str, Any] | None]:
    """Rail-line fit per keypoint (each hip on its own for ``hip_mid``), merged, then the P-spline.

    Fitting each hip on its own instead of their midpoint keeps the frames where one hip is
    missed and weights the far, noisier hip less (3.8 % instead of 4.0 % displacement NRMSE,
    6.6 % instead of 6.9 % force NRMSE on 30 trials of the seed-2018 small cohort).
    """
    cameras = data.cameras
    joints = ("hip_left", "hip_right") if data.trial.joint == "hip_mid" else (data.trial.joint,)
    fits, best = [], 0
    for joint in joints:
        pixels, conf = _joint_track(data, joint)
        count = _stereo_frames(pixels, conf)
        best = max(best, count)
        if count >= MIN_FRAMES:
            normalised = np.stack([undistort_points(c, pixels[v]) for v, c in enumerate(cameras)])
            fits.append(rail_displacement(cameras, normalised, conf))
    if not fits:
        raise _too_few_frames(data, best)
    position, information = merge_rail_fits(fits)
    times = data.keypoints.times
    track = spline_track(times, position, information, window=window, zero_at=float(times[0]))
    inlier_res = np.concatenate([f.residual_px[f.inliers] for f in fits])
    rms = float(np.sqrt(np.mean(inlier_res**2))) if inlier_res.size else None
    geometry = {
        "points_m": _cloud(fits[0].points),
        "line": {"origin_m": fits[0].origin.round(4).tolist(), "direction": fits[0].direction.round(6).tolist()},
    }
    return track, np.isfinite(position) & (information > 0), rms, geometry


def estimate_force(kin: Kinematics, data: TrialData, *, machine: Machine | None = None) -> np.ndarray | None:
    """Foot-plate force on the kinematics' grid; ``None`` without the patient's and the stack's mass."""
    trial = data.trial
    if trial.patient_mass_kg is None or trial.weight_mass_kg is None:
        return None
    machine = machine or trial.machine
    if kin.method == "paper":
        return paper_force(
            kin.track.acceleration_mps2,
            machine=machine,
            patient_mass_kg=trial.patient_mass_kg,
            weight_mass_kg=trial.weight_mass_kg,
        )
    return machine_force(
        kin.track.acceleration_mps2,
        kin.track.velocity_mps,
        machine=machine,
        patient_mass_kg=trial.patient_mass_kg,
        weight_mass_kg=trial.weight_mass_kg,
    )


@dataclass(frozen=True)
class Measured:
    """Ground truth on the kinematics' grid (``nan`` where the sensor does not reach)."""

    clock_offset_s: float
    displacement_m: np.ndarray | None
    force_n: np.ndarray | None
    peak_force_n: float | None


def measure(kin: Kinematics, data: TrialData) -> Measured | None:
    """Encoder and force plate resampled to the estimate's grid, clocks aligned if asked."""
    if data.encoder is None and data.force_plate is None:
        return None
    grid = kin.track.time_s
    offset = 0.0
    displacement = force = peak = None
    if data.encoder is not None:
        enc_t, counts = data.encoder
        enc_x = encoder_displacement(counts, data.trial.machine)
        if data.trial.align_clocks:
            offset = estimate_clock_offset(grid, kin.track.displacement_m, enc_t, enc_x)
        displacement = sample_at(enc_t, enc_x, grid, offset_s=offset)
    if data.force_plate is not None:
        fp_t, fp_f = data.force_plate
        force = sample_at(fp_t, fp_f, grid, offset_s=offset)
        inside = (fp_t >= grid[0] + offset) & (fp_t <= grid[-1] + offset)
        peak = float(np.max(fp_f[inside])) if inside.any() else None
    return Measured(offset, displacement, force, peak)


def _series(values: np.ndarray | None, digits: int) -> list[float | None] | None:
    if values is None:
        return None
    return [None if not math.isfinite(v) else round(float(v), digits) for v in values]


def _clean(value: Any) -> Any:
    """JSON-safe copy: non-finite floats become ``None``."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_clean(v) for v in value]
    return value


def _count(kin_method: str, displacement: np.ndarray) -> int:
    if kin_method == "paper":
        return count_repetitions(displacement)
    return count_repetitions(
        displacement, min_prominence_fraction=MIN_PROMINENCE_FRACTION, min_prominence_m=MIN_PROMINENCE_M
    )


def _repetitions(
    kin: Kinematics, track: Track, force: np.ndarray | None, machine: Machine, angles: np.ndarray | None
) -> list[dict[str, Any]]:
    reps = repetition_table(
        track.time_s,
        track.smoothed_m,
        track.velocity_mps,
        force_n=force,
        force_to_rail=math.cos(machine.alpha + machine.beta),
        min_prominence_fraction=MIN_PROMINENCE_FRACTION,
        min_prominence_m=MIN_PROMINENCE_M,
    )
    out = []
    for rep in reps:
        if angles is not None:
            in_rep = (track.time_s >= rep.start_s) & (track.time_s <= rep.end_s)
            peak_time = track.time_s[in_rep][np.argmax(track.smoothed_m[in_rep])]
            near = (np.abs(kin.frame_times - peak_time) <= 0.3) & np.isfinite(angles)
            if near.any():
                # The second largest angle near full extension: two frames must agree, so one
                # mis-detected knee does not flag (seed-2018 cohort: 16 of 20 hyper-extended
                # trials flagged, none of 485 others; the median found 12, the maximum gave 39 false flags).
                rep.knee_angle_deg = float(np.sort(angles[near])[-2] if near.sum() > 1 else angles[near][0])
                if rep.knee_angle_deg > HYPEREXTENSION_DEG:
                    rep.flags.append("hyperextension")
        out.append(rep.to_dict())
    return out


def build_result(
    data: TrialData, kin: Kinematics, *, machine: Machine | None = None, measured: Measured | None = None
) -> dict[str, Any]:
    """The result document of ``docs/formats.md`` for one trial.

    ``measured`` is :func:`measure`'s output when the caller already has it (the cohort
    run needs it for the machine fit first); it is computed here otherwise.
    """
    machine = machine or data.trial.machine
    track = kin.track
    force = estimate_force(kin, data, machine=machine)
    measured = measured if measured is not None else measure(kin, data)
    reps_est = _count(kin.method, track.smoothed_m)
    reps_meas = None
    meas_x = meas_f = None
    if measured is not None and measured.displacement_m is not None:
        meas_x = measured.displacement_m
        reps_meas = _count(kin.method, meas_x[np.isfinite(meas_x)])
    if measured is not None:
        meas_f = measured.force_n
    peak_est = float(np.max(force)) if force is not None else None
    accuracy = {
        "displacement_rmse_m": rmse(track.displacement_m, meas_x) if meas_x is not None else None,
        "displacement_nrmse": nrmse(track.displacement_m, meas_x) if meas_x is not None else None,
        "force_rmse_n": rmse(force, meas_f) if force is not None and meas_f is not None else None,
        "force_nrmse": nrmse(force, meas_f) if force is not None and meas_f is not None else None,
        "reps_error": count_error(reps_est, reps_meas),
    }
    repetitions_measured = None
    if meas_x is not None and np.all(np.isfinite(meas_x)):
        meas_track = Track(track.time_s, meas_x, meas_x, np.gradient(meas_x, track.time_s), track.time_s * 0)
        meas_force = meas_f if meas_f is not None and np.all(np.isfinite(meas_f)) else None
        repetitions_measured = _repetitions(kin, meas_track, meas_force, machine, None)
    result = {
        "format": RESULT_FORMAT,
        "pipeline_version": __version__,
        "method": kin.method,
        "displacement": {
            "time_s": _series(track.time_s, 4),
            "estimated_m": _series(track.displacement_m, 5),
            "measured_m": _series(meas_x, 5),
        },
        "force": {
            "time_s": _series(track.time_s, 4),
            "estimated_n": _series(force, 2),
            "measured_n": _series(meas_f, 2),
        },
        "reps": {"estimated": reps_est, "measured": reps_meas},
        "peak_force_n": {"estimated": peak_est, "measured": measured.peak_force_n if measured else None},
        "clock_offset_s": measured.clock_offset_s if measured else None,
        "accuracy": accuracy,
        "quality": {
            "frames": kin.frames,
            "frames_used": kin.frames_used,
            "reprojection_rmse_px": kin.reprojection_rmse_px,
        },
        "repetitions": _repetitions(kin, track, force, machine, kin.knee_angle_deg),
        "repetitions_measured": repetitions_measured,
        "geometry": kin.geometry,
        "trial": {
            "patient_id": data.trial.patient_id,
            "week": data.trial.week,
            "leg": data.trial.leg,
            "load_fraction_bw": data.trial.load_fraction_bw,
        },
        "machine": machine.to_dict(),
    }
    return _clean(result)


def run_trial(
    bundle: Path | str,
    *,
    method: str = "default",
    machine: Machine | None = None,
    calibration: Path | None = None,
    pose_regions: dict[str, tuple[int, int, int, int]] | None = None,
    overlay_dir: Path | None = None,
) -> dict[str, Any]:
    """Estimate one trial bundle and score it where it has sensors.

    This is the entry point the platform's worker calls.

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

    Returns
    -------
    dict
        The result document (JSON-ready, no NaN).

    Raises
    ------
    InputError
        Malformed or unusable input, with a message naming the file, row and field.
    """
    data = load_bundle(
        bundle, machine=machine, calibration=calibration, pose_regions=pose_regions, overlay_dir=overlay_dir
    )
    kin = estimate_kinematics(data, method=method)
    return build_result(data, kin)
