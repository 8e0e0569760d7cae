from __future__ import annotations

from rest_framework import mixins

from patients.api.base import ClinicScopedModelViewSet, ClinicScopedViewSet
from patients.api.serializers import ClinicSerializer, MachineSerializer, PatientSerializer
from patients.models import Clinic, Machine, Patient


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
