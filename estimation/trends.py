"""Progress over the programme: normalised weekly values and their least-squares trendline.

The reference paper (Kim et al. 2018, sec. V-D, Figs. 5-6) normalises each patient's
repetitions and peak force of the involved leg at 50 % body weight by that patient's
maximum over the study, averages over patients per week and fits a straight line.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike
from scipy.stats import linregress, t

#: Level of the confidence interval stated with each trend's increase.
TREND_CONFIDENCE = 0.95


@dataclass(frozen=True)
class Trend:
    """Least-squares line of ``values`` on ``weeks``; ``intercept`` is the value at week 0."""

    slope_per_week: float
    intercept: float
    r2: float | None
    increase_pct: float
    #: The 95 % confidence interval of ``increase_pct``; ``None`` from two weeks (no residual left).
    increase_ci_pct: tuple[float, float] | None = None

    def to_dict(self) -> dict[str, object]:
        return {
            "slope_per_week": self.slope_per_week,
            "intercept": self.intercept,
            "r2": self.r2,
            "increase_pct": self.increase_pct,
            "increase_ci_pct": list(self.increase_ci_pct) if self.increase_ci_pct else None,
        }


def linear_trend(weeks: ArrayLike, values: ArrayLike) -> Trend | None:
    """Ordinary least squares of ``values`` on ``weeks`` (``scipy.stats.linregress``).

    ``increase_pct`` is ``100 * slope * (last week - first week)``: the change over the
    study in percentage points of the normalised scale. ``r2`` is the squared correlation,
    ``None`` when the values do not vary. ``increase_ci_pct`` is its confidence interval at
    :data:`TREND_CONFIDENCE`, ``slope +- t(n - 2) stderr`` scaled alike (the regression's
    sampling error, e.g. Draper & Smith, *Applied Regression Analysis*, sec. 1.4); it treats
    the values as exact measurements around a line, so it does not hold an estimator's own
    systematic error. Returns ``None`` with fewer than two distinct weeks.
    """
    weeks = np.asarray(weeks, dtype=float)
    values = np.asarray(values, dtype=float)
    if np.unique(weeks).size < 2:
        return None
    fit = linregress(weeks, values)
    r2 = None if np.ptp(values) == 0 else float(fit.rvalue**2)
    span = 100.0 * (weeks.max() - weeks.min())
    interval = None
    if weeks.size > 2:
        # linregress leaves the standard error nan for flat values, which lie on their line exactly.
        stderr = 0.0 if r2 is None else fit.stderr
        half = float(t.ppf(0.5 + TREND_CONFIDENCE / 2, weeks.size - 2) * stderr)
        interval = (float(span * (fit.slope - half)), float(span * (fit.slope + half)))
    return Trend(float(fit.slope), float(fit.intercept), r2, float(span * fit.slope), interval)


def trend_text(line: dict[str, object], *, r_squared: str = "r²") -> str:
    """A trend document's increase, its confidence interval where it has one, and r^2, for a legend.

    ``+7.2 pp (95 % CI -6.4 to +20.8), r² 0.72``; ``r_squared`` names the last (``r2`` for a font
    without the superscript).
    """
    r2 = "n/a" if line["r2"] is None else f"{line['r2']:.2f}"
    interval = line.get("increase_ci_pct")
    stated = f" ({100 * TREND_CONFIDENCE:.0f} % CI {interval[0]:+.1f} to {interval[1]:+.1f})" if interval else ""
    return f"{line['increase_pct']:+.1f} pp{stated}, {r_squared} {r2}"


def normalise_by_patient_max(records: list[tuple[str, int, float]]) -> list[tuple[str, int, float]]:
    """Divide each ``(patient, week, value)`` by that patient's maximum value (non-positive maxima dropped)."""
    best: dict[str, float] = defaultdict(lambda: -np.inf)
    for patient, _, value in records:
        best[patient] = max(best[patient], value)
    return [(p, w, v / best[p]) for p, w, v in records if best[p] > 0]


def weekly_means(records: list[tuple[str, int, float]]) -> tuple[list[int], list[float]]:
    """Mean over patients per week (a patient's several values in one week are averaged first).

    Plain ``math.fsum`` on the small groups: ``np.mean`` per group cost 10 us of overhead each,
    most of the cohort summary's time for a clinic of 1,000 patients.
    """
    per_patient: dict[tuple[int, str], list[float]] = defaultdict(list)
    for patient, week, value in records:
        per_patient[(week, patient)].append(value)
    per_week: dict[int, list[float]] = defaultdict(list)
    for (week, _), values in per_patient.items():
        per_week[week].append(math.fsum(values) / len(values))
    weeks = sorted(per_week)
    return weeks, [math.fsum(per_week[w]) / len(per_week[w]) for w in weeks]


def trend_document(records: list[tuple[str, int, float]]) -> dict[str, object] | None:
    """``{"weeks", "mean"}`` of normalised records, and their :class:`Trend`'s fields (``None`` without one)."""
    if not records:
        return None
    weeks, means = weekly_means(normalise_by_patient_max(records))
    trend = linear_trend(np.array(weeks), np.array(means))
    document: dict[str, object] = {"weeks": weeks, "mean": means}
    document.update(trend.to_dict() if trend else dict.fromkeys((f.name for f in fields(Trend)), None))
    return document
