"""Penalised B-spline (P-spline) fits on a sparse basis: the GCV penalty, Tukey reweighting, local penalty weights.

The implementation behind :func:`estimation.smoothing.spline_track`, which builds the basis and
reads the fits out as a :class:`~estimation.smoothing.Track`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve, eigh
from scipy.ndimage import uniform_filter1d
from scipy.optimize import minimize_scalar
from scipy.sparse import csr_array
from scipy.stats import median_abs_deviation

from .robust import tukey_weights

#: Inflation of the effective degrees of freedom in GCV (Kim & Gu, *JRSS B* 66, 2004; mgcv's
#: ``gamma``). Plain GCV (1.0) has a spurious minimum at near-interpolation: it took it on one
#: trial of the seed-7 demo cohort (penalty 3e-8, the track bent by metres through a lost-track
#: gap). 1.2 removes it and, on the seed-1 and seed-7 small cohorts, beats 1.0, 1.4 and 1.8.
GCV_GAMMA = 1.2


def gcv_solve(
    basis: csr_array, y: np.ndarray, w: np.ndarray, penalty: np.ndarray, gram: np.ndarray
) -> tuple[np.ndarray, float, float]:
    """Coefficients at the GCV-optimal penalty, by one generalised eigendecomposition.

    ``gram`` is ``A = B^T W B`` (:func:`weighted_gram`). With ``P v = mu A v`` (``V^T A V = I``),
    the fit at any ``lam`` is ``B V s p`` with ``p = V^T B^T W y`` and ``s = (I + lam mu)^-1``, the
    hat matrix's trace is ``sum s``, and the weighted residual sum of squares
    ``y^T W y - sum (2 s - s^2) p^2``, so each GCV score costs a few operations on vectors of the
    basis' size. The GCV curve can have several minima: a grid of one point per decade over
    ``1e-8 .. 1e4`` finds the lowest, and ``scipy.optimize.minimize_scalar`` refines ``log10 lam``
    within a decade of it.
    """
    mu, vectors = eigh(penalty, _ridged(gram))
    mu = np.clip(mu, 0.0, None)
    projected = vectors.T @ (basis.T @ (w * y))
    energy, squares = float(np.sum(w * y**2)), projected**2
    n = y.size

    def score(log_lam: float) -> float:
        shrink = 1.0 / (1.0 + 10.0**log_lam * mu)
        dof = GCV_GAMMA * float(np.sum(shrink))
        if dof >= n - 1:
            return np.inf
        residual = max(energy - float(np.sum((2.0 - shrink) * shrink * squares)), 0.0)
        return n * residual / (n - dof) ** 2

    grid = np.arange(-8.0, 4.5, 1.0)
    scores = [score(v) for v in grid]
    start = float(grid[int(np.argmin(scores))])
    found = minimize_scalar(score, bounds=(max(start - 1.0, -8.0), min(start + 1.0, 4.0)), method="bounded")
    log_lam = float(found.x) if found.fun <= min(scores) else start
    lam = 10.0**log_lam
    dof = float(np.sum(1.0 / (1.0 + lam * mu)))
    return vectors @ (projected / (1.0 + lam * mu)), lam, dof


@dataclass(frozen=True)
class PSplineFit:
    """A P-spline fit: coefficients, penalty, degrees of freedom, residual scale, normal factor."""

    coefficients: np.ndarray
    lam: float
    dof: float
    scale: float
    factor: tuple


def gcv_fit(basis: csr_array, y: np.ndarray, w: np.ndarray, penalty: np.ndarray) -> PSplineFit:
    """The GCV fit under ``penalty`` (:func:`gcv_solve`), its residuals' robust scale and normal factor.

    One Gram matrix serves the GCV search and the normal factor at the chosen penalty.
    """
    gram = weighted_gram(basis, w)
    coefficients, lam, dof = gcv_solve(basis, y, w, penalty, gram)
    scale = median_abs_deviation((y - basis @ coefficients) * np.sqrt(w), scale="normal") + 1e-12
    return PSplineFit(coefficients, lam, dof, scale, cho_factor(_ridged(gram + lam * penalty)))


def reweighted(
    basis: csr_array, y: np.ndarray, w: np.ndarray, penalty: np.ndarray, fit: PSplineFit, rounds: int
) -> PSplineFit:
    """``fit`` after ``rounds`` of Tukey-biweight reweighting at its penalty."""
    coefficients, scale, factor = fit.coefficients, fit.scale, fit.factor
    for _ in range(rounds):
        standardised = (y - basis @ coefficients) * np.sqrt(w)
        scale = median_abs_deviation(standardised, scale="normal") + 1e-12
        robust = w * tukey_weights(standardised / scale)
        factor = normal_factor(basis, robust, fit.lam * penalty)
        coefficients = cho_solve(factor, basis.T @ (robust * y))
    return PSplineFit(coefficients, fit.lam, fit.dof, scale, factor)


def local_penalty_weights(fit: PSplineFit, difference: np.ndarray, *, width: int) -> np.ndarray:
    """Relative penalty weights of each penalised difference, from its local variance under ``fit``.

    The P-spline is the posterior mean under a prior in which each difference ``d_j = (D c)_j`` of
    the coefficients is ``N(0, sigma^2 / lam)``: one variance for the whole recording, too small for
    a slammed return and too large for a pause. Giving each difference its own variance ``tau_j^2``,
    the EM update is its posterior second moment, ``E[d_j^2 | y] = (D c)_j^2 + sigma^2 (D F^-1 D^T)_jj``
    (Dempster, Laird & Rubin 1977; ``F`` the normal matrix of ``fit``). Those are smoothed by a running
    mean over ``width`` differences: spatially adaptive smoothers take the variance as a smooth
    function of time (Ruppert & Carroll 2000; Krivobokova, Crainiceanu & Kauermann 2008 smooth its
    logarithm, which read worse here: docs/methods.md).
    The weights are ``mean(tau^2) / tau_j^2``; GCV then chooses the overall penalty again.
    """
    spread = np.sum(difference.T * cho_solve(fit.factor, difference.T), axis=0)
    second_moment = (difference @ fit.coefficients) ** 2 + fit.scale**2 * spread
    local = uniform_filter1d(second_moment, width, mode="nearest")
    typical = float(np.mean(local))
    return typical / np.maximum(local, 1e-12 * typical)


def normal_factor(basis: csr_array, weights: np.ndarray, penalty: np.ndarray) -> tuple:
    """Cholesky factor of ``B^T W B + penalty``, with a trace-relative ridge of 1e-9 for rank safety."""
    return cho_factor(_ridged(weighted_gram(basis, weights) + penalty))


def _ridged(matrix: np.ndarray) -> np.ndarray:
    """``matrix`` plus a trace-relative ridge of 1e-9 on its diagonal, for rank safety (a new array)."""
    return matrix + 1e-9 * np.trace(matrix) / matrix.shape[0] * np.eye(matrix.shape[0])


def weighted_gram(basis: csr_array, weights: np.ndarray) -> np.ndarray:
    """``B^T W B`` of a sparse B-spline design matrix (four basis functions are non-zero at any time)."""
    return (basis.T @ (basis * weights[:, None])).toarray()
