from __future__ import annotations

from drf_spectacular.utils import extend_schema
from rest_framework import mixins, serializers, viewsets
from rest_framework.decorators import action
from rest_framework.exceptions import PermissionDenied
from rest_framework.response import Response

from patients.api.base import ClinicScopedModelViewSet, ClinicScopedViewSet
from patients.api.filters import AuditEventFilter, MachineFilter, MembershipFilter, PatientFilter
from patients.api.query import StrictQueryMixin
from patients.api.serializers import (
    ClinicSerializer,
    MachineSerializer,
    MembershipSerializer,
    PatientSerializer,
)
from patients.models import AuditEvent, Clinic, Machine, Membership, Patient, admin_clinic_ids


class ClinicViewSet(mixins.ListModelMixin, mixins.RetrieveModelMixin, mixins.UpdateModelMixin, ClinicScopedViewSet):
    """The caller's clinics; an admin may PATCH the symmetry threshold and the default machine."""

    queryset = Clinic.objects.select_related("default_machine")
    serializer_class = ClinicSerializer
    ordering_fields = ["id", "name"]
    http_method_names = ["get", "patch", "head", "options"]
    admin_actions = {"partial_update"}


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
    ordering_fields = ["id", "name"]
    http_method_names = ["get", "post", "patch", "head", "options"]
    admin_actions = {"create", "partial_update"}

    def perform_create(self, serializer):
        if serializer.validated_data["clinic"].pk not in admin_clinic_ids(self.request.user):
            raise PermissionDenied("only a clinic admin may add machines")
        machine = serializer.save()
        machine.clinic.adopt_if_first(machine)


class PatientViewSet(ClinicScopedModelViewSet):
    """Patients; their progress document is served by ``sessions`` (``/patients/{id}/progress/``)."""

    queryset = Patient.objects.select_related("clinic")
    serializer_class = PatientSerializer
    filterset_class = PatientFilter
    ordering_fields = ["id", "code", "modified"]
    search_fields = ["code"]
    patient_path = ""
    admin_actions = {"destroy", "restore"}

    def get_queryset(self):
        if self.action == "restore":
            return Patient.objects.for_user(self.request.user, archived=True).exclude(archived_at=None)
        return super().get_queryset()

    def perform_destroy(self, instance):
        """DELETE archives: the patient and all their data hide, and a clinic admin can restore them."""
        self.audit(instance, AuditEvent.DELETE, f"patient {instance.pk} archived")
        instance.archive()

    @extend_schema(request=None, responses={200: PatientSerializer})
    @action(detail=True, methods=["post"])
    def restore(self, request, pk=None):
        patient = self.get_object()
        patient.restore()
        self.audit(patient, AuditEvent.CHANGE, f"patient {patient.pk} restored")
        return Response(self.get_serializer(patient).data)


class AuditEventSerializer(serializers.ModelSerializer):
    user = serializers.StringRelatedField()

    class Meta:
        model = AuditEvent
        fields = ["id", "at", "user", "clinic", "patient", "patient_code", "action", "what"]


class AuditEventViewSet(StrictQueryMixin, mixins.ListModelMixin, viewsets.GenericViewSet):
    """The audit log of the clinics where the caller is a clinic admin."""

    serializer_class = AuditEventSerializer
    filterset_class = AuditEventFilter
    ordering_fields = ["id", "at"]

    def get_queryset(self):
        admin_of = Membership.objects.filter(user=self.request.user, role=Membership.ADMIN).values("clinic_id")
        return AuditEvent.objects.filter(clinic_id__in=admin_of).select_related("user")


class MembershipViewSet(
    StrictQueryMixin,
    mixins.ListModelMixin,
    mixins.RetrieveModelMixin,
    mixins.CreateModelMixin,
    mixins.UpdateModelMixin,
    mixins.DestroyModelMixin,
    viewsets.GenericViewSet,
):
    """A clinic admin's members: add (creating the user if new), change role, remove from the clinic.

    Only the clinics the caller administers are in the queryset: a therapist sees none (403 on writes,
    an empty list on reads), another clinic's membership is a 404. Removing a member keeps the user
    and their audit trail; the caller cannot remove or demote themselves (a clinic keeps an admin).
    """

    serializer_class = MembershipSerializer
    filterset_class = MembershipFilter
    ordering_fields = ["id", "role"]
    http_method_names = ["get", "post", "patch", "delete", "head", "options"]

    def get_queryset(self):
        members = Membership.objects.filter(clinic_id__in=admin_clinic_ids(self.request.user))
        return members.select_related("user").order_by("clinic_id", "user__username")

    def check_permissions(self, request):
        super().check_permissions(request)
        if request.method not in ("GET", "HEAD", "OPTIONS") and not admin_clinic_ids(request.user):
            raise PermissionDenied("only a clinic admin may manage members")

    def perform_update(self, serializer):
        if serializer.instance.user_id == self.request.user.pk:
            raise PermissionDenied("you cannot change your own role")
        serializer.save()

    def perform_destroy(self, instance):
        if instance.user_id == self.request.user.pk:
            raise PermissionDenied("you cannot remove yourself")
        instance.delete()
