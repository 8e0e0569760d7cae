"""Whether an estimate reads a subject's change at full size: the within-series change slope and correlation.

A progress chart shows change, so a per-trial error says little by itself: an estimate that pulls
every week towards the subject's usual value can read each trial closer to the truth and every
change smaller. Here each series (one patient, leg and load over the weeks) is reduced to its
deviations from its own mean, on the log scale so that a change reads as a ratio, for the estimate
and for the truth alike. The least-squares slope of the estimate's deviations on the truth's is 1
when change is read at full size, below 1 when it is shrunk (regression dilution: Frost &
Thompson 2004, *J. R. Stat. Soc. A* 167) and above 1 when it is amplified; their correlation says
how much of the change is read above the noise. Removing each series' mean takes out what is
constant within it (a patient's bias, a machine's scale), which is what a calibration may correct
without touching change.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Hashable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats


@dataclass(frozen=True)
class ChangeAgreement:
    """How the estimate's within-series change follows the truth's."""

    #: Least-squares slope of the estimate's log deviations on the truth's (1: change at full size).
    slope: float
    #: Its 95 % confidence interval (Student's, on the pooled residuals).
    slope_interval: tuple[float, float]
    #: Pearson correlation of the two sets of deviations.
    correlation: float
    #: Series of at least ``min_tests`` tests, and the tests in them.
    series: int
    tests: int


#: RMS log deviation (dimensionless) below which a series does not change: the round-off of a log-mean
#: of equal values is about 1e-16, and a 1e-12 relative change is no measurement's.
NO_CHANGE_LOG = 1e-12


def change_agreement(
    estimated: Sequence[float],
    true: Sequence[float],
    series: Sequence[Hashable],
    *,
    min_tests: int = 3,
    level: float = 0.95,
) -> ChangeAgreement | None:
    """The within-series change slope and correlation of positive ``estimated`` against ``true`` values.

    Parameters
    ----------
    estimated, true : sequence of float, length n
        Paired positive values (a peak force, a count); non-finite or non-positive pairs are left out.
    series : sequence of hashable, length n
        Each pair's series, e.g. ``(patient, leg, load)``.
    min_tests : int
        Series with fewer usable pairs are left out (a series of two has one deviation, mirrored).
    level : float
        Confidence level of ``slope_interval``.

    Returns
    -------
    ChangeAgreement or None
        ``None`` when fewer than three degrees of freedom remain or the truth does not change.

    Notes
    -----
    With ``d_e`` and ``d_t`` the deviations pooled over ``k`` series and ``N`` tests, the slope is
    ``sum d_e d_t / sum d_t^2``; its standard error is the residual scale over ``sqrt(sum d_t^2)``
    on ``N - k - 1`` degrees of freedom (``k`` means were removed, one slope fitted).
    """
    estimated, true = np.asarray(estimated, dtype=float), np.asarray(true, dtype=float)
    if estimated.shape != true.shape or len(series) != estimated.size:
        raise ValueError(f"estimated {estimated.shape}, true {true.shape} and series ({len(series)}) must agree")
    kept = _series_rows(estimated, true, series, min_tests=min_tests)
    if not kept:
        return None
    d_e = np.concatenate([np.log(estimated[r]) - np.log(estimated[r]).mean() for r in kept])
    d_t = np.concatenate([np.log(true[r]) - np.log(true[r]).mean() for r in kept])
    freedom = d_t.size - len(kept) - 1
    spread = float(d_t @ d_t)
    if freedom < 3 or spread <= NO_CHANGE_LOG**2 * d_t.size:
        return None
    slope = float(d_e @ d_t) / spread
    residual = d_e - slope * d_t
    error = float(np.sqrt(residual @ residual / freedom / spread))
    half = float(stats.t.ppf(0.5 + level / 2, freedom)) * error
    moves = float(d_e @ d_e) > NO_CHANGE_LOG**2 * d_e.size
    correlation = float(np.corrcoef(d_e, d_t)[0, 1]) if moves else 0.0
    return ChangeAgreement(slope, (slope - half, slope + half), correlation, len(kept), int(d_t.size))


def _series_rows(
    estimated: np.ndarray, true: np.ndarray, series: Sequence[Hashable], *, min_tests: int
) -> list[np.ndarray]:
    """The indices of each series' usable pairs (both finite and positive), for series of ``min_tests`` or more."""
    usable = np.isfinite(estimated) & np.isfinite(true) & (estimated > 0) & (true > 0)
    groups: dict[Hashable, list[int]] = defaultdict(list)
    for index, key in enumerate(series):
        if usable[index]:
            groups[key].append(index)
    return [np.array(rows) for rows in groups.values() if len(rows) >= min_tests]
