"""Where each patient stands, for the patient list: latest limb symmetry, the trend's direction.

One query for all listed patients: the summary columns of their processed trials at 50 % body
weight (the programme's reference load, :func:`sessions.progress.done_at_reference_load`). The limb
symmetry index is the involved leg's value over the uninvolved leg's, x 100, in the latest week that
tested both (estimated values: what a clinic without an instrumented machine has).
"""

from __future__ import annotations

import datetime
from dataclasses import dataclass

from django.utils.html import format_html

from estimation import limb_symmetry_index

from .progress import done_at_reference_load

#: A slope under this share of the mean per week reads as steady, not as a direction.
STEADY_PER_WEEK = 0.005


@dataclass(frozen=True)
class Glance:
    lsi_reps_pct: float | None = None
    lsi_peak_pct: float | None = None
    lsi_week: int | None = None
    #: "up", "down" or "steady": the involved leg's estimated peak force over the weeks.
    peak_trend: str | None = None


def _direction(weeks: list[int], values: list[float]) -> str | None:
    """The least-squares slope's sign (closed form: a page computes a thousand of these)."""
    n = len(weeks)
    if n < 3:
        return None
    mean_w, mean_v = sum(weeks) / n, sum(values) / n
    spread = sum((w - mean_w) ** 2 for w in weeks)
    slope = sum((w - mean_w) * (v - mean_v) for w, v in zip(weeks, values, strict=True)) / spread
    if abs(slope) < STEADY_PER_WEEK * mean_v:
        return "steady"
    return "up" if slope > 0 else "down"


def _glance(involved_leg: str, latest: dict[tuple[int, str], tuple]) -> Glance:
    other_leg = "right" if involved_leg == "left" else "left"
    both = sorted(w for (w, leg) in latest if leg == involved_leg and (w, other_leg) in latest)
    mine = sorted((w, latest[(w, leg)][1]) for (w, leg) in latest if leg == involved_leg and latest[(w, leg)][1])
    direction = _direction([w for w, _ in mine], [p for _, p in mine])
    if not both:
        return Glance(peak_trend=direction)
    week = both[-1]
    (reps, peak), (other_reps, other_peak) = latest[(week, involved_leg)], latest[(week, other_leg)]
    return Glance(limb_symmetry_index(reps, other_reps), limb_symmetry_index(peak, other_peak), week, direction)


def patient_glances(patients, *, peak_column: str = "current_run__peak_force_estimated_n") -> dict[int, Glance]:
    """A :class:`Glance` per ACLR patient with an involved leg (controls have none).

    ``peak_column`` is the estimated peak the LSI and the trend read (the clinic's charted peak).
    """
    involved = {p.pk: p.involved_leg for p in patients if p.group == "aclr" and p.involved_leg}
    rows = done_at_reference_load(session__patient__in=list(involved)).values_list(
        "session__patient_id", "session__week", "leg", "current_run__reps_estimated", peak_column
    )
    latest: dict[int, dict[tuple[int, str], tuple]] = {pk: {} for pk in involved}
    for patient, week, leg, reps, peak in rows:
        latest[patient][(week, leg)] = (reps, peak)  # processing order: the last trial of a week counts
    return {pk: _glance(involved[pk], latest[pk]) for pk in involved}


def weeks_since(surgery: datetime.date | None, today: datetime.date | None = None) -> int | None:
    return ((today or datetime.date.today()) - surgery).days // 7 if surgery else None


def attention(glance: Glance, threshold: float, failed: int) -> str | None:
    """Why a patient needs the therapist's attention first, or ``None``.

    A failed trial (its results are missing); or an LSI short of the threshold while the involved
    leg's peak force is not rising (a plateau or a decline: the programme may need changing).
    """
    if failed:
        return f"{failed} trial{'s' if failed > 1 else ''} failed"
    short = [v for v in (glance.lsi_reps_pct, glance.lsi_peak_pct) if v is not None and v < threshold]
    if short and glance.peak_trend in ("steady", "down"):
        return f"short of {threshold:.0f} % and {'falling' if glance.peak_trend == 'down' else 'not rising'}"
    return None


_ARROWS = {"up": "\u2191 rising", "down": "\u2193 falling", "steady": "\u2192 steady"}


def glance_cells(glance: Glance, threshold: float) -> tuple[str, str, str]:
    """The list's three cells (LSI reps, LSI peak force, trend) as safe HTML: built here, a thousand rows
    of template conditionals cost the page more than the query does."""

    def lsi(value: float | None, week: int | None) -> str:
        if value is None:
            return "-"
        mark = "meets" if value >= threshold else "short"
        suffix = format_html(' <span class="muted">wk {}</span>', week) if week is not None else ""
        return format_html('<span class="lsi {}">{} %</span>{}', mark, round(value), suffix)

    return (
        lsi(glance.lsi_reps_pct, glance.lsi_week),
        lsi(glance.lsi_peak_pct, None),
        _ARROWS.get(glance.peak_trend, "-"),
    )
