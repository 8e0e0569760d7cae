"""A patient's weekly progress and a clinic's Table I, from the runs' summary columns.

Only the summary columns of each trial's current run are read (never the result documents),
in a constant number of queries, so the pages and endpoints stay fast for a clinic of
1,000 patients. The arithmetic is the estimation core's: eq. 4 for symmetry, per-patient
maximum normalisation and least-squares trendlines (``estimation.trends``).
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

import numpy as np

from estimation.repetitions import percent_symmetry
from estimation.trends import linear_trend, trend_document
from patients.models import Patient

from .models import Trial

SIDES = ("estimated", "measured")
_FIELDS = {
    "reps": ("current_run__reps_estimated", "current_run__reps_measured"),
    "peak_force_n": ("current_run__peak_force_estimated_n", "current_run__peak_force_measured_n"),
}


def _done_trials(**filters):
    return (
        Trial.objects.filter(status=Trial.DONE, current_run__isnull=False, **filters)
        .order_by("session__week", "processed_at")
        .values(
            "session__patient_id",
            "session__week",
            "leg",
            "load_fraction_bw",
            "current_run__reps_estimated",
            "current_run__reps_measured",
            "current_run__peak_force_estimated_n",
            "current_run__peak_force_measured_n",
            "current_run__displacement_nrmse",
            "current_run__force_nrmse",
            "current_run__reps_error",
        )
    )


def _same_load(a: float | None, b: float) -> bool:
    return a is not None and abs(a - b) < 1e-6


def _trend(weeks: list[int], values: list[float | None]) -> dict[str, Any] | None:
    pairs = [(w, v) for w, v in zip(weeks, values, strict=True) if v is not None]
    trend = linear_trend(np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])) if pairs else None
    return trend.to_dict() if trend else None


def patient_progress(patient: Patient, *, load: float = 0.5, leg: str | None = None) -> dict[str, Any]:
    """The progress document of the REST contract for one patient, load and leg."""
    leg = leg or patient.involved_leg or "left"
    other = "right" if leg == "left" else "left"
    latest: dict[tuple[int, str], dict] = {}
    for row in _done_trials(session__patient=patient):
        if _same_load(row["load_fraction_bw"], load):
            latest[(row["session__week"], row["leg"])] = row  # ordered by processing: the last one wins
    weeks = sorted({week for week, side in latest if side == leg})
    best = {
        (block, side): max((latest[(w, leg)][_FIELDS[block][k]] or 0 for w in weeks), default=0)
        for block in _FIELDS
        for k, side in enumerate(SIDES)
    }
    out_weeks = []
    for week in weeks:
        row, pair = latest[(week, leg)], latest.get((week, other))
        entry: dict[str, Any] = {"week": week}
        for block in _FIELDS:
            values = {side: row[_FIELDS[block][k]] for k, side in enumerate(SIDES)}
            entry[block] = values
            entry[f"{block.removesuffix('_n')}_normalized"] = {
                side: (values[side] / best[(block, side)] if values[side] is not None and best[(block, side)] else None)
                for side in SIDES
            }
        entry["symmetry_pct"] = {
            side: percent_symmetry(*(r[_FIELDS["reps"][k]] for r in ((row, pair) if leg == "right" else (pair, row))))
            if pair is not None
            else None
            for k, side in enumerate(SIDES)
        }
        out_weeks.append(entry)
    trend = {
        key: {side: _trend(weeks, [e[key][side] for e in out_weeks]) for side in SIDES}
        for key in ("reps_normalized", "peak_force_normalized")
    }
    return {
        "patient": patient.pk,
        "involved_leg": patient.involved_leg,
        "leg": leg,
        "load_fraction_bw": load,
        "weeks": out_weeks,
        "trend": trend,
    }


def _mean_accuracy(errors: list[float | None]) -> float | None:
    values = [e for e in errors if e is not None]
    return float(np.mean([100.0 * (1.0 - e) for e in values])) if values else None


def cohort_summary(clinic_ids: list[int]) -> dict[str, Any]:
    """Table I and the cohort trends over the given clinics (the cohort document of the contract)."""
    rows = list(_done_trials(session__patient__clinic__in=clinic_ids))
    scored = [r for r in rows if r["current_run__reps_measured"] is not None]
    sessions: dict[tuple[int, int, float], dict[str, dict]] = defaultdict(dict)
    for r in scored:
        sessions[(r["session__patient_id"], r["session__week"], r["load_fraction_bw"])][r["leg"]] = r
    symmetry_errors = []
    for legs in sessions.values():
        if "left" in legs and "right" in legs:
            est = percent_symmetry(
                legs["right"]["current_run__reps_estimated"], legs["left"]["current_run__reps_estimated"]
            )
            meas = percent_symmetry(
                legs["right"]["current_run__reps_measured"], legs["left"]["current_run__reps_measured"]
            )
            if est is not None and meas:
                symmetry_errors.append(abs(est - meas) / meas)
    involved = dict(Patient.objects.filter(clinic__in=clinic_ids, group="aclr").values_list("pk", "involved_leg"))
    records: dict[str, dict[str, list]] = {
        k: {s: [] for s in SIDES} for k in ("reps_normalized", "peak_force_normalized")
    }
    for r in rows:
        if involved.get(r["session__patient_id"]) != r["leg"] or not _same_load(r["load_fraction_bw"], 0.5):
            continue
        for key, block in (("reps_normalized", "reps"), ("peak_force_normalized", "peak_force_n")):
            for k, side in enumerate(SIDES):
                value = r[_FIELDS[block][k]]
                if value is not None:
                    records[key][side].append((r["session__patient_id"], r["session__week"], float(value)))
    return {
        "format": "aclpress-cohort-result/1",
        "table1": {
            "tests": len(scored),
            "displacement_accuracy_pct": _mean_accuracy([r["current_run__displacement_nrmse"] for r in scored]),
            "force_accuracy_pct": _mean_accuracy([r["current_run__force_nrmse"] for r in scored]),
            "reps_accuracy_pct": _mean_accuracy([r["current_run__reps_error"] for r in scored]),
            "symmetry_accuracy_pct": _mean_accuracy(symmetry_errors),
        },
        "trends": {
            key: {side: trend_document(rows_) for side, rows_ in sides.items()} for key, sides in records.items()
        },
    }
