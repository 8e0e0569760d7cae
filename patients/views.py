"""Pages: the patient list and the patient's progress."""

from __future__ import annotations

from django import forms
from django.contrib.auth.decorators import login_required
from django.db.models import Count, Max, Q
from django.shortcuts import get_object_or_404, redirect, render

from estimation import InputError
from estimation.calibration import parse_calibration
from sessions.charts import progress_figure, symmetry_figure, to_json
from sessions.models import Trial
from sessions.progress import patient_progress
from sessions.views import csv_response

from .models import AuditEvent, Clinic, Machine, Patient, clinic_ids


@login_required
def patient_list(request):
    patients = Patient.objects.filter(clinic__in=clinic_ids(request.user)).annotate(
        last_session=Max("sessions__date"),
        pending=Count("sessions__trials", filter=Q(sessions__trials__status__in=[Trial.QUEUED, Trial.RUNNING])),
        failed=Count("sessions__trials", filter=Q(sessions__trials__status=Trial.FAILED)),
        done=Count("sessions__trials", filter=Q(sessions__trials__status=Trial.DONE)),
    )
    query, group = request.GET.get("q", "").strip(), request.GET.get("group", "")
    if query:
        patients = patients.filter(code__icontains=query)
    if group in ("aclr", "control"):
        patients = patients.filter(group=group)
    if request.GET.get("format") == "csv":
        rows = [
            {
                "code": p.code,
                "group": p.group,
                "involved_leg": p.involved_leg,
                "last_session": p.last_session,
                "trials_done": p.done,
                "in_progress": p.pending,
                "failed": p.failed,
            }
            for p in patients
        ]
        return csv_response("patients.csv", rows)
    machines = Machine.objects.filter(clinic__in=clinic_ids(request.user))
    return render(
        request, "patients/list.html", {"patients": patients, "q": query, "group": group, "machines": machines}
    )


@login_required
def patient_detail(request, pk: int):
    patient = get_object_or_404(Patient.objects.select_related("clinic"), pk=pk, clinic__in=clinic_ids(request.user))
    try:
        load = float(request.GET.get("load", 0.5))
    except ValueError:
        load = 0.5
    leg = request.GET.get("leg") if request.GET.get("leg") in ("left", "right") else None
    progress = patient_progress(patient, load=load, leg=leg)
    AuditEvent.record(request.user, patient, AuditEvent.VIEW, "patient page")
    sessions = patient.sessions.prefetch_related("trials").order_by("week", "date")
    first = progress["weeks"][0] if progress["weeks"] else None
    rows = []
    for week in progress["weeks"]:
        session = next((s for s in sessions if s.week == week["week"]), None)
        since = (session.date - patient.surgery_date).days // 7 if session and patient.surgery_date else None
        change = None
        if first and week["peak_force_n"]["estimated"] is not None and first["peak_force_n"]["estimated"]:
            change = 100.0 * (week["peak_force_n"]["estimated"] / first["peak_force_n"]["estimated"] - 1.0)
        rows.append({**week, "weeks_since_surgery": since, "peak_change_pct": change})
    threshold = patient.clinic.symmetry_threshold_pct
    context = {
        "patient": patient,
        "progress": progress,
        "rows": rows,
        "sessions": sessions,
        "load": load,
        "leg": progress["leg"],
        "threshold": threshold,
        "charts": {
            "chart-reps": to_json(
                progress_figure(progress["weeks"], progress["trend"], "reps_normalized", "Repetitions, normalised")
            ),
            "chart-force": to_json(
                progress_figure(progress["weeks"], progress["trend"], "peak_force_normalized", "Peak force, normalised")
            ),
            "chart-symmetry": to_json(symmetry_figure(progress["weeks"], threshold)),
        },
    }
    return render(request, "patients/detail.html", context)


class PatientForm(forms.ModelForm):
    class Meta:
        model = Patient
        fields = ["clinic", "code", "group", "sex", "birth_year", "height_m", "mass_kg", "involved_leg", "surgery_date"]
        widgets = {"surgery_date": forms.DateInput(attrs={"type": "date"})}

    def __init__(self, *args, user=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.fields["clinic"].queryset = Clinic.objects.filter(pk__in=clinic_ids(user))


class MachineForm(forms.ModelForm):
    calibration_upload = forms.FileField(required=False, help_text="a ZED .conf or camera .toml file")

    class Meta:
        model = Machine
        fields = ["name", *Machine.PARAMETERS, "pose_regions"]

    def clean_calibration_upload(self):
        upload = self.cleaned_data.get("calibration_upload")
        if upload:
            try:
                parse_calibration(upload.read(), name=upload.name)
            except InputError as exc:
                raise forms.ValidationError(str(exc)) from exc
            upload.seek(0)
        return upload


@login_required
def patient_edit(request, pk: int | None = None):
    patient = None
    if pk is not None:
        patient = get_object_or_404(Patient, pk=pk, clinic__in=clinic_ids(request.user))
    form = PatientForm(request.POST or None, instance=patient, user=request.user)
    if request.method == "POST" and form.is_valid():
        saved = form.save()
        AuditEvent.record(request.user, saved, AuditEvent.CHANGE, "patient form")
        return redirect("page-patient", pk=saved.pk)
    return render(
        request, "patients/form.html", {"form": form, "title": f"Patient {patient.code}" if patient else "New patient"}
    )


@login_required
def machine_edit(request, pk: int):
    machine = get_object_or_404(Machine, pk=pk, clinic__in=clinic_ids(request.user))
    form = MachineForm(request.POST or None, request.FILES or None, instance=machine)
    if request.method == "POST" and form.is_valid():
        saved = form.save(commit=False)
        upload = form.cleaned_data.get("calibration_upload")
        if upload:
            saved.set_calibration(upload.name, upload.read())
        saved.save()
        return redirect("page-machine", pk=saved.pk)
    return render(request, "patients/form.html", {"form": form, "title": f"Machine {machine.name}", "multipart": True})
