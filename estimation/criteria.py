"""Return-to-sport criteria: the limb symmetry index and the minimal detectable change.

The limb symmetry index (LSI) is the involved leg's value over the uninvolved leg's, x 100
(Noyes et al. 1991's hop-test index; Grindem et al. 2016 use 90 % as a criterion). The paper's
symmetry (eq. 4, min/max of the legs' repetitions) stays beside it on the patient page.

The minimal detectable change at 95 % confidence is MDC95 = 1.96 x sqrt(2) x SEM, where SEM is the
standard error of measurement of stable subjects' repeated tests (Weir 2005; Haley & Fragala-Pinkham
2006). Here it comes from a clinic's own data: controls' and uninvolved legs' week-to-week tests.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

#: z of a two-sided 95 % interval.
Z95 = 1.959963984540054


@dataclass(frozen=True)
class DetectableChange:
    """SEM and MDC95 of one metric, and how much data they rest on."""

    sem: float
    mdc95: float
    subjects: int
    differences: int
    #: The mean of the values it rests on: ``mdc95 / mean`` is the MDC95 as a share of the value.
    mean: float | None = None

    @property
    def relative_mdc95(self) -> float | None:
        """MDC95 over the mean value (``None`` where the mean is not positive)."""
        return self.mdc95 / self.mean if self.mean and self.mean > 0 else None


def limb_symmetry_index(involved: float | None, uninvolved: float | None) -> float | None:
    """``100 x involved / uninvolved``; ``None`` where either is missing or the uninvolved value is 0."""
    if involved is None or not uninvolved:
        return None
    return 100.0 * involved / uninvolved


def minimal_detectable_change(series: Iterable[Sequence[float]]) -> DetectableChange | None:
    """MDC95 from repeated tests of subjects who are stable but for a steady trend.

    Parameters
    ----------
    series : iterable of sequences of float
        Per subject (or per control leg), the metric at successive tests, in order.

    Returns
    -------
    DetectableChange or None
        ``None`` when fewer than two differences are available.

    Notes
    -----
    For each subject the successive differences ``d`` are taken and their own mean removed, so a
    steady training trend is not counted as noise. With independent errors of variance SEM^2,
    ``Var(d) = 2 SEM^2``; pooling over subjects with ``N - k`` degrees of freedom (``N``
    differences of ``k`` subjects) gives ``SEM^2 = sum (d - mean_i d)^2 / (2 (N - k))``.
    """
    squares, count, subjects, total, tests = 0.0, 0, 0, 0.0, 0
    for values in series:
        values = [float(v) for v in values if v is not None and math.isfinite(float(v))]
        if len(values) < 3:
            continue  # two differences at least, or the subject's mean difference eats the one there is
        total, tests = total + sum(values), tests + len(values)
        differences = [b - a for a, b in itertools.pairwise(values)]
        mean = sum(differences) / len(differences)
        squares += sum((d - mean) ** 2 for d in differences)
        count += len(differences)
        subjects += 1
    if count - subjects < 2:
        return None
    sem = math.sqrt(squares / (2.0 * (count - subjects)))
    return DetectableChange(
        sem=sem, mdc95=Z95 * math.sqrt(2.0) * sem, subjects=subjects, differences=count, mean=total / tests
    )


@dataclass(frozen=True)
class ThresholdStatus:
    """Where a series of weekly LSI values stands against a threshold, and since when."""

    latest_pct: float | None
    latest_week: int | None
    first_met_week: int | None
    #: The first week of the latest run of weeks on the same side of the threshold as the latest.
    since_week: int | None
    met: bool

    @property
    def text(self) -> str:
        """A sentence that cannot be read as met today when it is not: "first met in week 3, not met since week 7"."""
        if self.latest_week is None:
            return "no week with both legs tested yet"
        if self.first_met_week is None:
            return "not yet met"
        if self.met:
            first = f", first in week {self.first_met_week}" if self.first_met_week != self.since_week else ""
            return f"met since week {self.since_week}{first}"
        return f"first met in week {self.first_met_week}, not met since week {self.since_week}"


def threshold_status(lsi_by_week: dict[int, float], threshold: float) -> ThresholdStatus:
    """The latest LSI of ``lsi_by_week`` (week: LSI %) against ``threshold`` %, with the weeks it was met.

    A week meets the threshold when its LSI is at least ``threshold``; ``since_week`` is the first
    of the unbroken run of weeks, ending with the latest, that are on the latest week's side.
    """
    weeks = sorted(lsi_by_week)
    if not weeks:
        return ThresholdStatus(None, None, None, None, False)
    meets = [lsi_by_week[w] >= threshold for w in weeks]
    since = len(weeks) - 1
    while since > 0 and meets[since - 1] == meets[-1]:
        since -= 1
    first = next((w for w, ok in zip(weeks, meets, strict=True) if ok), None)
    return ThresholdStatus(lsi_by_week[weeks[-1]], weeks[-1], first, weeks[since], meets[-1])


def lsi_interval(
    involved: float, involved_interval: Sequence[float], uninvolved: float, uninvolved_interval: Sequence[float]
) -> tuple[float, float] | None:
    """The 95 % interval of ``100 x involved / uninvolved`` from each leg's 95 % interval.

    The two legs' estimates are taken as independent with log-normal errors: the log half-widths
    add in quadrature (the delta method for a ratio). ``None`` where a value or bound is not positive.
    """
    values = (involved, *involved_interval, uninvolved, *uninvolved_interval)
    if any(v is None or not v > 0 for v in values):
        return None
    half_involved = 0.5 * math.log(involved_interval[1] / involved_interval[0])
    half_uninvolved = 0.5 * math.log(uninvolved_interval[1] / uninvolved_interval[0])
    lsi = 100.0 * involved / uninvolved
    half = math.hypot(half_involved, half_uninvolved)
    return lsi * math.exp(-half), lsi * math.exp(half)


def lsi_mdc95(lsi_pct: float, relative_mdc95: float) -> float:
    """The MDC95 of an LSI near ``lsi_pct``, in LSI points, from the metric's MDC95 as a share of its value.

    ``log LSI = log involved - log uninvolved``, each leg with the same independent week-to-week
    noise: the log LSI's week-to-week difference has twice one leg's variance, so its MDC95 is
    ``sqrt(2)`` times the metric's relative MDC95 (first order in the relative SEM).
    """
    return math.sqrt(2.0) * relative_mdc95 * lsi_pct
