"""Long recordings smoothed in overlapping blocks, so that their cost grows with their length.

:func:`~estimation.smoothing.spline_track` fits one P-spline to the whole recording. Its
generalised eigendecomposition and the acceleration's posterior variance are dense in the
spline's coefficients (one every 0.15 s), so its time grows with the cube of the recording's
length and its memory with the square (``docs/methods.md`` gives the figures). A cubic
B-spline's coefficients are pinned by the frames within a few knots of them, so a block of the
recording fitted on its own agrees with the whole fit away from the block's ends.
:func:`blockwise_spline_track` fits blocks of at most :data:`BLOCK_S` that overlap by
:data:`OVERLAP_S`, each with its own GCV penalty, and joins them with weights that sum to one:
each block's weight is 1 on its own part and falls linearly to 0 across the middle half of each
overlap, as weighted overlap-add joins short-time blocks (Crochiere, *IEEE Trans. ASSP* 28, 1980).
So no sample is read within a quarter of an overlap of a block's end, and no cut makes a step.
Recordings of at most :data:`BLOCK_S` are fitted whole, as before.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np

from .kinematics import MIN_FRAMES
from .smoothing import OUTPUT_STEP_S, PEAK_STEP_S, Track, spline_track, uniform_grid, zero_frames

__all__ = ["BLOCK_S", "OVERLAP_S", "block_spans", "blockwise_spline_track"]

#: Longest span (s) fitted as one spline. The bench's and the paper's 35-s tests stay whole; a
#: 60-s fit takes about half a second on one core.
BLOCK_S = 60.0
#: Overlap (s) of neighbouring blocks. Their weights cross over its middle half, so no sample is
#: read within 2.5 s (16 knots) of a block's end, where the ends' extra freedom (the acceleration's
#: variance there, shrunk by ``smoothing._edge_shrinkage``) lives (``tests/test_blockwise.py``).
OVERLAP_S = 10.0


def block_spans(
    start: float, end: float, *, origin: float, block_s: float = BLOCK_S, overlap_s: float = OVERLAP_S
) -> list[tuple[float, float]]:
    """Spans of equal length, at most about ``block_s``, that cover ``[start, end]`` and overlap by ``overlap_s``.

    Every span starts on the output grid from ``origin`` (rounded down to it), so that each
    block's grid is a run of the recording's.

    Raises
    ------
    ValueError
        If the overlap is not positive or not shorter than the block.
    """
    if not 0.0 < overlap_s < block_s:
        raise ValueError(f"overlap_s must lie strictly between 0 and block_s ({block_s}), got {overlap_s}")
    span = end - start
    if span <= block_s:
        return [(start, end)]
    count = math.ceil((span - overlap_s) / (block_s - overlap_s))
    length = (span + (count - 1) * overlap_s) / count
    starts = [
        origin + OUTPUT_STEP_S * math.floor((start + k * (length - overlap_s) - origin) / OUTPUT_STEP_S)
        for k in range(count)
    ]
    return [(a, a + length) for a in starts[:-1]] + [(starts[-1], end)]


def blockwise_spline_track(
    times: np.ndarray,
    position: np.ndarray,
    information: np.ndarray,
    *,
    window: tuple[float, float],
    zero_at: float | None = None,
    block_s: float = BLOCK_S,
    overlap_s: float = OVERLAP_S,
) -> Track:
    """:func:`~estimation.smoothing.spline_track`, fitted in overlapping blocks where the recording is long.

    Parameters
    ----------
    times, position, information : ndarray, shape (n,)
        As :func:`~estimation.smoothing.spline_track` takes them.
    window : (start, end)
        Output interval (camera clock).
    zero_at : float, optional
        As :func:`~estimation.smoothing.spline_track` reads it; in blocks the mean is read off the
        owning block's curve on its 10-ms grid, linearly interpolated (within 0.1 mm of the
        spline at the sled's accelerations).
    block_s, overlap_s : float
        Longest span fitted whole, and the overlap of neighbouring blocks.

    Returns
    -------
    Track
        On the output grids of ``window``: each sample from the block that owns it, or near a cut
        the two blocks' weighted mean; its ``standard_error_m`` the root mean square of the
        blocks', weighted by their frames.
    """
    usable = np.isfinite(position) & (information > 0)
    seen = times[usable]
    if not seen.size:
        return spline_track(times, position, information, window=window, zero_at=zero_at)
    start, end = min(seen[0], window[0]), max(seen[-1], window[1])
    if end - start <= block_s:
        return spline_track(times, position, information, window=window, zero_at=zero_at)
    spans = _with_frames(block_spans(start, end, origin=window[0], block_s=block_s, overlap_s=overlap_s), seen)
    cuts = np.array([(nxt[0] + prev[1]) / 2 for prev, nxt in itertools.pairwise(spans)])
    steps = OUTPUT_STEP_S, PEAK_STEP_S
    grids = [uniform_grid(*window, step) for step in steps]
    zero_times = None if zero_at is None else zero_frames(seen, zero_at)
    shares = [_shares(grid, cuts, overlap_s / 4) for grid in grids]
    wanted = {k for on_grid in shares for k, share in enumerate(on_grid) if share.any()}
    zero_owner = None if zero_times is None else int(np.searchsorted(cuts, zero_times[0], side="right"))
    blocks, frames = {}, {}
    for k in sorted(wanted | {zero_owner} - {None}):
        inside = (times >= spans[k][0]) & (times <= spans[k][1])
        blocks[k] = spline_track(times[inside], position[inside], information[inside], window=spans[k])
        frames[k] = int(np.sum(inside & usable))
    error = math.sqrt(sum(frames[k] * blocks[k].standard_error_m ** 2 for k in blocks) / sum(frames.values()))

    def stitched(level: str | None) -> Track:
        parts = {k: getattr(track, level) if level else track for k, track in blocks.items()}
        zero = 0.0
        if zero_owner is not None:
            twin = parts[zero_owner].fine
            zero = float(np.mean(np.interp(zero_times, twin.time_s, twin.displacement_m)))
        twins = {k: track.fine for k, track in parts.items()}
        main, fine = (
            _joined(grid, step, share, on, window[0], zero, error)
            for grid, step, share, on in zip(grids, steps, shares, (parts, twins), strict=True)
        )
        return replace(main, fine=fine)

    return replace(stitched(None), uniform=stitched("uniform"))


def _with_frames(spans: list[tuple[float, float]], seen: np.ndarray) -> list[tuple[float, float]]:
    """``spans``, each one with fewer than ``MIN_FRAMES`` usable frames merged into a neighbour."""
    spans = list(spans)
    while len(spans) > 1:
        counts = [int(np.sum((seen >= a) & (seen <= b))) for a, b in spans]
        short = next((k for k, count in enumerate(counts) if count < MIN_FRAMES), None)
        if short is None:
            break
        other = short + 1 if short + 1 < len(spans) else short - 1
        low, high = sorted((short, other))
        spans[low : high + 1] = [(spans[low][0], spans[high][1])]
    return spans


def _shares(grid: np.ndarray, cuts: np.ndarray, half_s: float) -> list[np.ndarray]:
    """Each block's weight at every sample of ``grid``.

    1 on the block's own part, falling linearly to 0 across ``half_s`` either side of each cut, so
    that the weights sum to 1 and no cut makes a step.
    """
    rising = [np.ones(grid.size), *(np.clip((grid - cut + half_s) / (2 * half_s), 0.0, 1.0) for cut in cuts)]
    rising.append(np.zeros(grid.size))
    return [rising[k] * (1.0 - rising[k + 1]) for k in range(cuts.size + 1)]


def _joined(
    grid: np.ndarray,
    step: float,
    shares: list[np.ndarray],
    tracks: dict[int, Track],
    origin: float,
    zero: float,
    error: float,
) -> Track:
    """One track on ``grid`` (``step`` apart from ``origin``): the blocks' samples weighted by their ``shares``.

    Positions are less ``zero``. Each block's grid starts on a point of this one, so its samples are read by index.
    """
    position, velocity, acceleration = (np.zeros(grid.size) for _ in range(3))
    for k, track in tracks.items():
        at = np.flatnonzero(shares[k])
        local = at - round((float(track.time_s[0]) - origin) / step)
        weight = shares[k][at]
        position[at] += weight * track.displacement_m[local]
        velocity[at] += weight * track.velocity_mps[local]
        acceleration[at] += weight * track.acceleration_mps2[local]
    position -= zero
    return Track(grid, position, position, velocity, acceleration, error)
