"""Weekly sessions, their trials, the trials' files and every estimation run."""

from __future__ import annotations

from django.core.exceptions import ValidationError
from django.core.validators import MaxValueValidator, MinValueValidator
from django.db import models
from django.utils import timezone

from patients.models import ClinicScopedQuerySet, Machine, Patient, within

#: The programme runs 12 weeks; a year of follow-up is the most any clinic records.
LAST_WEEK = 52


class Session(models.Model):
    CLINIC_PATH = "patient__clinic"

    patient = models.ForeignKey(Patient, on_delete=models.CASCADE, related_name="sessions")
    date = models.DateField()
    week = models.PositiveIntegerField(
        help_text="1-based week of the programme (1-52)",
        validators=[
            MinValueValidator(1, "weeks of the programme count from 1"),
            MaxValueValidator(LAST_WEEK, f"weeks of the programme run to {LAST_WEEK} at most"),
        ],
    )
    body_mass_kg = models.FloatField(null=True, blank=True, validators=within(10, 400))
    notes = models.TextField(blank=True)
    created = models.DateTimeField(auto_now_add=True)
    modified = models.DateTimeField(auto_now=True)

    objects = ClinicScopedQuerySet.as_manager()

    class Meta:
        ordering = ["patient", "week", "date"]
        constraints = [models.UniqueConstraint(fields=["patient", "week"], name="one_session_per_patient_week")]

    def __str__(self) -> str:
        return f"{self.patient} week {self.week}"

    def clean(self) -> None:
        """One session per patient and week: the progress charts have one point per week."""
        same_week = Session.objects.filter(patient_id=self.patient_id, week=self.week).exclude(pk=self.pk)
        if self.patient_id is not None and same_week.exists():
            raise ValidationError({"week": f"this patient already has a session in week {self.week}"})


class Trial(models.Model):
    UPLOADED, QUEUED, RUNNING, DONE, FAILED = "uploaded", "queued", "running", "done", "failed"
    STATUSES = [(s, s) for s in (UPLOADED, QUEUED, RUNNING, DONE, FAILED)]
    LEGS = [("left", "Left"), ("right", "Right")]
    CLINIC_PATH = "session__patient__clinic"

    session = models.ForeignKey(Session, on_delete=models.CASCADE, related_name="trials")
    leg = models.CharField(max_length=5, choices=LEGS)
    load_fraction_bw = models.FloatField(null=True, blank=True)
    weight_mass_kg = models.FloatField(null=True, blank=True)
    machine = models.ForeignKey(Machine, on_delete=models.SET_NULL, null=True, blank=True, related_name="trials")
    status = models.CharField(max_length=10, choices=STATUSES, default=UPLOADED, db_index=True)
    progress = models.FloatField(default=0.0)
    error = models.TextField(blank=True)
    created = models.DateTimeField(auto_now_add=True)
    modified = models.DateTimeField(auto_now=True, db_index=True)
    processed_at = models.DateTimeField(null=True, blank=True)
    calibration_name = models.CharField(max_length=255, blank=True, help_text="the calibration the last run used")
    calibration_sha256 = models.CharField(max_length=64, blank=True)
    #: The last successful run: a re-run replaces it only when it succeeds.
    current_run = models.ForeignKey("EstimationRun", on_delete=models.SET_NULL, null=True, blank=True, related_name="+")

    objects = ClinicScopedQuerySet.as_manager()

    class Meta:
        ordering = ["session", "id"]

    def __str__(self) -> str:
        return f"trial {self.pk} ({self.leg}, {self.load_fraction_bw})"

    def queue(self) -> bool:
        """Mark as queued unless a worker holds it; returns whether it was queued."""
        return (
            Trial.objects.filter(pk=self.pk)
            .exclude(status=Trial.RUNNING)
            .update(status=Trial.QUEUED, progress=0.0, error="", modified=timezone.now())
            == 1
        )

    def claim(self) -> bool:
        """Atomically move queued -> running: of two workers, exactly one gets the trial."""
        return (
            Trial.objects.filter(pk=self.pk, status=Trial.QUEUED).update(
                status=Trial.RUNNING, progress=0.0, modified=timezone.now()
            )
            == 1
        )

    def report_progress(self, fraction: float) -> None:
        # Queryset updates skip auto_now: the sweeper reads ``modified`` as the worker's heartbeat.
        Trial.objects.filter(pk=self.pk, status=Trial.RUNNING).update(progress=float(fraction), modified=timezone.now())

    def succeed(self, run: EstimationRun, *, calibration: tuple[str, str]) -> None:
        """Done, with this run's results and the (name, sha256) of the calibration it used."""
        Trial.objects.filter(pk=self.pk).update(
            status=Trial.DONE,
            progress=1.0,
            error="",
            processed_at=timezone.now(),
            current_run=run,
            modified=timezone.now(),
            calibration_name=calibration[0],
            calibration_sha256=calibration[1],
        )

    def fail(self, message: str) -> None:
        """Failed with a sentence a therapist can act on; the previous results stay."""
        Trial.objects.filter(pk=self.pk).update(
            status=Trial.FAILED, progress=0.0, error=message, modified=timezone.now()
        )


def trial_file_path(instance: TrialFile, filename: str) -> str:
    return f"clinic-{instance.trial.session.patient.clinic_id}/trial-{instance.trial_id}/{instance.name}"


class TrialFile(models.Model):
    OVERLAY = "overlay"
    KINDS = [
        (k, k)
        for k in (
            "trial_json",
            "calibration",
            "left_video",
            "right_video",
            "stereo_video",
            "video",
            "frame_times",
            "keypoints",
            "encoder",
            "force_plate",
            "overlay",
            "other",
        )
    ]

    trial = models.ForeignKey(Trial, on_delete=models.CASCADE, related_name="files")
    kind = models.CharField(max_length=20, choices=KINDS)
    #: Path inside the trial bundle (what trial.json names).
    name = models.CharField(max_length=255)
    file = models.FileField(upload_to=trial_file_path, max_length=500)
    original_name = models.CharField(max_length=255)
    size = models.BigIntegerField()
    sha256 = models.CharField(max_length=64)

    class Meta:
        constraints = [models.UniqueConstraint(fields=["trial", "name"], name="one_file_per_bundle_path")]

    def __str__(self) -> str:
        return self.name


class EstimationRun(models.Model):
    """One attempt to estimate a trial: status, timestamps, error and log in one place."""

    RUNNING, DONE, FAILED = "running", "done", "failed"
    STATUSES = [(s, s) for s in (RUNNING, DONE, FAILED)]

    trial = models.ForeignKey(Trial, on_delete=models.CASCADE, related_name="runs")
    pipeline_version = models.CharField(max_length=40)
    method = models.CharField(max_length=20, default="default")
    parameters = models.JSONField(default=dict)
    status = models.CharField(max_length=10, choices=STATUSES, default=RUNNING)
    started_at = models.DateTimeField(default=timezone.now)
    finished_at = models.DateTimeField(null=True, blank=True)
    host = models.CharField(max_length=255, blank=True)
    attempt = models.PositiveIntegerField(default=1)
    error = models.TextField(blank=True)
    log = models.TextField(blank=True)
    result = models.JSONField(null=True, blank=True)
    reps_estimated = models.IntegerField(null=True, blank=True)
    reps_measured = models.IntegerField(null=True, blank=True)
    peak_force_estimated_n = models.FloatField(null=True, blank=True)
    peak_force_measured_n = models.FloatField(null=True, blank=True)
    #: The estimated peak's 95 % interval, where the machine's calibration gives one.
    peak_force_low_n = models.FloatField(null=True, blank=True)
    peak_force_high_n = models.FloatField(null=True, blank=True)
    displacement_nrmse = models.FloatField(null=True, blank=True)
    force_nrmse = models.FloatField(null=True, blank=True)
    reps_error = models.FloatField(null=True, blank=True)

    class Meta:
        ordering = ["-started_at"]

    def __str__(self) -> str:
        return f"run {self.pk} of trial {self.trial_id} ({self.status})"

    def store_result(self, result: dict) -> None:
        """Keep the result document and its summary columns (for fast queries)."""
        self.result = result
        self.reps_estimated = result["reps"]["estimated"]
        self.reps_measured = result["reps"]["measured"]
        self.peak_force_estimated_n = result["peak_force_n"]["estimated"]
        self.peak_force_measured_n = result["peak_force_n"]["measured"]
        self.peak_force_low_n, self.peak_force_high_n = result["peak_force_n"].get("interval") or (None, None)
        self.displacement_nrmse = result["accuracy"]["displacement_nrmse"]
        self.force_nrmse = result["accuracy"]["force_nrmse"]
        self.reps_error = result["accuracy"]["reps_error"]
