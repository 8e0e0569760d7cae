from __future__ import annotations

from rest_framework import serializers

from patients.api.base import ClinicScopedModelSerializer, ScopedRelatedField
from patients.models import Clinic, Machine, Patient


class ClinicSerializer(ClinicScopedModelSerializer):
    default_machine = ScopedRelatedField(Machine, required=False, allow_null=True)

    class Meta:
        model = Clinic
        fields = ["id", "name", "symmetry_threshold_pct", "default_machine"]
        read_only_fields = ["name"]


class MachineSerializer(ClinicScopedModelSerializer):
    clinic = ScopedRelatedField(Clinic, required=False)
    #: null means "no regions", stored as the empty object (the column is not nullable).
    pose_regions = serializers.JSONField(required=False, allow_null=True)

    def validate_pose_regions(self, value):
        return value or {}

    class Meta:
        model = Machine
        fields = ["id", "clinic", "name", *Machine.PARAMETERS, "calibration_sha256", "pose_regions"]
        read_only_fields = ["calibration_sha256"]
        validators = []  # (clinic, name) is checked by Machine.clean(), after the clinic default


class PatientSerializer(ClinicScopedModelSerializer):
    clinic = ScopedRelatedField(Clinic, required=False)

    class Meta:
        model = Patient
        fields = [
            "id",
            "clinic",
            "code",
            "group",
            "sex",
            "birth_year",
            "height_m",
            "mass_kg",
            "involved_leg",
            "surgery_date",
            "modified",
        ]
        read_only_fields = ["modified"]
        validators = []  # (clinic, code) is checked by Patient.clean(), after the clinic default
