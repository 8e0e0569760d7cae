"""A patient's return-to-sport criteria and the clinic's minimal detectable changes, for the patient page.

The criteria read the estimated summary columns at 50 % body weight (the programme's reference
load): what a clinic without an instrumented machine has. The MDC95 of each metric comes from the
clinic's own stable legs, the controls' two and the ACLR patients' uninvolved one, week to week
(:func:`estimation.minimal_detectable_change`), at one load (a load's tests are not pooled with
another's), for the estimate and, where the clinic's trials carry a plate, for the plate beside it.
"""

from __future__ import annotations

from collections import defaultdict

from django.core.cache import cache

from estimation import (
    TREND_LOAD_BW,
    DetectableChange,
    ThresholdStatus,
    change_agreement,
    limb_symmetry_index,
    lsi_interval,
    minimal_detectable_change,
    threshold_status,
)
from patients.models import Patient

from .progress import done_at_load, inputs_key

METRICS = {"reps": "current_run__reps_estimated", "peak_force_n": "current_run__peak_force_estimated_n"}
#: Each metric's estimate and plate columns, for the MDC95 of both (``<metric>_plate``).
MDC_COLUMNS = {
    "reps": ("current_run__reps_estimated", "current_run__reps_measured"),
    "peak_force_n": ("current_run__peak_force_estimated_n", "current_run__peak_force_measured_n"),
    "repeatable_peak_n": ("current_run__repeatable_peak_estimated_n", "current_run__repeatable_peak_measured_n"),
}
#: Which peak each MDC95 key belongs to (``sessions.progress.PEAKS``).
PEAK_METRICS = {"window": "peak_force_n", "repeatable": "repeatable_peak_n"}


def change_figures(
    clinic_ids: list[int], *, load: float = TREND_LOAD_BW
) -> tuple[dict[str, DetectableChange | None], dict[str, float | None]]:
    """:func:`detectable_changes` and :func:`peak_change_slopes` at ``load``, from one query (cached)."""
    key = f"change-figures:{load:g}:" + inputs_key(clinic_ids)
    return cache.get_or_set(key, lambda: _change_figures(clinic_ids, load), timeout=24 * 3600)


def relative_mdc(change: DetectableChange | None) -> float | None:
    """The MDC95 as a share of its metric's value, where there is an MDC95."""
    return change.relative_mdc95 if change else None


def detectable_changes(clinic_ids: list[int], *, load: float = TREND_LOAD_BW) -> dict[str, DetectableChange | None]:
    """MDC95 per metric at ``load`` from the clinics' stable legs, estimate and plate.

    Keys: each of :data:`MDC_COLUMNS` for the estimate, and the same with ``_plate`` for the
    plate's own (``None`` where the clinic's stable legs carry no plate, or too few repeated tests).
    """
    return change_figures(clinic_ids, load=load)[0]


def peak_change_slopes(clinic_ids: list[int], *, load: float = TREND_LOAD_BW) -> dict[str, float | None]:
    """Per peak, the slope of its estimate's week-to-week change on the plate's.

    Every leg at ``load`` whose trials carry both, each (patient, leg) a series
    (:func:`estimation.change_agreement`: 1 where the estimate reads the plate's change at full
    size, below 1 where it shrinks it). ``None`` with too few such tests.
    """
    return change_figures(clinic_ids, load=load)[1]


def _change_figures(
    clinic_ids: list[int], load: float
) -> tuple[dict[str, DetectableChange | None], dict[str, float | None]]:
    columns = [column for pair in MDC_COLUMNS.values() for column in pair]
    rows = done_at_load(load, session__patient__clinic__in=clinic_ids).values_list(
        "session__patient_id",
        "session__patient__group",
        "session__patient__involved_leg",
        "leg",
        "session__week",
        *columns,
    )
    weekly: dict[tuple[int, str], dict[int, tuple]] = defaultdict(dict)
    stable: set[tuple[int, str]] = set()
    for patient, group, involved, leg, week, *values in rows:
        weekly[(patient, leg)][week] = values  # the last processed trial of a week counts
        if group == "control" or (involved and leg != involved):
            stable.add((patient, leg))
    return _stable_changes(weekly, stable), _change_slopes(weekly)


def _stable_changes(weekly: dict[tuple[int, str], dict[int, tuple]], stable: set) -> dict[str, DetectableChange | None]:
    """Each metric's MDC95, estimate and plate, over the ``stable`` legs' weekly values."""
    changes = {}
    for k, metric in enumerate(MDC_COLUMNS):
        for side, offset in (("", 0), ("_plate", 1)):
            index = 2 * k + offset
            series = [[weeks[w][index] for w in sorted(weeks)] for leg, weeks in weekly.items() if leg in stable]
            changes[metric + side] = minimal_detectable_change(series)
    return changes


def _change_slopes(weekly: dict[tuple[int, str], dict[int, tuple]]) -> dict[str, float | None]:
    """Each peak's change slope, estimate on plate, over every leg's weekly values."""
    tests = [(leg, values) for leg, weeks in weekly.items() for values in weeks.values()]
    slopes = {}
    for peak, metric in PEAK_METRICS.items():
        index = 2 * list(MDC_COLUMNS).index(metric)
        agreement = change_agreement(
            [float("nan") if values[index] is None else values[index] for _, values in tests],
            [float("nan") if values[index + 1] is None else values[index + 1] for _, values in tests],
            [leg for leg, _ in tests],
        )
        slopes[peak] = agreement.slope if agreement is not None else None
    return slopes


def default_peak(changes: dict[str, DetectableChange | None], slopes: dict[str, float | None] | None = None) -> str:
    """The peak a chart shows unless the therapist chooses: the one that detects the smaller change.

    Each peak's MDC95 as a share of its value; where the clinic's plates give both peaks' change
    slopes (:func:`peak_change_slopes`), divided by its slope: the smallest change of the plate's
    value that the estimate reads above its noise. A peak whose change is read shrunk has a small
    MDC95 for that reason, and the slope gives it back its size (the ratio of the estimate's MDC95
    to the plate's would prefer it: ``docs/methods.md``, change). Else the repeatable peak.
    """
    shares = {
        peak: changes[metric].relative_mdc95
        for peak, metric in PEAK_METRICS.items()
        if changes.get(metric) is not None and changes[metric].relative_mdc95 is not None
    }
    if len(shares) < len(PEAK_METRICS):
        return "repeatable"
    if slopes and all(slopes.get(peak) and slopes[peak] > 0 for peak in PEAK_METRICS):
        shares = {peak: share / slopes[peak] for peak, share in shares.items()}
    return min(shares, key=shares.get)


def clinic_default_peak(clinic_ids: list[int], *, load: float = TREND_LOAD_BW) -> str:
    """:func:`default_peak` on the clinics' MDC95 and change slopes at ``load``."""
    return default_peak(*change_figures(clinic_ids, load=load))


#: Each peak's interval columns (low, high), beside :data:`MDC_COLUMNS`' estimate column.
INTERVAL_COLUMNS = {
    "peak_force_n": ("current_run__peak_force_low_n", "current_run__peak_force_high_n"),
    "repeatable_peak_n": ("current_run__repeatable_peak_low_n", "current_run__repeatable_peak_high_n"),
}


def patient_lsi(patient: Patient, *, load: float = TREND_LOAD_BW, peak: str = "window") -> dict[str, list[dict]] | None:
    """Per metric (``reps``, ``peak_force_n``: the peak ``peak`` names), the LSI of each week that tested both legs.

    Each entry: ``week``, ``lsi_pct`` and ``interval`` (the LSI's 95 % interval where both legs'
    peaks carry one, :func:`estimation.lsi_interval`; else ``None``). ``None`` for a patient who is
    not an ACLR patient with an involved leg. One query.
    """
    if patient.group != "aclr" or not patient.involved_leg:
        return None
    metric = PEAK_METRICS[peak]
    columns = (METRICS["reps"], MDC_COLUMNS[metric][0], *INTERVAL_COLUMNS[metric])
    weekly: dict[int, dict[str, tuple]] = defaultdict(dict)
    for week, leg, *values in done_at_load(load, session__patient=patient).values_list(
        "session__week", "leg", *columns
    ):
        weekly[week][leg] = values  # processing order: the last trial of a week counts
    involved = patient.involved_leg
    uninvolved = "right" if involved == "left" else "left"
    series: dict[str, list[dict]] = {"reps": [], "peak_force_n": []}
    for week, legs in sorted(weekly.items()):
        if involved not in legs or uninvolved not in legs:
            continue
        (reps, force, low, high), (other_reps, other_force, other_low, other_high) = legs[involved], legs[uninvolved]
        for key, value, interval in (
            ("reps", limb_symmetry_index(reps, other_reps), None),
            (
                "peak_force_n",
                limb_symmetry_index(force, other_force),
                _lsi_interval(force, low, high, other_force, other_low, other_high),
            ),
        ):
            if value is not None:
                series[key].append({"week": week, "lsi_pct": value, "interval": interval})
    return series


def _lsi_interval(force, low, high, other_force, other_low, other_high) -> list[float] | None:
    if None in (force, low, high, other_force, other_low, other_high):
        return None
    interval = lsi_interval(force, (low, high), other_force, (other_low, other_high))
    return list(interval) if interval else None


def patient_criteria(
    patient: Patient, threshold: float, *, peak: str = "window", lsi: dict[str, list[dict]] | None = None
) -> dict[str, ThresholdStatus] | None:
    """Per metric, at the reference load: where the latest LSI stands against ``threshold``, and since when.

    ``peak_force_n`` is the peak ``peak`` names (:data:`PEAK_METRICS`); ``lsi``, where the caller has
    it, is :func:`patient_lsi` at the reference load. ``None`` for a patient who is not an ACLR
    patient with an involved leg.
    """
    series = lsi if lsi is not None else patient_lsi(patient, peak=peak)
    if series is None:
        return None
    return {
        metric: threshold_status({row["week"]: row["lsi_pct"] for row in rows}, threshold)
        for metric, rows in series.items()
    }
