"""Pages that edit the clinic's records: patients, and the machine form (the machine page, with its fits
and trials, and the pages that chart live in ``sessions``)."""

from __future__ import annotations

from django import forms
from django.contrib.auth.decorators import login_required
from django.shortcuts import get_object_or_404, redirect, render

from .models import AuditEvent, Clinic, Machine, Patient


class PatientForm(forms.ModelForm):
    class Meta:
        model = Patient
        fields = ["clinic", "code", "group", "sex", "birth_year", "height_m", "mass_kg", "involved_leg", "surgery_date"]
        widgets = {"surgery_date": forms.DateInput(attrs={"type": "date"})}

    def __init__(self, *args, user=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.fields["clinic"].queryset = Clinic.objects.for_user(user)


class MachineForm(forms.ModelForm):
    calibration_upload = forms.FileField(required=False, help_text="a ZED .conf or camera .toml file")

    class Meta:
        model = Machine
        fields = ["name", *Machine.PARAMETERS, "pose_regions"]

    def clean_calibration_upload(self):
        upload = self.cleaned_data.get("calibration_upload")
        if upload:
            Machine.check_calibration(upload.name, upload.read())
            upload.seek(0)
        return upload


@login_required
def patient_edit(request, pk: int | None = None):
    patient = get_object_or_404(Patient.objects.for_user(request.user), pk=pk) if pk is not None else None
    form = PatientForm(request.POST or None, instance=patient, user=request.user)
    if request.method == "POST" and form.is_valid():
        saved = form.save()
        AuditEvent.record(request.user, saved, AuditEvent.CHANGE, "patient form")
        return redirect("page-patient", pk=saved.pk)
    return render(
        request, "patients/form.html", {"form": form, "title": f"Patient {patient.code}" if patient else "New patient"}
    )
