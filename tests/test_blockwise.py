"""Long recordings smoothed in overlapping blocks (`estimation/blockwise.py`)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from numpy.testing import assert_allclose

from estimation.blockwise import BLOCK_S, OVERLAP_S, block_spans, blockwise_spline_track
from estimation.methods import default
from estimation.pipeline import run_trial
from estimation.smoothing import OUTPUT_STEP_S, spline_track
from estimation.tools.cli import main as cli_main
from estimation.tools.truth import Truth, _against_truth
from synth.cohort import CohortSpec, generate_cohort


def _sled(t: np.ndarray) -> np.ndarray:
    """A set of 2.7-s repetitions whose range swells and shrinks, from rest at 0."""
    return 0.15 * (1 - np.cos(2 * np.pi * t / 2.7)) * (1 + 0.2 * np.sin(t / 13))


def _sled_acceleration(t: np.ndarray) -> np.ndarray:
    w, s = 2 * np.pi / 2.7, 1 / 13
    f, df, ddf = 0.15 * (1 - np.cos(w * t)), 0.15 * w * np.sin(w * t), 0.15 * w**2 * np.cos(w * t)
    g, dg, ddg = 1 + 0.2 * np.sin(s * t), 0.2 * s * np.cos(s * t), -0.2 * s**2 * np.sin(s * t)
    return ddf * g + 2 * df * dg + f * ddg


def _frames(duration_s: float, hz: float, *, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Jittered frame times and 6 mm of white noise on the sled (the held-out track's typical noise)."""
    rng = np.random.default_rng(seed)
    times = np.sort(np.arange(0.0, duration_s, 1.0 / hz) + rng.normal(0, 0.003, int(duration_s * hz)))
    return times, _sled(times) + rng.normal(0, 0.006, times.size)


class TestBlockSpans:
    def test_it_keeps_a_short_recording_whole(self):
        assert block_spans(0.0, BLOCK_S, origin=0.0) == [(0.0, BLOCK_S)]

    def test_it_covers_a_long_recording_with_overlapping_blocks_on_the_grid(self):
        spans = block_spans(-0.37, 611.2, origin=0.0)
        assert spans[0][0] <= -0.37 and spans[-1][1] == 611.2
        for (start, end), (following, _) in itertools.pairwise(spans):
            # Each start is rounded down to the output grid, so lengths and overlaps move by a step at most.
            assert end - start <= BLOCK_S + OUTPUT_STEP_S
            assert OVERLAP_S - OUTPUT_STEP_S <= end - following <= OVERLAP_S + OUTPUT_STEP_S
        starts = np.array([start for start, _ in spans]) / OUTPUT_STEP_S
        assert_allclose(starts, np.round(starts), atol=1e-9)

    def test_it_refuses_an_overlap_as_long_as_the_block(self):
        with pytest.raises(ValueError, match="overlap_s must lie strictly between 0 and block_s"):
            block_spans(0.0, 200.0, origin=0.0, block_s=30.0, overlap_s=30.0)


class TestBlockwiseSplineTrack:
    def test_it_fits_a_recording_of_one_block_as_the_whole_spline_does(self):
        times, position = _frames(35.0, 8.0, seed=3)
        kwargs = {"window": (0.0, 35.0), "zero_at": 0.0}
        whole = spline_track(times, position, np.ones_like(times), **kwargs)
        blocks = blockwise_spline_track(times, position, np.ones_like(times), **kwargs)
        for series in ("displacement_m", "velocity_mps", "acceleration_mps2"):
            assert np.array_equal(getattr(whole, series), getattr(blocks, series))
            assert np.array_equal(getattr(whole.uniform.fine, series), getattr(blocks.uniform.fine, series))

    @pytest.mark.parametrize("hz", [8.0, 30.0])
    def test_it_follows_the_sled_as_closely_as_the_whole_fit(self, hz):
        times, position = _frames(150.0, hz, seed=11)
        kwargs = {"window": (0.0, 149.0), "zero_at": 0.0}
        whole = spline_track(times, position, np.ones_like(times), **kwargs)
        blocks = blockwise_spline_track(times, position, np.ones_like(times), **kwargs)
        assert np.array_equal(whole.time_s, blocks.time_s) and np.array_equal(whole.fine.time_s, blocks.fine.time_s)
        truth = _sled(blocks.time_s) - np.mean(_sled(times[times <= 0.5]))  # the track's zero, on the true sled
        truth_acceleration = _sled_acceleration(blocks.time_s)
        for track in (blocks, blocks.uniform):
            assert np.all(np.isfinite(track.acceleration_mps2)) and np.all(np.isfinite(track.fine.displacement_m))
        # Each block chooses its own penalty, so the two agree within the estimator's own spread, not to
        # rounding: 10 % more error against the truth than the whole fit at most (a few per cent measured).
        for mine, reference in ((blocks, whole), (blocks.uniform, whole.uniform)):
            error = np.sqrt(np.mean((mine.acceleration_mps2 - truth_acceleration) ** 2))
            assert error <= 1.10 * np.sqrt(np.mean((reference.acceleration_mps2 - truth_acceleration) ** 2))
        position_error = np.sqrt(np.mean((blocks.displacement_m - truth) ** 2))
        assert position_error <= 1.10 * np.sqrt(np.mean((whole.displacement_m - truth) ** 2))
        # Both read the zero at the first half second's frames (0.1 mm: the 10-ms grid's interpolation).
        assert_allclose(blocks.displacement_m[:10], whole.displacement_m[:10], atol=2 * whole.standard_error_m)
        assert_allclose(blocks.standard_error_m, whole.standard_error_m, rtol=0.1)

    def test_it_bridges_a_block_without_frames(self):
        times, position = _frames(200.0, 8.0, seed=5)
        keep = (times < 60.0) | (times > 135.0)
        blocks = blockwise_spline_track(times[keep], position[keep], np.ones(keep.sum()), window=(0.0, 199.0))
        assert np.all(np.isfinite(blocks.displacement_m)) and np.all(np.isfinite(blocks.acceleration_mps2))
        seen = (blocks.time_s < 55.0) | (blocks.time_s > 140.0)
        # Away from the gap, the sled is followed to within its noise (6 mm a frame, 1-2 mm after smoothing).
        offset = np.median(blocks.displacement_m[seen] - _sled(blocks.time_s[seen]))
        assert np.sqrt(np.mean((blocks.displacement_m[seen] - _sled(blocks.time_s[seen]) - offset) ** 2)) < 0.004


@pytest.fixture(scope="module")
def long_trials(tmp_path_factory):
    """One held-out patient's four 130-s trials at 8 Hz (the generator's set goes on and tires over them)."""
    folder = tmp_path_factory.mktemp("long")
    spec = CohortSpec(aclr_patients=1, control_patients=0, weeks=1, camera_hz=8.0, target_tests=None, duration_s=130.0)
    generate_cohort(folder, seed=17, spec=spec, family="held_out")
    return folder, Truth.read(folder)


def test_it_estimates_a_long_trial_as_well_as_the_whole_fit(long_trials, monkeypatch):
    folder, truth = long_trials
    errors = {}
    for name in ("blocks", "whole"):
        if name == "whole":
            monkeypatch.setattr(default, "blockwise_spline_track", spline_track)
        for path in truth.document["trials"]:
            result = run_trial(folder / path)
            errors[name, path] = _against_truth(result, truth.series(path), (0.0, 130.0))
    for path in truth.document["trials"]:
        (blocks_x, blocks_f), (whole_x, whole_f) = errors["blocks", path], errors["whole", path]
        # Half a point of NRMSE: the blocks' own penalties moved these trials' figures by 0.03 points at most
        # (uncalibrated displacement 7.5-12.8 %, force 4.2-5.5 %), and 150-s cohorts' by hundredths.
        assert blocks_x <= whole_x + 0.005 and blocks_f <= whole_f + 0.005, (path, errors)


def test_it_benchmarks_a_trial_by_its_length(capsys):
    assert cli_main(["bench-long", "--duration-s", "35", "--camera-hz", "8"]) == 0
    row = capsys.readouterr().out.strip().splitlines()[-1].split()
    duration, cpu_s, peak_mb, displacement, force = row
    assert duration == "35" and float(cpu_s) > 0 and float(peak_mb) > 0
    # A held-out 35-s trial reads 5-8 % displacement and force NRMSE uncalibrated; 20 % would be a broken run.
    assert 0 < float(displacement.rstrip("%")) < 20 and 0 < float(force.rstrip("%")) < 20
