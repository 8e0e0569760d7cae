from __future__ import annotations

from django.contrib.auth import get_user_model
from django.contrib.auth.password_validation import validate_password
from django.core.exceptions import ValidationError as DjangoValidationError
from rest_framework import serializers

from patients.api.base import ClinicScopedModelSerializer, ScopedRelatedField
from patients.models import Clinic, Machine, MachineFit, Membership, Patient, admin_clinic_ids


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
        fields = ["id", "clinic", "name", *Machine.PARAMETERS, "calibration_sha256", "pose_regions", "adopted_fit"]
        read_only_fields = ["calibration_sha256", "adopted_fit"]
        validators = []  # (clinic, name) is checked by Machine.clean(), after the clinic default


class MachineFitSerializer(serializers.ModelSerializer):
    """One version of a machine's fit: what it was fitted from, its values and uncertainty, and its evidence."""

    created_by = serializers.StringRelatedField()

    class Meta:
        model = MachineFit
        fields = [
            "id",
            "machine",
            "version",
            "status",
            "error",
            "created",
            "created_by",
            "finished_at",
            "trial_ids",
            "entered",
            "per_patient",
            "pooled",
            "standard_error",
            "held_out",
            "nrmse_entered",
            "nrmse_fitted",
            "adopted",
        ]
        read_only_fields = fields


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


class MembershipSerializer(serializers.ModelSerializer):
    """A clinic's member; POST creates the user when the username is new (the password validators run)."""

    username = serializers.CharField(source="user.username", max_length=150)
    password = serializers.CharField(write_only=True, required=False, trim_whitespace=False, max_length=4096)
    clinic = ScopedRelatedField(Clinic)

    class Meta:
        model = Membership
        fields = ["id", "clinic", "username", "role", "password"]

    def validate_username(self, value: str) -> str:
        if self.instance is not None and value != self.instance.user.username:
            raise serializers.ValidationError("a member's username cannot change; remove and add them")
        return value

    def validate(self, attrs):
        if attrs.get("clinic") is not None and attrs["clinic"].pk not in admin_clinic_ids(self.context["request"].user):
            raise serializers.ValidationError({"clinic": "you are not an admin of this clinic"})
        if self.instance is None:
            attrs["user"] = self._user(attrs.pop("user")["username"], attrs.pop("password", None))
            if Membership.objects.filter(user=attrs["user"], clinic=attrs["clinic"]).exists():
                raise serializers.ValidationError({"username": "is already a member of this clinic"})
        return attrs

    @staticmethod
    def _user(username: str, password: str | None):
        users = get_user_model().objects
        existing = users.filter(username=username).first()
        if existing is not None:
            return existing
        if not password:
            raise serializers.ValidationError({"password": "is required for a new user"})
        user = users.model(username=username)
        try:
            validate_password(password, user)
        except DjangoValidationError as exc:
            raise serializers.ValidationError({"password": exc.messages}) from exc
        user.set_password(password)
        user.save()
        return user

    def update(self, instance, validated_data):
        validated_data.pop("user", None)
        validated_data.pop("password", None)
        validated_data.pop("clinic", None)  # a membership stays in its clinic
        return super().update(instance, validated_data)
