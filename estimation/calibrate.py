"""What a clinic's instrumented trials teach about its machine and its camera, leave-one-patient-out.

From the trials that carry an encoder and a force plate, for each patient, using only the
*other* patients' trials (a patient's own sensors never enter their estimates):

1. ``track_lag_s``, ``track_lead_s`` and ``track_gain``: how the camera track follows the
   encoder. Hips on soft tissue follow the seat late and travel a little less than it. Late may
   be a delay (the track read at ``t + lag``) or a first-order lag (the track led by
   ``x + lead x'``, the inverse of a lag of that time constant); which one, or what mixture, is
   read off the data: at each delay of a 5-ms grid the encoder is fitted by least squares on the
   track's position and velocity, pooled over the trials whose clocks are shared (no
   ``align_clocks``), and the delay with the least residual wins. ``track_gain`` is then the
   least-squares scale from the corrected track to the encoder's travel (mean-removed),
   ``sum cov / sum var`` over trials, each track first scaled to its posterior rail depth under the
   others' camera readings (``rail_depth_m``, ``rail_depth_spread_m``: :mod:`estimation.rail_depth`).
2. friction and the moving mass fraction: :func:`estimation.force.solve_machine` on the tracks
   corrected by that lag and gain, each trial screened (once, on its own data) by its force NRMSE
   under the stored machine.
3. ``peak_model``: the plates' dynamic peak (above the force at rest) by least squares, each
   trial weighted by 1 / its plate's peak (:func:`_peak_terms`: unbiased in ratio), on
   :func:`peak_features` of the estimated force: its largest dynamic part while the sled rises
   and while it returns, the same of the track under one uniform penalty (where its penalty
   adapts locally, :func:`estimation.smoothing.spline_track`), and the squares of the track's top
   speeds, with an intercept; and
   ``peak_interval_log``, the 95 % prediction interval (:func:`estimation.predictive.prediction_interval`) of
   ``log(measured / estimated)`` where each trial's estimate comes from the model fitted without
   its own patient: the interval of a trial's peak, calibrated as the model is used, on a patient
   it never saw (docs/methods.md gives the figures);
4. ``repeatable_peak_model``: the repeatable peak's calibration curve (:mod:`estimation.repeatable_peak`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial

import numpy as np

from .force import FitSample, NormalEquations, machine_force, normal_equations, solve_machine
from .machine import Machine
from .predictive import leave_one_group_out, prediction_interval, weighted_lstsq
from .rail_depth import RailDepth, depth_gain, depth_prior
from .repeatable_peak import calibrate_repeatable, repeatable_peaks
from .scoring import nrmse
from .smoothing import Track

#: A trial whose camera force under the stored machine misses its force plate by more than
#: this NRMSE is a failed track, not information about friction: it stays out of the fit.
FIT_SCREEN_NRMSE = 0.5
#: Delays of the camera track behind the encoder searched by the calibration (s), 5 ms apart:
#: soft tissue follows the seat by tens of milliseconds, and a camera's time stamps may be late or early.
DELAY_GRID_S = np.arange(-100, 101) * 0.005
#: Residuals (as a share of a trial's encoder variance) within this of the least count as a tie.
DELAY_TIE = 1e-9
#: How far inside the window the peak is looked for (s): the spline's second derivative is poorly
#: held by data in its outermost knot spans.
PEAK_EDGE_S = 0.4


@dataclass(frozen=True)
class Instrumented:
    """One trial with encoder and force plate: its camera track and its sensors on the track's grid."""

    patient: str
    machine: Machine
    track: Track
    displacement_m: np.ndarray
    force_n: np.ndarray
    peak_force_n: float
    patient_mass_kg: float
    weight_mass_kg: float
    #: Whether the sensors' clock differs from the camera's (then the lag cannot be seen).
    align_clocks: bool = False
    #: The camera's reading of the hips' rail depth (:mod:`estimation.rail_depth`), where it has one.
    rail_depth: RailDepth | None = None

    def corrected(self, *, lag_s: float = 0.0, lead_s: float = 0.0, gain: float = 1.0) -> Instrumented:
        """The same trial with its camera track advanced, led and scaled (:meth:`Track.corrected`)."""
        return replace(self, track=self.track.corrected(lag_s=lag_s, lead_s=lead_s, gain=gain))


def _force(sample: Instrumented, machine: Machine, track: Track | None = None) -> np.ndarray:
    """The complete model's force on the sample's camera track (or on ``track``, its uniform twin)."""
    t = sample.track if track is None else track
    return machine_force(
        t.acceleration_mps2,
        t.velocity_mps,
        machine=machine,
        patient_mass_kg=sample.patient_mass_kg,
        weight_mass_kg=sample.weight_mass_kg,
    )


def force_at_rest(machine: Machine, patient_mass_kg: float, weight_mass_kg: float) -> float:
    """The plate force of the complete model with the sled still: the static part of any peak."""
    zero = np.zeros(1)
    return float(
        machine_force(zero, zero, machine=machine, patient_mass_kg=patient_mass_kg, weight_mass_kg=weight_mass_kg)[0]
    )


def _interior(time_s: np.ndarray, force_n: np.ndarray, edge_s: float) -> np.ndarray:
    """Where the peak is looked for: finite forces at least ``edge_s`` inside the series (all if fewer than 3)."""
    finite = np.isfinite(force_n)
    inside = finite & (time_s >= time_s[0] + edge_s) & (time_s <= time_s[-1] - edge_s)
    return inside if inside.sum() >= 3 else finite


def interior_peak(time_s: np.ndarray, force_n: np.ndarray, edge_s: float = PEAK_EDGE_S) -> float:
    """The largest force at least ``edge_s`` inside the series (all of it if shorter)."""
    return float(np.max(force_n[_interior(time_s, force_n, edge_s)]))


def _gain_terms(sample: Instrumented) -> tuple[float, float]:
    ok = np.isfinite(sample.displacement_m) & np.isfinite(sample.track.displacement_m)
    x = sample.track.displacement_m[ok] - sample.track.displacement_m[ok].mean()
    y = sample.displacement_m[ok] - sample.displacement_m[ok].mean()
    return float(x @ y), float(x @ x)


def plausible(sample: Instrumented) -> bool:
    """Whether the trial's camera force under its stored machine is near its plate (a failed track is not)."""
    error = nrmse(_force(sample, sample.machine), sample.force_n)
    return error is not None and error < FIT_SCREEN_NRMSE


def _machine_for(others: list[Instrumented], reference: Machine) -> Machine | None:
    total = NormalEquations(np.zeros((3, 3)), np.zeros(3), 0)
    for s in others:
        sample = FitSample(
            s.track.acceleration_mps2, s.track.velocity_mps, s.force_n, s.patient_mass_kg, s.weight_mass_kg
        )
        total = total + normal_equations(sample, s.machine)
    return solve_machine(total, reference) if total.samples >= 10 else None


def peak_features(track: Track, rest_n: float, *, force_of: Callable[[Track], np.ndarray]) -> np.ndarray:
    """``(1, push, return, return speed^2, push speed^2, uniform push, uniform return)`` of a trial.

    ``push`` and ``return`` are the largest estimated force (``force_of`` a track) above the force
    at rest while the track rises and while it returns (either falls back on the other when a phase
    is absent), inside :data:`PEAK_EDGE_S` of its edges, read on the track's ``fine`` twin where it
    has one; the last two are the same of ``track.uniform`` (the frames under one penalty), or of
    the track itself where it has none. The locally adaptive track follows a slam that the frames
    hold, and its peak also follows the frames' noise where they do not: the least squares of
    :func:`_peak_terms` weighs the two on each cohort's own plates.
    """
    own = _phase_peaks(track, rest_n, force_of)
    uniform = _phase_peaks(track.uniform, rest_n, force_of) if track.uniform is not None else own
    return np.concatenate([own, uniform[1:3]])


def _phase_peaks(track: Track, rest_n: float, force_of: Callable[[Track], np.ndarray]) -> np.ndarray:
    """``(1, push, return, return speed^2, push speed^2)``: see :func:`peak_features`."""
    track = track.fine if track.fine is not None else track
    force_n, v = force_of(track), track.velocity_mps
    inside = _interior(track.time_s, force_n, PEAK_EDGE_S)
    rising, returning = inside & (v >= 0), inside & (v < 0)
    push = float(np.max(force_n[rising])) if rising.any() else float(np.max(force_n[inside]))
    back = float(np.max(force_n[returning])) if returning.any() else push
    return np.array([1.0, push - rest_n, back - rest_n, np.max(-v[inside], initial=0.0) ** 2, np.max(v[inside]) ** 2])


def _peak_terms(others: list[Instrumented], machine: Machine) -> tuple[tuple, tuple | None] | None:
    """The peak model's coefficients over ``others``, and the 95 % prediction interval of the log ratios
    of their plates' peaks to the model's, each modelled without its own patient
    (:func:`~estimation.predictive.leave_one_group_out`)."""
    rows, rest, measured = [], [], []
    # The fit weighs each trial by 1 / its plate's peak, so a peak that is not positive is no reading.
    others = [s for s in others if s.peak_force_n > 0]
    for sample in others:
        rest.append(force_at_rest(machine, sample.patient_mass_kg, sample.weight_mass_kg))
        rows.append(peak_features(sample.track, rest[-1], force_of=partial(_force, sample, machine)))
        measured.append(sample.peak_force_n)
    features, rest, measured = np.array(rows), np.asarray(rest), np.asarray(measured)
    if len(rows) < features.shape[1] + 3 or not np.all(np.isfinite(features)):
        return None
    # Weights 1 / peak make the intercept's normal equation sum((estimate - peak) / peak) = 0:
    # the fit is unbiased in ratio, the way a peak's error is stated (docs/methods.md).
    weights = 1.0 / measured
    coefficients = weighted_lstsq(features, measured - rest, weights)
    groups = np.array([s.patient for s in others])
    unseen = leave_one_group_out(features, measured - rest, groups, weights=weights)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.log(measured / (rest + unseen))
    ratio = ratio[np.isfinite(ratio)]
    model = tuple(float(c) for c in coefficients)
    if ratio.size < 5:
        return model, None
    return model, prediction_interval(ratio)


def _dynamics_terms(sample: Instrumented) -> np.ndarray | None:
    """Per delay of :data:`DELAY_GRID_S`: the normal equations of the encoder on the camera's position and velocity.

    Each row holds ``(xx, xv, vv, xy, vy, yy)`` of the mean-removed series, the camera's read at
    ``t + delay``, over the samples that every delay of the grid can read, divided by ``yy`` so that
    every trial weighs the same. ``None`` for a trial whose clocks differ from the camera's.
    """
    if sample.align_clocks:
        return None
    t, y = sample.track.time_s, sample.displacement_m
    inside = np.isfinite(y) & (t + DELAY_GRID_S[0] >= t[0]) & (t + DELAY_GRID_S[-1] <= t[-1])
    if inside.sum() < 20:
        return None
    at = t[inside][None, :] + DELAY_GRID_S[:, None]
    x = np.interp(at, t, sample.track.displacement_m)
    v = np.interp(at, t, sample.track.velocity_mps)
    x, v = x - x.mean(axis=1, keepdims=True), v - v.mean(axis=1, keepdims=True)
    y = y[inside] - y[inside].mean()
    yy = float(y @ y)
    if yy <= 0 or not (np.all(np.isfinite(x)) and np.all(np.isfinite(v))):
        return None
    xx, xv, vv = np.sum(x * x, axis=1), np.sum(x * v, axis=1), np.sum(v * v, axis=1)
    terms = np.column_stack([xx, xv, vv, x @ y, v @ y, np.full(xx.size, yy)])
    return terms / yy


def _delay_and_lead(terms: np.ndarray) -> tuple[float, float]:
    """The delay and lead of the pooled normal equations: the least residual over the grid, lead >= 0.

    At each delay ``d`` the encoder ``y`` is fitted as ``g (x + lead x')`` of the camera track read
    at ``t + d``; a negative lead (the camera ahead of the sled at high frequencies) is refitted
    as none. Where several delays fit alike within :data:`DELAY_TIE` (a single frequency, for which
    a delay and a lead are the same correction), the longest delay, with the least lead, wins.
    """
    xx, xv, vv, xy, vy, yy = terms.T
    det = xx * vv - xv**2
    with np.errstate(invalid="ignore", divide="ignore"):
        g = (vv * xy - xv * vy) / det
        h = (xx * vy - xv * xy) / det
        lead = h / g
        both = yy - (g * xy + h * vy)
        alone = yy - xy**2 / xx
    usable = (det > 1e-12 * xx * vv) & (g > 0) & (lead > 0)
    residual = np.where(usable, both, alone)
    lead = np.where(usable, lead, 0.0)
    best = np.nanmin(residual)
    tied = np.flatnonzero(residual <= best + DELAY_TIE * np.mean(yy))
    chosen = int(tied[-1])
    return float(DELAY_GRID_S[chosen]), float(lead[chosen])


def _dynamics(samples: list[Instrumented], patients: set[str]) -> dict[str, tuple[float, float]]:
    """Per patient, the track's delay and lead fitted on the other patients' trials with shared clocks."""
    found = [(s.patient, terms) for s in samples if (terms := _dynamics_terms(s)) is not None]
    out = {}
    for patient in patients:
        others = [terms for q, terms in found if q != patient]
        out[patient] = _delay_and_lead(np.sum(others, axis=0)) if others else (0.0, 0.0)
    return out


def leave_one_patient_out(samples: list[Instrumented], patients: set[str]) -> dict[str, Machine]:
    """Per patient, the machine and camera calibration fitted on every other patient's instrumented trials."""
    if not samples:
        return {}
    # Each trial is screened on its own data alone, so the screen can be decided once.
    kept = [s for s in samples if plausible(s)]
    dynamics = _dynamics(kept, patients)
    fitted = {}
    for patient in patients:
        lag, lead = dynamics[patient]
        others = [s.corrected(lag_s=lag, lead_s=lead) for s in kept if s.patient != patient]
        machine = _fit_others(others, lag, lead)
        if machine is not None:
            fitted[patient] = machine
    return fitted


def _fit_others(others: list[Instrumented], lag: float, lead: float) -> Machine | None:
    """The calibration from ``others`` (tracks already advanced by ``lag`` and led by ``lead``)."""
    if not others:
        return None
    prior = depth_prior([s.rail_depth for s in others if s.rail_depth is not None])
    mean, spread = prior if prior is not None else (None, None)
    others = [s.corrected(gain=depth_gain(s.rail_depth, mean_m=mean, spread_m=spread)) for s in others]
    cov, var = np.sum([_gain_terms(s) for s in others], axis=0)
    if var <= 0:
        return None
    gain = float(np.clip(cov / var, 0.5, 1.5))
    others = [s.corrected(gain=gain) for s in others]
    camera = {"track_lag_s": lag, "track_lead_s": lead, "track_gain": gain}
    depth = {"rail_depth_m": mean, "rail_depth_spread_m": spread}
    machine = _machine_for(others, replace(others[0].machine, **camera, **depth))
    if machine is None:
        return None
    peak = _peak_terms(others, machine)
    if peak is not None:
        machine = replace(machine, peak_model=peak[0], peak_interval_log=peak[1])
    repeatable = _repeatable_terms(others, machine)
    if repeatable is not None:
        machine = replace(machine, repeatable_peak_model=repeatable[0], repeatable_peak_interval_log=repeatable[1])
    return machine


def _repeatable_terms(others: list[Instrumented], machine: Machine) -> tuple[tuple, tuple | None] | None:
    """The repeatable peak's calibration curve over ``others`` (:func:`.repeatable_peak.calibrate_repeatable`)."""
    rows = []
    for sample in others:
        rest = force_at_rest(machine, sample.patient_mass_kg, sample.weight_mass_kg)
        force_of = partial(_force, sample, machine)
        peaks = repeatable_peaks(sample.track, sample.displacement_m, sample.force_n, force_of=force_of)
        rows.append((sample.patient, rest, *peaks))
    return calibrate_repeatable(rows)
