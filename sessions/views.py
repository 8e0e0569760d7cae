"""Pages: a trial's detail with live status, the upload page and the session form."""

from __future__ import annotations

import datetime

from django import forms
from django.contrib.auth.decorators import login_required
from django.core.exceptions import PermissionDenied
from django.db import transaction
from django.http import FileResponse, Http404, HttpResponse
from django.shortcuts import get_object_or_404, redirect, render
from django.views.decorators.http import require_POST

from estimation import InputError
from patients.models import AuditEvent, Patient

from .bundles import SINGLE_FILES, accept_upload
from .charts import geometry_figure, series_figure, to_json
from .dispatch import enqueue
from .drop import classify_drop, session_for_date
from .exports import csv_response
from .models import LAST_WEEK, Session, Trial, TrialFile


def _trial(request, pk: int) -> Trial:
    related = ("session__patient__clinic", "current_run", "machine", "machine_fit")
    return get_object_or_404(Trial.objects.for_user(request.user).select_related(*related), pk=pk)


#: How the per-rep table names the flags other than ``incomplete`` (``estimation.repetitions``).
FLAG_NOTES = {"slam": "slammed: a fast catch", "break": "a long pause after it"}


def repetition_rows(repetitions: list[dict]) -> list[dict]:
    """Each repetition once, with one status: counted, counted on a short range, or not counted.

    The core flags ``incomplete`` both a push the rule does not count and a counted one whose range
    falls short of the set's best (``estimation.repetitions.repetition_table``); the page says which.
    """
    best = max((r["range_m"] for r in repetitions if r.get("range_m") is not None), default=None)
    rows = []
    for rep in repetitions:
        flags = rep.get("flags") or []
        if not rep.get("counted", True):
            status = "not counted: the sled did not cross its mean on the way down (the machine's rule)"
        elif "incomplete" in flags and best:
            status = f"counted, short range ({100 * rep['range_m'] / best:.0f} % of the set's best)"
        else:
            status = "counted"
        notes = [FLAG_NOTES.get(flag, flag) for flag in flags if flag != "incomplete"]
        rows.append({**rep, "status": status, "notes": notes})
    return rows


@login_required
def trial_detail(request, pk: int):
    trial = _trial(request, pk)
    AuditEvent.record(request.user, trial.session.patient, AuditEvent.VIEW, f"trial page {trial.pk}")
    result = trial.current_run.document() if trial.current_run else None
    charts = {}
    if result:
        charts["chart-displacement"] = to_json(
            series_figure(result["displacement"], "estimated_m", "measured_m", "Sled displacement", "m")
        )
        if result["force"]["estimated_n"]:
            charts["chart-force"] = to_json(
                series_figure(result["force"], "estimated_n", "measured_n", "Foot-plate force", "N")
            )
    context = {
        "trial": trial,
        "result": result,
        "charts": charts,
        "repetitions": repetition_rows(result.get("repetitions") or []) if result else [],
        "has_geometry": bool(result and result.get("geometry")),
        "is_admin": Trial.objects.administered_by(request.user).filter(pk=trial.pk).exists(),
        "overlays": trial.files.filter(kind=TrialFile.OVERLAY).order_by("name"),
    }
    return render(request, "sessions/trial.html", context)


@login_required
def trial_geometry(request, pk: int):
    """The hip's 3-D cloud as a Plotly figure, fetched when the therapist asks for it (WebGL is slow to start)."""
    trial = _trial(request, pk)
    result = trial.current_run.document() if trial.current_run else None
    if not result or not result.get("geometry"):
        raise Http404("the trial has no 3-D geometry")
    return HttpResponse(to_json(geometry_figure(result["geometry"])), content_type="application/json")


@login_required
def trial_repetitions_csv(request, pk: int):
    trial = _trial(request, pk)
    result = trial.current_run.result if trial.current_run else None
    if not result:
        raise Http404("the trial has no results yet")
    AuditEvent.record(request.user, trial.session.patient, AuditEvent.EXPORT, f"repetitions of trial {trial.pk}")
    rows = [
        {"repetition": k + 1, **{key: ("; ".join(v) if isinstance(v, list) else v) for key, v in rep.items()}}
        for k, rep in enumerate(result.get("repetitions") or [])
    ]
    return csv_response(f"trial-{trial.pk}-repetitions.csv", rows)


@login_required
def trial_overlay(request, pk: int, file_id: int):
    trial = _trial(request, pk)
    record = trial.files.filter(pk=file_id, kind=TrialFile.OVERLAY).first()
    if record is None:
        raise Http404("no such overlay frame")
    what = f"overlay {record.name} of trial {trial.pk}"
    AuditEvent.record(request.user, trial.session.patient, AuditEvent.VIEW, what)
    return FileResponse(record.file.open("rb"), content_type="image/png")


@login_required
@require_POST
def trial_rerun(request, pk: int):
    trial = _trial(request, pk)
    if not Trial.objects.administered_by(request.user).filter(pk=trial.pk).exists():
        raise PermissionDenied("only a clinic admin may re-run a trial")
    if trial.status != Trial.RUNNING:
        enqueue(trial, reprocess=True)
        AuditEvent.record(request.user, trial.session.patient, AuditEvent.CHANGE, f"trial {trial.pk} re-run")
    return redirect("page-trial", pk=trial.pk)


class UploadForm(forms.Form):
    patient = forms.ModelChoiceField(queryset=Patient.objects.none())
    week = forms.IntegerField(min_value=1, max_value=LAST_WEEK, help_text="1-based week of the programme")
    date = forms.DateField(widget=forms.DateInput(attrs={"type": "date"}))
    bundle = forms.FileField(required=False, help_text="a zip of the trial bundle (trial.json and the files it names)")
    trial_json = forms.FileField(required=False, label="or trial.json", help_text="with the single files it names:")

    def __init__(self, *args, user=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.fields["patient"].queryset = Patient.objects.for_user(user)
        for name in SINGLE_FILES:
            self.fields[name] = forms.FileField(required=False, label=name.replace("_", " "))

    def clean(self):
        data = super().clean()
        if not data.get("bundle") and not data.get("trial_json"):
            self.add_error("bundle", "send a bundle zip, or trial.json and its files")
        if data.get("bundle") and any(data.get(k) for k in ("trial_json", *SINGLE_FILES)):
            self.add_error("bundle", "send either a bundle zip or single files, not both")
        return data


class DropForm(forms.Form):
    """The one-drop upload: who, when, and the leg and load where the drop has no trial.json to say them."""

    patient = forms.ModelChoiceField(queryset=Patient.objects.none())
    date = forms.DateField(widget=forms.DateInput(attrs={"type": "date"}), help_text="the session's date")
    leg = forms.ChoiceField(
        required=False, choices=[("", "from the bundle's trial.json"), ("left", "left"), ("right", "right")]
    )
    load = forms.TypedChoiceField(
        required=False,
        coerce=float,
        empty_value=None,
        choices=[("", "from the bundle's trial.json"), ("0.3", "30 % body weight"), ("0.5", "50 % body weight")],
    )

    def __init__(self, *args, user=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.fields["patient"].queryset = Patient.objects.for_user(user)


@login_required
def upload(request):
    """One drop zone: a bundle zip, trial.json with its files, or videos with a calibration."""
    form = DropForm(request.POST or None, initial={"date": datetime.date.today()}, user=request.user)
    if request.method == "POST" and form.is_valid():
        trial = _accept_drop(request, form)
        if trial is not None:
            return redirect("page-trial", pk=trial.pk)
    return render(request, "sessions/drop.html", {"form": form})


def _accept_drop(request, form: DropForm) -> Trial | None:
    """The dropped files as a stored, queued trial; ``None`` with the error shown by its field."""
    patient, data = form.cleaned_data["patient"], form.cleaned_data
    files = request.FILES.getlist("files")
    try:
        with transaction.atomic():  # a refused drop leaves no new session behind
            session = session_for_date(patient, data["date"])
            mass = session.body_mass_kg or patient.mass_kg
            bundle, singles = classify_drop(files, leg=data["leg"] or None, load=data["load"], mass_kg=mass)
            trial = accept_upload(session, machine=patient.clinic.machine_for(), bundle=bundle, files=singles)
    except InputError as exc:
        form.add_error(exc.field if exc.field in form.fields else None, str(exc))
        return None
    AuditEvent.record(request.user, patient, AuditEvent.UPLOAD, f"trial {trial.pk}")
    enqueue(trial)
    return trial


@login_required
def upload_advanced(request):
    """The form with one input per trial file, for a bundle laid out by hand."""
    form = UploadForm(request.POST or None, request.FILES or None, user=request.user)
    if request.method == "POST" and form.is_valid():
        patient = form.cleaned_data["patient"]
        session, _ = Session.objects.get_or_create(
            patient=patient, week=form.cleaned_data["week"], defaults={"date": form.cleaned_data["date"]}
        )
        files = {k: form.cleaned_data[k] for k in ("trial_json", *SINGLE_FILES) if form.cleaned_data.get(k)}
        try:
            trial = accept_upload(
                session, machine=patient.clinic.machine_for(), bundle=form.cleaned_data.get("bundle"), files=files
            )
        except InputError as exc:
            field = exc.field if exc.field in form.fields else "trial_json" if files else "bundle"
            form.add_error(field, str(exc))
        else:
            AuditEvent.record(request.user, patient, AuditEvent.UPLOAD, f"trial {trial.pk}")
            enqueue(trial)
            return redirect("page-trial", pk=trial.pk)
    return render(request, "sessions/upload.html", {"form": form})


class SessionForm(forms.ModelForm):
    class Meta:
        model = Session
        fields = ["date", "week", "body_mass_kg", "notes"]
        widgets = {"date": forms.DateInput(attrs={"type": "date"})}


@login_required
def session_edit(request, patient_pk: int, pk: int | None = None):
    patient = get_object_or_404(Patient.objects.for_user(request.user), pk=patient_pk)
    session = get_object_or_404(Session, pk=pk, patient=patient) if pk is not None else None
    # The patient is set before validation, so Session.clean() sees the (patient, week) pair.
    form = SessionForm(request.POST or None, instance=session or Session(patient=patient))
    if request.method == "POST" and form.is_valid():
        saved = form.save()
        AuditEvent.record(request.user, patient, AuditEvent.CHANGE, f"session {saved.pk}")
        return redirect("page-patient", pk=patient.pk)
    title = f"{patient.code}: session week {session.week}" if session else f"{patient.code}: new session"
    return render(request, "patients/form.html", {"form": form, "title": title})
