"""Filtersets of the patients app, and the pieces every app's filtersets share.

A foreign-key filter is a plain id matched inside the caller's already scoped rows: another
clinic's id and a missing id answer alike (200, an empty page), so a filter is no oracle for
what exists elsewhere. (django-filter's choice filters checked the id against every row of the
table: 200 for another clinic's id, 400 for a missing one.)
"""

from __future__ import annotations

import re
from datetime import timedelta

import django_filters
from django import forms
from django_filters.fields import IsoDateTimeField
from drf_spectacular.types import OpenApiTypes
from drf_spectacular.utils import extend_schema_field

from patients.models import AuditEvent, Machine, Membership, Patient

#: Real time zones lie within UTC-12 .. UTC+14; PostgreSQL refuses offsets past 15:59.
_MAX_OFFSET = timedelta(hours=14)


class _WholeNumberField(forms.IntegerField):
    """Digits only: Django's own field also takes ``1.0`` and ``+1``, which the schema's integer does not."""

    def to_python(self, value):
        if value not in self.empty_values and not re.fullmatch(r"-?[0-9]{1,18}", str(value).strip()):
            raise forms.ValidationError("must be a whole number")
        return super().to_python(value)


@extend_schema_field(OpenApiTypes.INT)
class IdFilter(django_filters.NumberFilter):
    """A related object's id; matched within the caller's rows, so any id that is not theirs matches nothing."""

    field_class = _WholeNumberField


class StrictFilterSet(django_filters.FilterSet):
    """A filter sent empty (``?status=``) or with a control character (``...Z%00``) is an error.

    An empty filter is not a filter left out, as the schema says; a control character is in no
    valid value, and a parser that stops short of it (a date-time) would take the rest as valid.
    """

    def is_valid(self) -> bool:
        valid = super().is_valid()
        sent = {name: self.data.get(name) for name in self.filters if name in self.data}
        wrong = 0
        for name, value in sent.items():
            if value == "":
                self.form.add_error(name, "must not be empty; leave the parameter out instead")
            elif not value.isprintable():
                self.form.add_error(name, "must not hold control characters")
            else:
                continue
            wrong += 1
        return valid and not wrong


class _SaneIsoDateTimeField(IsoDateTimeField):
    def clean(self, value):
        parsed = super().clean(value)
        if parsed is not None and parsed.utcoffset() is not None and abs(parsed.utcoffset()) > _MAX_OFFSET:
            raise forms.ValidationError("the UTC offset must lie within -14:00 and +14:00")
        return parsed


class SaneIsoDateTimeFilter(django_filters.IsoDateTimeFilter):
    """An ISO 8601 date-time whose offset a database can hold (``+16:00`` is a 400, not a 500)."""

    field_class = _SaneIsoDateTimeField


class MachineFilter(StrictFilterSet):
    clinic = IdFilter()

    class Meta:
        model = Machine
        fields = ["clinic"]


class MembershipFilter(StrictFilterSet):
    clinic = IdFilter()

    class Meta:
        model = Membership
        fields = ["clinic"]


class PatientFilter(StrictFilterSet):
    clinic = IdFilter()

    class Meta:
        model = Patient
        fields = ["clinic", "group", "involved_leg"]


class AuditEventFilter(StrictFilterSet):
    clinic = IdFilter()
    patient = IdFilter()

    class Meta:
        model = AuditEvent
        fields = ["clinic", "patient", "action"]
