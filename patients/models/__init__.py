"""The patients app's models: the clinic's records, machine fits and the audit log (one module each)."""

from .audit import AuditEvent
from .fits import MachineFit
from .records import (
    Clinic,
    ClinicScopedQuerySet,
    Machine,
    Membership,
    Patient,
    admin_clinic_ids,
    calibration_path,
    clinic_ids,
    no_control_characters,
    not_in_a_future_year,
    within,
)

__all__ = [
    "AuditEvent",
    "Clinic",
    "ClinicScopedQuerySet",
    "Machine",
    "MachineFit",
    "Membership",
    "Patient",
    "admin_clinic_ids",
    "calibration_path",
    "clinic_ids",
    "no_control_characters",
    "not_in_a_future_year",
    "within",
]
