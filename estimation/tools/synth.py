"""A synthetic cohort in the contract's format, for the demo, the tests and the benchmark.

The protocol is the reference paper's Experiment section (Kim et al. 2018, sec. IV):
ACLR patients tested weekly for 12 weeks and matched controls once; each session four
35-s single-leg intervals at 30 % and 50 % of body weight on each leg; a ZED stereo
camera (HD, 120 mm baseline) on the wall about 4 m away at about 8 Hz; an encoder on the
pulley at 55 Hz and a force plate at 192 Hz. Trials whose camera or sensor data "failed to
record" are dropped so that the full cohort has the paper's 505 tests.

What makes it realistic, and therefore hard:

* sled motion: minimum-jerk pushes and slower returns (Flash & Hogan, *J. Neurosci.* 5,
  1985), pauses at the bottom, fatigue over the set, occasional breaks, slammed returns
  and incomplete last repetitions; the involved leg gains strength over the weeks;
* physics the paper's eq. 3 leaves out: the weight stack's inertia ``m_w (r2/r1)^2``,
  Coulomb and viscous friction, and only part of the body riding with the sled;
* the pose estimator: per-view pixel jitter, slowly drifting per-view bias, views that
  disagree in ``y``, a hip keypoint that slides with hip flexion, gross mis-detections,
  missed detections, whole seconds of a lost track, and confidences that only loosely
  follow the error;
* irregular frame times (gamma-distributed intervals, dropped frames), and sensor clocks
  offset from the camera's in some trials (``align_clocks``).

``ground_truth.json`` beside ``cohort.json`` keeps what the generator knows and the
pipeline must not see (true repetitions, true machine parameters, clock offsets).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..io import Camera, write_csv, write_keypoints_csv
from ..io.calibration import write_zed_conf
from ..machine import Machine
from .synth_capture import body, frame_times, machine_frame, observe, rig
from .synth_motion import DURATION_S, full_range, sled_motion, true_force

ENCODER_HZ = 55.0
FORCE_HZ = 192.0
FULL_COHORT_TESTS = 505


@dataclass(frozen=True)
class CohortSpec:
    """Size of a synthetic cohort."""

    aclr_patients: int = 12
    control_patients: int = 12
    weeks: int = 12
    camera_hz: float = 8.0
    target_tests: int | None = FULL_COHORT_TESTS

    @classmethod
    def small(cls, camera_hz: float = 8.0) -> CohortSpec:
        """Three ACLR patients over four weeks and two controls: 56 tests before drop-outs."""
        return cls(aclr_patients=3, control_patients=2, weeks=4, camera_hz=camera_hz, target_tests=50)


def generate_trial(
    out: Path,
    rng: np.random.Generator,
    *,
    patient: dict[str, object],
    week: int,
    leg: str,
    load_fraction: float,
    capacity: float,
    cameras: tuple[Camera, Camera],
    to_camera: np.ndarray,
    hip_start: np.ndarray,
    machine: Machine,
    truth_machine: dict[str, float],
    camera_hz: float,
) -> dict[str, object]:
    """Write one trial bundle into ``out``; returns its ground-truth record."""
    out.mkdir(parents=True, exist_ok=True)
    mass = float(patient["mass_kg"])
    weight = round(load_fraction * mass)
    height = float(patient["height_m"])
    thigh, shank = 0.245 * height, 0.246 * height
    beta = machine.beta
    rail = to_camera @ np.array([-math.cos(beta), math.sin(beta), 0.0])
    travel = full_range(thigh, shank)
    plan = sled_motion(rng, capacity=capacity, load_fraction=load_fraction, range_m=travel)
    force = true_force(
        plan.time_s,
        plan.displacement_m,
        machine=machine,
        patient_mass_kg=mass,
        weight_mass_kg=weight,
        moving_fraction=truth_machine["moving_mass_fraction"],
        friction_n=truth_machine["friction_n"],
        viscous=truth_machine["viscous_ns_per_m"],
    )
    times = frame_times(rng, camera_hz)
    capture = times + rng.normal(0, 0.003, times.size)
    x_cam = np.interp(capture, plan.time_s, plan.displacement_m)
    hyper = bool(rng.random() < 0.05)
    joints, hyperextended = body(
        x_cam,
        rail=rail,
        hip_start=hip_start,
        to_camera=to_camera,
        leg=leg,
        thigh_m=thigh,
        shank_m=shank,
        hyperextends=hyper,
    )
    flexion = 1.0 - x_cam / travel
    thigh_dir = {}
    for side in ("left", "right"):
        d = joints[f"knee_{side}"] - joints[f"hip_{side}"]
        thigh_dir[side] = d / np.linalg.norm(d, axis=1, keepdims=True)
    lost = None
    if rng.random() < 0.03:
        start = rng.uniform(3, 28)
        lost = (start, start + rng.uniform(1.5, 4.0))
    near_side = "left" if to_camera[2, 2] > 0 else "right"
    views = observe(rng, cameras, joints, near_side, flexion, thigh_dir, lost, times)

    align = bool(rng.random() < 0.2)
    offset = float(rng.uniform(-2.0, 2.0)) if align else 0.0
    enc_t = np.arange(0.0, DURATION_S + 0.5, 1.0 / ENCODER_HZ) + rng.uniform(0, 0.003)
    enc_t = np.sort(enc_t + rng.normal(0, 0.0008, enc_t.size))
    enc_x = np.interp(enc_t, plan.time_s, plan.displacement_m)
    counts = np.round(enc_x / (2 * math.pi * machine.r1_m) * machine.encoder_counts_per_rev)
    fp_t = np.arange(0.0, DURATION_S + 0.5, 1.0 / FORCE_HZ) + rng.uniform(0, 0.003)
    body_sway = np.convolve(rng.normal(0, 1.0, fp_t.size), np.ones(40) / math.sqrt(40), mode="same") * 4.0
    fp_f = np.interp(fp_t, plan.time_s, force) + rng.normal(0, 3.0, fp_t.size) + body_sway

    write_keypoints_csv(out / "keypoints.csv", times, views, time_format="%.3f")
    write_csv(out / "encoder.csv", ("time_s", "counts"), [enc_t + offset, counts], ["%.4f", "%d"])
    write_csv(out / "force_plate.csv", ("time_s", "force_n"), [fp_t + offset, fp_f], ["%.4f", "%.2f"])
    (out / "calibration.conf").write_text(write_zed_conf(*cameras))
    trial = {
        "format": "aclpress-trial/1",
        "patient_id": patient["id"],
        "week": week,
        "patient_mass_kg": mass,
        "leg": leg,
        "load_fraction_bw": load_fraction,
        "weight_mass_kg": float(weight),
        "window_s": [0.0, DURATION_S],
        "joint": "hip_mid",
        "machine": {
            k: v
            for k, v in machine.to_dict().items()
            if k not in ("friction_n", "viscous_ns_per_m", "moving_mass_fraction")
        },
        "calibration": "calibration.conf",
        "keypoints": "keypoints.csv",
        "encoder": "encoder.csv",
        "force_plate": "force_plate.csv",
        "align_clocks": align,
    }
    (out / "trial.json").write_text(json.dumps(trial, indent=1))
    return {
        "reps": plan.reps,
        "flags": plan.flags,
        "clock_offset_s": offset,
        "hyperextension": bool(hyperextended.any()),
        "lost_track_s": list(lost) if lost else None,
        "capacity": capacity,
    }


def _programme(rng: np.random.Generator, spec: CohortSpec) -> tuple[list[dict], list[tuple]]:
    """The patients, and every test of the programme: (patient, week, leg, load, capacity at that load)."""
    patients: list[dict] = []
    plan: list[tuple] = []
    for k in range(spec.aclr_patients + spec.control_patients):
        aclr = k < spec.aclr_patients
        pid = f"P{k + 1:02d}" if aclr else f"C{k - spec.aclr_patients + 1:02d}"
        mass = float(np.clip(rng.normal(78.1, 10.7), 50, 110))
        patient = {
            "id": pid,
            "group": "aclr" if aclr else "control",
            "involved_leg": str(rng.choice(["left", "right"])) if aclr else None,
            "mass_kg": round(mass, 1),
            "height_m": round(float(np.clip(rng.normal(1.755, 0.0876), 1.55, 1.95)), 3),
        }
        patients.append(patient)
        start = rng.uniform(0.62, 0.8)
        gain = rng.uniform(0.12, 0.25)
        healthy = rng.uniform(0.95, 1.05)
        for week in range(1, (spec.weeks if aclr else 1) + 1):
            for load in (0.3, 0.5):
                for leg in ("left", "right"):
                    if aclr and leg == patient["involved_leg"]:
                        capacity = min(
                            start
                            + gain * (1 - math.exp(-week / 5.0)) / (1 - math.exp(-12 / 5.0))
                            + rng.normal(0, 0.02),
                            healthy,
                        )
                    else:
                        capacity = healthy + rng.normal(0, 0.02)
                    plan.append((patient, week, leg, load, capacity))
    return patients, plan


def generate_cohort(out: Path, *, seed: int, spec: CohortSpec | None = None) -> dict[str, object]:
    """Write a cohort folder (``cohort.json`` + bundles) and ``ground_truth.json``.

    Returns the ground-truth document.
    """
    spec = spec or CohortSpec()
    rng = np.random.default_rng(seed)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cameras = rig(rng)
    to_camera, hip_start = machine_frame(rng)
    machine = Machine()
    truth_machine = {
        "moving_mass_fraction": float(rng.uniform(0.8, 0.9)),
        "friction_n": float(rng.uniform(20, 40)),
        "viscous_ns_per_m": float(rng.uniform(10, 25)),
    }
    patients, plan = _programme(rng, spec)
    keep = np.ones(len(plan), dtype=bool)
    if spec.target_tests is not None and spec.target_tests < len(plan):
        keep[rng.choice(len(plan), len(plan) - spec.target_tests, replace=False)] = False
    truth_trials = {}
    for (patient, week, leg, load, capacity), kept in zip(plan, keep, strict=False):
        trial_rng = np.random.default_rng(rng.integers(2**63))
        if not kept:
            continue
        rel = f"{patient['id']}/week{week:02d}/{leg}_{round(load * 100)}"
        truth_trials[rel] = generate_trial(
            out / rel,
            trial_rng,
            patient=patient,
            week=week,
            leg=leg,
            load_fraction=load,
            capacity=capacity,
            cameras=cameras,
            to_camera=to_camera,
            hip_start=hip_start,
            machine=machine,
            truth_machine=truth_machine,
            camera_hz=spec.camera_hz,
        )
    cohort = {
        "format": "aclpress-cohort/1",
        "patients": [{k: p[k] for k in ("id", "group", "involved_leg", "mass_kg")} for p in patients],
    }
    (out / "cohort.json").write_text(json.dumps(cohort, indent=1))
    truth = {
        "format": "aclpress-synth-truth/1",
        "seed": seed,
        "camera_hz": spec.camera_hz,
        "machine": {**machine.to_dict(), **truth_machine},
        "patients": patients,
        "trials": truth_trials,
    }
    (out / "ground_truth.json").write_text(json.dumps(truth, indent=1))
    return truth
