"""A patient's weekly progress and a clinic's Table I, from the runs' summary columns.

Only the summary columns of each trial's current run are read (never the result documents),
in a constant number of queries, so the pages and endpoints stay fast for a clinic of
1,000 patients. The arithmetic is the estimation core's: eq. 4 for symmetry, per-patient
maximum normalisation and least-squares trendlines (``estimation.trends``); the
accuracy means are SQL averages of the same per-trial ``100 (1 - error)``.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

import numpy as np
from django.core.cache import cache
from django.db.models import Avg, Count, F, Max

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


def _accuracy(column: str):
    """Mean of 100 (1 - error) over the trials that have the error (SQL ignores the nulls, as the core does)."""
    return Avg(100.0 * (1.0 - F(f"current_run__{column}")))


def cached_cohort_summary(clinic_ids: list[int]) -> dict[str, Any]:
    """:func:`cohort_summary`, recomputed only when a trial of these clinics changed.

    The key is the clinics, their trials' count and latest ``modified``: one indexed query.
    Computing the summary of 48,000 trials takes about 0.65 s on PostgreSQL; a page or an
    API client asking again gets it from the cache (Django's cache: per process by default,
    shared when a cache server is configured).
    """
    state = Trial.objects.filter(session__patient__clinic__in=clinic_ids).aggregate(n=Count("pk"), last=Max("modified"))
    last = state["last"].isoformat() if state["last"] else "none"
    key = "cohort-summary:" + ",".join(map(str, sorted(clinic_ids))) + f":{state['n']}:{last}"
    summary = cache.get(key)
    if summary is None:
        summary = cohort_summary(clinic_ids)
        cache.set(key, summary, timeout=24 * 3600)
    return summary


def cohort_summary(clinic_ids: list[int]) -> dict[str, Any]:
    """Table I and the cohort trends over the given clinics (the cohort document of the contract).

    Three queries whatever the clinic's size: the accuracies are SQL averages; symmetry pairs
    the legs of each session and load from a narrow tuple query; the trends read only the
    involved leg at 50 % body weight.
    """
    done = Trial.objects.filter(status=Trial.DONE, current_run__isnull=False, session__patient__clinic__in=clinic_ids)
    scored = done.filter(current_run__reps_measured__isnull=False)
    table = scored.aggregate(
        tests=Count("pk"),
        displacement_accuracy_pct=_accuracy("displacement_nrmse"),
        force_accuracy_pct=_accuracy("force_nrmse"),
        reps_accuracy_pct=_accuracy("reps_error"),
    )
    sessions: dict[tuple, dict[str, tuple[int | None, int | None]]] = defaultdict(dict)
    for patient, week, load, leg, est, meas in scored.values_list(
        "session__patient_id",
        "session__week",
        "load_fraction_bw",
        "leg",
        "current_run__reps_estimated",
        "current_run__reps_measured",
    ):
        sessions[(patient, week, load)][leg] = (est, meas)
    symmetry_errors = []
    for legs in sessions.values():
        if "left" in legs and "right" in legs:
            est = percent_symmetry(legs["right"][0], legs["left"][0])
            meas = percent_symmetry(legs["right"][1], legs["left"][1])
            if est is not None and meas:
                symmetry_errors.append(abs(est - meas) / meas)
    table["symmetry_accuracy_pct"] = (
        float(np.mean([100.0 * (1.0 - e) for e in symmetry_errors])) if symmetry_errors else None
    )
    records: dict[str, dict[str, list]] = {
        k: {s: [] for s in SIDES} for k in ("reps_normalized", "peak_force_normalized")
    }
    involved = done.filter(
        session__patient__group="aclr",
        leg=F("session__patient__involved_leg"),
        load_fraction_bw__gt=0.5 - 1e-6,
        load_fraction_bw__lt=0.5 + 1e-6,
    )
    for patient, week, *values in involved.values_list(
        "session__patient_id",
        "session__week",
        "current_run__reps_estimated",
        "current_run__reps_measured",
        "current_run__peak_force_estimated_n",
        "current_run__peak_force_measured_n",
    ):
        for (key, side), value in zip(
            (
                ("reps_normalized", "estimated"),
                ("reps_normalized", "measured"),
                ("peak_force_normalized", "estimated"),
                ("peak_force_normalized", "measured"),
            ),
            values,
            strict=True,
        ):
            if value is not None:
                records[key][side].append((patient, week, float(value)))
    return {
        "format": "aclpress-cohort-result/1",
        "table1": table,
        "trends": {
            key: {side: trend_document(rows_) for side, rows_ in sides.items()} for key, sides in records.items()
        },
    }
