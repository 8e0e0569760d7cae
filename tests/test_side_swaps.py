"""Frames a pose detector labelled mirror-wise: found off the working foot, checked by the knees, swapped back."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from estimation import estimate_kinematics, load_bundle, run_trial
from estimation.io.tables import JOINT_INDEX
from estimation.methods import default
from estimation.side_swaps import SIDE_PAIRS, mirrored_frames, with_sides_restored
from estimation.tools.truth import Truth
from synth import CohortSpec, generate_cohort
from tests.relabel import other_side, relabelled_copy, track_error

TIMES = np.arange(0.0, 30.0, 0.125)
MIRRORED = np.zeros(TIMES.size, dtype=bool)
MIRRORED[40:46] = MIRRORED[120:128] = True


def _legs(rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """Two views of a still working foot, a resting foot that rides the seat, and both knees."""
    travel = 60.0 * (1.0 - np.cos(2 * np.pi * TIMES / 2.5))[:, None] * np.array([1.0, -0.3])

    def seen(x: float, y: float, moving: float) -> np.ndarray:
        return np.stack([np.array([x, y]) + moving * travel + rng.normal(0, 2.0, (TIMES.size, 2)) for _ in range(2)])

    return seen(500, 600, 0.0), seen(380, 470, 1.0), seen(470, 500, 0.6), seen(360, 400, 1.0)


def _swap(first: np.ndarray, second: np.ndarray, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two joints' labels swapped in view 0 at ``frames``."""
    first, second = first.copy(), second.copy()
    first[0, frames], second[0, frames] = second[0, frames], first[0, frames].copy()
    return first, second


def test_it_finds_the_frames_a_detector_mirrored() -> None:
    foot, rest, knee, other_knee = _legs(np.random.default_rng(3))
    found = mirrored_frames(TIMES, _swap(foot, rest, MIRRORED), _swap(knee, other_knee, MIRRORED))
    assert_array_equal(found[0], MIRRORED)
    assert not found[1].any()


def test_a_detector_that_swapped_only_the_feet_is_left_as_it_is() -> None:
    """The knees stand as they were, so the frame is not mirrored: the still reference's gate misses the foot."""
    foot, rest, knee, other_knee = _legs(np.random.default_rng(4))
    assert not mirrored_frames(TIMES, _swap(foot, rest, MIRRORED), (knee, other_knee)).any()


def test_where_the_knees_were_missed_the_ankles_decide() -> None:
    foot, rest, knee, other_knee = _legs(np.random.default_rng(5))
    knee[0, MIRRORED] = other_knee[0, MIRRORED] = np.nan
    assert_array_equal(mirrored_frames(TIMES, _swap(foot, rest, MIRRORED), (knee, other_knee))[0], MIRRORED)


def test_a_foot_the_detector_misplaced_alone_is_no_mirror() -> None:
    """A working ankle thrown 40 px off, with the other ankle where it was, is a jump, not a swap."""
    foot, rest, knee, other_knee = _legs(np.random.default_rng(6))
    foot[0, MIRRORED] += 40.0
    assert not mirrored_frames(TIMES, (foot, rest), (knee, other_knee)).any()


def test_it_refuses_arrays_of_different_shapes() -> None:
    foot, rest, knee, other_knee = _legs(np.random.default_rng(7))
    with pytest.raises(ValueError, match="differ in shape"):
        mirrored_frames(TIMES, (foot, rest[:, :-1]), (knee, other_knee))


def _mirrored_views(views: dict[str, np.ndarray], view: str, frames: np.ndarray) -> dict[str, np.ndarray]:
    out = dict(views)
    out[view] = views[view].copy()
    for part in SIDE_PAIRS:
        left, right = JOINT_INDEX[f"{part}_left"], JOINT_INDEX[f"{part}_right"]
        out[view][frames, left], out[view][frames, right] = views[view][frames, right], views[view][frames, left]
    return out


@pytest.fixture(scope="module")
def held_out(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("side_swaps") / "cohort"
    generate_cohort(folder, seed=5, spec=CohortSpec.small(), family="held_out")
    return folder


def test_it_puts_a_mirrored_trial_back(held_out: Path) -> None:
    data = load_bundle(sorted(held_out.glob("P01/week01/*"))[0])
    unchanged, none = with_sides_restored(data)
    assert unchanged is data and none == 0  # the simulator mirrors nothing
    view = data.cameras[0].name
    frames = np.zeros(data.keypoints.times.size, dtype=bool)
    frames[60:66] = True
    mirrored = replace(
        data, keypoints=replace(data.keypoints, views=_mirrored_views(data.keypoints.views, view, frames))
    )
    restored, count = with_sides_restored(mirrored)
    ankles = [JOINT_INDEX[f"ankle_{side}"] for side in ("left", "right")]
    # A frame that missed an ankle cannot be read, so it stays mirrored; every other one comes back.
    readable = frames & np.all(np.isfinite(data.keypoints.views[view][:, ankles, :2]), axis=(1, 2))
    assert count == readable.sum() >= 4
    assert_array_equal(
        restored.keypoints.views[view][~frames | readable], data.keypoints.views[view][~frames | readable]
    )


def _body_mirrored(time_s: float, joint: str) -> str:
    """Every left-right label swapped in both views for 0.75 s of every 10 s."""
    return other_side(joint) if (time_s + 5.0) % 10.0 < 0.75 else joint


def _error_against_truth(bundle: Path, truth: Truth, relative: str) -> float:
    return track_error(estimate_kinematics(load_bundle(bundle)), truth, relative)


def test_a_detector_that_mirrors_the_body_costs_the_track_little(held_out: Path, tmp_path: Path, monkeypatch) -> None:
    truth = Truth.read(held_out)
    bundles = sorted(held_out.glob("P01/week0*/*"))[:12]
    relative = [str(b.relative_to(held_out)) for b in bundles]
    clean = [_error_against_truth(b, truth, r) for b, r in zip(bundles, relative, strict=True)]
    mirrored = [relabelled_copy(b, tmp_path / f"mirrored{k}", _body_mirrored) for k, b in enumerate(bundles)]
    restored = [_error_against_truth(b, truth, r) for b, r in zip(mirrored, relative, strict=True)]
    monkeypatch.setattr(default, "with_sides_restored", lambda data: (data, 0))
    as_labelled = [_error_against_truth(b, truth, r) for b, r in zip(mirrored, relative, strict=True)]
    # Measured over these 12 camera-only tracks: 10.65 % of the travel clean, 10.64 % with the body
    # mirrored and swapped back, 10.92 % with the mirrored frames read as labelled (better in 9 of
    # 12). The bounds leave half the gap and a tenth of a point for other platforms' round-off.
    assert np.mean(restored) < np.mean(clean) + 0.001
    assert np.mean(restored) < np.mean(as_labelled) - 0.0014
    assert np.sum(np.array(restored) < np.array(as_labelled)) >= 7


def test_the_result_counts_the_frames_swapped_back(held_out: Path, tmp_path: Path) -> None:
    bundle = sorted(held_out.glob("P01/week01/*"))[0]
    assert "mirrored_frames" not in run_trial(bundle)["quality"]
    quality = run_trial(relabelled_copy(bundle, tmp_path / "mirrored", _body_mirrored))["quality"]
    # 0.75 s of every 10 s at 8 Hz in two views: about 50 frames of a view, less those missing an ankle.
    assert 20 <= quality["mirrored_frames"] <= 60
