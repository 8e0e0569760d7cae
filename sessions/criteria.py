"""A patient's return-to-sport criteria and the clinic's minimal detectable changes, for the patient page.

Both read the estimated summary columns at 50 % body weight (the programme's reference load):
what a clinic without an instrumented machine has. The MDC95 of each metric comes from the
clinic's own stable legs, the controls' two and the ACLR patients' uninvolved one, week to week
(:func:`estimation.minimal_detectable_change`).
"""

from __future__ import annotations

from collections import defaultdict

from django.core.cache import cache

from estimation import DetectableChange, limb_symmetry_index, minimal_detectable_change
from patients.models import Patient

from .progress import done_at_reference_load, inputs_key

METRICS = {"reps": "current_run__reps_estimated", "peak_force_n": "current_run__peak_force_estimated_n"}


def detectable_changes(clinic_ids: list[int]) -> dict[str, DetectableChange | None]:
    """MDC95 per metric from the clinics' stable legs (cached on the clinics' inputs key)."""
    key = "detectable-changes:" + inputs_key(clinic_ids)
    found = cache.get(key)
    if found is None:
        rows = done_at_reference_load(session__patient__clinic__in=clinic_ids).values_list(
            "session__patient_id",
            "session__patient__group",
            "session__patient__involved_leg",
            "leg",
            "session__week",
            *METRICS.values(),
        )
        weekly: dict[tuple[int, str], dict[int, tuple]] = defaultdict(dict)
        for patient, group, involved, leg, week, *values in rows:
            if group == "control" or (involved and leg != involved):
                weekly[(patient, leg)][week] = values  # the last processed trial of a week counts
        found = {
            metric: minimal_detectable_change([[weeks[w][k] for w in sorted(weeks)] for weeks in weekly.values()])
            for k, metric in enumerate(METRICS)
        }
        cache.set(key, found, timeout=24 * 3600)
    return found


def patient_criteria(patient: Patient, threshold: float) -> dict[str, dict] | None:
    """Per metric: the latest LSI and its week, and the first week it met ``threshold`` (ACLR patients only)."""
    if patient.group != "aclr" or not patient.involved_leg:
        return None
    weekly: dict[int, dict[str, tuple]] = defaultdict(dict)
    for week, leg, *values in done_at_reference_load(session__patient=patient).values_list(
        "session__week", "leg", *METRICS.values()
    ):
        weekly[week][leg] = values
    uninvolved = "right" if patient.involved_leg == "left" else "left"
    return {
        metric: _criterion(_lsi_by_week(weekly, patient.involved_leg, uninvolved, k), threshold)
        for k, metric in enumerate(METRICS)
    }


def _lsi_by_week(weekly: dict[int, dict[str, tuple]], involved: str, uninvolved: str, k: int) -> dict[int, float]:
    """Metric ``k``'s LSI in each week that tested both legs, in week order."""
    lsi = {}
    for week, legs in sorted(weekly.items()):
        if involved in legs and uninvolved in legs:
            value = limb_symmetry_index(legs[involved][k], legs[uninvolved][k])
            if value is not None:
                lsi[week] = value
    return lsi


def _criterion(lsi: dict[int, float], threshold: float) -> dict:
    met = [week for week, value in lsi.items() if value >= threshold]
    latest = max(lsi) if lsi else None
    return {"lsi_pct": lsi[latest] if latest else None, "week": latest, "first_met_week": met[0] if met else None}
