"""The repeatable peak force beside the paper's: what a leg does repetition after repetition, and its calibration.

The paper's peak is the largest force of the window, the set's one fastest catch: an extreme value
that moves from week to week with how hard one repetition was slammed, and that a camera at 8 Hz
cannot see. The repeatable peak is the interquartile mean of the counted repetitions' peak forces
(:func:`~estimation.repetitions.repeatable_peak_force`). Where a clinic's instrumented trials
calibrate the machine, the camera's reading goes through one calibration curve for every trial, a
measurement model inverted (:func:`calibrate_repeatable`), so that a week's change is read at full
size instead of being pulled towards the cohort's usual value.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Sequence
from typing import Any

import numpy as np

from .machine import Machine
from .predictive import prediction_interval
from .repetitions import repeatable_peak_force, repetition_peaks_on, repetition_table, sensor_repeatable_peak
from .smoothing import Track

__all__ = [
    "calibrate_repeatable",
    "power_calibration",
    "repeatable_dynamic",
    "repeatable_peak_block",
    "repeatable_peaks",
]


def power_calibration(camera_log: np.ndarray, plate_log: np.ndarray) -> tuple[float, float] | None:
    """``(a, b)`` of the measurement model ``camera_log = a + b plate_log`` by least squares in that direction.

    Classical (inverse) calibration (Osborne 1991, *Int. Stat. Rev.* 59): the reading that carries
    the error is the response, the reference the regressor, so ``b`` is not diluted by the
    reading's noise, and the model is inverted to read the reference (:func:`repeatable_dynamic`).
    ``None`` with fewer than three pairs, no spread in the reference or a slope that is not positive.
    """
    camera_log, plate_log = np.asarray(camera_log, dtype=float), np.asarray(plate_log, dtype=float)
    spread = float(np.var(plate_log)) if plate_log.size else 0.0
    if plate_log.size < 3 or spread <= 0:
        return None
    b = float(np.mean((plate_log - plate_log.mean()) * (camera_log - camera_log.mean())) / spread)
    return (float(camera_log.mean() - b * plate_log.mean()), b) if b > 0 else None


def repeatable_dynamic(camera_dynamic_n: float, model: tuple[float, float]) -> float:
    """The plate's dynamic repeatable peak read off the camera's by the measurement model ``(a, b)``.

    The model states the camera's dynamic part as ``exp(a) plate^b``; the inverse is
    ``exp((log camera - a) / b)``.
    """
    a, b = model
    return float(np.exp((np.log(camera_dynamic_n) - a) / b))


def repeatable_peaks(
    track: Track, encoder_m: np.ndarray, plate_n: np.ndarray, *, force_of: Callable[[Track], np.ndarray]
) -> tuple[float | None, float | None]:
    """The camera's and the plate's repeatable peak of one instrumented trial.

    The camera's repetitions are found on ``track`` and their peaks read on its ``fine`` twin
    (``force_of`` a track gives its estimated force), as the result document reads them; the
    plate's on the encoder's track ``encoder_m`` with the plate's force ``plate_n`` (both on the
    track's grid), as the machine counts.
    """
    reps = repetition_table(track.time_s, track.smoothed_m, track.velocity_mps, force_n=force_of(track))
    if track.fine is not None:
        fine_peaks = repetition_peaks_on(reps, track.fine.time_s, force_of(track.fine))
        for rep, peak in zip(reps, fine_peaks, strict=True):
            rep.peak_force_n = peak
    plate = None
    if np.all(np.isfinite(encoder_m)) and np.all(np.isfinite(plate_n)):
        plate = sensor_repeatable_peak(track.time_s, encoder_m, plate_n)
    return repeatable_peak_force(reps), plate


def calibrate_repeatable(
    rows: Sequence[tuple[Hashable, float, float | None, float | None]],
) -> tuple[tuple[float, float], tuple[float, float] | None] | None:
    """The repeatable peak's measurement model and the 95 % prediction interval of its log ratio.

    Parameters
    ----------
    rows : sequence of (patient, rest, camera, plate)
        Per instrumented trial: the force at rest and the camera's and the plate's repeatable peak (N).
        Rows whose peaks are missing or not above the force at rest are left out.

    Returns
    -------
    ((a, b), (low, high)) or None
        The model of :func:`power_calibration` on the dynamic parts (the peaks above the force at
        rest), and the interval of ``log(plate / calibrated)`` (:func:`~estimation.predictive.prediction_interval`),
        each trial calibrated by the model fitted without its own patient (``None`` with fewer than
        five); ``None`` with fewer than five rows or no model.

    Notes
    -----
    The smoother attenuates a push's acceleration, the more the faster the push, so ``b < 1``. Its
    inverse reads a change at full size, where a regression of the plate on the camera would shrink
    every week towards the cohort's usual value (regression dilution), and a gain alone would leave
    it short by ``b``.
    """
    kept = [(p, rest, c, m) for p, rest, c, m in rows if c is not None and m is not None and c > rest and m > rest]
    if len(kept) < 5:
        return None
    groups = np.array([row[0] for row in kept])
    rest = np.array([row[1] for row in kept])
    camera = np.log(np.array([row[2] for row in kept]) - rest)
    plate = np.log(np.array([row[3] for row in kept]) - rest)
    model = power_calibration(camera, plate)
    if model is None:
        return None
    residual = []
    for k, group in enumerate(groups):
        unseen = power_calibration(camera[groups != group], plate[groups != group])
        if unseen is not None:
            dynamic = repeatable_dynamic(float(np.exp(camera[k])), unseen)
            residual.append(math.log((rest[k] + math.exp(plate[k])) / (rest[k] + dynamic)))
    return model, prediction_interval(np.asarray(residual)) if len(residual) >= 5 else None


def repeatable_peak_block(
    repetitions: list[dict[str, Any]], measured: list[dict[str, Any]] | None, machine: Machine, *, rest_n: float | None
) -> dict[str, Any]:
    """The result document's ``repeatable_peak_force_n``: the estimate's and the plate's repeatable peak.

    Where the machine is calibrated, the estimate's dynamic part (above the force at rest
    ``rest_n``) is read through ``machine.repeatable_peak_model`` and carries the 95 % interval
    ``machine.repeatable_peak_interval_log``.
    """
    estimated = repeatable_peak_force(repetitions)
    block: dict[str, Any] = {"measured": repeatable_peak_force(measured) if measured else None}
    if estimated is None or rest_n is None or machine.repeatable_peak_model is None or estimated <= rest_n:
        return {"estimated": estimated} | block
    estimated = rest_n + repeatable_dynamic(estimated - rest_n, machine.repeatable_peak_model)
    block["estimated"] = estimated
    if machine.repeatable_peak_interval_log is not None:
        low, high = machine.repeatable_peak_interval_log
        block["interval"] = [estimated * math.exp(low), estimated * math.exp(high)]
    return block
