"""The simulator stands apart from the estimator, and no trial's own sensors change its estimate."""

from __future__ import annotations

import ast
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from estimation import run_cohort, run_trial
from synth import DEMO_RECOVERIES, CohortSpec, Recovery, generate_cohort
from synth.capture import Pose, body

ROOT = Path(__file__).resolve().parent.parent


def test_synth_imports_nothing_of_the_estimator() -> None:
    for path in (ROOT / "synth").rglob("*.py"):
        tree = ast.parse(path.read_text())
        modules = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
        modules += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level == 0]
        assert not [m for m in modules if m.split(".")[0] == "estimation"], path.name


def test_synth_writes_a_cohort_with_the_estimator_unimportable(tmp_path: Path) -> None:
    code = (
        "import sys; sys.modules['estimation'] = None\n"
        "from synth import CohortSpec, generate_cohort\n"
        f"generate_cohort({str(tmp_path)!r}, seed=3, spec=CohortSpec(1, 0, 1, 8.0, 2), family='held_out')\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    truth = json.loads((tmp_path / "ground_truth.json").read_text())
    assert truth["family"] == "held_out" and len(truth["trials"]) == 2
    for record in truth["trials"].values():
        assert record["reps"] > 5 and record["peak_force_n"] > 500
        assert (tmp_path / record["series"]).is_file()


def _scramble_sensors(bundle: Path, rng: np.random.Generator) -> None:
    """Shuffle the encoder's counts and the plate's forces in time: same files, nonsense content."""
    for name in ("encoder.csv", "force_plate.csv"):
        lines = (bundle / name).read_text().splitlines()
        times = [line.split(",")[0] for line in lines[1:]]
        values = [line.split(",")[1] for line in lines[1:]]
        shuffled = [values[k] for k in rng.permutation(len(values))]
        (bundle / name).write_text("\n".join([lines[0], *(f"{t},{v}" for t, v in zip(times, shuffled, strict=True))]))


def test_no_trials_own_sensors_change_its_estimate(small_cohort: Path, tmp_path: Path) -> None:
    rel = next(iter(json.loads((small_cohort / "ground_truth.json").read_text())["trials"]))
    bundle = tmp_path / "scrambled"
    shutil.copytree(small_cohort / rel, bundle)
    _scramble_sensors(bundle, np.random.default_rng(0))
    for method in ("paper", "default"):
        before, after = run_trial(small_cohort / rel, method=method), run_trial(bundle, method=method)
        assert after["displacement"]["measured_m"] != before["displacement"]["measured_m"]
        for block, key in (("displacement", "estimated_m"), ("force", "estimated_n")):
            assert after[block][key] == before[block][key]
        assert after["reps"]["estimated"] == before["reps"]["estimated"]
        assert after["peak_force_n"]["estimated"] == before["peak_force_n"]["estimated"]


def test_no_patients_own_sensors_change_their_estimates_in_a_cohort(small_cohort: Path, tmp_path: Path) -> None:
    folder = tmp_path / "cohort"
    shutil.copytree(small_cohort, folder)
    rng = np.random.default_rng(1)
    for bundle in (folder / "P02").rglob("trial.json"):
        _scramble_sensors(bundle.parent, rng)
    before, after = run_cohort(small_cohort), run_cohort(folder)
    mine = [(b, a) for b, a in zip(before["trials"], after["trials"], strict=True) if b["patient_id"] == "P02"]
    assert mine and before["machine_fit"]["patients"]["P02"] == after["machine_fit"]["patients"]["P02"]
    for b, a in mine:
        assert a["reps"]["estimated"] == b["reps"]["estimated"]
        assert a["peak_force_n"]["estimated"] == b["peak_force_n"]["estimated"]
        assert a["peak_force_n"].get("interval") == b["peak_force_n"].get("interval")


def test_a_resting_foot_on_the_floor_stays_where_the_seat_would_have_carried_it() -> None:
    rail = np.array([-0.9, 0.4, 0.0]) / np.linalg.norm([-0.9, 0.4, 0.0])
    x_hip = np.linspace(0.0, 0.35, 30)
    flexion = 1.0 - x_hip / 0.35
    joints = {}
    for on_floor in (False, True):
        pose = Pose(rail, np.array([0.1, 0.2, 4.0]), np.eye(3), "left", 0.43, 0.43, 1.0, 0.0, on_floor)
        joints[on_floor] = body(x_hip, flexion, pose, hyperextends=False)[0]
    # On the seat the resting (right) ankle travels with the hips; on the floor it stands where it
    # started, so the two agree at the first frame and the floor's never moves.
    carried, standing = joints[False]["ankle_right"], joints[True]["ankle_right"]
    offset = carried - joints[False]["hip_right"]
    np.testing.assert_allclose(offset, np.broadcast_to(offset[0], offset.shape), atol=1e-12)
    np.testing.assert_allclose(standing, np.broadcast_to(carried[0], standing.shape), atol=1e-12)
    np.testing.assert_array_equal(joints[True]["ankle_left"], joints[False]["ankle_left"])
    np.testing.assert_array_equal(joints[True]["hip_right"], joints[False]["hip_right"])


def test_the_demo_cohort_tells_a_recovery(tmp_path: Path) -> None:
    """The demo's three stories, in the simulator's own truth: strength, rests and the surgery dates."""
    truth = generate_cohort(tmp_path, seed=7, spec=CohortSpec.demo(camera_hz=8.0))
    patients = {p["id"]: p for p in json.loads((tmp_path / "cohort.json").read_text())["patients"]}
    assert [patients[p]["surgery_weeks_before_week1"] for p in ("P01", "P02", "P03")] == [8, 10, 7]
    assert "surgery_weeks_before_week1" not in patients["C01"]

    def involved(pid: str, weeks: range, key: str, *, leg: str | None = None) -> float:
        leg = leg or patients[pid]["involved_leg"]
        rel = [f"{pid}/week{w:02d}/{leg}_50" for w in weeks]
        return float(np.mean([truth["trials"][r][key] for r in rel if r in truth["trials"]]))

    # Strength relative to the healthy leg (about 1, +-0.05): P01 from about 0 to about 1, P02 no higher
    # than 0.35 of it plus the trial noise (0.02 sd), P03 recovered by the last weeks.
    assert involved("P01", range(1, 3), "capacity") < 0.25 and involved("P01", range(11, 13), "capacity") > 0.85
    assert involved("P02", range(9, 13), "capacity") < 0.45
    assert involved("P03", range(9, 13), "capacity") > 0.9
    # P03's rests, three times a healthy leg's, cost repetitions at that strength: a repetitions LSI short of 90 %.
    other = "right" if patients["P03"]["involved_leg"] == "left" else "left"
    assert involved("P03", range(9, 13), "reps") < 0.9 * involved("P03", range(9, 13), "reps", leg=other)


def test_a_story_leaves_the_other_cohorts_draws_alone() -> None:
    """Regression guard: the bench's cohorts (no stories) keep their random draws bit for bit."""
    assert Recovery(0.7, 0.9).strength(12) == pytest.approx(0.9, abs=1e-12)
    assert CohortSpec().recoveries == () and CohortSpec.small().recoveries == ()
    assert len(DEMO_RECOVERIES) == CohortSpec.demo().aclr_patients
