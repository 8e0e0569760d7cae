"""Filtersets of the sessions app (scoped choices, as in :mod:`patients.api.filters`)."""

from __future__ import annotations

import django_filters

from patients.api.filters import SaneIsoDateTimeFilter, scoped
from patients.models import Patient
from sessions.models import Session, Trial


class SessionFilter(django_filters.FilterSet):
    patient = django_filters.ModelChoiceFilter(queryset=scoped(Patient))

    class Meta:
        model = Session
        fields = ["patient", "week"]


class TrialFilter(django_filters.FilterSet):
    session = django_filters.ModelChoiceFilter(queryset=scoped(Session))
    modified_since = SaneIsoDateTimeFilter(field_name="modified", lookup_expr="gte")

    class Meta:
        model = Trial
        fields = ["session", "status", "leg", "modified_since"]
