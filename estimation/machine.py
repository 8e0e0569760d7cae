"""Leg-press machine parameters: the ``machine`` block of trial.json (read by ``estimation.io``).

The symbols follow the reference paper (Kim et al. 2018, section III-D, eq. 1-3):
``m_s`` sled mass, ``I`` combined pulley inertia, ``r_1`` and ``r_2`` pulley radii,
``alpha`` foot-plate angle to vertical, ``beta`` rail angle to horizontal.

Three optional fields go beyond the paper; they are written by ``fit-machine``
(:func:`estimation.force.fit_machine`) from trials that have a force plate and are
used only by the ``default`` method:

``friction_n``
    Coulomb friction of sled and pulleys along the rail, in newtons.
``viscous_ns_per_m``
    Viscous friction coefficient, in N s / m.
``moving_mass_fraction``
    Fraction of the patient's mass that moves with the sled (the legs rotate about
    the fixed feet, so not all of the body accelerates with the sled).

Five more describe how the camera's view of this machine relates to its sensors; they are
fitted from other patients' instrumented trials (:mod:`estimation.calibrate`) and used by the
``default`` method only:

``track_lag_s``
    How long the hips lag the sled as a delay (soft tissue follows the seat): the track is advanced by it.
``track_lead_s``
    The time constant of a first-order lag of the hips behind the sled: the track is led by it
    (``x + lead x'``), after the advance.
``track_gain``
    Sled travel per metre of hip travel (soft tissue: the hips move a little less than the seat).
``peak_model``
    Coefficients of the plate's dynamic peak (above the force at rest) on ``(1, push, return,
    return speed^2, push speed^2, uniform push, uniform return)``: the estimated force's largest
    dynamic part while the sled rises and while it returns, the squares of the track's top speeds,
    and the same two peaks of the track smoothed under one uniform penalty. The smoothed track's
    acceleration peaks are attenuated, more for faster motion; a slammed return's is lost. A fit
    stored with the first five only (before December 2026) applies to those five.
``peak_interval_log``
    ``(low, high)``: the 95 % interval of a trial's peak force as ``log(measured / estimated
    peak)``, a prediction interval of that log ratio over the calibration's trials, each modelled
    without its own patient (``estimation.calibrate``). A fit stored before 2026-12-18 holds the
    2.5 and 97.5 % quantiles of the fit's own log ratios, which are narrower.
``repeatable_peak_model``, ``repeatable_peak_interval_log``
    ``(a, b)``: the camera's repeatable peak (the interquartile mean of the counted repetitions' peak forces)
    above the force at rest as ``exp(a) plate^b`` of the plate's, fitted over the calibration's
    trials and inverted for each trial; and the 95 % prediction interval of ``log(plate /
    calibrated camera)``. One calibration curve for every trial, so a week's change is not pulled
    towards the patient's usual value (``estimation.calibrate``).
``rail_depth_m``, ``rail_depth_spread_m``
    The hips' rail depth from the camera over the calibration's trials (their median) and the
    spread of the trials' true depths beyond their own errors (:func:`estimation.rail_depth.depth_prior`):
    each trial's track is scaled towards its empirical-Bayes posterior depth. Camera-only
    readings; a fit stored before 2026-12-21 has neither, and its trials keep their own depth.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any


@dataclass(frozen=True)
class Machine:
    """Dynamic-model parameters of one leg press (SI units, angles in degrees)."""

    name: str = "Body Masters MD-122"
    sled_mass_kg: float = 32.0
    pulley_inertia_kgm2: float = 0.015
    r1_m: float = 0.045
    r2_m: float = 0.09
    alpha_deg: float = 20.0
    beta_deg: float = 15.0
    encoder_counts_per_rev: float = 40000.0
    friction_n: float = 0.0
    viscous_ns_per_m: float = 0.0
    moving_mass_fraction: float = 1.0
    track_lag_s: float = 0.0
    track_lead_s: float = 0.0
    track_gain: float = 1.0
    peak_model: tuple[float, ...] | None = None
    peak_interval_log: tuple[float, float] | None = None
    rail_depth_m: float | None = None
    rail_depth_spread_m: float | None = None
    repeatable_peak_model: tuple[float, float] | None = None
    repeatable_peak_interval_log: tuple[float, float] | None = None

    @property
    def alpha(self) -> float:
        return math.radians(self.alpha_deg)

    @property
    def beta(self) -> float:
        return math.radians(self.beta_deg)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)
