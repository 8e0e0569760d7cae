"""Filtersets of the patients app, and the pieces every app's filtersets share.

Foreign-key filters choose only among the caller's clinics' rows, so another clinic's id and
a missing id answer alike (400, "not one of the available choices"): a filter is no oracle
for what exists elsewhere.
"""

from __future__ import annotations

from datetime import timedelta

import django_filters
from django import forms
from django_filters.fields import IsoDateTimeField

from patients.models import AuditEvent, Clinic, Machine, Patient

#: Real time zones lie within UTC-12 .. UTC+14; PostgreSQL refuses offsets past 15:59.
_MAX_OFFSET = timedelta(hours=14)


def scoped(model):
    """A ``queryset`` for a ``ModelChoiceFilter``: the model's rows of the caller's clinics."""
    return lambda request: model.objects.for_user(request.user if request else None)


class _SaneIsoDateTimeField(IsoDateTimeField):
    def clean(self, value):
        parsed = super().clean(value)
        if parsed is not None and parsed.utcoffset() is not None and abs(parsed.utcoffset()) > _MAX_OFFSET:
            raise forms.ValidationError("the UTC offset must lie within -14:00 and +14:00")
        return parsed


class SaneIsoDateTimeFilter(django_filters.IsoDateTimeFilter):
    """An ISO 8601 date-time whose offset a database can hold (``+16:00`` is a 400, not a 500)."""

    field_class = _SaneIsoDateTimeField


class MachineFilter(django_filters.FilterSet):
    clinic = django_filters.ModelChoiceFilter(queryset=scoped(Clinic))

    class Meta:
        model = Machine
        fields = ["clinic"]


class PatientFilter(django_filters.FilterSet):
    clinic = django_filters.ModelChoiceFilter(queryset=scoped(Clinic))

    class Meta:
        model = Patient
        fields = ["clinic", "group", "involved_leg"]


class AuditEventFilter(django_filters.FilterSet):
    clinic = django_filters.ModelChoiceFilter(queryset=scoped(Clinic))
    patient = django_filters.ModelChoiceFilter(queryset=scoped(Patient))

    class Meta:
        model = AuditEvent
        fields = ["clinic", "patient", "action"]
