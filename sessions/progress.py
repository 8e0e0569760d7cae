"""A patient's weekly progress and a clinic's Table I, from the runs' summary columns.

Only the summary columns of each trial's current run are read (never the result documents),
one narrow tuple query for each document, so the pages and endpoints stay fast for a clinic
of 1,000 patients. The arithmetic is the estimation core's own (``estimation.summary``): the
cohort command and these pages compute each figure with the same code.
"""

from __future__ import annotations

import math
import time
from typing import Any

from django.conf import settings
from django.core.cache import cache
from django.db.models import Count, Max

from estimation import TREND_LOAD_BW, TrialSummary, cohort_trends, patient_weeks, table_one
from patients.models import Patient

from .models import Session, Trial

DEFAULT_LOAD = 0.5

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
#: The two peak forces a progress document can chart, as the columns that take the peak fields'
#: place: the paper's (the largest force of the window) and the repeatable one (the interquartile mean of the
#: counted repetitions' peaks: ``estimation.repeatable_peak``).
PEAKS = {
    "window": {},
    "repeatable": {
        "peak_force_estimated_n": "current_run__repeatable_peak_estimated_n",
        "peak_force_measured_n": "current_run__repeatable_peak_measured_n",
        "peak_force_low_n": "current_run__repeatable_peak_low_n",
        "peak_force_high_n": "current_run__repeatable_peak_high_n",
    },
}


#: Each peak's short name, for chart titles.
PEAK_SHORT = {"window": "Peak force (the paper's)", "repeatable": "Repeatable peak force"}
#: Each peak's name on the pages, charts and report.
PEAK_LABELS = {
    "window": "Peak force (the paper's: largest in the set)",
    "repeatable": "Repeatable peak force (mean of the middle repetitions)",
}


def _done(**filters):
    return Trial.objects.filter(status=Trial.DONE, current_run__isnull=False, **filters)


def done_at_reference_load(**filters):
    """Processed trials at the programme's reference load (``TREND_LOAD_BW``), in week and processing order.

    The patient list's glances and the patient page's criteria read these; of several trials of one
    week and leg, the last processed comes last.
    """
    return done_at_load(TREND_LOAD_BW, **filters)


def done_at_load(load: float, **filters):
    """Processed trials of current patients at ``load`` (a fraction of body weight), in week and processing order."""
    near = {"load_fraction_bw__gt": load - 1e-6, "load_fraction_bw__lt": load + 1e-6}
    return _done(session__patient__archived_at=None, **near, **filters).order_by("session__week", "processed_at")


def _summaries(queryset, *, leave_out: tuple[str, ...] = (), peak: str = "window") -> list[TrialSummary]:
    """One row per trial, reading only the columns its document needs; the peak fields from ``peak``'s columns."""
    columns = _COLUMNS | PEAKS[peak]
    fields = [f for f in columns if f not in leave_out]
    return [
        TrialSummary(**dict(zip(fields, row, strict=True))) for row in queryset.values_list(*map(columns.get, fields))
    ]


def parse_peak(text: str | None) -> str | None:
    """A ``?peak=`` value: ``window`` or ``repeatable``; absent means ``None`` (the clinic's default)."""
    if text is None or text in PEAKS:
        return text
    raise ValueError(f"must be one of {', '.join(PEAKS)}, got {text!r}")


def parse_load(text: str | None) -> float:
    """A ``?load=`` value: a finite fraction of body weight in (0, 2]; absent means 0.5."""
    if text is None:
        return DEFAULT_LOAD
    try:
        load = float(text)
    except ValueError:
        raise ValueError("must be a number such as 0.3 or 0.5") from None
    if not math.isfinite(load) or not 0 < load <= 2:
        raise ValueError(f"must be a fraction of body weight above 0 and at most 2, got {text}")
    return load


def patient_progress(
    patient: Patient, *, load: float = 0.5, leg: str | None = None, peak: str = "window"
) -> dict[str, Any]:
    """The progress document of the REST contract for one patient, load and leg.

    ``peak`` chooses which peak force fills ``peak_force_n`` and its trend (:data:`PEAKS`); the
    document says which in its optional ``peak`` field.
    """
    leg = leg or patient.involved_leg or "left"
    queryset = _done(session__patient=patient).order_by("session__week", "processed_at")
    rows = _summaries(queryset, leave_out=_ACCURACY, peak=peak)
    weeks, trend = patient_weeks(rows, leg=leg, load=load)
    return {
        "patient": patient.pk,
        "involved_leg": patient.involved_leg,
        "leg": leg,
        "load_fraction_bw": load,
        "peak": peak,
        "weeks": weeks,
        "trend": trend,
    }


def weeks_since_surgery(patient: Patient, sessions) -> dict[int, int]:
    """Programme week: whole weeks from the surgery to that week's session (empty without a surgery date)."""
    if patient.surgery_date is None:
        return {}
    return {s.week: (s.date - patient.surgery_date).days // 7 for s in sessions}


def cached_patient_progress(
    patient: Patient, *, load: float = 0.5, leg: str | None = None, peak: str = "window"
) -> dict[str, Any]:
    """:func:`patient_progress`, recomputed only when the patient's clinic's data changed (:func:`inputs_key`)."""
    key = f"patient-progress:{patient.pk}:{load:g}:{leg}:{peak}:" + inputs_key([patient.clinic_id])
    return cache.get_or_set(key, lambda: patient_progress(patient, load=load, leg=leg, peak=peak), timeout=3600)


def _state(queryset) -> str:
    state = queryset.aggregate(n=Count("pk"), last=Max("modified"))
    return f"{state['n']}@{state['last'].isoformat() if state['last'] else 'none'}"


def inputs_key(clinic_ids: list[int]) -> str:
    """A cache key that changes whenever a trial, session or patient of these clinics does.

    Reading it costs three aggregates over the clinics' rows (about 40 ms for 48,000 trials on
    PostgreSQL), so a process keeps it for ``ACLPRESS_INPUTS_KEY_TTL_S`` seconds: a page may show
    data that many seconds old, as if it had been asked for that much earlier.
    """
    ttl = settings.ACLPRESS_INPUTS_KEY_TTL_S
    if ttl <= 0:
        return _inputs_key(clinic_ids)
    ids = ",".join(map(str, sorted(clinic_ids)))
    now = time.monotonic()
    held = _HELD_KEYS.get(ids)
    if held is None or now - held[0] >= ttl:
        held = _HELD_KEYS[ids] = (now, _inputs_key(clinic_ids))
    return held[1]


#: Per process, each clinic set's inputs key and when it was read (:func:`inputs_key`).
_HELD_KEYS: dict[str, tuple[float, str]] = {}


def _inputs_key(clinic_ids: list[int]) -> str:
    inputs = (
        Trial.objects.filter(session__patient__clinic__in=clinic_ids),
        Session.objects.filter(patient__clinic__in=clinic_ids),
        Patient.objects.filter(clinic__in=clinic_ids),
    )
    return ",".join(map(str, sorted(clinic_ids))) + ":" + ":".join(map(_state, inputs))


def cached_cohort_summary(clinic_ids: list[int]) -> dict[str, Any]:
    """:func:`cohort_summary`, recomputed only when one of its inputs changed.

    The summary reads the trials (their runs), the sessions (their weeks) and the patients
    (group, involved leg): the key holds each one's count and latest ``modified``, so an
    edit or a deletion of any of them is a new key. Computing the summary of 48,000 trials
    takes about 0.65 s on PostgreSQL; a page or an API client asking again gets it from the
    cache (Django's cache: per process by default, shared when a cache server is configured).
    """
    key = "cohort-summary:" + inputs_key(clinic_ids)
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
    current = {"session__patient__clinic__in": clinic_ids, "session__patient__archived_at": None}
    rows = _summaries(_done(**current), leave_out=_INTERVAL)
    patients = Patient.objects.filter(clinic__in=clinic_ids, group="aclr", archived_at=None)
    involved = dict(patients.values_list("pk", "involved_leg"))
    return {"format": "aclpress-cohort-result/1", "table1": table_one(rows), "trends": cohort_trends(rows, involved)}
