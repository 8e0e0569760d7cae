"""A synthetic cohort in the contract's format: the paper's protocol, one family's physics and capture.

The protocol is the reference paper's Experiment section (Kim et al. 2018, sec. IV): ACLR
patients tested weekly for 12 weeks and matched controls once; each session four 35-s
single-leg intervals at 30 % and 50 % of body weight on each leg; a ZED stereo camera about
4 m away at about 8 Hz; an encoder on the pulley at 55 Hz and a force plate at 192 Hz. Trials
that "failed to record" are dropped so that the full cohort has the paper's 505 tests.

Beside ``cohort.json``: ``ground_truth.json`` (per trial the machine's count on the true
track, the true peak force, the clock offset, the hidden machine parameters) and
``ground_truth/<trial>.csv`` (the true displacement and force at 50 Hz, camera clock). The
pipeline never reads either; the benchmark scores against them.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .capture import Pose, body, frame_times, lagged, machine_frame, observe, rig
from .families import FAMILIES, TUNING, Family
from .files import write_csv, write_keypoints, write_truth_series, zed_conf
from .physics import DURATION_S, full_range, machine_count, sled_motion, true_force

ENCODER_HZ = 55.0
FORCE_HZ = 192.0
FULL_COHORT_TESTS = 505


@dataclass(frozen=True)
class Recovery:
    """One ACLR patient's involved leg over the programme, relative to the healthy leg's strength.

    The strength rises from ``start`` in week 1 towards ``plateau`` with a time constant of
    ``weeks`` (reaching the plateau in week 12 up to the exponential's remainder); ``pause_factor``
    lengthens the involved leg's rests between repetitions (an endurance deficit that costs
    repetitions, not force). ``surgery_weeks`` is how long before week 1 the reconstruction was.
    """

    start: float
    plateau: float
    weeks: float = 5.0
    pause_factor: float = 1.0
    surgery_weeks: int = 6

    def strength(self, week: int) -> float:
        return self.start + (self.plateau - self.start) * (1 - math.exp(-week / self.weeks)) / (
            1 - math.exp(-12 / self.weeks)
        )


#: ``make demo``'s three ACLR patients: one who crosses a 90 % peak-force LSI around week 9 and is
#: ready, one who plateaus below it, and one whose force recovers while the repetitions lag.
DEMO_RECOVERIES = (
    Recovery(start=0.0, plateau=1.0, weeks=14.0, surgery_weeks=8),
    Recovery(start=0.0, plateau=0.35, weeks=3.0, surgery_weeks=10),
    Recovery(start=0.6, plateau=1.0, weeks=3.0, pause_factor=3.0, surgery_weeks=7),
)


@dataclass(frozen=True)
class CohortSpec:
    """Size of a synthetic cohort."""

    aclr_patients: int = 12
    control_patients: int = 12
    weeks: int = 12
    camera_hz: float = 8.0
    target_tests: int | None = FULL_COHORT_TESTS
    #: Length of each recording (s): the paper's 35-s test, or longer for the long-recording benchmark.
    duration_s: float = DURATION_S
    #: The first ACLR patients' recoveries as given (the others drawn at random): the demo's story.
    recoveries: tuple[Recovery, ...] = ()

    @classmethod
    def small(cls, camera_hz: float = 8.0) -> CohortSpec:
        """Three ACLR patients over four weeks and two controls: 56 tests before drop-outs."""
        return cls(aclr_patients=3, control_patients=2, weeks=4, camera_hz=camera_hz, target_tests=50)

    @classmethod
    def demo(cls, camera_hz: float = 8.0) -> CohortSpec:
        """``make demo``'s cohort: three ACLR patients and two controls over the whole 12-week programme.

        140 of the 240 possible tests (the full cohort keeps 505 of 1,152): enough that most weeks of
        each patient's involved leg at 50 % body weight have a trial, so the trends mean something.
        """
        return cls(
            aclr_patients=3,
            control_patients=2,
            weeks=12,
            camera_hz=camera_hz,
            target_tests=140,
            recoveries=DEMO_RECOVERIES,
        )


def _hidden_machine(rng: np.random.Generator, family: Family) -> dict[str, float]:
    """What no spec sheet gives: friction and the share of the body that rides with the sled."""
    hidden = {
        "moving_mass_fraction": float(rng.uniform(0.8, 0.9) if not family.stribeck else rng.uniform(0.7, 0.85)),
        "friction_n": float(rng.uniform(20, 40)),
        "viscous_ns_per_m": float(rng.uniform(10, 25)),
    }
    if family.stribeck:
        hidden |= {"breakaway_n": hidden["friction_n"] * float(rng.uniform(1.6, 2.4)), "stribeck_mps": 0.04}
    return hidden


@dataclass(frozen=True)
class _Setting:
    """What every trial of the cohort shares."""

    family: Family
    cameras: tuple
    to_camera: np.ndarray
    hip_start: np.ndarray
    hidden: dict[str, float]
    camera_hz: float
    duration_s: float = DURATION_S


def _sensors(rng: np.random.Generator, setting: _Setting, t: np.ndarray, x: np.ndarray, force: np.ndarray) -> dict:
    """Encoder counts and plate force as the instrumented machine logs them, on its own clock."""
    machine = setting.family.machine
    align = bool(rng.random() < 0.2)
    offset = float(rng.uniform(-2.0, 2.0)) if align else 0.0
    enc_t = np.arange(0.0, setting.duration_s + 0.5, 1.0 / ENCODER_HZ) + rng.uniform(0, 0.003)
    enc_t = np.sort(enc_t + rng.normal(0, 0.0008, enc_t.size))
    counts = np.round(np.interp(enc_t, t, x) / (2 * math.pi * machine["r1_m"]) * machine["encoder_counts_per_rev"])
    fp_t = np.arange(0.0, setting.duration_s + 0.5, 1.0 / FORCE_HZ) + rng.uniform(0, 0.003)
    sway = np.convolve(rng.normal(0, 1.0, fp_t.size), np.ones(40) / math.sqrt(40), mode="same") * 4.0
    fp_f = np.interp(fp_t, t, force) + rng.normal(0, 3.0, fp_t.size) + sway
    return {"align": align, "offset": offset, "encoder": (enc_t + offset, counts), "plate": (fp_t + offset, fp_f)}


def _trial_document(patient: dict, week: int, leg: str, load: float, weight: float, setting: _Setting, align: bool):
    return {
        "format": "aclpress-trial/1",
        "patient_id": patient["id"],
        "week": week,
        "patient_mass_kg": float(patient["mass_kg"]),
        "leg": leg,
        "load_fraction_bw": load,
        "weight_mass_kg": weight,
        "window_s": [0.0, setting.duration_s],
        "joint": "hip_mid",
        "machine": dict(setting.family.machine),
        "calibration": "calibration.conf",
        "keypoints": "keypoints.csv",
        "encoder": "encoder.csv",
        "force_plate": "force_plate.csv",
        "align_clocks": align,
    }


def generate_trial(
    out: Path, truth_csv: Path, rng: np.random.Generator, setting: _Setting, test: tuple
) -> dict[str, object]:
    """Write one trial bundle into ``out`` and its true series to ``truth_csv``; returns its truth record."""
    patient, week, leg, load, capacity, pause = test
    family = setting.family
    out.mkdir(parents=True, exist_ok=True)
    mass = float(patient["mass_kg"])
    weight = float(round(load * mass))
    thigh, shank = 0.245 * patient["height_m"], 0.246 * patient["height_m"]
    beta = math.radians(family.machine["beta_deg"])
    travel = full_range(thigh, shank)
    plan = sled_motion(
        rng,
        family,
        capacity=capacity,
        load_fraction=load,
        range_m=travel,
        week=week,
        duration_s=setting.duration_s,
        pause_factor=pause,
    )
    force = true_force(plan.time_s, plan.displacement_m, family, patient_mass_kg=mass, weight_mass_kg=weight,
                       hidden=setting.hidden)  # fmt: skip
    times = frame_times(rng, family, setting.camera_hz, setting.duration_s)
    capture = times + rng.normal(0, 0.003, times.size)
    hips = lagged(plan.time_s, plan.displacement_m, patient["hip_lag_s"]) * patient["hip_gain"]
    x_hip = np.interp(capture, plan.time_s, hips)
    pose = Pose(
        rail=setting.to_camera @ np.array([-math.cos(beta), math.sin(beta), 0.0]),
        hip_start=setting.hip_start,
        to_camera=setting.to_camera,
        leg=leg,
        thigh_m=thigh,
        shank_m=shank,
        hip_gain=patient["hip_gain"],
        pelvic_tilt_rad=math.radians(patient["pelvic_tilt_deg"]),
        resting_foot_on_floor=family.resting_foot_on_floor,
    )
    flexion = 1.0 - np.interp(capture, plan.time_s, plan.displacement_m) / travel
    joints, hyperextended = body(x_hip, flexion, pose, hyperextends=bool(rng.random() < 0.05))
    thigh_dir = {}
    for side in ("left", "right"):
        d = joints[f"knee_{side}"] - joints[f"hip_{side}"]
        thigh_dir[side] = d / np.linalg.norm(d, axis=1, keepdims=True)
    lost = None
    if rng.random() < 0.03:
        start = rng.uniform(3, 28)
        lost = (start, start + rng.uniform(1.5, 4.0))
    near_side = "left" if setting.to_camera[2, 2] > 0 else "right"
    views = observe(rng, family, setting.cameras, joints, near_side, flexion, thigh_dir, lost, times)
    sensors = _sensors(rng, setting, plan.time_s, plan.displacement_m, force)
    write_keypoints(out / "keypoints.csv", times, views)
    write_csv(out / "encoder.csv", ("time_s", "counts"), list(sensors["encoder"]), ["%.4f", "%d"])
    write_csv(out / "force_plate.csv", ("time_s", "force_n"), list(sensors["plate"]), ["%.4f", "%.2f"])
    (out / "calibration.conf").write_text(zed_conf(*setting.cameras))
    document = _trial_document(patient, week, leg, load, weight, setting, sensors["align"])
    (out / "trial.json").write_text(json.dumps(document, indent=1))
    window = plan.time_s <= setting.duration_s
    write_truth_series(truth_csv, plan.time_s[window], plan.displacement_m[window], force[window])
    return {
        "reps": machine_count(plan.displacement_m[window]),
        "peak_force_n": float(np.max(force[window])),
        "flags": plan.flags,
        "clock_offset_s": sensors["offset"],
        "hyperextension": bool(hyperextended.any()),
        "lost_track_s": list(lost) if lost else None,
        "capacity": capacity,
    }


def _patient(rng: np.random.Generator, family: Family, pid: str, aclr: bool) -> dict:
    return {
        "id": pid,
        "group": "aclr" if aclr else "control",
        "involved_leg": str(rng.choice(["left", "right"])) if aclr else None,
        "mass_kg": round(float(np.clip(rng.normal(78.1, 10.7), 50, 110)), 1),
        "height_m": round(float(np.clip(rng.normal(1.755, 0.0876), 1.55, 1.95)), 3),
        "hip_gain": float(rng.uniform(*family.hip_gain)),
        "hip_lag_s": float(rng.uniform(*family.hip_lag_s)),
        "pelvic_tilt_deg": float(rng.uniform(*family.pelvic_tilt_deg)),
    }


def _programme(rng: np.random.Generator, family: Family, spec: CohortSpec) -> tuple[list[dict], list[tuple]]:
    """The patients, and every test of the programme: (patient, week, leg, load, capacity, pause factor)."""
    patients: list[dict] = []
    plan: list[tuple] = []
    for k in range(spec.aclr_patients + spec.control_patients):
        aclr = k < spec.aclr_patients
        pid = f"P{k + 1:02d}" if aclr else f"C{k - spec.aclr_patients + 1:02d}"
        patient = _patient(rng, family, pid, aclr)
        patients.append(patient)
        start, gain, healthy = rng.uniform(0.62, 0.8), rng.uniform(0.12, 0.25), rng.uniform(0.95, 1.05)
        story = spec.recoveries[k] if aclr and k < len(spec.recoveries) else None
        if story is not None:
            patient["surgery_weeks_before_week1"] = story.surgery_weeks
        for week in range(1, (spec.weeks if aclr else 1) + 1):
            if story is not None:
                recovered = healthy * story.strength(week)
            else:
                recovered = start + gain * (1 - math.exp(-week / 5.0)) / (1 - math.exp(-12 / 5.0))
            for load in (0.3, 0.5):
                for leg in ("left", "right"):
                    pause = 1.0
                    if aclr and leg == patient["involved_leg"]:
                        capacity = min(recovered + rng.normal(0, 0.02), healthy)
                        pause = story.pause_factor if story is not None else 1.0
                    else:
                        capacity = healthy + rng.normal(0, 0.02)
                    plan.append((patient, week, leg, load, capacity, pause))
    return patients, plan


def generate_cohort(
    out: Path, *, seed: int, spec: CohortSpec | None = None, family: Family | str = TUNING
) -> dict[str, object]:
    """Write a cohort folder (``cohort.json`` + bundles) and its truth; returns ``ground_truth.json``'s document."""
    spec = spec or CohortSpec()
    family = FAMILIES[family] if isinstance(family, str) else family
    rng = np.random.default_rng(seed)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cameras = rig(rng, family)
    to_camera, hip_start = machine_frame(rng, family)
    hidden = _hidden_machine(rng, family)
    setting = _Setting(family, cameras, to_camera, hip_start, hidden, spec.camera_hz, spec.duration_s)
    patients, plan = _programme(rng, family, spec)
    keep = np.ones(len(plan), dtype=bool)
    if spec.target_tests is not None and spec.target_tests < len(plan):
        keep[rng.choice(len(plan), len(plan) - spec.target_tests, replace=False)] = False
    truth_trials = {}
    for test, kept in zip(plan, keep, strict=True):
        trial_rng = np.random.default_rng(rng.integers(2**63))
        if not kept:
            continue
        patient, week, leg, load = test[:4]
        rel = f"{patient['id']}/week{week:02d}/{leg}_{round(load * 100)}"
        truth_csv = out / "ground_truth" / f"{rel.replace('/', '_')}.csv"
        truth_trials[rel] = generate_trial(out / rel, truth_csv, trial_rng, setting, test)
        truth_trials[rel]["series"] = str(truth_csv.relative_to(out))
    cohort = {
        "format": "aclpress-cohort/1",
        "patients": [
            {k: p[k] for k in ("id", "group", "involved_leg", "mass_kg", "surgery_weeks_before_week1") if k in p}
            for p in patients
        ],
    }
    (out / "cohort.json").write_text(json.dumps(cohort, indent=1))
    truth = {
        "format": "aclpress-synth-truth/2",
        "family": family.name,
        "seed": seed,
        "camera_hz": spec.camera_hz,
        "machine": {**family.machine, **setting.hidden},
        "patients": patients,
        "trials": truth_trials,
    }
    (out / "ground_truth.json").write_text(json.dumps(truth, indent=1))
    return truth
