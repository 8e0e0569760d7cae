"""Scoring a cohort run against the simulator's truth: the benchmark's figures, never a method against itself.

The truth is what the generator knows and the pipeline never reads (``ground_truth.json`` and
``ground_truth/*.csv``): the true sled displacement and plate force, the machine's count on the
true track, the true peak force. Table I is the paper's, computed by ``estimation.summary`` with
the truth in place of the sensors.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..change import change_agreement
from ..cohort import CohortTrial
from ..criteria import minimal_detectable_change
from ..kinematics import trial_window
from ..repetitions import sensor_repeatable_peak
from ..scoring import count_error, nrmse, sensor_range
from ..summary import TREND_LOAD_BW, TrialSummary, cohort_trends, same_load, table_one
from ..trends import linear_trend


@dataclass(frozen=True)
class Truth:
    """A cohort's ground truth."""

    folder: Path
    document: dict[str, Any]

    @classmethod
    def read(cls, folder: Path) -> Truth:
        return cls(Path(folder), json.loads((Path(folder) / "ground_truth.json").read_text()))

    def trial(self, path: str) -> dict[str, Any]:
        return self.document["trials"][path]

    def series(self, path: str) -> np.ndarray:
        """``(n, 3)``: time, true displacement, true force."""
        return np.loadtxt(self.folder / self.trial(path)["series"], delimiter=",", skiprows=1, ndmin=2)


def _against_truth(
    result: dict[str, Any], series: np.ndarray, window: tuple[float, float]
) -> tuple[float | None, float | None]:
    """Displacement and force NRMSE of the estimate against the true series at the estimate's times.

    Each divides by the true series' own range inside ``window`` (its 50-Hz samples), so that the
    figure does not depend on the estimate's output grid (:func:`~estimation.scoring.nrmse`).
    """
    t = np.asarray(result["displacement"]["time_s"], dtype=float)
    true_x = np.interp(t, series[:, 0], series[:, 1])
    true_f = np.interp(t, series[:, 0], series[:, 2])
    estimate_x = np.asarray([np.nan if v is None else v for v in result["displacement"]["estimated_m"]])
    displacement = nrmse(estimate_x, true_x, spread=sensor_range(series[:, 0], series[:, 1], window))
    force_values = result["force"]["estimated_n"]
    if not force_values:
        return displacement, None
    estimate_f = np.asarray([np.nan if v is None else v for v in force_values])
    return displacement, nrmse(estimate_f, true_f, spread=sensor_range(series[:, 0], series[:, 2], window))


def truth_rows(trials: list[CohortTrial], truth: Truth, root: Path) -> list[TrialSummary]:
    """One row per done trial with the truth where the sensors would be: Table I against the truth."""
    rows = []
    for trial in trials:
        if trial.result is None:
            continue
        path = str(trial.bundle.path.relative_to(root))
        known, result = truth.trial(path), trial.result
        displacement, force = _against_truth(result, truth.series(path), trial_window(trial.data))
        info = result["trial"]
        rows.append(
            TrialSummary(
                trial.patient,
                info["week"],
                info["leg"],
                info["load_fraction_bw"],
                result["reps"]["estimated"],
                known["reps"],
                result["peak_force_n"]["estimated"],
                known["peak_force_n"],
                displacement,
                force,
                count_error(result["reps"]["estimated"], known["reps"]),
            )
        )
    return rows


def true_repeatable_peak(series: np.ndarray, window: tuple[float, float]) -> float | None:
    """The repeatable peak (:func:`~estimation.repetitions.repeatable_peak_force`) of the true track and force."""
    inside = (series[:, 0] >= window[0]) & (series[:, 0] <= window[1])
    t, x, f = series[inside, 0], series[inside, 1], series[inside, 2]
    if t.size < 4:
        return None
    return sensor_repeatable_peak(t, x, f)


def repeatable_rows(
    trials: list[CohortTrial], rows: list[TrialSummary], truth: Truth
) -> tuple[list[TrialSummary], list[TrialSummary], list[tuple[float, float] | None]]:
    """``rows`` with the repeatable peak in place of the window's: the estimate's, the plate's, and their intervals."""
    done = [t for t in trials if t.result is not None]
    estimated, plates, intervals = [], [], []
    for row, trial in zip(rows, done, strict=True):
        block = trial.result["repeatable_peak_force_n"]
        path = str(trial.bundle.path.relative_to(truth.folder))
        known = true_repeatable_peak(truth.series(path), trial_window(trial.data))
        estimated.append(row._replace(peak_force_estimated_n=block["estimated"], peak_force_measured_n=known))
        plates.append(row._replace(peak_force_estimated_n=block["measured"], peak_force_measured_n=known))
        intervals.append(tuple(block["interval"]) if block.get("interval") else None)
    return estimated, plates, intervals


def peak_force_figures(rows: list[TrialSummary], intervals: list[tuple[float, float] | None]) -> dict[str, Any]:
    """Per-trial peak force against the true peak: mean |error| %, bias %, correlation, interval coverage."""
    pairs = [
        (r.peak_force_estimated_n, r.peak_force_measured_n)
        for r in rows
        if r.peak_force_estimated_n and r.peak_force_measured_n
    ]
    estimated, true = np.array(pairs).T
    error = estimated / true - 1.0
    held = [
        lo <= r.peak_force_measured_n <= hi
        for r, i in zip(rows, intervals, strict=True)
        if i and r.peak_force_measured_n
        for lo, hi in [i]
    ]
    return {
        "mean_abs_error_pct": 100.0 * float(np.mean(np.abs(error))),
        "bias_pct": 100.0 * float(np.mean(error)),
        "correlation": float(np.corrcoef(estimated, true)[0, 1]),
        "interval_coverage_pct": 100.0 * float(np.mean(held)) if held else None,
    }


def patient_trend_signs(rows: list[TrialSummary], involved_leg: dict, *, min_change_pp: float = 5.0) -> dict:
    """Per ACLR patient (involved leg, 50 % BW): whether the estimated peak-force trend has the true sign.

    Only patients whose true change over the programme exceeds ``min_change_pp`` count.
    """
    right, counted = 0, 0
    for patient, leg in involved_leg.items():
        mine = [
            r for r in rows if r.patient == patient and r.leg == leg and same_load(r.load_fraction_bw, TREND_LOAD_BW)
        ]
        if len({r.week for r in mine}) < 3:
            continue
        weeks = np.array([r.week for r in mine], dtype=float)
        lines = {}
        for side, values in (
            ("estimated", [r.peak_force_estimated_n for r in mine]),
            ("true", [r.peak_force_measured_n for r in mine]),
        ):
            values = np.array(values, dtype=float)
            lines[side] = linear_trend(weeks, values / values.max())
        if lines["true"] is None or abs(lines["true"].increase_pct) <= min_change_pp:
            continue
        counted += 1
        right += int(np.sign(lines["estimated"].increase_pct) == np.sign(lines["true"].increase_pct))
    return {"patients": counted, "right_sign_pct": 100.0 * right / counted if counted else None}


def _series_key(row: TrialSummary) -> tuple:
    return (row.patient, row.leg, round(float(row.load_fraction_bw), 3))


def _mdc_pct(rows: list[TrialSummary]) -> float | None:
    """MDC95 of the peak force over ``rows``' series, in % of their mean peak (:func:`minimal_detectable_change`)."""
    weekly: dict[tuple, dict[int, float]] = {}
    for r in rows:
        if r.peak_force_estimated_n:
            weekly.setdefault((r.patient, r.leg), {})[r.week] = r.peak_force_estimated_n
    change = minimal_detectable_change([[weeks[w] for w in sorted(weeks)] for weeks in weekly.values()])
    values = [v for weeks in weekly.values() for v in weeks.values()]
    return 100.0 * change.mdc95 / float(np.mean(values)) if change else None


def change_figures(rows: list[TrialSummary], plate_rows: list[TrialSummary], involved_leg: dict) -> dict[str, Any]:
    """The peak force's change against the truth: what a progress chart rests on.

    ``rows`` carry the estimate and ``plate_rows`` the plate's own peak, each beside the true peak
    (``peak_force_measured_n``). Returns the within-series change slope, its 95 % interval and the
    change correlation (:func:`~estimation.change.change_agreement`, series of one patient, leg and
    load with three tests or more); per load, the MDC95 of the estimate and of the plate on the
    same stable legs (the controls' and the ACLR patients' uninvolved ones), in % of the mean peak;
    and the cohort's peak-force trend less the true trend, in points.
    """

    def agreement(sample: list[TrialSummary]) -> dict[str, Any] | None:
        found = change_agreement(
            [r.peak_force_estimated_n or np.nan for r in sample],
            [r.peak_force_measured_n or np.nan for r in sample],
            [_series_key(r) for r in sample],
        )
        if found is None:
            return None
        return {
            "slope": found.slope,
            "slope_interval": list(found.slope_interval),
            "correlation": found.correlation,
            "series": found.series,
        }

    stable = [r for r in rows if involved_leg.get(r.patient) != r.leg]
    stable_plates = [r for r in plate_rows if involved_leg.get(r.patient) != r.leg]
    mdc = {}
    for load in sorted({round(float(r.load_fraction_bw), 3) for r in stable}):
        estimate = _mdc_pct([r for r in stable if same_load(r.load_fraction_bw, load)])
        plate = _mdc_pct([r for r in stable_plates if same_load(r.load_fraction_bw, load)])
        ratio = estimate / plate if estimate is not None and plate else None
        mdc[f"{load:g}"] = {"estimate_pct": estimate, "plate_pct": plate, "ratio": ratio}
    trend = cohort_trends(rows, involved_leg)["peak_force_normalized"]
    known = trend["estimated"] and trend["measured"]
    return {
        "estimate": agreement(rows),
        "plate": agreement(plate_rows),
        "mdc95": mdc,
        "trend_error_pp": trend["estimated"]["increase_pct"] - trend["measured"]["increase_pct"] if known else None,
    }


def score(trials: list[CohortTrial], truth: Truth, patients: list[dict]) -> dict[str, Any]:
    """Table I, peak force, its change and the trends of one method's run, all against the truth."""
    rows = truth_rows(trials, truth, truth.folder)
    involved = {p["id"]: p["involved_leg"] for p in patients if p.get("group") == "aclr"}
    done = [t for t in trials if t.result is not None]
    measured_rows = [
        r._replace(
            reps_estimated=t.result["reps"]["measured"], peak_force_estimated_n=t.result["peak_force_n"]["measured"]
        )
        for r, t in zip(rows, done, strict=True)
    ]
    intervals = [_interval(t.result) for t in done]
    return {
        "table1": table_one(rows),
        "peak_force": peak_force_figures(rows, intervals),
        "trends": cohort_trends(rows, involved),
        "trends_measured": cohort_trends(measured_rows, involved),
        "patient_signs": patient_trend_signs(rows, involved),
        "change": change_figures(rows, measured_rows, involved),
        "repeatable": _repeatable_figures(trials, rows, truth, involved),
    }


def _repeatable_figures(
    trials: list[CohortTrial], rows: list[TrialSummary], truth: Truth, involved: dict
) -> dict[str, Any]:
    """The repeatable peak against the true repeatable peak: per trial and its change."""
    estimated, plates, intervals = repeatable_rows(trials, rows, truth)
    return {
        "peak_force": peak_force_figures(estimated, intervals),
        "change": change_figures(estimated, plates, involved),
    }


def _interval(result: dict[str, Any]) -> tuple[float, float] | None:
    interval = result["peak_force_n"].get("interval")
    return tuple(interval) if interval else None
