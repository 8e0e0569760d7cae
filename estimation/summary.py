"""Table I, left/right symmetry and the progress trends, from one plain row per trial.

The cohort command (:func:`estimation.run_cohort`) and the platform (``sessions.progress``)
both summarise through this module, so each figure has one implementation:

- Table I (Kim et al. 2018): the mean over scored trials of ``100 (1 - error)`` for
  displacement NRMSE, force NRMSE and the repetition count, and the same for eq. 4's
  percent symmetry over the sessions where both legs were tested at one load;
- the cohort trends (sec. V-D, Figs. 5-6): the involved leg of ACLR patients at 50 %
  body weight, normalised per patient, averaged per week, with a least-squares line;
- one patient's weekly series at a load and leg, normalised by the patient's best week.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Hashable, Iterable, Mapping
from typing import Any, NamedTuple

from .repetitions import percent_symmetry
from .trends import linear_trend, trend_document

#: The load of the paper's progress figures, as a fraction of body weight.
TREND_LOAD_BW = 0.5
#: Loads closer than this are the same load (they are stored as floats).
LOAD_TOLERANCE = 1e-6
SIDES = ("estimated", "measured")
TREND_KEYS = ("reps_normalized", "peak_force_normalized")


class TrialSummary(NamedTuple):
    """What the summaries read of one trial's result."""

    patient: Hashable
    week: int | None
    leg: str
    load_fraction_bw: float | None
    reps_estimated: int | None
    reps_measured: int | None
    peak_force_estimated_n: float | None
    peak_force_measured_n: float | None
    displacement_nrmse: float | None = None
    force_nrmse: float | None = None
    reps_error: float | None = None
    #: The estimated peak force's 95 % interval, where the estimate carries one.
    peak_force_low_n: float | None = None
    peak_force_high_n: float | None = None

    @classmethod
    def from_result(cls, patient: Hashable, result: Mapping[str, Any]) -> TrialSummary:
        """The row of one result document."""
        info, accuracy = result["trial"], result["accuracy"]
        return cls(
            patient,
            info["week"],
            info["leg"],
            info["load_fraction_bw"],
            result["reps"]["estimated"],
            result["reps"]["measured"],
            result["peak_force_n"]["estimated"],
            result["peak_force_n"]["measured"],
            accuracy["displacement_nrmse"],
            accuracy["force_nrmse"],
            accuracy["reps_error"],
            *(result["peak_force_n"].get("interval") or (None, None)),
        )

    def value(self, key: str, side: str) -> float | None:
        """``reps`` or ``peak_force`` (also as ``*_normalized``), estimated or measured."""
        block = "reps" if key.startswith("reps") else "peak_force"
        return getattr(self, f"{block}_{side}" + ("_n" if block == "peak_force" else ""))


def same_load(a: float | None, b: float) -> bool:
    return a is not None and abs(a - b) < LOAD_TOLERANCE


def _mean_accuracy(errors: Iterable[float | None]) -> float | None:
    values = [100.0 * (1.0 - e) for e in errors if e is not None and math.isfinite(e)]
    return math.fsum(values) / len(values) if values else None


def symmetry_errors(rows: Iterable[TrialSummary]) -> list[float]:
    """Per session and load tested on both legs, ``|est - meas| / meas`` of eq. 4's percent symmetry."""
    sessions: dict[tuple, dict[str, TrialSummary]] = defaultdict(dict)
    for row in rows:
        sessions[(row.patient, row.week, row.load_fraction_bw)][row.leg] = row
    errors = []
    for legs in sessions.values():
        if "left" in legs and "right" in legs:
            right, left = legs["right"], legs["left"]
            est = percent_symmetry(right.reps_estimated, left.reps_estimated)
            meas = percent_symmetry(right.reps_measured, left.reps_measured)
            if est is not None and meas:
                errors.append(abs(est - meas) / meas)
    return errors


def table_one(rows: Iterable[TrialSummary]) -> dict[str, Any]:
    """The paper's Table I over the trials whose repetitions the machine measured."""
    scored = [r for r in rows if r.reps_measured is not None]
    symmetry = symmetry_errors(scored)
    return {
        "tests": len(scored),
        "displacement_accuracy_pct": _mean_accuracy(r.displacement_nrmse for r in scored),
        "force_accuracy_pct": _mean_accuracy(r.force_nrmse for r in scored),
        "reps_accuracy_pct": _mean_accuracy(r.reps_error for r in scored),
        "symmetry_accuracy_pct": _mean_accuracy(symmetry),
        "symmetry_sessions": len(symmetry),
    }


def cohort_trends(rows: Iterable[TrialSummary], involved_leg: Mapping[Hashable, str]) -> dict[str, Any]:
    """Normalised repetitions and peak force of the involved leg at 50 % body weight, per week, with their lines.

    Parameters
    ----------
    involved_leg : mapping
        Patient to involved leg, for the ACLR patients only (controls have none).
    """
    records: dict[str, dict[str, list[tuple[Hashable, int, float]]]] = {k: {s: [] for s in SIDES} for k in TREND_KEYS}
    for row in rows:
        if row.week is None or involved_leg.get(row.patient) != row.leg:
            continue
        if not same_load(row.load_fraction_bw, TREND_LOAD_BW):
            continue
        for key in TREND_KEYS:
            for side in SIDES:
                value = row.value(key, side)
                if value is not None:
                    records[key][side].append((row.patient, int(row.week), float(value)))
    return {key: {side: trend_document(found) for side, found in sides.items()} for key, sides in records.items()}


def _normalised(value: float | None, best: float) -> float | None:
    return value / best if value is not None and best else None


def patient_weeks(rows: Iterable[TrialSummary], *, leg: str, load: float) -> tuple[list[dict[str, Any]], dict]:
    """One patient's weekly series at ``load`` on ``leg``, and the trend of its normalised values.

    Rows come in processing order: of several trials in one week, leg and load, the last
    counts. Each week gives repetitions and peak force, both normalised by the leg's best
    week, and eq. 4's symmetry against the other leg in the same week and load.
    """
    other = "right" if leg == "left" else "left"
    latest = {(r.week, r.leg): r for r in rows if same_load(r.load_fraction_bw, load)}
    weeks = sorted(week for week, side in latest if side == leg)
    best = {
        (key, side): max((latest[(w, leg)].value(key, side) or 0 for w in weeks), default=0)
        for key in TREND_KEYS
        for side in SIDES
    }
    out = [_week_entry(week, latest[(week, leg)], latest.get((week, other)), leg, best) for week in weeks]
    trend = {key: {side: _trend(weeks, [e[key][side] for e in out]) for side in SIDES} for key in TREND_KEYS}
    return out, trend


def _week_entry(
    week: int, row: TrialSummary, pair: TrialSummary | None, leg: str, best: dict[tuple[str, str], float]
) -> dict[str, Any]:
    """One week of :func:`patient_weeks`: raw and normalised values, and symmetry against ``pair``.

    An estimated peak force with a 95 % interval carries it, raw and normalised, as ``interval``.
    """
    right, left = (row, pair) if leg == "right" else (pair, row)
    entry: dict[str, Any] = {"week": week}
    for key, block in zip(TREND_KEYS, ("reps", "peak_force_n"), strict=True):
        entry[block] = {side: row.value(key, side) for side in SIDES}
        entry[key] = {side: _normalised(row.value(key, side), best[(key, side)]) for side in SIDES}
    if row.peak_force_low_n is not None and row.peak_force_high_n is not None:
        interval = [row.peak_force_low_n, row.peak_force_high_n]
        best_peak = best[("peak_force_normalized", "estimated")]
        entry["peak_force_n"]["interval"] = interval
        entry["peak_force_normalized"]["interval"] = [v / best_peak for v in interval] if best_peak else None
    entry["symmetry_pct"] = {
        side: percent_symmetry(right.value("reps", side), left.value("reps", side)) if pair else None for side in SIDES
    }
    return entry


def _trend(weeks: list[int], values: list[float | None]) -> dict[str, Any] | None:
    pairs = [(w, v) for w, v in zip(weeks, values, strict=True) if v is not None]
    trend = linear_trend([p[0] for p in pairs], [p[1] for p in pairs]) if pairs else None
    return trend.to_dict() if trend else None
