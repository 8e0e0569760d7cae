from __future__ import annotations

from rest_framework import serializers

from patients.api.base import ClinicScopedModelSerializer, ScopedRelatedField
from patients.models import Machine, Patient
from sessions.bundles import SINGLE_FILES
from sessions.models import Session, Trial


class SessionSerializer(ClinicScopedModelSerializer):
    patient = ScopedRelatedField(Patient)

    class Meta:
        model = Session
        fields = ["id", "patient", "date", "week", "body_mass_kg", "notes"]
        validators = []  # (patient, week) is checked by Session.clean()


TRIAL_FIELDS = [
    "id",
    "session",
    "patient",
    "leg",
    "load_fraction_bw",
    "weight_mass_kg",
    "machine",
    "status",
    "progress",
    "error",
    "created",
    "modified",
    "processed_at",
    "calibration_name",
    "machine_fit",
]


class TrialSerializer(serializers.ModelSerializer):
    session = ScopedRelatedField(Session)
    #: The session's patient, so a client lists and filters a patient's trials without a join.
    patient = serializers.IntegerField(source="session.patient_id", read_only=True)
    machine = ScopedRelatedField(Machine, required=False, allow_null=True)

    class Meta:
        model = Trial
        fields = TRIAL_FIELDS
        # A trial is written by uploading its bundle; the API changes none of these directly.
        read_only_fields = [f for f in TRIAL_FIELDS if f not in ("id", "session", "machine")]


class TrialUploadSerializer(serializers.Serializer):
    """POST /trials/: a session and a bundle zip, or trial.json and the single files it names."""

    session = ScopedRelatedField(Session)
    machine = ScopedRelatedField(Machine, required=False, allow_null=True)
    bundle = serializers.FileField(required=False)
    trial_json = serializers.FileField(required=False)

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        for name in SINGLE_FILES:
            self.fields[name] = serializers.FileField(required=False)

    def validate(self, attrs):
        machine, session = attrs.get("machine"), attrs["session"]
        if machine is not None and machine.clinic_id != session.patient.clinic_id:
            raise serializers.ValidationError({"machine": "belongs to another clinic than the session"})
        if not attrs.get("bundle") and not attrs.get("trial_json"):
            raise serializers.ValidationError({"bundle": "send a bundle zip, or trial_json and its files"})
        return attrs
