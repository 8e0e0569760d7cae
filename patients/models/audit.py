"""The audit log: who viewed or changed which patient's data, and the clinic's own records."""

from __future__ import annotations

from django.conf import settings
from django.db import models

from .records import Clinic, ClinicScopedQuerySet, Patient


class AuditEvent(models.Model):
    """Who viewed or changed which patient's data, when: readable by the clinic's admins."""

    CLINIC_PATH = "clinic"

    VIEW, CHANGE, DELETE, UPLOAD, EXPORT = "view", "change", "delete", "upload", "export"
    ACTIONS = [(a, a) for a in (VIEW, CHANGE, DELETE, UPLOAD, EXPORT)]

    at = models.DateTimeField(auto_now_add=True, db_index=True)
    user = models.ForeignKey(settings.AUTH_USER_MODEL, on_delete=models.SET_NULL, null=True, related_name="+")
    clinic = models.ForeignKey(Clinic, on_delete=models.CASCADE, related_name="audit_events")
    patient = models.ForeignKey(Patient, on_delete=models.SET_NULL, null=True, blank=True, related_name="+")
    #: The patient's code at the time (kept when the patient is deleted).
    patient_code = models.CharField(max_length=40, blank=True)
    action = models.CharField(max_length=10, choices=ACTIONS)
    what = models.CharField(max_length=200, help_text="the page or endpoint, e.g. 'progress' or 'trial 12'")

    objects = ClinicScopedQuerySet.as_manager()

    class Meta:
        ordering = ["-at"]

    @classmethod
    def record(cls, user, patient: Patient, action: str, what: str) -> None:
        cls.record_many(user, [patient], action, what)

    @classmethod
    def record_clinic(cls, user, clinic_id: int, action: str, what: str) -> None:
        """A change to the clinic's own records (a machine's fit), not to one patient's data."""
        who = user if user and user.is_authenticated else None
        cls.objects.create(user=who, clinic_id=clinic_id, action=action, what=what[:200])

    @classmethod
    def record_many(cls, user, patients, action: str, what: str) -> None:
        """One event per patient, in one query (a cohort export touches every patient's data)."""
        who = user if user and user.is_authenticated else None
        cls.objects.bulk_create(
            cls(user=who, clinic_id=p.clinic_id, patient=p, patient_code=p.code, action=action, what=what[:200])
            for p in patients
        )
