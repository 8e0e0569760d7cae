from __future__ import annotations

from drf_spectacular.utils import OpenApiParameter, extend_schema
from rest_framework import mixins, serializers, viewsets
from rest_framework.decorators import action
from rest_framework.exceptions import ValidationError
from rest_framework.renderers import BrowsableAPIRenderer, JSONRenderer
from rest_framework.response import Response

from patients.api.base import ClinicScopedModelViewSet, ClinicScopedViewSet
from patients.api.serializers import ClinicSerializer, MachineSerializer, PatientSerializer
from patients.models import AuditEvent, Clinic, Machine, Membership, Patient
from sessions.api.renderers import CSVRenderer, progress_rows
from sessions.progress import patient_progress


class ClinicViewSet(mixins.ListModelMixin, mixins.RetrieveModelMixin, ClinicScopedViewSet):
    queryset = Clinic.objects.all()
    serializer_class = ClinicSerializer
    clinic_field = "pk"


class MachineViewSet(
    mixins.ListModelMixin,
    mixins.RetrieveModelMixin,
    mixins.CreateModelMixin,
    mixins.UpdateModelMixin,
    ClinicScopedViewSet,
):
    queryset = Machine.objects.all()
    serializer_class = MachineSerializer
    filterset_fields = ["clinic"]
    http_method_names = ["get", "post", "patch", "head", "options"]


class PatientViewSet(ClinicScopedModelViewSet):
    queryset = Patient.objects.select_related("clinic")
    serializer_class = PatientSerializer
    filterset_fields = ["clinic", "group", "involved_leg"]
    patient_path = ""

    @extend_schema(parameters=[OpenApiParameter("load", float), OpenApiParameter("leg", str)], responses={200: dict})
    @action(detail=True, methods=["get"], renderer_classes=[JSONRenderer, BrowsableAPIRenderer, CSVRenderer])
    def progress(self, request, pk=None):
        """The patient's weekly series at one load and leg (default 0.5 and the involved leg); ``?format=csv``."""
        patient = self.get_object()
        try:
            load = float(request.query_params.get("load", 0.5))
        except ValueError:
            raise ValidationError({"load": "must be a number such as 0.3 or 0.5"}) from None
        leg = request.query_params.get("leg")
        if leg not in (None, "left", "right"):
            raise ValidationError({"leg": "must be left or right"})
        document = patient_progress(patient, load=load, leg=leg)
        csv_export = request.accepted_renderer.format == "csv"
        self.audit(patient, AuditEvent.EXPORT if csv_export else AuditEvent.VIEW, "progress")
        if csv_export:
            return Response(progress_rows(document))
        return Response(document)


class AuditEventSerializer(serializers.ModelSerializer):
    user = serializers.StringRelatedField()

    class Meta:
        model = AuditEvent
        fields = ["id", "at", "user", "clinic", "patient", "patient_code", "action", "what"]


class AuditEventViewSet(mixins.ListModelMixin, viewsets.GenericViewSet):
    """The audit log of the clinics where the caller is a clinic admin."""

    serializer_class = AuditEventSerializer
    filterset_fields = ["clinic", "patient", "action"]

    def get_queryset(self):
        admin_of = Membership.objects.filter(user=self.request.user, role=Membership.ADMIN).values("clinic_id")
        return AuditEvent.objects.filter(clinic_id__in=admin_of).select_related("user")
