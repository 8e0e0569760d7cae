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

from ..cohort import CohortTrial
from ..kinematics import trial_window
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


def peak_force_figures(rows: list[TrialSummary], intervals: list[tuple[float, float] | None]) -> dict[str, Any]:
    """Per-trial peak force against the true peak: mean |error| %, bias %, correlation, interval coverage."""
    pairs = [(r.peak_force_estimated_n, r.peak_force_measured_n) for r in rows if r.peak_force_estimated_n]
    estimated, true = np.array(pairs).T
    error = estimated / true - 1.0
    held = [lo <= r.peak_force_measured_n <= hi for r, i in zip(rows, intervals, strict=True) if i for lo, hi in [i]]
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


def score(trials: list[CohortTrial], truth: Truth, patients: list[dict]) -> dict[str, Any]:
    """Table I, peak force and the trends of one method's run, all against the truth."""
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
    }


def _interval(result: dict[str, Any]) -> tuple[float, float] | None:
    interval = result["peak_force_n"].get("interval")
    return tuple(interval) if interval else None
