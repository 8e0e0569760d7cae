"""A patient's weekly progress and a clinic's Table I, from the runs' summary columns.

Only the summary columns of each trial's current run are read (never the result documents),
one narrow tuple query for each document, so the pages and endpoints stay fast for a clinic
of 1,000 patients. The arithmetic is the estimation core's own (``estimation.summary``): the
cohort command and these pages compute each figure with the same code.
"""

from __future__ import annotations

from typing import Any

from django.core.cache import cache
from django.db.models import Count, Max

from estimation import TrialSummary, cohort_trends, patient_weeks, table_one
from patients.models import Patient

from .models import Trial

#: :class:`estimation.TrialSummary`'s fields and the columns that hold them.
_COLUMNS = {
    "patient": "session__patient_id",
    "week": "session__week",
    "leg": "leg",
    "load_fraction_bw": "load_fraction_bw",
    "reps_estimated": "current_run__reps_estimated",
    "reps_measured": "current_run__reps_measured",
    "peak_force_estimated_n": "current_run__peak_force_estimated_n",
    "peak_force_measured_n": "current_run__peak_force_measured_n",
    "displacement_nrmse": "current_run__displacement_nrmse",
    "force_nrmse": "current_run__force_nrmse",
    "reps_error": "current_run__reps_error",
    "peak_force_low_n": "current_run__peak_force_low_n",
    "peak_force_high_n": "current_run__peak_force_high_n",
}
_ACCURACY = ("displacement_nrmse", "force_nrmse", "reps_error")
_INTERVAL = ("peak_force_low_n", "peak_force_high_n")


def _done(**filters):
    return Trial.objects.filter(status=Trial.DONE, current_run__isnull=False, **filters)


def _summaries(queryset, *, leave_out: tuple[str, ...] = ()) -> list[TrialSummary]:
    """One row per trial, reading only the columns its document needs."""
    fields = [f for f in _COLUMNS if f not in leave_out]
    return [
        TrialSummary(**dict(zip(fields, row, strict=True))) for row in queryset.values_list(*map(_COLUMNS.get, fields))
    ]


def patient_progress(patient: Patient, *, load: float = 0.5, leg: str | None = None) -> dict[str, Any]:
    """The progress document of the REST contract for one patient, load and leg."""
    leg = leg or patient.involved_leg or "left"
    rows = _summaries(_done(session__patient=patient).order_by("session__week", "processed_at"), leave_out=_ACCURACY)
    weeks, trend = patient_weeks(rows, leg=leg, load=load)
    return {
        "patient": patient.pk,
        "involved_leg": patient.involved_leg,
        "leg": leg,
        "load_fraction_bw": load,
        "weeks": weeks,
        "trend": trend,
    }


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

    Two queries whatever the clinics' size: the trials' summary columns, and the ACLR
    patients' involved legs.
    """
    rows = _summaries(_done(session__patient__clinic__in=clinic_ids), leave_out=_INTERVAL)
    involved = dict(Patient.objects.filter(clinic__in=clinic_ids, group="aclr").values_list("pk", "involved_leg"))
    return {"format": "aclpress-cohort-result/1", "table1": table_one(rows), "trends": cohort_trends(rows, involved)}
