"""Filtersets of the sessions app (ids matched within the caller's rows, as in :mod:`patients.api.filters`)."""

from __future__ import annotations

from patients.api.filters import IdFilter, SaneIsoDateTimeFilter, StrictFilterSet
from sessions.models import Session, Trial


class SessionFilter(StrictFilterSet):
    patient = IdFilter()
    week = IdFilter()

    class Meta:
        model = Session
        fields = ["patient", "week"]


class TrialFilter(StrictFilterSet):
    session = IdFilter()
    patient = IdFilter(field_name="session__patient")
    modified_since = SaneIsoDateTimeFilter(field_name="modified", lookup_expr="gte")

    class Meta:
        model = Trial
        fields = ["session", "patient", "status", "leg", "modified_since"]
