"""The pages that chart: the patient list with its processing state, a patient's progress, the cohort."""

from __future__ import annotations

import datetime
from collections import OrderedDict
from dataclasses import dataclass

from django.contrib.auth.decorators import login_required
from django.core.cache import cache
from django.core.paginator import Paginator
from django.db.models import Count, Max, Q
from django.shortcuts import get_object_or_404, render
from django.template.loader import render_to_string
from django.urls import reverse
from django.utils.formats import date_format
from django.utils.html import format_html
from django.utils.safestring import mark_safe

from estimation import TREND_LOAD_BW, DetectableChange, trend_text
from patients.models import AuditEvent, Clinic, Machine, Patient, clinic_ids

from .charts import cohort_figure, lsi_figure, mdc_text, newtons, progress_figure, symmetry_figure, to_json
from .criteria import (
    MDC_COLUMNS,
    PEAK_METRICS,
    change_figures,
    clinic_default_peak,
    default_peak,
    patient_criteria,
    patient_lsi,
    relative_mdc,
)
from .exports import csv_response
from .glance import Glance, attention, glance_cells, patient_glances, weeks_since
from .models import Trial
from .progress import (
    DEFAULT_LOAD,
    PEAK_LABELS,
    PEAK_SHORT,
    PEAKS,
    cached_cohort_summary,
    inputs_key,
    parse_load,
    patient_progress,
    weeks_since_surgery,
)


@login_required
def patient_list(request):
    # A NUL cannot reach PostgreSQL's text comparison; codes never hold one anyway.
    query, group = request.GET.get("q", "").replace("\x00", "").strip(), request.GET.get("group", "")
    ids = clinic_ids(request.user)
    rows = [
        row
        for row in _listed_patients(request.user, ids)
        if (not query or query.lower() in row.code.lower()) and (group not in ("aclr", "control") or row.group == group)
    ]
    if request.GET.get("format") == "csv":
        fields = ("code", "group", "involved_leg", "last_session")
        counts = {"trials_done": "done", "in_progress": "pending", "failed": "failed"}
        return csv_response(
            "patients.csv",
            [{**{f: getattr(r, f) for f in fields}, **{k: getattr(r, v) for k, v in counts.items()}} for r in rows],
        )
    sort = request.GET.get("sort", "attention")
    rows.sort(key=_SORTS.get(sort, _SORTS["attention"]))
    page = Paginator(rows, PATIENTS_PER_PAGE).get_page(request.GET.get("page"))
    context = {
        "patients": page,
        "page": page,
        "q": query,
        "group": group,
        "machines": Machine.objects.filter(clinic__in=ids),  # Machine.objects.for_user, without asking again
        "sort": sort,
        "threshold": _threshold(ids),
    }
    return render(request, "sessions/patient_list.html", context)


@dataclass(frozen=True)
class ListedPatient:
    """One row of the patient list: the patient's facts, processing counts and where they stand."""

    pk: int
    code: str
    group: str
    group_display: str
    involved_leg: str | None
    weeks_since_surgery: int | None
    last_session: datetime.date | None
    pending: int
    failed: int
    done: int
    glance: Glance
    attention: str | None
    #: The row as safe HTML, built once with the rest: a template loop over 100 rows cost more than the query.
    html: str


def _listed_patients(user, ids: list[int]) -> list[ListedPatient]:
    """Every patient of the caller's clinics as a :class:`ListedPatient`, rebuilt only when their data changed.

    The counts, the glances and the attention reasons of 1,000 patients take tens of milliseconds
    to read; a list request then only filters, sorts and pages them.
    """
    key = f"patient-list:{user.pk}:{datetime.date.today()}:" + inputs_key(ids)  # weeks since surgery move daily
    rows = _LISTS.get(key)
    if rows is None:
        rows = _LISTS[key] = _patient_rows(user, ids)
        while len(_LISTS) > _LISTS_KEPT:
            _LISTS.popitem(last=False)
    return rows


#: Per process, the latest lists of patients by key (:func:`_listed_patients`), oldest first. Held as
#: objects, not in Django's cache: unpickling 1,000 rows took 10 ms, half of a list request.
_LISTS: OrderedDict[str, list] = OrderedDict()
_LISTS_KEPT = 32


def _patient_rows(user, ids: list[int]) -> list[ListedPatient]:
    patients = Patient.objects.for_user(user).annotate(
        last_session=Max("sessions__date"),
        pending=Count("sessions__trials", filter=Q(sessions__trials__status__in=[Trial.QUEUED, Trial.RUNNING])),
        failed=Count("sessions__trials", filter=Q(sessions__trials__status=Trial.FAILED)),
        done=Count("sessions__trials", filter=Q(sessions__trials__status=Trial.DONE)),
    )
    patients = list(patients)
    peak = clinic_default_peak(ids)
    glances = patient_glances(patients, peak_column=MDC_COLUMNS[PEAK_METRICS[peak]][0])
    threshold = _threshold(ids)
    rows = []
    for p in patients:
        glance = glances.get(p.pk, Glance())
        facts = {
            "pk": p.pk,
            "code": p.code,
            "group": p.group,
            "group_display": p.get_group_display(),
            "involved_leg": p.involved_leg,
            "weeks_since_surgery": weeks_since(p.surgery_date),
            "last_session": p.last_session,
            "pending": p.pending,
            "failed": p.failed,
            "done": p.done,
            "glance": glance,
            "attention": attention(glance, threshold, p.failed),
        }
        rows.append(ListedPatient(**facts, html=_row_html(facts, glance_cells(glance, threshold))))
    return rows


def _row_html(row: dict, cells: tuple[str, str, str]) -> str:
    """One patient's row of the list from its :class:`ListedPatient` fields (every value escaped)."""
    processing = format_html('<span class="status">{} in progress</span>', row["pending"]) if row["pending"] else ""
    if row["failed"]:
        failed = '<span class="status failed" title="trials that failed">&#9888; {} failed</span>'
        processing = format_html("{} " + failed, processing, row["failed"])
    reason, since = row["attention"], row["weeks_since_surgery"]
    return format_html(
        '<tr><td><a href="{}">{}</a></td><td>{}</td><td>{}</td><td>{}</td><td>{}</td>'
        "<td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
        reverse("page-patient", args=[row["pk"]]),
        row["code"],
        format_html('<span class="lsi short">{}</span>', reason) if reason else "",
        row["group_display"],
        row["involved_leg"] or "-",
        "-" if since is None else since,
        *cells,
        date_format(row["last_session"]) if row["last_session"] else "-",
        row["done"],
        processing,
    )


#: Rows per page of the patient list (sorted over all patients first).
PATIENTS_PER_PAGE = 100
#: ``?sort=`` keys of the patient list; patients without a value go last.
_SORTS = {
    "attention": lambda p: (p.attention is None, p.code),
    "code": lambda p: p.code,
    "lsi_reps": lambda p: (p.glance.lsi_reps_pct is None, p.glance.lsi_reps_pct or 0.0),
    "lsi_peak": lambda p: (p.glance.lsi_peak_pct is None, p.glance.lsi_peak_pct or 0.0),
    "weeks": lambda p: (p.weeks_since_surgery is None, p.weeks_since_surgery or 0),
    "last_session": lambda p: (p.last_session is None, p.last_session or datetime.date.min),
    "failed": lambda p: -p.failed,
}


def _threshold(ids: list[int]) -> float:
    """The return-to-sport threshold of the first of these clinics (the caller's)."""
    return Clinic.objects.filter(pk__in=ids).values_list("symmetry_threshold_pct", flat=True).first() or 90.0


def _weekly_rows(progress: dict, since_surgery: dict[int, int], peak_change: DetectableChange | None) -> list[dict]:
    """The progress weeks with weeks since surgery and the estimated peak force's change from the first week.

    ``beyond_mdc`` says whether that change is larger than the clinic's MDC95 (``None``: no MDC yet).
    """
    first = progress["weeks"][0] if progress["weeks"] else None
    rows = []
    for week in progress["weeks"]:
        change = beyond = None
        if first and week["peak_force_n"]["estimated"] is not None and first["peak_force_n"]["estimated"]:
            change = 100.0 * (week["peak_force_n"]["estimated"] / first["peak_force_n"]["estimated"] - 1.0)
            difference = week["peak_force_n"]["estimated"] - first["peak_force_n"]["estimated"]
            beyond = abs(difference) > peak_change.mdc95 if peak_change and week is not first else None
        since = since_surgery.get(week["week"])
        rows.append({**week, "weeks_since_surgery": since, "peak_change_pct": change, "beyond_mdc": beyond})
    return rows


def _criteria_rows(criteria: dict | None, changes: dict, peak: str, dates: dict) -> list[dict]:
    """The criteria table's rows: each metric's status against the threshold, with the dates of its weeks."""
    if not criteria:
        return []
    rows = []
    for metric, label, change in (
        ("reps", "Repetitions", changes["reps"]),
        ("peak_force_n", PEAK_LABELS[peak], changes[PEAK_METRICS[peak]]),
    ):
        status = criteria[metric]
        rows.append(
            {
                "label": label,
                "status": status,
                "latest_date": dates.get(status.latest_week),
                "mdc": mdc_text(change.mdc95, metric) if change else None,
                "legs": change.subjects if change else None,
            }
        )
    return rows


#: The charted trends a page reads out where they cannot be told from no change.
_TREND_NAMES = {"reps_normalized": "repetitions", "peak_force_normalized": "peak force"}


def _unreadable_trends(trend: dict) -> list[str]:
    """The estimated trends whose 95 % interval spans zero, each named with its legend's text."""
    unreadable = []
    for key, name in _TREND_NAMES.items():
        line = trend.get(key, {}).get("estimated") or {}
        interval = line.get("increase_ci_pct")
        if interval and interval[0] <= 0.0 <= interval[1]:
            unreadable.append(f"{name} ({trend_text(line)})")
    return unreadable


def _mdc(change: DetectableChange | None) -> float | None:
    return change.mdc95 if change else None


def _charts(progress: dict, lsi: dict | None, changes: dict, peak: str, threshold: float, since: dict) -> dict:
    weeks, trend, peak_change = progress["weeks"], progress["trend"], changes[PEAK_METRICS[peak]]
    charts = {
        "chart-reps": progress_figure(
            weeks, trend, "reps_normalized", "Repetitions, normalised", mdc95=_mdc(changes["reps"]), since_surgery=since
        ),
        "chart-force": progress_figure(
            weeks,
            trend,
            "peak_force_normalized",
            f"{PEAK_SHORT[peak]}, normalised",
            mdc95=_mdc(peak_change),
            since_surgery=since,
        ),
    }
    if lsi is not None:
        charts["chart-lsi-reps"] = lsi_figure(
            lsi["reps"], threshold, "LSI, repetitions", mdc95_share=relative_mdc(changes["reps"]), since_surgery=since
        )
        charts["chart-lsi-force"] = lsi_figure(
            lsi["peak_force_n"],
            threshold,
            f"LSI, {PEAK_SHORT[peak].lower()}",
            mdc95_share=relative_mdc(peak_change),
            since_surgery=since,
        )
    charts["chart-symmetry"] = symmetry_figure(weeks, threshold, since_surgery=since)
    return {key: to_json(figure) for key, figure in charts.items()}


def _selection(request, patient: Patient) -> tuple[float, str | None, str | None]:
    """The page's ``?load=``, ``?leg=`` and ``?peak=`` (an unknown value falls back to the default)."""
    try:
        load = parse_load(request.GET.get("load"))
    except ValueError:
        load = DEFAULT_LOAD
    leg = request.GET.get("leg") if request.GET.get("leg") in ("left", "right") else None
    peak = request.GET.get("peak") if request.GET.get("peak") in PEAKS else None
    return load, leg, peak


def patient_page(patient: Patient, *, load: float, leg: str | None, peak: str | None) -> dict:
    """What the patient page shows: progress, criteria, MDC95 and the charts' JSON, from the patient's rows."""
    changes, slopes = change_figures([patient.clinic_id], load=load)
    peak = peak or default_peak(changes, slopes)
    progress = patient_progress(patient, load=load, leg=leg, peak=peak)
    sessions = list(patient.sessions.prefetch_related("trials").order_by("week", "date"))
    since = weeks_since_surgery(patient, sessions)
    threshold = patient.clinic.symmetry_threshold_pct
    lsi = patient_lsi(patient, load=load, peak=peak)
    criteria = patient_criteria(patient, threshold, peak=peak, lsi=lsi if load == TREND_LOAD_BW else None)
    reference_changes = changes if load == TREND_LOAD_BW else change_figures([patient.clinic_id])[0]
    peak_change = changes[PEAK_METRICS[peak]]
    return {
        "progress": progress,
        "rows": _weekly_rows(progress, since, peak_change),
        "criteria": _criteria_rows(criteria, reference_changes, peak, {s.week: s.date for s in sessions}),
        "changes": changes,
        "peak": peak,
        "peak_change": peak_change,
        "peak_plate_change": changes[PEAK_METRICS[peak] + "_plate"],
        "peak_mdc_text": newtons(_mdc(peak_change)),
        "peak_plate_mdc_text": newtons(_mdc(changes[PEAK_METRICS[peak] + "_plate"])),
        "sessions": sessions,
        "load": load,
        "leg": progress["leg"],
        "threshold": threshold,
        "unreadable_trends": _unreadable_trends(progress["trend"]),
        "charts": _charts(progress, lsi, changes, peak, threshold, since),
        "weeks_since_surgery_now": weeks_since(patient.surgery_date),
    }


@login_required
def patient_detail(request, pk: int):
    patient = get_object_or_404(Patient.objects.for_user(request.user).select_related("clinic"), pk=pk)
    load, leg, peak = _selection(request, patient)
    AuditEvent.record(request.user, patient, AuditEvent.VIEW, "patient page")
    # Built once per selection and per state of the clinic's data: the figures, criteria and MDC95
    # take a few hundred milliseconds, and twenty colleagues may open the same pages.
    key = f"patient-page:{patient.pk}:{load:g}:{leg}:{peak}:" + inputs_key([patient.clinic_id])
    body = cache.get(key)
    if body is None:
        context = {"patient": patient, **patient_page(patient, load=load, leg=leg, peak=peak)}
        body = render_to_string("sessions/_patient_body.html", context, request=request)
        cache.set(key, body, timeout=3600)
    # The body is this project's own template's output, cached: safe as it was when rendered.
    return render(request, "sessions/patient_detail.html", {"patient": patient, "body": mark_safe(body)})


@login_required
def cohort(request):
    summary = cached_cohort_summary(clinic_ids(request.user))
    charts = {
        "chart-reps": to_json(cohort_figure(summary["trends"], "reps_normalized", "Repetitions, normalised (mean)")),
        "chart-force": to_json(
            cohort_figure(summary["trends"], "peak_force_normalized", "Peak force, normalised (mean)")
        ),
    }
    return render(request, "sessions/cohort.html", {"summary": summary, "charts": charts})
