"""The one base class of every API view: querysets scoped to the caller's clinics.

Another clinic's object is simply not in the queryset, so it answers 404, never 403:
existence is not disclosed.
"""

from __future__ import annotations

from rest_framework import mixins, viewsets

from patients.models import clinic_ids


class ClinicScopedViewSet(viewsets.GenericViewSet):
    #: Lookup from the model to its clinic, e.g. ``"session__patient__clinic"``.
    clinic_field = "clinic"

    def get_queryset(self):
        return super().get_queryset().filter(**{f"{self.clinic_field}__in": clinic_ids(self.request.user)})

    def scoped(self, queryset, clinic_field: str):
        """Another model's queryset limited to the caller's clinics (for related-field choices)."""
        return queryset.filter(**{f"{clinic_field}__in": clinic_ids(self.request.user)})


class ClinicScopedModelViewSet(
    mixins.ListModelMixin,
    mixins.RetrieveModelMixin,
    mixins.CreateModelMixin,
    mixins.UpdateModelMixin,
    mixins.DestroyModelMixin,
    ClinicScopedViewSet,
):
    """List, read, create, PATCH and delete (no PUT: clients send only what changes)."""

    http_method_names = ["get", "post", "patch", "delete", "head", "options"]
