"""The result document of one trial (``docs/formats.md``): the estimate, and its score where sensors exist.

A trial's own encoder and force plate are read here only, after its estimate is made:
they score it and never enter it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from . import __version__
from .calibrate import force_at_rest, interior_peak, peak_features
from .io import TrialData
from .kinematics import Kinematics, trial_window
from .machine import Machine
from .methods import get_method
from .rail_depth import depth_gain
from .repeatable_peak import repeatable_peak_block
from .repetitions import count_repetitions, repetition_peaks_on, repetition_table
from .scoring import (
    count_error,
    encoder_displacement,
    estimate_clock_offset,
    in_window,
    nrmse,
    rmse,
    sample_at,
    sensor_range,
)
from .smoothing import Track

RESULT_FORMAT = "aclpress-result/1"
#: Knee angle at full extension beyond which a repetition is flagged: any extension past straight.
#: On the seed-2018 cohort, normal trials peak at 157-165 degrees and hyper-extended ones at 183-187.
HYPEREXTENSION_DEG = 180.0


@dataclass(frozen=True)
class Measured:
    """The instrumented machine's sensors on the kinematics' grid (``nan`` where a sensor does not reach)."""

    clock_offset_s: float
    displacement_m: np.ndarray | None
    force_n: np.ndarray | None
    peak_force_n: float | None
    #: The machine's count: the paper's rule on the encoder's own samples inside the window.
    repetitions: int | None = None
    #: The range (max - min) of the encoder's and the plate's own samples inside the window: what
    #: the result's NRMSE divides by (:func:`~estimation.scoring.nrmse`).
    displacement_range_m: float | None = None
    force_range_n: float | None = None


def estimate_force(kin: Kinematics, data: TrialData, *, machine: Machine | None = None) -> np.ndarray | None:
    """Foot-plate force on the kinematics' grid by the kinematics' method; ``None`` without both masses."""
    trial = data.trial
    if trial.patient_mass_kg is None or trial.weight_mass_kg is None:
        return None
    return get_method(kin.method).force(
        kin.track,
        machine=machine or trial.machine,
        patient_mass_kg=trial.patient_mass_kg,
        weight_mass_kg=trial.weight_mass_kg,
    )


def measure(kin: Kinematics, data: TrialData) -> Measured | None:
    """Encoder and force plate resampled to the estimate's grid, clocks aligned if trial.json asks."""
    if data.encoder is None and data.force_plate is None:
        return None
    grid = kin.track.time_s
    window = trial_window(data)
    offset = 0.0
    displacement = force = peak = reps = displacement_range = force_range = None
    if data.encoder is not None:
        enc_t, counts = data.encoder
        enc_x = encoder_displacement(counts, data.trial.machine)
        if data.trial.align_clocks:
            offset = estimate_clock_offset(grid, kin.track.displacement_m, enc_t, enc_x)
        displacement = sample_at(enc_t, enc_x, grid, offset_s=offset)
        inside = in_window(enc_t, window, offset_s=offset)
        reps = count_repetitions(enc_x[inside]) if inside.sum() >= 2 else None
        displacement_range = sensor_range(enc_t, enc_x, window, offset_s=offset)
    if data.force_plate is not None:
        fp_t, fp_f = data.force_plate
        force = sample_at(fp_t, fp_f, grid, offset_s=offset)
        inside = in_window(fp_t, window, offset_s=offset)
        peak = float(np.max(fp_f[inside])) if inside.any() else None
        force_range = sensor_range(fp_t, fp_f, window, offset_s=offset)
    return Measured(offset, displacement, force, peak, reps, displacement_range, force_range)


def _quality(kin: Kinematics, data: TrialData, depth_scale: float) -> dict[str, Any]:
    """How the track was read: frames, residuals and each optional note (``docs/formats.md``).

    ``depth_scale`` is the factor that took the track to the machine's rail depth (:func:`build_result`).
    """
    quality: dict[str, Any] = {
        "frames": kin.frames,
        "frames_used": kin.frames_used,
        "reprojection_rmse_px": kin.reprojection_rmse_px,
    }
    if data.keypoints.notes:
        quality["warnings"] = list(data.keypoints.notes)
    if kin.shared_motion_px is not None:
        quality["shared_image_motion_px"] = kin.shared_motion_px
        quality["shared_image_motion_joints"] = list(kin.shared_motion_joints)
    if kin.mirrored_frames:
        quality["mirrored_frames"] = kin.mirrored_frames
    if kin.rail_depth is not None:
        quality["rail_depth_m"] = round(kin.rail_depth.depth_m, 3)
        quality["rail_depth_se_m"] = round(kin.rail_depth.standard_error_m, 3)
        quality["depth_scale"] = round(depth_scale, 4)
    if kin.frame_gaps_s:
        quality["frame_gaps_s"] = [[round(start, 3), round(end, 3)] for start, end in kin.frame_gaps_s]
    if data.keypoints.view_lags_s is not None:
        quality["view_lags_s"] = data.keypoints.view_lags_s
    return quality


def _peak(
    kin: Kinematics,
    force: np.ndarray | None,
    machine: Machine,
    *,
    rest_n: float | None,
    force_of: Callable[[Track], np.ndarray],
) -> dict[str, Any]:
    """The estimated peak plate force and, where the machine is calibrated, its 95 % interval.

    Uncalibrated: the largest estimated force (inside the method's edge margin). Calibrated
    (:mod:`estimation.calibrate`, on other patients' force plates): the force at rest plus
    ``machine.peak_model`` applied to the trial's :func:`~estimation.calibrate.peak_features`
    (of its track and of the track's uniform twin, where it has one). Either is read on the track's
    ``fine`` twin where it has one (:data:`~estimation.smoothing.PEAK_STEP_S`). ``force_of`` a track
    gives its estimated force, ``rest_n`` is the force at rest.
    """
    if force is None:
        return {"estimated": None}
    if machine.peak_model is None:
        fine = kin.track.fine
        time_s, read = (kin.track.time_s, force) if fine is None else (fine.time_s, force_of(fine))
        return {"estimated": interior_peak(time_s, read, get_method(kin.method).peak_edge_s)}
    features = peak_features(kin.track, rest_n, force_of=force_of)
    # A fit stored with five coefficients applies to the first five features until it is re-fitted.
    model = np.asarray(machine.peak_model)
    peak = float(rest_n + features[: model.size] @ model)
    block: dict[str, Any] = {"estimated": peak}
    if machine.peak_interval_log is not None:
        low, high = machine.peak_interval_log
        block["interval"] = [peak * math.exp(low), peak * math.exp(high)]
    return block


def _series(values: np.ndarray | None, digits: int) -> list[float | None] | None:
    """Rounded values, ``None`` for non-finite ones."""
    if values is None:
        return None
    rounded = np.round(np.asarray(values, dtype=float), digits)
    return [v if math.isfinite(v) else None for v in rounded.tolist()]


def _json_safe(value: Any) -> Any:
    """A copy in which non-finite floats are ``None``."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    return value


def _repetitions(
    track: Track,
    force: np.ndarray | None,
    machine: Machine,
    frame_times: np.ndarray,
    angles: np.ndarray | None,
    fine_force: np.ndarray | None = None,
) -> list[dict[str, Any]]:
    """The per-repetition table; each repetition's peak force read on the track's ``fine`` twin where given."""
    reps = repetition_table(
        track.time_s,
        track.smoothed_m,
        track.velocity_mps,
        force_n=force,
        force_to_rail=math.cos(machine.alpha + machine.beta),
    )
    if fine_force is not None and track.fine is not None:
        for rep, peak in zip(reps, repetition_peaks_on(reps, track.fine.time_s, fine_force), strict=True):
            rep.peak_force_n = peak
    out = []
    for rep in reps:
        if angles is not None:
            in_rep = (track.time_s >= rep.start_s) & (track.time_s <= rep.end_s)
            peak_time = track.time_s[in_rep][np.argmax(track.smoothed_m[in_rep])]
            near = (np.abs(frame_times - peak_time) <= 0.3) & np.isfinite(angles)
            if near.any():
                # The second largest angle near full extension: two frames must agree, so one
                # mis-detected knee does not flag.
                rep.knee_angle_deg = float(np.sort(angles[near])[-2] if near.sum() > 1 else angles[near][0])
                if rep.knee_angle_deg > HYPEREXTENSION_DEG:
                    rep.flags.append("hyperextension")
        out.append(rep.to_dict())
    return out


def _measured_repetitions(
    track: Track, measured: Measured | None, machine: Machine, frame_times: np.ndarray
) -> list[dict[str, Any]] | None:
    """The per-repetition table of the encoder's own track (with the plate's force), where both cover the window."""
    if measured is None or measured.displacement_m is None or not np.all(np.isfinite(measured.displacement_m)):
        return None
    x = measured.displacement_m
    meas_track = Track(track.time_s, x, x, np.gradient(x, track.time_s), track.time_s * 0)
    force = measured.force_n
    force = force if force is not None and np.all(np.isfinite(force)) else None
    return _repetitions(meas_track, force, machine, frame_times, None)


def _accuracy(kin: Kinematics, force, measured: Measured | None, reps_est, reps_meas) -> dict[str, float | None]:
    """Errors against the sensors, each NRMSE over the sensor's own range in the window."""
    x = kin.track.displacement_m
    meas_x = measured.displacement_m if measured else None
    meas_f = measured.force_n if measured else None
    with_force = force is not None and meas_f is not None
    return {
        "displacement_rmse_m": rmse(x, meas_x) if meas_x is not None else None,
        "displacement_nrmse": nrmse(x, meas_x, spread=measured.displacement_range_m) if meas_x is not None else None,
        "force_rmse_n": rmse(force, meas_f) if with_force else None,
        "force_nrmse": nrmse(force, meas_f, spread=measured.force_range_n) if with_force else None,
        "reps_error": count_error(reps_est, reps_meas),
    }


def build_result(
    data: TrialData, kin: Kinematics, *, machine: Machine | None = None, measured: Measured | None = None
) -> dict[str, Any]:
    """The result document of ``docs/formats.md`` for one trial.

    ``measured`` is :func:`measure`'s output when the caller already has it (the cohort
    run needs it for the machine fit first); it is computed here otherwise.
    """
    machine = machine or data.trial.machine
    method = get_method(kin.method)
    # The camera track as the sled's: advanced, led and scaled by the machine's calibration (if any),
    # its scale first taken to the rail depth the machine's trials hold.
    depth = depth_gain(kin.rail_depth, mean_m=machine.rail_depth_m, spread_m=machine.rail_depth_spread_m)
    kin = replace(
        kin,
        track=kin.track.corrected(
            lag_s=machine.track_lag_s, lead_s=machine.track_lead_s, gain=machine.track_gain * depth
        ),
    )
    track = kin.track
    force = estimate_force(kin, data, machine=machine)
    measured = measured if measured is not None else measure(kin, data)
    meas_x = measured.displacement_m if measured is not None else None
    meas_f = measured.force_n if measured is not None else None
    reps_est = method.count(track)
    reps_meas = measured.repetitions if measured is not None else None
    fine_force = (
        estimate_force(replace(kin, track=track.fine), data, machine=machine)
        if force is not None and track.fine is not None
        else None
    )

    def force_of(on: Track) -> np.ndarray:
        """The estimated force on ``on``: the fine twin's is already read."""
        if on is track.fine and fine_force is not None:
            return fine_force
        return estimate_force(replace(kin, track=on), data, machine=machine)

    repetitions = _repetitions(track, force, machine, kin.frame_times, kin.knee_angle_deg, fine_force)
    rest = force_at_rest(machine, data.trial.patient_mass_kg, data.trial.weight_mass_kg) if force is not None else None
    repetitions_measured = _measured_repetitions(track, measured, machine, kin.frame_times)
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
        "reps": {
            "estimated": reps_est,
            "measured": reps_meas,
            "incomplete": sum(not r["counted"] for r in repetitions),
        },
        "peak_force_n": _peak(kin, force, machine, rest_n=rest, force_of=force_of)
        | {"measured": measured.peak_force_n if measured else None},
        "repeatable_peak_force_n": repeatable_peak_block(repetitions, repetitions_measured, machine, rest_n=rest),
        "clock_offset_s": measured.clock_offset_s if measured else None,
        "accuracy": _accuracy(kin, force, measured, reps_est, reps_meas),
        "quality": _quality(kin, data, depth),
        "repetitions": repetitions,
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
    # The series (``_series``) and the geometry (finite points, rounded) are JSON-safe as written:
    # walking their thousands of values again cost 4 ms a trial.
    written_safe = ("displacement", "force", "geometry")
    return {key: value if key in written_safe else _json_safe(value) for key, value in result.items()}
