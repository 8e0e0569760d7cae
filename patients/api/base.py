"""The one base class of every API view: querysets scoped to the caller's clinics.

Another clinic's object is simply not in the queryset, so it answers 404, never 403:
existence is not disclosed.
"""

from __future__ import annotations

from rest_framework import mixins, viewsets
from rest_framework.response import Response

from patients.models import AuditEvent, clinic_ids


class ClinicScopedViewSet(viewsets.GenericViewSet):
    #: Lookup from the model to its clinic, e.g. ``"session__patient__clinic"``.
    clinic_field = "clinic"
    #: Attribute path from an object to its patient for the audit log (``None``: not patient data).
    patient_path: str | None = None

    def audit(self, obj, action: str, what: str | None = None) -> None:
        """Record who viewed or changed this patient's data (``AuditEvent``)."""
        if self.patient_path is None:
            return
        patient = obj
        for attribute in filter(None, self.patient_path.split(".")):
            patient = getattr(patient, attribute)
        AuditEvent.record(self.request.user, patient, action, what or f"{self.basename} {obj.pk}")

    def get_queryset(self):
        return super().get_queryset().filter(**{f"{self.clinic_field}__in": clinic_ids(self.request.user)})


class AuditedMixin:
    """Reads, changes and deletions of patient data go to the audit log (list it before DRF's mixins)."""

    def retrieve(self, request, *args, **kwargs):
        instance = self.get_object()
        self.audit(instance, AuditEvent.VIEW)
        return Response(self.get_serializer(instance).data)

    def perform_update(self, serializer):
        super().perform_update(serializer)
        self.audit(serializer.instance, AuditEvent.CHANGE)

    def perform_destroy(self, instance):
        self.audit(instance, AuditEvent.DELETE)
        super().perform_destroy(instance)


class ClinicScopedModelViewSet(
    AuditedMixin,
    mixins.ListModelMixin,
    mixins.RetrieveModelMixin,
    mixins.CreateModelMixin,
    mixins.UpdateModelMixin,
    mixins.DestroyModelMixin,
    ClinicScopedViewSet,
):
    """List, read, create, PATCH and delete (no PUT: clients send only what changes)."""

    http_method_names = ["get", "post", "patch", "delete", "head", "options"]
