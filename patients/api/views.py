from __future__ import annotations

from rest_framework import mixins, serializers, viewsets

from patients.api.base import ClinicScopedModelViewSet, ClinicScopedViewSet
from patients.api.filters import AuditEventFilter, MachineFilter, PatientFilter
from patients.api.serializers import ClinicSerializer, MachineSerializer, PatientSerializer
from patients.models import AuditEvent, Clinic, Machine, Membership, Patient


class ClinicViewSet(mixins.ListModelMixin, mixins.RetrieveModelMixin, ClinicScopedViewSet):
    queryset = Clinic.objects.all()
    serializer_class = ClinicSerializer


class MachineViewSet(
    mixins.ListModelMixin,
    mixins.RetrieveModelMixin,
    mixins.CreateModelMixin,
    mixins.UpdateModelMixin,
    ClinicScopedViewSet,
):
    queryset = Machine.objects.all()
    serializer_class = MachineSerializer
    filterset_class = MachineFilter
    http_method_names = ["get", "post", "patch", "head", "options"]

    def perform_create(self, serializer):
        machine = serializer.save()
        machine.clinic.adopt_if_first(machine)


class PatientViewSet(ClinicScopedModelViewSet):
    """Patients; their progress document is served by ``sessions`` (``/patients/{id}/progress/``)."""

    queryset = Patient.objects.select_related("clinic")
    serializer_class = PatientSerializer
    filterset_class = PatientFilter
    patient_path = ""


class AuditEventSerializer(serializers.ModelSerializer):
    user = serializers.StringRelatedField()

    class Meta:
        model = AuditEvent
        fields = ["id", "at", "user", "clinic", "patient", "patient_code", "action", "what"]


class AuditEventViewSet(mixins.ListModelMixin, viewsets.GenericViewSet):
    """The audit log of the clinics where the caller is a clinic admin."""

    serializer_class = AuditEventSerializer
    filterset_class = AuditEventFilter

    def get_queryset(self):
        admin_of = Membership.objects.filter(user=self.request.user, role=Membership.ADMIN).values("clinic_id")
        return AuditEvent.objects.filter(clinic_id__in=admin_of).select_related("user")
