"""Resampling the irregular camera track and estimating its derivatives.

* :func:`moving_average_track` - for the ``paper`` method: linear resampling onto a
  uniform grid at the mean frame rate, a centred moving average, and central
  differences. The paper smooths the displacement before counting repetitions and
  differentiates it for force (sec. III-D, III-E) without naming a smoother; this is the
  plainest reading, documented in ``docs/methods.md``.
* :func:`spline_track` - for the ``default`` method: a penalised cubic B-spline
  (P-spline, Eilers & Marx 1996) with the penalty chosen by generalised
  cross-validation (Craven & Wahba, *Numer. Math.* 31, 1979), weighted by each frame's
  Fisher information and made robust by Tukey-biweight reweighting, its penalty then made
  to follow the motion by empirical-Bayes local variances (the fits themselves are in
  ``estimation/_pspline.py``). Velocity and acceleration are the spline's own derivatives, so
  no finite difference amplifies the noise. (``scipy.interpolate.make_smoothing_spline`` does the same for a cubic
  smoothing spline, but its GCV search costs about 180 ms per 35-s trial here against
  the 50-ms budget; one generalised eigendecomposition gives the whole GCV curve.)
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.interpolate import BSpline
from scipy.linalg import cho_solve
from scipy.ndimage import uniform_filter1d
from scipy.sparse import csr_array

from ._pspline import PSplineFit, gcv_fit, local_penalty_weights, reweighted


@dataclass(frozen=True)
class Track:
    """A displacement track on a uniform time grid with its derivatives."""

    time_s: np.ndarray
    displacement_m: np.ndarray
    smoothed_m: np.ndarray
    velocity_mps: np.ndarray
    acceleration_mps2: np.ndarray
    #: Typical standard error of the smoothed position (m): the residual scale times the root of
    #: the average leverage, ``sigma sqrt(dof / n)``; 0 where the smoother gives none.
    standard_error_m: float = 0.0
    #: The same frames smoothed under one penalty over the whole window, where the track's penalty
    #: adapts locally (:func:`spline_track`): the peak model reads both (:mod:`estimation.calibrate`).
    uniform: Track | None = None
    #: The same curve on a grid of :data:`PEAK_STEP_S`, where a spline gives one: the peak is read
    #: there (:mod:`estimation.calibrate`), since the output grid would miss the top of a short push.
    fine: Track | None = None

    def corrected(self, *, lag_s: float = 0.0, lead_s: float = 0.0, gain: float = 1.0) -> Track:
        """The track advanced by ``lag_s``, led by ``lead_s`` and scaled by ``gain``, in that order.

        Advancing reads each series at ``t + lag_s`` (held at its ends): the inverse of a pure
        delay. Leading adds ``lead_s`` times each series' derivative (``x + lead_s x'``): the
        exact inverse of a first-order lag of that time constant, whose output ``y`` obeys
        ``y + lead_s y' = x``. The acceleration's derivative is taken by central differences
        on the grid. The standard error is scaled by the gain only; the ``uniform`` track is
        corrected alike.
        """
        if lag_s == 0.0 and lead_s == 0.0 and gain == 1.0:
            return self
        t = self.time_s

        def moved(values: np.ndarray) -> np.ndarray:
            return np.interp(t + lag_s, t, values) if lag_s else values

        x, v, a = moved(self.smoothed_m), moved(self.velocity_mps), moved(self.acceleration_mps2)
        raw = moved(self.displacement_m)
        if lead_s:
            jerk = np.gradient(a, t) if t.size > 1 else np.zeros_like(a)
            x, raw, v, a = x + lead_s * v, raw + lead_s * v, v + lead_s * a, a + lead_s * jerk
        twins = (
            twin.corrected(lag_s=lag_s, lead_s=lead_s, gain=gain) if twin is not None else None
            for twin in (self.uniform, self.fine)
        )
        return Track(t, gain * raw, gain * x, gain * v, gain * a, gain * self.standard_error_m, *twins)


def uniform_grid(start: float, end: float, step: float) -> np.ndarray:
    """Times ``start, start + step, ...`` not beyond ``end`` (inclusive within 1e-9 s)."""
    count = int(np.floor((end - start) / step + 1e-9)) + 1
    return start + step * np.arange(max(count, 1))


def moving_average_track(
    times: np.ndarray, displacement: np.ndarray, *, window: tuple[float, float], smoothing_s: float = 0.4
) -> Track:
    """The ``paper`` method's resampling, smoothing and differentiation.

    Parameters
    ----------
    times, displacement : ndarray, shape (n,)
        Frame times and the per-frame displacement (``nan`` for unusable frames).
    window : (start, end)
        Output interval (camera clock).
    smoothing_s : float
        Width of the centred moving average, rounded to an odd number (at least 3) of samples.
    """
    ok = np.isfinite(displacement)
    t, x = times[ok], displacement[ok]
    step = float(np.mean(np.diff(t)))
    grid = uniform_grid(window[0], window[1], step)
    raw = np.interp(grid, t, x)
    width = max(3, round(smoothing_s / step) | 1)
    smoothed = uniform_filter1d(raw, width, mode="nearest")
    velocity = np.gradient(smoothed, step)
    return Track(grid, raw, smoothed, velocity, np.gradient(velocity, step))


#: Rounds of the locally adaptive penalty after the uniform one
#: (:func:`~estimation._pspline.local_penalty_weights`). On the tuning family's 505-test cohort at
#: 8 Hz, one, two and three rounds all read 94.33 % force accuracy; the calibrated peak's
#: correlation 0.823, 0.847 and 0.848 (docs/methods.md).
ADAPTIVE_ROUNDS = 2
#: Width (s) of the running mean that smooths the local variances of the penalised differences: one
#: variance per difference overfits, and a push, a return or a pause lasts about a second. Chosen on
#: the tuning family among 0.6, 1, 1.4 and 1.8 s (force 94.16, 94.33, 94.34, 94.32 % with one round).
ADAPTIVE_WINDOW_S = 1.0
#: Spacing of the spline's knots in frame intervals (the median interval between usable frames):
#: a knot per 1.2 frames lets the spline draw whatever the frames hold, at any frame rate, and the
#: GCV penalty, not the knots, decides the smoothness (Eilers & Marx 1996). At 8 Hz it is the
#: 0.15 s chosen on the tuning family (docs/methods.md, the smoother).
KNOTS_PER_FRAME = 1.2
#: Closest spacing (s) of the knots, whatever the frame rate: the force's fastest feature, a slammed
#: catch, lasts about 0.3 s, and knots 0.04 s apart (1.2 frames at 30 Hz) put seven spans on it.
#: Closer knots draw nothing more and cost the cube of their number per block: at 60 Hz, 0.02-s
#: knots took a 5-minute trial 204 s on one core (docs/experiments.md).
FINEST_KNOT_S = 0.04
#: Step (s) of the grid on which :func:`spline_track` also evaluates its curve for the peak. On the
#: 0.05-s output grid the calibrated peak read 7.43 % off the truth on the tuning family's 505-test
#: cohort at 8 Hz (correlation 0.862), on this grid 6.99 % (0.888); at 30 Hz 7.05 % (0.894) against
#: 6.85 % (0.905); held out, 8.7 % both at 8 Hz and 8.4 against 8.6 % at 30 Hz (docs/methods.md).
#: The output grid stays: the force series do not change.
PEAK_STEP_S = 0.01
#: Step (s) of :func:`spline_track`'s output grid, on which the force series is read and scored.
OUTPUT_STEP_S = 0.05


def spline_track(
    times: np.ndarray,
    position: np.ndarray,
    information: np.ndarray,
    *,
    window: tuple[float, float],
    step_s: float = OUTPUT_STEP_S,
    peak_step_s: float = PEAK_STEP_S,
    knot_spacing_s: float | None = None,
    penalty_order: int = 3,
    robust_rounds: int = 2,
    adaptive_rounds: int = ADAPTIVE_ROUNDS,
    zero_at: float | None = None,
) -> Track:
    """Robust, locally adaptive penalised-spline (P-spline) smoothing of an irregularly sampled track.

    Cubic B-splines on knots every ``knot_spacing_s`` with a difference penalty of order
    ``penalty_order`` on their coefficients (Eilers & Marx, *Statist. Sci.* 11, 1996),
    the penalty chosen by generalised cross-validation (Craven & Wahba, 1979) with the
    degrees of freedom inflated by :data:`~estimation._pspline.GCV_GAMMA`, frames
    weighted by their Fisher information, then Tukey-biweight reweighting at that penalty.
    A third-order penalty leaves constant acceleration unpenalised, so the second
    derivative (force) is not flattened towards zero. The same freedom lets the acceleration
    wander near the ends, where few frames pin the curve: there it is shrunk towards zero by
    :func:`_edge_shrinkage`. That fit is the ``uniform`` track; ``adaptive_rounds`` of
    :func:`~estimation._pspline.local_penalty_weights` on the GCV fits before reweighting then
    let the penalty follow the motion (light through a slam, heavy through a pause), and the
    last, reweighted, is the track.

    Parameters
    ----------
    times, position : ndarray, shape (n,)
        Frame times and positions (``nan`` for unusable frames).
    information : ndarray, shape (n,)
        Relative inverse variance of each position.
    window : (start, end)
        Output interval (camera clock).
    step_s : float
        Output grid step.
    knot_spacing_s : float, optional
        Spacing of the knots (s); by default :func:`knot_spacing` of the usable frames.
    peak_step_s : float
        Step of the ``fine`` twin's grid, on which the peak is read.
    robust_rounds : int
        Tukey reweighting rounds after the last GCV fit of each track.
    adaptive_rounds : int
        Rounds of the locally adaptive penalty (0: the uniform penalty only).
    zero_at : float, optional
        Start of the recording: the mean smoothed position at the frames of the half second from
        it (at the first usable frame if there are none) becomes displacement 0.

    Returns
    -------
    Track
        ``displacement_m`` and ``smoothed_m`` are both the spline (it is the estimate);
        ``standard_error_m`` its typical standard error; ``acceleration_mps2`` the spline's
        second derivative after :func:`_edge_shrinkage`; ``uniform`` the same under one penalty;
        each has its ``fine`` twin on the grid of ``peak_step_s``.
    """
    ok = np.isfinite(position) & (information > 0)
    t, y = times[ok], position[ok]
    w = information[ok] / np.mean(information[ok])
    lo, hi = min(t[0], window[0]), max(t[-1], window[1])
    knot_spacing_s = knot_spacing(t) if knot_spacing_s is None else knot_spacing_s
    inner = np.linspace(lo, hi, max(int(np.ceil((hi - lo) / knot_spacing_s)), 1) + 1)
    knots = np.concatenate([[lo] * 3, inner, [hi] * 3])
    basis = BSpline.design_matrix(t, knots, 3)
    difference = np.diff(np.eye(basis.shape[1]), n=penalty_order, axis=0)
    penalty = difference.T @ difference
    fit = gcv_fit(basis, y, w, penalty)
    grid = uniform_grid(window[0], window[1], step_s)
    # The protocol starts at rest: the first half second's mean is steadier than the
    # spline's end point (2.2 % vs 1.5 % of the range in offset on the synthetic cohort). It is
    # read at that half second's frames: where the frames resume only after a gap, the spline
    # between them is unsupported (a held-out trial that lost 1.5 s of frames read 0.35 m at rest).
    zero_times = None if zero_at is None else zero_frames(t, zero_at)
    fine = uniform_grid(window[0], window[1], peak_step_s)
    grids = ((grid, _curvature_design(knots, grid)), (fine, _curvature_design(knots, fine)))
    uniform = _track(knots, reweighted(basis, y, w, penalty, fit, robust_rounds), zero_times, y.size, grids)
    if not adaptive_rounds:
        return uniform
    width = max(1, round(ADAPTIVE_WINDOW_S / knot_spacing_s))
    for _ in range(adaptive_rounds):
        weights = local_penalty_weights(fit, difference, width=width)
        penalty = difference.T @ (weights[:, None] * difference)
        fit = gcv_fit(basis, y, w, penalty)
    adaptive = _track(knots, reweighted(basis, y, w, penalty, fit, robust_rounds), zero_times, y.size, grids)
    return replace(adaptive, uniform=uniform)


def knot_spacing(times: np.ndarray) -> float:
    """The knot spacing (s) for frames at ``times``: :data:`KNOTS_PER_FRAME` median frame intervals.

    The median, not the mean, so that bursts of dropped frames do not coarsen the spline where
    frames are present; never closer than :data:`FINEST_KNOT_S`.
    """
    intervals = np.diff(np.asarray(times, dtype=float))
    intervals = intervals[intervals > 0]
    if intervals.size == 0:
        raise ValueError("knot_spacing needs at least two distinct frame times")
    return max(KNOTS_PER_FRAME * float(np.median(intervals)), FINEST_KNOT_S)


def zero_frames(times: np.ndarray, zero_at: float) -> np.ndarray:
    """The usable frames' ``times`` of the half second from ``zero_at``, or the first one if there are none."""
    starting = times[(times >= zero_at) & (times <= zero_at + 0.5)]
    return starting if starting.size else times[:1]


def _curvature_design(knots: np.ndarray, grid: np.ndarray) -> csr_array:
    """Each cubic basis function's second derivative at the grid, ``(grid, coefficients)``.

    Those second derivatives are linear B-splines, four of them non-zero at any time: a sparse
    design matrix, the same for every fit on these knots.
    """
    count = knots.size - 4
    curvature = BSpline(knots, np.eye(count), 3).derivative(2)
    linear = curvature.t.size - curvature.k - 1
    return BSpline.design_matrix(grid, curvature.t, curvature.k, extrapolate=True) @ csr_array(curvature.c[:linear])


def _track(
    knots: np.ndarray,
    fit: PSplineFit,
    zero_times: np.ndarray | None,
    frames: int,
    grids: tuple[tuple[np.ndarray, csr_array], tuple[np.ndarray, csr_array]],
) -> Track:
    """The fit on the output grid and its ``fine`` twin: position from its zero, derivatives, the ends shrunk.

    ``grids`` holds the output grid and the fine twin's, each beside :func:`_curvature_design` of the
    knots there.
    """
    spline = BSpline(knots, fit.coefficients, 3, extrapolate=True)
    zero = float(np.mean(spline(zero_times))) if zero_times is not None else 0.0
    error = float(fit.scale * np.sqrt(fit.dof / frames))
    # The acceleration's posterior variance: the coefficients' covariance scale^2 (B^T W B + lam P)^-1
    # (Wahba 1983) read through each basis function's second derivative at the grid.
    covariance = cho_solve(fit.factor, np.eye(fit.coefficients.size))

    def on(grid: np.ndarray, second: csr_array) -> Track:
        value = spline(grid) - zero
        variance = fit.scale**2 * np.asarray(second.multiply(second @ covariance).sum(axis=1)).ravel()
        acceleration = _edge_shrinkage(spline.derivative(2)(grid), variance)
        return Track(grid, value, value, spline.derivative(1)(grid), acceleration, error)

    (grid, second), (fine_grid, fine_second) = grids
    return replace(on(grid, second), fine=on(fine_grid, fine_second))


def _edge_shrinkage(acceleration: np.ndarray, variance: np.ndarray) -> np.ndarray:
    """The acceleration shrunk towards zero where its posterior variance exceeds the window's median.

    Near the ends of the recording a few frames pin the spline, and the third-order penalty
    leaves the acceleration's level free, so the estimate's variance ``v(t)`` there is several
    times its median ``m`` over the window. A sled that stays on its rail accelerates about zero
    on average; with ``S`` the acceleration's variance over the window less ``m``, each sample is
    weighted by ``(S + m) / (S + v(t))`` (at most 1): the Wiener weight of a zero-mean signal against
    the variance the estimate has beyond the typical sample (Wiener 1949; the empirical-Bayes
    reading of James & Stein 1961). Where ``v(t) <= m`` nothing changes. On the tuning family's
    505-test cohort at 8 Hz the first and last 0.5 s held 12 % of the force's squared error in
    3 % of its samples; the shrinkage raised force accuracy from 93.62 to 93.98 % there and from
    92.53 to 92.77 % on the held-out family (``docs/methods.md``).
    """
    typical = float(np.median(variance))
    signal = max(float(np.mean(acceleration**2)) - typical, 0.0)
    if signal + typical <= 0.0:
        return acceleration
    return acceleration * np.minimum(1.0, (signal + typical) / (signal + variance))
