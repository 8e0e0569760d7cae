"""Versions of a machine's dynamic-model fit from the clinic's instrumented trials."""

from __future__ import annotations

from datetime import timedelta

from django.conf import settings
from django.db import models, transaction
from django.utils import timezone

import estimation

from .audit import AuditEvent
from .records import ClinicScopedQuerySet, Machine


class MachineFit(models.Model):
    """One version of a machine's dynamic-model fit from the clinic's instrumented trials.

    Friction, moving mass, the camera track's lag and gain and the peak-force model, fitted
    leave-one-patient-out by the estimation core (:func:`estimation.calibrate_machine`): each
    patient who contributed trials has a fit from the others (``per_patient``), everyone else gets
    the fit from all of them (``pooled``). It is adopted only if it lowers the held-out force NRMSE
    against the machine's entered parameters. Not the camera's calibration file
    (``Machine.calibration``).
    """

    QUEUED, RUNNING, DONE, FAILED = "queued", "running", "done", "failed"
    STATUSES = [(s, s) for s in (QUEUED, RUNNING, DONE, FAILED)]
    CLINIC_PATH = "machine__clinic"

    machine = models.ForeignKey(Machine, on_delete=models.CASCADE, related_name="fits")
    version = models.PositiveIntegerField()
    status = models.CharField(max_length=10, choices=STATUSES, default=QUEUED)
    error = models.TextField(blank=True)
    log = models.TextField(blank=True)
    created = models.DateTimeField(auto_now_add=True)
    created_by = models.ForeignKey(settings.AUTH_USER_MODEL, on_delete=models.SET_NULL, null=True, related_name="+")
    finished_at = models.DateTimeField(null=True, blank=True)
    #: The trials it was fitted from (ids), and the entered parameters it was compared with.
    trial_ids = models.JSONField(default=list)
    entered = models.JSONField(default=dict)
    #: Fitted fields per contributing patient (keyed by patient id), and the fit from all of them.
    per_patient = models.JSONField(default=dict)
    pooled = models.JSONField(null=True, blank=True)
    #: Jackknife standard error over the leave-one-out fits, per scalar parameter.
    standard_error = models.JSONField(default=dict)
    #: Per trial: patient, force NRMSE and peak force entered / fitted, measured peak (the page's plot).
    held_out = models.JSONField(default=list)
    nrmse_entered = models.FloatField(null=True, blank=True)
    nrmse_fitted = models.FloatField(null=True, blank=True)
    adopted = models.BooleanField(default=False)

    objects = ClinicScopedQuerySet.as_manager()

    class Meta:
        ordering = ["machine", "-version"]
        constraints = [models.UniqueConstraint(fields=["machine", "version"], name="one_fit_per_machine_version")]

    def __str__(self) -> str:
        return f"{self.machine} fit v{self.version}"

    @classmethod
    def start(cls, machine: Machine, user) -> MachineFit:
        """A new queued version (the next number for this machine)."""
        with transaction.atomic():
            Machine.objects.select_for_update().filter(pk=machine.pk).first()
            last = cls.objects.filter(machine=machine).aggregate(models.Max("version"))["version__max"] or 0
            entered = {field: getattr(machine, field) for field in Machine.PARAMETERS}
            return cls.objects.create(machine=machine, version=last + 1, created_by=user, entered=entered)

    #: A fit queued or running this long has lost its worker: a new request may replace it.
    STALE_AFTER = timedelta(minutes=30)

    @classmethod
    def fail_abandoned(cls) -> int:
        """Fail the fits queued or running for :attr:`STALE_AFTER` (their worker or message was lost)."""
        abandoned = cls.objects.filter(
            status__in=[cls.QUEUED, cls.RUNNING], created__lt=timezone.now() - cls.STALE_AFTER
        )
        return abandoned.update(
            status=cls.FAILED, error="the worker stopped before the fit finished", finished_at=timezone.now()
        )

    @classmethod
    def pending(cls, machine: Machine) -> MachineFit | None:
        """The machine's fit still queued or running, if any; an abandoned one is failed first."""
        cls.fail_abandoned()
        return cls.objects.filter(machine=machine, status__in=[cls.QUEUED, cls.RUNNING]).first()

    def record(self, found: estimation.MachineFit, *, trial_ids: list[int], log: str) -> None:
        """Store what the core found, and adopt it on the machine if it lowers the held-out force NRMSE."""
        self.trial_ids, self.log = trial_ids, log
        self.per_patient = {p: estimation.fitted_fields(m) for p, m in found.per_patient.items()}
        self.pooled = estimation.fitted_fields(found.pooled) if found.pooled else None
        self.standard_error = found.standard_error
        self.held_out = [
            {
                "trial": int(t.key),
                "patient": int(t.patient),
                "nrmse_entered": t.nrmse_entered,
                "nrmse_fitted": t.nrmse_fitted,
                "peak_measured_n": t.peak_measured_n,
                "peak_entered_n": t.peak_entered_n,
                "peak_fitted_n": t.peak_fitted_n,
            }
            for t in found.trials
        ]
        self.nrmse_entered, self.nrmse_fitted = found.nrmse_entered, found.nrmse_fitted
        self.status, self.finished_at = MachineFit.DONE, timezone.now()
        self.adopted = found.improves and self.pooled is not None
        with transaction.atomic():
            self.save()
            what = f"machine {self.machine_id} fit v{self.version} {self.outcome}"
            AuditEvent.record_clinic(self.created_by, self.machine.clinic_id, AuditEvent.CHANGE, what)
            if self.adopted:
                Machine.objects.filter(pk=self.machine_id).update(adopted_fit=self)

    @property
    def outcome(self) -> str:
        """What became of a done fit, as its audit event and ``manage.py fit_machines`` say it."""
        return "adopted" if self.adopted else "not adopted: it did not lower the held-out force error"

    def fields_for(self, patient_id: int) -> dict | None:
        return self.per_patient.get(str(patient_id), self.pooled)
