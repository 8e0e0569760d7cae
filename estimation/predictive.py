"""How well a fit predicts what it was not fitted on: leave-one-group-out predictions and prediction intervals.

The calibration (:mod:`estimation.calibrate`) fits its peak model on other patients' plates and
states a 95 % interval for a new patient's peak. The fit's own residuals understate that error by
what its coefficients absorb, and a small sample's quantiles hold one more draw less often than
their level says; :func:`leave_one_group_out` and :func:`prediction_interval` are the remedies.
:func:`weighted_lstsq` is the fit itself, weighted so that the peak is unbiased in ratio.
"""

from __future__ import annotations

import numpy as np
from scipy import stats


def leave_one_group_out(
    features: np.ndarray, target: np.ndarray, groups: np.ndarray, *, weights: np.ndarray | None = None
) -> np.ndarray:
    """Each row's target as predicted by least squares on the rows of the other groups alone.

    Leave-one-group-out cross-validation (Stone 1974), by group rather than by row where a group's
    rows share a cause (a patient's trials share a body and a technique).

    Parameters
    ----------
    features : ndarray, shape (n, p)
        The design matrix.
    target : ndarray, shape (n,)
        What the least squares fits.
    groups : ndarray, shape (n,)
        Each row's group label.
    weights : ndarray, shape (n,), optional
        Positive weights of the rows in the least squares (:func:`weighted_lstsq`); equal if omitted.

    Returns
    -------
    ndarray, shape (n,)
        The predictions; ``nan`` for a group whose absence leaves fewer rows than coefficients.
    """
    features, target, groups = np.asarray(features, dtype=float), np.asarray(target, dtype=float), np.asarray(groups)
    if features.ndim != 2 or target.shape != (features.shape[0],) or groups.shape != target.shape:
        raise ValueError(f"features {features.shape}, target {target.shape} and groups {groups.shape} must agree")
    weights = np.ones(target.shape) if weights is None else np.asarray(weights, dtype=float)
    predicted = np.full(target.shape, np.nan)
    for group in np.unique(groups):
        own = groups == group
        if np.count_nonzero(~own) >= features.shape[1]:
            coefficients = weighted_lstsq(features[~own], target[~own], weights[~own])
            predicted[own] = features[own] @ coefficients
    return predicted


def weighted_lstsq(features: np.ndarray, target: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The coefficients that minimise ``sum(weights * (features @ b - target)^2)``.

    Parameters
    ----------
    features : ndarray, shape (n, p)
    target : ndarray, shape (n,)
    weights : ndarray, shape (n,)
        Positive; the rows are scaled by their square roots and solved by :func:`numpy.linalg.lstsq`.

    Returns
    -------
    ndarray, shape (p,)
    """
    features, target, weights = (np.asarray(a, dtype=float) for a in (features, target, weights))
    if weights.shape != target.shape or not np.all(weights > 0):
        raise ValueError(f"weights {weights.shape} must be positive, one per row of target {target.shape}")
    root = np.sqrt(weights)
    return np.linalg.lstsq(features * root[:, None], target * root)[0]


def prediction_interval(sample: np.ndarray, *, level: float = 0.95) -> tuple[float, float]:
    """The interval that holds one more draw of a normal population with probability ``level``.

    ``mean +- t s sqrt(1 + 1/n)``, with ``t`` Student's quantile on ``n - 1`` degrees of freedom
    (e.g. Geisser 1993, *Predictive Inference*, ch. 2): exact for normal samples of any size, where
    the sample's own quantiles hold a new draw less often the fewer they are (about ``(n - 1) /
    (n + 1)`` for the extremes of ``n``).
    """
    sample = np.asarray(sample, dtype=float)
    if sample.ndim != 1 or sample.size < 2 or not np.all(np.isfinite(sample)):
        raise ValueError(f"prediction_interval needs at least 2 finite values in one dimension, got {sample.shape}")
    half = stats.t.ppf(0.5 + level / 2, sample.size - 1) * sample.std(ddof=1) * np.sqrt(1 + 1 / sample.size)
    return float(sample.mean() - half), float(sample.mean() + half)
