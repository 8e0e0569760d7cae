"""Pages that edit the clinic's records: patients, and the machine form (the machine page, with its fits
and trials, and the pages that chart live in ``sessions``)."""

from __future__ import annotations

from django import forms
from django.contrib.auth.decorators import login_required
from django.shortcuts import get_object_or_404, redirect, render

import estimation

from .models import AuditEvent, Clinic, Machine, Patient


class PatientForm(forms.ModelForm):
    class Meta:
        model = Patient
        fields = ["clinic", "code", "group", "sex", "birth_year", "height_m", "mass_kg", "involved_leg", "surgery_date"]
        widgets = {"surgery_date": forms.DateInput(attrs={"type": "date"})}

    def __init__(self, *args, user=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.fields["clinic"].queryset = Clinic.objects.for_user(user)


#: The machine form's label and help text per dynamic-model parameter (``Machine.PARAMETERS``): what it is, its unit.
PARAMETER_TEXT = {
    "sled_mass_kg": ("Sled mass (kg)", "the carriage with its seat and back rest, without added plates"),
    "pulley_inertia_kgm2": ("Pulley inertia (kg m\u00b2)", "of the encoder's pulley; 0 where the machine has none"),
    "r1_m": ("Inner pulley radius r1 (m)", "the radius the cable leaves from (Kim et al. 2018, Fig. 2)"),
    "r2_m": ("Outer pulley radius r2 (m)", "the radius the encoder reads (Kim et al. 2018, Fig. 2)"),
    "alpha_deg": ("Rail incline \u03b1 (degrees)", "the sled's rail against the horizontal"),
    "beta_deg": ("Foot-plate angle \u03b2 (degrees)", "the foot plate against the rail's normal"),
    "encoder_counts_per_rev": ("Encoder counts per revolution", "from the encoder's data sheet"),
    "friction_n": (
        "Dry friction (N)",
        "the rail's friction force; 0 if unknown (a fit from instrumented trials sets it)",
    ),
    "viscous_ns_per_m": ("Viscous damping (N s/m)", "friction that grows with the sled's speed; 0 if unknown"),
    "moving_mass_fraction": (
        "Moving-mass fraction",
        "share of the sled and plates that moves with the feet; 1 unless a fit from instrumented trials says otherwise",
    ),
}
#: The pose region's four edges: form-field suffix and label, in ``[x0, y0, x1, y1]`` order.
REGION_EDGES = (("x0", "left edge"), ("y0", "top edge"), ("x1", "right edge"), ("y1", "bottom edge"))


class MachineForm(forms.ModelForm):
    """A machine's profile as labelled fields with units; the pose regions as four pixel edges per camera."""

    calibration_upload = forms.FileField(
        required=False, label="New camera calibration", help_text="a ZED .conf or camera .toml file"
    )

    class Meta:
        model = Machine
        fields = ["name", *Machine.PARAMETERS]
        labels = {name: text[0] for name, text in PARAMETER_TEXT.items()}
        help_texts = {name: text[1] for name, text in PARAMETER_TEXT.items()}

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        for camera in self.region_cameras():
            box = (self.instance.pose_regions or {}).get(camera) or [None] * 4
            for (suffix, edge), value in zip(REGION_EDGES, box, strict=True):
                self.fields[f"region_{camera}_{suffix}"] = forms.IntegerField(
                    required=False,
                    min_value=0,
                    initial=value,
                    label=f"{camera} camera: machine region, {edge} (px)",
                    help_text="where the machine is in this view, so pose estimation follows the patient on it"
                    if suffix == "x0"
                    else "",
                )

    def region_cameras(self) -> list[str]:
        """The cameras a region can be given for: the calibration's and those with one, else a stereo pair's."""
        names = list((self.instance.pose_regions or {}).keys())
        names += [name for name in ("left", "right") if name not in names and not self.instance.calibration]
        if self.instance.calibration:
            try:
                with self.instance.calibration.open("rb") as stored:
                    cameras = estimation.parse_calibration(stored.read(), name=self.instance.calibration.name)
                names = [c.name for c in cameras] + [n for n in names if n not in {c.name for c in cameras}]
            except (OSError, estimation.InputError):
                pass  # a file the storage lost, or an old format: the stored regions still show
        return names

    def clean_calibration_upload(self):
        upload = self.cleaned_data.get("calibration_upload")
        if upload:
            Machine.check_calibration(upload.name, upload.read())
            upload.seek(0)
        return upload

    def clean(self):
        data = super().clean()
        regions = {}
        for camera in self.region_cameras():
            box = [data.get(f"region_{camera}_{suffix}") for suffix, _ in REGION_EDGES]
            if all(v is None for v in box):
                continue
            if any(v is None for v in box):
                self.add_error(f"region_{camera}_x0", f"give all four edges of the {camera} camera region, or none")
                continue
            try:
                estimation.parse_pose_regions({camera: box}, file="machine")
            except estimation.InputError as exc:
                self.add_error(f"region_{camera}_x0", exc.detail)
                continue
            regions[camera] = box
        self.instance.pose_regions = regions
        return data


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
