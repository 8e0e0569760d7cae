"""Clinics, their users, leg-press machines and patients (pseudonymous codes only)."""

from __future__ import annotations

import hashlib
import unicodedata
from datetime import date
from typing import TYPE_CHECKING

from django.conf import settings
from django.core.exceptions import ValidationError
from django.core.files.base import ContentFile
from django.core.validators import MaxValueValidator, MinValueValidator, RegexValidator
from django.db import models
from django.utils import timezone

import estimation

if TYPE_CHECKING:
    from .fits import MachineFit


def no_control_characters(value: str) -> None:
    """Names are shown on pages, in CSV and in reports: no control characters, no NUL."""
    bad = sorted({f"U+{ord(c):04X}" for c in value if unicodedata.category(c) == "Cc"})
    if bad:
        raise ValidationError(f"must not contain control characters (found {', '.join(bad)})")


def not_in_a_future_year(value: int) -> None:
    if value > date.today().year:
        raise ValidationError(f"{value} is in the future")


def within(low: float, high: float) -> list:
    """Both bounds of a number: a profile or measurement outside them is a typing error, not a machine."""
    return [MinValueValidator(low), MaxValueValidator(high)]


def clinic_ids(user) -> list[int]:
    """The clinics whose data ``user`` may see (none for an anonymous user)."""
    if user is None or not user.is_authenticated:
        return []
    return list(Membership.objects.filter(user=user).values_list("clinic_id", flat=True))


def admin_clinic_ids(user) -> list[int]:
    """The clinics where ``user`` is a clinic admin: members, machines and deletions are theirs."""
    if user is None or not user.is_authenticated:
        return []
    return list(Membership.objects.filter(user=user, role=Membership.ADMIN).values_list("clinic_id", flat=True))


class ClinicScopedQuerySet(models.QuerySet):
    """Rows of the caller's clinics: pages and API alike call :meth:`for_user`, so another clinic's row is a 404.

    Each model names the lookup from itself to its clinic in ``CLINIC_PATH``, and, where it is a
    patient's data, the lookup prefix to its patient in ``PATIENT_PATH`` (archived patients hide).
    """

    def for_user(self, user, *, archived: bool = False) -> ClinicScopedQuerySet:
        """The caller's clinics' rows; an archived patient's rows only when ``archived`` is asked for."""
        rows = self.filter(**{f"{self.model.CLINIC_PATH}__in": clinic_ids(user)})
        patient = getattr(self.model, "PATIENT_PATH", None)
        if patient is not None and not archived:
            rows = rows.filter(**{f"{patient}archived_at": None})
        return rows

    def administered_by(self, user) -> ClinicScopedQuerySet:
        """Rows of the clinics where ``user`` is a clinic admin."""
        return self.filter(**{f"{self.model.CLINIC_PATH}__in": admin_clinic_ids(user)})


class Clinic(models.Model):
    CLINIC_PATH = "pk"

    name = models.CharField(max_length=200, unique=True, validators=[no_control_characters])
    #: Limb symmetry index below which a week is shown as short of return-to-sport (no standard sets it).
    symmetry_threshold_pct = models.FloatField(default=90.0, validators=[MinValueValidator(0), MaxValueValidator(100)])
    #: The machine a trial is processed with when its upload names none (every route asks :meth:`machine_for`).
    default_machine = models.ForeignKey("Machine", on_delete=models.SET_NULL, null=True, blank=True, related_name="+")
    created = models.DateTimeField(auto_now_add=True)

    objects = ClinicScopedQuerySet.as_manager()

    class Meta:
        ordering = ["name"]

    def __str__(self) -> str:
        return self.name

    def clean(self) -> None:
        if self.default_machine is not None and self.default_machine.clinic_id != self.pk:
            raise ValidationError({"default_machine": "is a machine of another clinic"})

    def machine_for(self, requested: Machine | None = None) -> Machine | None:
        """The one rule for a trial's machine: the one its upload names, else the clinic's default."""
        return requested or self.default_machine

    def adopt_if_first(self, machine: Machine) -> None:
        """A clinic's first machine becomes its default, so uploads that name none still get one."""
        Clinic.objects.filter(pk=self.pk, default_machine=None).update(default_machine=machine)
        self.refresh_from_db(fields=["default_machine"])


class Membership(models.Model):
    THERAPIST = "therapist"
    ADMIN = "admin"
    ROLES = [(THERAPIST, "Therapist"), (ADMIN, "Clinic admin")]

    user = models.ForeignKey(settings.AUTH_USER_MODEL, on_delete=models.CASCADE, related_name="memberships")
    clinic = models.ForeignKey(Clinic, on_delete=models.CASCADE, related_name="memberships")
    role = models.CharField(max_length=20, choices=ROLES, default=THERAPIST)

    class Meta:
        constraints = [models.UniqueConstraint(fields=["user", "clinic"], name="one_membership_per_clinic")]

    def __str__(self) -> str:
        return f"{self.user} at {self.clinic} ({self.role})"


def calibration_path(instance: Machine, filename: str) -> str:
    return f"clinic-{instance.clinic_id}/machines/calibration-{date.today():%Y%m%d}-{filename}"


class Machine(models.Model):
    """A leg-press profile: the ``machine`` block of trial.json plus the camera's current calibration."""

    CLINIC_PATH = "clinic"

    #: The dynamic-model parameters, the fields of the ``machine`` block (forms and the API list them).
    PARAMETERS = (
        "sled_mass_kg",
        "pulley_inertia_kgm2",
        "r1_m",
        "r2_m",
        "alpha_deg",
        "beta_deg",
        "encoder_counts_per_rev",
        "friction_n",
        "viscous_ns_per_m",
        "moving_mass_fraction",
    )

    clinic = models.ForeignKey(Clinic, on_delete=models.CASCADE, related_name="machines")
    name = models.CharField(max_length=200, validators=[no_control_characters])
    sled_mass_kg = models.FloatField(default=32.0, validators=within(0.1, 1000))
    pulley_inertia_kgm2 = models.FloatField(default=0.015, validators=within(0, 10))
    r1_m = models.FloatField(default=0.045, validators=within(0.001, 1))
    r2_m = models.FloatField(default=0.09, validators=within(0.001, 1))
    alpha_deg = models.FloatField(default=20.0, validators=within(-80, 80))
    beta_deg = models.FloatField(default=15.0, validators=within(-80, 80))
    encoder_counts_per_rev = models.FloatField(default=40000.0, validators=within(1, 1e7))
    friction_n = models.FloatField(default=0.0, validators=within(0, 5000))
    viscous_ns_per_m = models.FloatField(default=0.0, validators=within(0, 10000))
    moving_mass_fraction = models.FloatField(default=1.0, validators=within(0, 1.5))
    calibration = models.FileField(upload_to=calibration_path, blank=True)
    #: Per camera name, [x0, y0, x1, y1] in pixels: where the machine is, so pose estimation tracks
    #: the patient on it and not a bystander.
    pose_regions = models.JSONField(default=dict, blank=True)
    calibration_sha256 = models.CharField(max_length=64, blank=True, editable=False)
    #: The dynamic-model fit its camera-only (and instrumented) trials are estimated with, if any.
    adopted_fit = models.ForeignKey(
        "MachineFit", on_delete=models.SET_NULL, null=True, blank=True, related_name="+", editable=False
    )

    objects = ClinicScopedQuerySet.as_manager()

    class Meta:
        ordering = ["name"]
        constraints = [models.UniqueConstraint(fields=["clinic", "name"], name="machine_name_unique_in_clinic")]

    def __str__(self) -> str:
        return self.name

    def as_estimation_machine(self) -> estimation.Machine:
        """The stored profile as the estimation core's :class:`~estimation.Machine`."""
        return estimation.Machine(name=self.name, **{field: getattr(self, field) for field in self.PARAMETERS})

    def clean(self) -> None:
        """Every rule of a machine profile: forms and serializers both call this."""
        try:
            estimation.parse_pose_regions(self.pose_regions or None, file="machine")
        except estimation.InputError as exc:
            raise ValidationError({"pose_regions": exc.detail}) from exc
        same_name = Machine.objects.filter(clinic_id=self.clinic_id, name=self.name).exclude(pk=self.pk)
        if self.clinic_id is not None and same_name.exists():
            raise ValidationError({"name": "another machine of this clinic has this name"})

    @staticmethod
    def check_calibration(name: str, data: bytes) -> None:
        """A ``ValidationError`` with the core's sentence unless ``data`` is a calibration the core reads."""
        try:
            estimation.parse_calibration(data, name=name)
        except estimation.InputError as exc:
            raise ValidationError(str(exc)) from exc

    def fit_for(self, patient_id: int) -> tuple[MachineFit | None, dict | None]:
        """The adopted fit and its fields for a trial of this patient (never fitted on the patient's own trials)."""
        fit = self.adopted_fit
        return (fit, fit.fields_for(patient_id)) if fit is not None else (None, None)

    def set_calibration(self, name: str, data: bytes) -> None:
        """Store a new calibration file (checked by :meth:`check_calibration` first)."""
        self.check_calibration(name, data)
        self.calibration.save(name, ContentFile(data), save=False)
        self.calibration_sha256 = hashlib.sha256(data).hexdigest()


class Patient(models.Model):
    CLINIC_PATH = "clinic"
    PATIENT_PATH = ""
    GROUPS = [("aclr", "ACL reconstruction"), ("control", "Control")]
    LEGS = [("left", "Left"), ("right", "Right")]
    SEXES = [("female", "Female"), ("male", "Male"), ("other", "Other"), ("unknown", "Not recorded")]

    clinic = models.ForeignKey(Clinic, on_delete=models.CASCADE, related_name="patients")
    code = models.CharField(
        max_length=40,
        validators=[RegexValidator(r"^[A-Za-z0-9_.-]+$", "a pseudonymous code: letters, digits, . _ - only")],
        help_text="Pseudonymous code, unique in the clinic. Never a name.",
    )
    group = models.CharField(max_length=10, choices=GROUPS, default="aclr")
    sex = models.CharField(max_length=10, choices=SEXES, default="unknown")
    birth_year = models.PositiveIntegerField(
        null=True, blank=True, validators=[MinValueValidator(1900), not_in_a_future_year]
    )
    height_m = models.FloatField(null=True, blank=True, validators=within(0.5, 2.5))
    mass_kg = models.FloatField(null=True, blank=True, validators=within(10, 400))
    involved_leg = models.CharField(max_length=5, choices=LEGS, null=True, blank=True)
    surgery_date = models.DateField(null=True, blank=True)
    created = models.DateTimeField(auto_now_add=True)
    modified = models.DateTimeField(auto_now=True)
    #: Deleting a patient archives it: hidden everywhere, nothing removed, restorable by a clinic admin.
    archived_at = models.DateTimeField(null=True, blank=True, db_index=True)

    objects = ClinicScopedQuerySet.as_manager()

    class Meta:
        ordering = ["code"]
        constraints = [models.UniqueConstraint(fields=["clinic", "code"], name="patient_code_unique_in_clinic")]

    def __str__(self) -> str:
        return self.code

    def clean(self) -> None:
        """Every rule of a patient record: forms and serializers both call this."""
        if self.group == "aclr" and not self.involved_leg:
            raise ValidationError({"involved_leg": "an ACLR patient needs the involved leg"})
        if self.surgery_date is not None:
            self._check_surgery_date()
        same_code = Patient.objects.filter(clinic_id=self.clinic_id, code=self.code).exclude(pk=self.pk)
        if self.clinic_id is not None and same_code.exists():
            raise ValidationError({"code": "another patient of this clinic has this code"})

    def archive(self) -> None:
        self.archived_at = timezone.now()
        self.save(update_fields=["archived_at", "modified"])

    def restore(self) -> None:
        self.archived_at = None
        self.save(update_fields=["archived_at", "modified"])

    def _check_surgery_date(self) -> None:
        # Rehabilitation follows surgery: a date ahead of today, or before the patient was born, is a typo.
        if self.surgery_date > date.today():
            raise ValidationError({"surgery_date": "is in the future"})
        if self.birth_year is not None and self.surgery_date.year < self.birth_year:
            raise ValidationError({"surgery_date": "is before the birth year"})
        if self.surgery_date.year < 1950:
            raise ValidationError({"surgery_date": "is before 1950"})
