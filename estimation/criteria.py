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
