"""One trial end to end: the result document, degenerate data, clock alignment, the command line."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from estimation import InputError, TrialData, TrialSpec, run_trial
from estimation.geometry import project_points
from estimation.io.tables import JOINT_INDEX, JOINTS, Keypoints
from estimation.kinematics import frame_gaps, knee_angles
from tests.conftest import make_rig

TRUTH_KEYS = ("displacement", "force", "reps", "peak_force_n", "clock_offset_s", "accuracy", "quality")


@pytest.mark.parametrize("method", ["paper", "default"])
def test_it_returns_a_complete_json_safe_result(small_cohort: Path, method: str) -> None:
    result = run_trial(small_cohort / "P02" / "week02" / "right_50", method=method)
    json.dumps(result, allow_nan=False)  # no NaN anywhere
    assert result["format"] == "aclpress-result/1"
    assert all(key in result for key in TRUTH_KEYS)
    n = len(result["displacement"]["time_s"])
    assert n == len(result["displacement"]["estimated_m"]) == len(result["force"]["estimated_n"]) > 100
    assert result["reps"]["estimated"] > 5
    assert len(result["repetitions"]) >= result["reps"]["estimated"] - 1
    assert result["accuracy"]["displacement_nrmse"] < 0.2


def test_it_leaves_sensor_fields_null_without_sensors(small_cohort: Path, tmp_path: Path) -> None:
    bundle = tmp_path / "t"
    truth = json.loads((small_cohort / "ground_truth.json").read_text())["trials"]
    shutil.copytree(small_cohort / next(rel for rel in truth if rel.startswith("P01/week02")), bundle)
    doc = json.loads((bundle / "trial.json").read_text())
    for key in ("encoder", "force_plate", "weight_mass_kg"):
        doc.pop(key)
    (bundle / "trial.json").write_text(json.dumps(doc))
    result = run_trial(bundle)
    assert result["displacement"]["measured_m"] is None
    assert result["force"]["estimated_n"] is None  # no stack mass: no force, never a made-up one
    assert result["reps"]["measured"] is None
    assert set(result["accuracy"].values()) == {None}
    assert result["reps"]["estimated"] > 5


def test_it_estimates_the_clock_offset_it_is_asked_to(small_cohort: Path) -> None:
    truth = json.loads((small_cohort / "ground_truth.json").read_text())["trials"]
    aligned = [rel for rel, t in truth.items() if t["clock_offset_s"] != 0.0]
    assert aligned, "the generator puts an offset on about a fifth of the trials"
    for rel in aligned[:3]:
        result = run_trial(small_cohort / rel)
        # The sensor's 55 Hz samples against a smoothed 8 Hz track: within 20 ms.
        assert result["clock_offset_s"] == pytest.approx(truth[rel]["clock_offset_s"], abs=0.02)


def test_it_refuses_a_window_with_too_few_frames(small_cohort: Path, tmp_path: Path) -> None:
    bundle = tmp_path / "t"
    shutil.copytree(small_cohort / "P01" / "week01" / "right_30", bundle)
    doc = json.loads((bundle / "trial.json").read_text())
    doc["window_s"] = [10.0, 10.5]
    (bundle / "trial.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match="trial.json: window_s: holds [0-9] camera frames"):
        run_trial(bundle)


def test_it_refuses_keypoints_without_any_stereo_frame(small_cohort: Path, tmp_path: Path) -> None:
    bundle = tmp_path / "t"
    shutil.copytree(small_cohort / "P01" / "week01" / "right_30", bundle)
    lines = (bundle / "keypoints.csv").read_text().splitlines()
    keep = [lines[0]] + [x for x in lines[1:] if not (",right,hip" in x and float(x.split(",")[0]) > 1.0)]
    keep = [x for x in keep if not (",left,hip" in x and x.split(",")[0] != "time_s" and float(x.split(",")[0]) <= 1.0)]
    (bundle / "keypoints.csv").write_text("\n".join(keep))
    with pytest.raises(InputError, match="is seen by two views in 0 frames"):
        run_trial(bundle)


def test_the_command_line_prints_json_and_exits_2_on_bad_input(small_cohort: Path, tmp_path: Path) -> None:
    bundle = small_cohort / "C01" / "week01" / "left_50"
    done = subprocess.run(
        [sys.executable, "-m", "estimation", "run", str(bundle), "--json", "--method", "paper"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert json.loads(done.stdout)["method"] == "paper"
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "trial.json").write_text("{not json")
    done = subprocess.run(
        [sys.executable, "-m", "estimation", "run", str(broken)], capture_output=True, text=True, check=False
    )
    assert done.returncode == 2
    assert "trial.json: is not valid JSON (line 1" in done.stderr
    assert "Traceback" not in done.stderr


def test_repetition_counts_match_the_machines_count_on_most_trials(small_cohort: Path) -> None:
    truth = json.loads((small_cohort / "ground_truth.json").read_text())["trials"]
    found = [(run_trial(small_cohort / rel)["reps"], truth[rel]["reps"]) for rel in truth]
    # The machine's rule on the true track; a stutter straddling the mean at 8 Hz is the usual miss.
    # All 50 trials, uncalibrated: 38 right (41 before the shared image motion was taken out; on
    # the 505-test cohort 98.53 against 98.56 % right). The first 12 alone swung by one trial.
    assert np.mean([r["estimated"] == true for r, true in found]) >= 0.7
    assert np.mean([abs(r["estimated"] - true) <= 1 for r, true in found]) == 1.0
    # The encoder's own count: its 55-Hz samples may miss a crossing that the true track makes.
    assert np.mean([r["measured"] == true for r, true in found]) >= 0.8


def test_knee_angle_reads_beyond_180_degrees_when_the_knee_bends_backwards() -> None:
    cams = make_rig()
    n = 20
    hip = np.tile([0.0, 0.0, 4.0], (n, 1))
    ankle = np.tile([0.8, 0.0, 4.0], (n, 1))
    # Knee above the hip-ankle line (camera y points down) at first, then 3 cm past it.
    lift = np.where(np.arange(n) < 12, -0.4, 0.03)
    knee = np.column_stack([np.full(n, 0.4), lift, np.full(n, 4.0)])
    views = {}
    for cam in cams:
        arr = np.full((n, len(JOINTS), 3), np.nan)
        for name, points in (("hip_left", hip), ("knee_left", knee), ("ankle_left", ankle)):
            arr[:, JOINT_INDEX[name], :2] = project_points(cam, points)
            arr[:, JOINT_INDEX[name], 2] = 0.9
        views[cam.name] = arr
    data = TrialData(TrialSpec(leg="left"), cams, Keypoints(np.arange(n) / 8.0, views), None, None)
    angles = knee_angles(data)
    # Flexed: 2 * atan(0.4 / 0.4) = 90 degrees; past straight: 360 - 2 * (90 - atan(0.03 / 0.4)).
    np.testing.assert_allclose(angles[:12], 90.0, atol=0.5)  # lens distortion, undone to ~1e-3 px
    np.testing.assert_allclose(angles[12:], 180.0 + 2 * np.degrees(np.arctan(0.03 / 0.4)), atol=0.5)


def _still_bundle(source: Path, bundle: Path, *, jitter_px: float, seed: int) -> Path:
    """``source`` with every keypoint held at its first position plus white jitter, and a still encoder."""
    shutil.copytree(source, bundle)
    rng = np.random.default_rng(seed)
    lines = (bundle / "keypoints.csv").read_text().splitlines()
    first: dict[tuple[str, str], tuple[float, float]] = {}
    out = [lines[0]]
    for line in lines[1:]:
        t, view, joint, x, y, c = line.split(",")
        x0, y0 = first.setdefault((view, joint), (float(x), float(y)))
        dx, dy = rng.normal(0, jitter_px, 2)
        out.append(f"{t},{view},{joint},{x0 + dx:.2f},{y0 + dy:.2f},{c}")
    (bundle / "keypoints.csv").write_text("\n".join(out))
    enc = (bundle / "encoder.csv").read_text().splitlines()
    (bundle / "encoder.csv").write_text("\n".join([enc[0]] + [f"{r.split(',')[0]},0" for r in enc[1:]]))
    return bundle


def test_a_motionless_trial_gives_zero_repetitions_and_null_errors(small_cohort: Path, tmp_path: Path) -> None:
    # The default method only: the paper's mean crossings count jitter as repetitions, as written.
    bundle = _still_bundle(small_cohort / "C02" / "week01" / "right_50", tmp_path / "still", jitter_px=1.5, seed=0)
    result = run_trial(bundle)
    json.dumps(result, allow_nan=False)
    assert result["reps"] == {"estimated": 0, "measured": 0, "incomplete": 0}
    assert result["accuracy"]["reps_error"] is None  # 0 of 0: undefined, not 0 %
    assert result["accuracy"]["displacement_nrmse"] is None  # no measured range to normalise by
    assert result["repetitions"] == []


@pytest.mark.parametrize("jitter_px", [3.0, 5.0, 8.0])
def test_a_still_sled_with_noisy_keypoints_counts_no_repetitions(
    small_cohort: Path, tmp_path: Path, jitter_px: float
) -> None:
    # Regression: with 3-5 px of jitter the count's band alone let a still sled's smoothed noise
    # count 1-2 repetitions (3 of 12 seeds and levels). Four seeds per level.
    source = small_cohort / "C02" / "week01" / "right_50"
    for seed in range(4):
        bundle = _still_bundle(source, tmp_path / f"still_{seed}", jitter_px=jitter_px, seed=seed)
        assert run_trial(bundle)["reps"]["estimated"] == 0, f"seed {seed}"


def test_it_reports_the_stretches_of_the_window_without_a_frame() -> None:
    # The pattern of the held-out trial that lost 1.5 s of frames: one at 0.1 s, then from 1.58 s.
    times = np.concatenate([[0.1], np.arange(1.58, 10.0, 0.125)])
    used = np.ones(times.size, dtype=bool)
    used[20:29] = False  # nine frames the track did not use: 1.25 s between the used ones
    gaps = frame_gaps(times, used, (0.0, 12.0))
    # The window's start to the first frame is 0.1 s (no gap); the dropped 1.48 s, the unused 1.25 s
    # (from the last used frame before them to the first after), and the window's 2 s after the last
    # frame; with a 1.3-s threshold the 1.25 s no longer counts, and frames every 0.125 s hold none.
    assert_allclose(gaps, [(0.1, 1.58), (times[19], times[29]), (times[-1], 12.0)])
    assert frame_gaps(times, used, (0.0, 12.0), min_gap_s=1.3) == ((0.1, 1.58), (times[-1], 12.0))
    assert frame_gaps(times, np.ones(times.size, dtype=bool), (1.58, 9.0)) == ()


def test_a_trial_whose_frames_were_dropped_says_where(trial_bundle: Path, tmp_path: Path) -> None:
    bundle = tmp_path / "dropped"
    shutil.copytree(trial_bundle, bundle)
    path = bundle / "keypoints.csv"
    with path.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    kept = [row for row in rows if not 10.0 <= float(row["time_s"]) <= 12.0]
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(kept)
    result = run_trial(bundle)
    (gap,) = result["quality"]["frame_gaps_s"]
    # The last frame before 10 s and the first after 12 s: within one 8-Hz frame interval (and its
    # jitter) of the 2 s that were cut.
    assert 9.8 < gap[0] < 10.0 and 12.0 < gap[1] < 12.2
    assert "frame_gaps_s" not in run_trial(trial_bundle)["quality"]
