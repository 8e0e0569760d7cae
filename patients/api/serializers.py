from __future__ import annotations

from rest_framework import serializers

from estimation import InputError
from estimation.bundle import parse_pose_regions
from patients.models import Clinic, Machine, Patient, clinic_ids


class ScopedClinicField(serializers.PrimaryKeyRelatedField):
    """A clinic of the caller's; defaults to their only clinic when they have one."""

    def get_queryset(self):
        return Clinic.objects.filter(pk__in=clinic_ids(self.context["request"].user))


def with_default_clinic(serializer: serializers.ModelSerializer, attrs: dict) -> dict:
    """Fill ``clinic`` on create when the caller belongs to exactly one clinic."""
    if "clinic" not in attrs and serializer.instance is None:
        ids = clinic_ids(serializer.context["request"].user)
        if len(ids) != 1:
            raise serializers.ValidationError({"clinic": "required: you belong to several clinics"})
        attrs["clinic"] = Clinic.objects.get(pk=ids[0])
    return attrs


class ClinicSerializer(serializers.ModelSerializer):
    class Meta:
        model = Clinic
        fields = ["id", "name", "symmetry_threshold_pct"]


class MachineSerializer(serializers.ModelSerializer):
    clinic = ScopedClinicField(required=False)

    class Meta:
        model = Machine
        fields = [
            "id",
            "clinic",
            "name",
            *Machine.PARAMETERS,
            "calibration_sha256",
            "pose_regions",
        ]
        read_only_fields = ["calibration_sha256"]
        validators = []  # (clinic, name) is checked in validate(), after the clinic default

    def validate_pose_regions(self, value):
        try:
            parse_pose_regions(value or None, file="machine")
        except InputError as exc:
            raise serializers.ValidationError(exc.detail) from exc
        return value

    def validate(self, attrs):
        attrs = with_default_clinic(self, super().validate(attrs))
        clinic = attrs.get("clinic", getattr(self.instance, "clinic", None))
        name = attrs.get("name", getattr(self.instance, "name", None))
        if Machine.objects.filter(clinic=clinic, name=name).exclude(pk=getattr(self.instance, "pk", None)).exists():
            raise serializers.ValidationError({"name": "another machine of this clinic has this name"})
        return attrs


class PatientSerializer(serializers.ModelSerializer):
    clinic = ScopedClinicField(required=False)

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
        # The (clinic, code) constraint is checked in validate(), after the clinic default is filled in.
        validators = []

    def validate(self, attrs):
        attrs = with_default_clinic(self, super().validate(attrs))
        clinic = attrs.get("clinic", getattr(self.instance, "clinic", None))
        code = attrs.get("code", getattr(self.instance, "code", None))
        duplicate = Patient.objects.filter(clinic=clinic, code=code).exclude(pk=getattr(self.instance, "pk", None))
        if duplicate.exists():
            raise serializers.ValidationError({"code": "another patient of this clinic has this code"})
        group = attrs.get("group", getattr(self.instance, "group", "aclr"))
        involved = attrs.get("involved_leg", getattr(self.instance, "involved_leg", None))
        if group == "aclr" and involved is None:
            raise serializers.ValidationError({"involved_leg": "an ACLR patient needs the involved leg"})
        return attrs
