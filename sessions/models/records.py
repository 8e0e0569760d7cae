"""Weekly sessions, their trials and the trials' files (the runs are in ``runs``)."""

from __future__ import annotations

from datetime import timedelta
from typing import TYPE_CHECKING

from django.conf import settings
from django.core.exceptions import ValidationError
from django.core.validators import MaxValueValidator, MinValueValidator
from django.db import IntegrityError, models, transaction
from django.db.models.signals import post_delete
from django.dispatch import receiver
from django.utils import timezone

from patients.models import ClinicScopedQuerySet, Machine, Patient, within

if TYPE_CHECKING:
    from .runs import EstimationRun

#: The programme runs 12 weeks; a year of follow-up is the most any clinic records.
LAST_WEEK = 52


class Session(models.Model):
    CLINIC_PATH = "patient__clinic"
    PATIENT_PATH = "patient__"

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


class TrialQuerySet(ClinicScopedQuerySet):
    def instrumented(self) -> TrialQuerySet:
        """Trials that carry both an encoder log and a force-plate log (what a machine fit learns from)."""
        return self.filter(files__kind="encoder").filter(files__kind="force_plate").distinct()

    def stale(self) -> TrialQuerySet:
        """Running trials whose worker has been silent for ``ACLPRESS_STALE_RUN_S``: it died."""
        cutoff = timezone.now() - timedelta(seconds=settings.ACLPRESS_STALE_RUN_S)
        return self.filter(status=Trial.RUNNING).filter(models.Q(heartbeat_at__lt=cutoff) | models.Q(heartbeat_at=None))


class Trial(models.Model):
    UPLOADED, QUEUED, RUNNING, DONE, FAILED = "uploaded", "queued", "running", "done", "failed"
    STATUSES = [(s, s) for s in (UPLOADED, QUEUED, RUNNING, DONE, FAILED)]
    LEGS = [("left", "Left"), ("right", "Right")]
    CLINIC_PATH = "session__patient__clinic"
    PATIENT_PATH = "session__patient__"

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
    #: The machine's dynamic-model fit the last run used (``None``: the parameters as entered).
    machine_fit = models.ForeignKey(
        "patients.MachineFit", on_delete=models.SET_NULL, null=True, blank=True, related_name="+"
    )
    #: The last successful run: a re-run replaces it only when it succeeds.
    current_run = models.ForeignKey("EstimationRun", on_delete=models.SET_NULL, null=True, blank=True, related_name="+")
    #: The outbox: queued at ``queued_at``, its message handed to the broker at ``dispatched_at``
    #: (null: not yet, e.g. the broker was down); the sweeper sends what is still waiting.
    queued_at = models.DateTimeField(null=True, blank=True)
    dispatched_at = models.DateTimeField(null=True, blank=True, db_index=True)
    priority = models.PositiveSmallIntegerField(default=0)
    #: While running: which worker process holds it ("host:pid") and when it last said so.
    claimed_by = models.CharField(max_length=255, blank=True)
    heartbeat_at = models.DateTimeField(null=True, blank=True, db_index=True)
    #: Runs started since a person last queued the trial (the sweeper's re-queues do not reset it).
    attempts = models.PositiveIntegerField(default=0)

    objects = TrialQuerySet.as_manager()

    class Meta:
        ordering = ["session", "id"]

    def __str__(self) -> str:
        return f"trial {self.pk} ({self.leg}, {self.load_fraction_bw})"

    def queue(self, *, priority: int = 0, by_person: bool = True) -> bool:
        """Mark as queued unless a worker holds it; returns whether it was queued.

        The message is not sent here: :func:`sessions.dispatch.enqueue` sends it once this row
        is committed, and the sweeper re-sends any that never left.
        """
        now = timezone.now()
        fields = {"status": Trial.QUEUED, "progress": 0.0, "error": "", "modified": now}
        fields |= {"queued_at": now, "dispatched_at": None, "priority": priority, "claimed_by": ""}
        if by_person:
            fields["attempts"] = 0
        return Trial.objects.filter(pk=self.pk).exclude(status=Trial.RUNNING).update(**fields) == 1

    def claim(self, worker: str) -> bool:
        """Atomically take a queued trial (or a stale run's) for ``worker``: of two workers, exactly one gets it."""
        takeable = models.Q(status=Trial.QUEUED) | models.Q(pk__in=Trial.objects.stale().values("pk"))
        now = timezone.now()
        return (
            Trial.objects.filter(takeable, pk=self.pk).update(
                status=Trial.RUNNING,
                progress=0.0,
                claimed_by=worker,
                heartbeat_at=now,
                modified=now,
                attempts=models.F("attempts") + 1,
            )
            == 1
        )

    def close_open_runs(self) -> None:
        """Runs left open by a worker that died are failed: the takeover and the sweeper both call this."""
        run = self.runs.model  # EstimationRun, in .runs
        self.runs.filter(status=run.RUNNING).update(
            status=run.FAILED, error="the worker stopped during this run", finished_at=timezone.now()
        )

    def beat(self, worker: str, *, progress: float | None = None) -> None:
        """The worker's heartbeat: this run is alive (the sweeper reads ``heartbeat_at``), and how far it is."""
        fields = {"heartbeat_at": timezone.now()} | ({"progress": float(progress)} if progress is not None else {})
        Trial.objects.filter(pk=self.pk, status=Trial.RUNNING, claimed_by=worker).update(**fields)

    def succeed(self, run: EstimationRun, *, worker: str, calibration: tuple[str, str]) -> bool:
        """Done, with this run's results and the (name, sha256) of the calibration it used.

        Only the worker that holds the trial may finish it: a run that was taken over as stale
        and then finished after all is not written (returns ``False``), so no trial is done twice.
        """
        now = timezone.now()
        return (
            Trial.objects.filter(pk=self.pk, status=Trial.RUNNING, claimed_by=worker).update(
                status=Trial.DONE,
                progress=1.0,
                error="",
                processed_at=now,
                current_run=run,
                modified=now,
                calibration_name=calibration[0],
                calibration_sha256=calibration[1],
                machine_fit_id=run.machine_fit_id,
            )
            == 1
        )

    def fail(self, message: str, *, worker: str | None = None) -> bool:
        """Failed with a sentence a therapist can act on; the previous results stay."""
        holder = {"status": Trial.RUNNING, "claimed_by": worker} if worker is not None else {}
        updated = Trial.objects.filter(pk=self.pk, **holder).update(
            status=Trial.FAILED, progress=0.0, error=message, modified=timezone.now()
        )
        return updated == 1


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


class UploadKey(models.Model):
    """An ``Idempotency-Key`` a client sent with an upload, and the trial its first request made.

    A retry with the same key (the answer was lost, the connection dropped) gets that trial
    back instead of a duplicate. Keys are per user: two clients cannot collide.
    """

    user = models.ForeignKey(settings.AUTH_USER_MODEL, on_delete=models.CASCADE, related_name="+")
    key = models.CharField(max_length=255)
    trial = models.ForeignKey(Trial, on_delete=models.CASCADE, related_name="+")
    #: SHA-256 over the first request's fields and files (:func:`sessions.api.views.upload_fingerprint`):
    #: the same key with another body is a client error, not a retry. Empty for keys kept before it.
    fingerprint = models.CharField(max_length=64, blank=True, default="")
    created = models.DateTimeField(auto_now_add=True)

    class Meta:
        constraints = [models.UniqueConstraint(fields=["user", "key"], name="one_trial_per_upload_key")]

    @classmethod
    def remember(cls, user, key: str, trial: Trial, *, fingerprint: str = "") -> bool:
        """Record the key's trial; ``False`` when another request recorded one first."""
        try:
            with transaction.atomic():
                cls.objects.create(user=user, key=key, trial=trial, fingerprint=fingerprint)
        except IntegrityError:
            return False
        return True


@receiver(post_delete, sender=TrialFile)
def _delete_stored_file(sender, instance: TrialFile, **kwargs) -> None:
    """A trial's or an overlay's file leaves storage with its row, once the deletion is committed."""
    storage, name = instance.file.storage, instance.file.name
    if name:
        transaction.on_commit(lambda: storage.delete(name))
