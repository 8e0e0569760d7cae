"""The base classes of every API view and serializer: querysets scoped to the caller's clinics.

Another clinic's object is simply not in the queryset, so it answers 404, never 403:
existence is not disclosed. Serializers run the model's own ``clean()``, the one place
each rule of a record is written.
"""

from __future__ import annotations

import copy

from django.core.exceptions import ValidationError as DjangoValidationError
from django.db import IntegrityError
from drf_spectacular.types import OpenApiTypes
from drf_spectacular.utils import extend_schema_field
from rest_framework import mixins, serializers, viewsets
from rest_framework.exceptions import APIException
from rest_framework.renderers import JSONRenderer
from rest_framework.response import Response
from rest_framework.views import exception_handler as drf_exception_handler

from patients.api.query import StrictQueryMixin
from patients.models import AuditEvent, Clinic, clinic_ids


class ClinicScopedViewSet(StrictQueryMixin, viewsets.GenericViewSet):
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
        return super().get_queryset().for_user(self.request.user)


def exception_handler(exc, context):
    """DRF's handler; a 409 for a database constraint that two racing clients met past ``clean()``.

    Errors are JSON even where the client asked for CSV (``?format=csv``), a PDF or a C3D file:
    a file of an error would be read as data.
    """
    if isinstance(exc, IntegrityError):
        exc = Conflict()
    request = context.get("request")
    # No media type yet: negotiation itself failed (an unknown ?format=), and DRF would fall back to
    # the view's first renderer, a file renderer for the exports.
    media = getattr(request, "accepted_media_type", None) or ""
    if request is not None and not media.startswith(("application/json", "text/html")):
        request.accepted_renderer, request.accepted_media_type = JSONRenderer(), "application/json"
    response = drf_exception_handler(exc, context)
    if response is not None:
        response.data = error_body(response.data)
    return response


def error_body(data) -> dict:
    """Every 4xx in one shape: ``{"detail": sentence, "errors": {field: [messages]}}``.

    ``detail`` is always there, a sentence a person can read (the first problem, named by its
    field); ``errors`` comes with a request that was invalid, every problem by field, as DRF's
    serializers report them (``non_field_errors`` for one that names no field).
    """
    if isinstance(data, dict) and set(data) <= {"detail"}:
        return {"detail": str(data.get("detail", ""))}
    errors = data if isinstance(data, dict) else {"non_field_errors": data}
    return {"detail": _first_problem(errors), "errors": errors}


def _first_problem(errors, field: str = "") -> str:
    if isinstance(errors, dict):
        name, value = next(iter(errors.items()), ("", ""))
        inner = name if not field else f"{field}.{name}"
        return _first_problem(value, "" if name == "non_field_errors" else inner)
    if isinstance(errors, list | tuple):
        return _first_problem(errors[0], field) if errors else field
    message = str(errors)
    # A file's own errors start with its name already ("keypoints.csv row 12: ...").
    return f"{field}: {message}" if field and not message.startswith(field) else message


class Conflict(APIException):
    status_code = 409
    default_detail = "another record already holds these values; reload and try again"
    default_code = "conflict"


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


@extend_schema_field(OpenApiTypes.INT)
class ScopedRelatedField(serializers.PrimaryKeyRelatedField):
    """A related object of the caller's clinics; any other id reads as not existing."""

    def __init__(self, model, **kwargs):
        self.model = model
        super().__init__(**kwargs)

    def get_queryset(self):
        return self.model.objects.for_user(self.context["request"].user)


class ClinicScopedModelSerializer(serializers.ModelSerializer):
    """Fills ``clinic`` with the caller's only clinic on create, then runs the model's ``clean()``."""

    def validate(self, attrs):
        attrs = super().validate(attrs)
        fields = {f.name for f in self.Meta.model._meta.fields}
        if "clinic" in fields and "clinic" not in attrs and self.instance is None:
            ids = clinic_ids(self.context["request"].user)
            if len(ids) != 1:
                raise serializers.ValidationError({"clinic": "required: you belong to several clinics"})
            attrs["clinic"] = Clinic.objects.get(pk=ids[0])
        probe = copy.copy(self.instance) if self.instance is not None else self.Meta.model()
        for name, value in attrs.items():
            setattr(probe, name, value)
        try:
            probe.clean()
        except DjangoValidationError as exc:
            raise serializers.ValidationError(exc.message_dict if hasattr(exc, "error_dict") else exc.messages) from exc
        return attrs
