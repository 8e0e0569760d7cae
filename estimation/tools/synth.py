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

from ..force import FRICTION_VELOCITY_MPS, G
from ..geometry import project_points
from ..io import JOINTS, Camera, write_csv, write_keypoints_csv
from ..io.calibration import write_zed_conf
from ..machine import Machine

DURATION_S = 35.0
ENCODER_HZ = 55.0
FORCE_HZ = 192.0
FULL_COHORT_TESTS = 505
_FINE_HZ = 500.0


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


def _rig(rng: np.random.Generator) -> tuple[Camera, Camera]:
    """A ZED-like stereo pair at HD: left camera is the world frame."""
    size = (1280, 720)
    fx = 700.0 + rng.normal(0, 5)
    left = Camera(
        "left",
        np.array([[fx, 0, 640 + rng.normal(0, 4)], [0, fx, 360 + rng.normal(0, 4)], [0, 0, 1]]),
        np.array([-0.17, 0.028, 0.0004, -0.0002, 0.0]),
        np.eye(3),
        np.zeros(3),
        size,
    )
    rvec = rng.normal(0, 0.002, 3)
    import cv2  # noqa: PLC0415 - only the generator builds rotations from vectors

    rotation, _ = cv2.Rodrigues(rvec)
    centre = np.array([0.120, rng.normal(0, 0.0003), rng.normal(0, 0.0005)])
    fx_r = fx + rng.normal(0, 2)
    right = Camera(
        "right",
        np.array([[fx_r, 0, 640 + rng.normal(0, 4)], [0, fx_r, 360 + rng.normal(0, 4)], [0, 0, 1]]),
        np.array([-0.168, 0.027, -0.0003, 0.0003, 0.0]),
        rotation,
        -rotation @ centre,
        size,
    )
    return left, right


def _machine_frame(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Rotation machine->camera and the mid-hip start position in camera coordinates.

    Machine frame: X horizontal along the machine towards the foot plate, Y up, Z away
    from the camera. The camera looks at the machine's side, yawed and pitched a little.
    """
    base = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, 1.0]])
    yaw, pitch = math.radians(rng.uniform(-14, 14)), math.radians(rng.uniform(6, 14))
    r_yaw = np.array([[math.cos(yaw), 0, math.sin(yaw)], [0, 1, 0], [-math.sin(yaw), 0, math.cos(yaw)]])
    r_pitch = np.array([[1, 0, 0], [0, math.cos(pitch), -math.sin(pitch)], [0, math.sin(pitch), math.cos(pitch)]])
    hip_start = np.array([rng.uniform(-0.35, -0.15), rng.uniform(0.35, 0.55), rng.uniform(3.8, 4.2)])
    return r_pitch @ r_yaw @ base, hip_start


def _min_jerk(tau: np.ndarray) -> np.ndarray:
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5


@dataclass(frozen=True)
class SetPlan:
    """What the patient does in one 35-s interval."""

    time_s: np.ndarray
    displacement_m: np.ndarray
    reps: int
    flags: dict[str, int]


def sled_motion(rng: np.random.Generator, *, capacity: float, load_fraction: float, range_m: float) -> SetPlan:
    """Sled displacement over one interval on a fine grid.

    Parameters
    ----------
    capacity : float
        The leg's strength relative to a healthy leg (about 0.6-1.05).
    load_fraction : float
        Load on the stack as a fraction of body weight.
    range_m : float
        The patient's full range of motion on this machine.
    """
    t = np.arange(0.0, DURATION_S + 1.0, 1.0 / _FINE_HZ)
    x = np.zeros_like(t)
    effort = load_fraction / 0.5 * (1.25 - capacity)
    push0 = 0.72 + 0.55 * effort + rng.normal(0, 0.04)
    ret0 = 1.05 * push0 + 0.25 + rng.normal(0, 0.05)
    fatigue = rng.uniform(0.10, 0.30) * (0.6 + effort)
    clock = rng.uniform(0.6, 2.0)
    bottom = 0.0
    reps = 0
    flags = {"break": 0, "slam": 0, "incomplete": 0, "stutter": 0}
    did_break = rng.random() < 0.12
    break_at = rng.uniform(10, 24)
    while clock < DURATION_S + 1.0:
        progress = clock / DURATION_S
        slow = 1.0 + fatigue * progress
        push = push0 * slow * rng.uniform(0.94, 1.06)
        ret = ret0 * slow * rng.uniform(0.94, 1.06)
        extent = range_m * rng.uniform(0.9, 0.99) * (1.0 - 0.08 * fatigue * progress)
        if progress > 0.8 and rng.random() < 0.25:
            extent *= rng.uniform(0.55, 0.8)
            flags["incomplete"] += 1
        if rng.random() < 0.05:
            ret *= 0.5
            flags["slam"] += 1
        top_hold = rng.uniform(0.03, 0.15)
        pause = rng.uniform(0.12, 0.35) * slow
        if did_break and clock > break_at:
            pause += rng.uniform(2.0, 3.0)
            did_break = False
            flags["break"] += 1
        segments = ((bottom, extent, push), (extent, extent, top_hold))
        low = rng.uniform(0.0, 0.015)
        if rng.random() < 0.05 + 0.12 * progress:
            # A stutter on the way down: the patient catches the weight and pushes a little.
            mid = extent * rng.uniform(0.35, 0.65)
            bump = rng.uniform(0.02, 0.06)
            segments += ((extent, mid, 0.5 * ret), (mid, mid + bump, 0.3), (mid + bump, low, 0.6 * ret))
            flags["stutter"] += 1
        else:
            segments += ((extent, low, ret),)
        segments += ((low, low, pause),)
        for start, end, duration in segments:
            sel = (t >= clock) & (t < clock + duration)
            x[sel] = start + (end - start) * _min_jerk((t[sel] - clock) / duration)
            clock += duration
        x[t >= clock] = low
        bottom = low
        if clock - pause <= DURATION_S:
            reps += 1
    return SetPlan(t, x, reps, flags)


def true_force(
    t: np.ndarray,
    x: np.ndarray,
    *,
    machine: Machine,
    patient_mass_kg: float,
    weight_mass_kg: float,
    moving_fraction: float,
    friction_n: float,
    viscous: float,
) -> np.ndarray:
    """Foot-plate force of the complete model (``estimation.force``) with the true parameters."""
    v = np.gradient(x, t)
    a = np.gradient(v, t)
    ratio = machine.r2_m / machine.r1_m
    moving = moving_fraction * patient_mass_kg + machine.sled_mass_kg
    inertia = moving + machine.pulley_inertia_kgm2 / machine.r1_m**2 + weight_mass_kg * ratio**2
    along = (
        inertia * a
        + ratio * weight_mass_kg * G
        + moving * G * math.sin(machine.beta)
        + friction_n * np.tanh(v / FRICTION_VELOCITY_MPS)
        + viscous * v
    )
    return along / math.cos(machine.alpha + machine.beta)


def _frame_times(rng: np.random.Generator, camera_hz: float) -> np.ndarray:
    mean = 1.0 / camera_hz
    shape = 8.0 if camera_hz < 15 else 40.0
    intervals = rng.gamma(shape, mean / shape, size=int(DURATION_S * camera_hz * 1.5) + 10)
    drop = rng.random(intervals.size) < 0.03
    intervals[drop] *= 2.0
    times = rng.uniform(0.0, 0.1) + np.cumsum(intervals)
    return times[times < DURATION_S]


def _body(
    x: np.ndarray,
    *,
    rail: np.ndarray,
    hip_start: np.ndarray,
    to_camera: np.ndarray,
    leg: str,
    thigh_m: float,
    shank_m: float,
    hyperextends: bool,
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """3-D joint positions (camera frame) for sled displacements ``x``; the working leg's foot is on the plate.

    Returns the joints and, per frame, whether the working knee is hyper-extended (a
    patient who ``hyperextends`` does so once the leg is within 1.5 % of straight).
    """
    hip_mid = hip_start + np.outer(x, rail)
    lateral = to_camera[:, 2]  # machine Z (away from the camera) in camera coordinates
    up = to_camera @ np.array([0.0, 1.0, 0.0])
    rest = math.hypot(thigh_m, shank_m)
    towards_plate = -rail
    # Ankle on the plate: 45 degrees off the rail, in the sagittal plane, at 90-degree knee.
    sagittal_normal = lateral / np.linalg.norm(lateral)
    tilt = math.radians(45.0)
    in_plane = np.cross(sagittal_normal, towards_plate)
    ankle_dir = math.cos(tilt) * towards_plate + math.sin(tilt) * in_plane * np.sign(in_plane @ up)
    joints = {}
    hyperextended = np.zeros(x.size, dtype=bool)
    for side, sign in (("left", -1.0), ("right", 1.0)):
        offset = sign * 0.09 * sagittal_normal
        hip = hip_mid + offset
        if side == leg:
            ankle = hip_start + offset + rest * ankle_dir
        else:
            ankle = hip + 0.55 * (thigh_m + shank_m) * (0.8 * towards_plate - 0.6 * up)
        span = ankle - hip
        dist = np.linalg.norm(span, axis=1, keepdims=True)
        reach = np.clip(dist, 1e-6, thigh_m + shank_m - 1e-4)
        along = (thigh_m**2 - shank_m**2 + reach**2) / (2 * reach)
        height = np.sqrt(np.clip(thigh_m**2 - along**2, 0.0, None))
        bend = np.cross(span / dist, sagittal_normal)
        bend *= np.sign(np.sum(bend * up, axis=1, keepdims=True) + 1e-12)
        if hyperextends and side == leg:
            hyperextended = dist[:, 0] > 0.985 * (thigh_m + shank_m)
            height[hyperextended] = -0.02
        knee = hip + span / dist * along + bend * height
        joints[f"hip_{side}"] = hip
        joints[f"knee_{side}"] = knee
        joints[f"ankle_{side}"] = ankle
        joints[f"shoulder_{side}"] = hip - 0.5 * towards_plate + 0.25 * up + 0.08 * offset
    return joints, hyperextended


def _observe(
    rng: np.random.Generator,
    cameras: tuple[Camera, Camera],
    joints: dict[str, np.ndarray],
    near_side: str,
    flexion: np.ndarray,
    thigh_dir: dict[str, np.ndarray],
    lost_track: tuple[float, float] | None,
    times: np.ndarray,
) -> dict[str, np.ndarray]:
    """Pose-estimator output per view: ``(n, len(JOINTS), 3)`` of x, y, confidence."""
    n = times.size
    out = {}
    slide = rng.normal(0.0, 0.008)  # metres the hip keypoint slides along the thigh per unit flexion
    for view_number, cam in enumerate(cameras):
        arr = np.full((n, len(JOINTS), 3), np.nan)
        y_offset = rng.normal(0.0, 1.5)
        drift = np.zeros((n, 2))
        for k in range(1, n):
            drift[k] = 0.8 * drift[k - 1] + rng.normal(0, 1.5 * math.sqrt(1 - 0.8**2), 2)
        for j, name in enumerate(JOINTS):
            points = joints[name]
            if name.startswith("hip"):
                points = points + slide * flexion[:, None] * thigh_dir[name.split("_")[1]]
            pix = project_points(cam, points)
            far = not name.endswith(near_side)
            sigma = 2.0 * (1.4 if far else 1.0)
            pix = pix + rng.normal(0, sigma, (n, 2)) + drift
            pix[:, 1] += y_offset
            conf = np.clip(rng.normal(0.82 if not far else 0.62, 0.08, n), 0.05, 0.99)
            outlier = rng.random(n) < (0.008 if not far else 0.015)
            angle = rng.uniform(0, 2 * math.pi, n)
            jump = rng.uniform(8, 30, n)
            pix[outlier] += np.column_stack([np.cos(angle), np.sin(angle)])[outlier] * jump[outlier, None]
            conf[outlier] = rng.uniform(0.25, 0.7, outlier.sum())
            if lost_track is not None and view_number == 0:
                lost = (times >= lost_track[0]) & (times <= lost_track[1])
                pix[lost] += rng.uniform(20, 40) * np.array([1.0, 0.3])
                conf[lost] = rng.uniform(0.45, 0.75, lost.sum())
            missing = rng.random(n) < (0.04 if not far else 0.08)
            pix[missing] = np.nan
            conf[missing] = np.nan
            arr[:, j, :2] = pix
            arr[:, j, 2] = conf
        out[cam.name] = arr
    return out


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
    full_range = _full_range(thigh, shank)
    plan = sled_motion(rng, capacity=capacity, load_fraction=load_fraction, range_m=full_range)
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
    times = _frame_times(rng, camera_hz)
    capture = times + rng.normal(0, 0.003, times.size)
    x_cam = np.interp(capture, plan.time_s, plan.displacement_m)
    hyper = bool(rng.random() < 0.05)
    joints, hyperextended = _body(
        x_cam,
        rail=rail,
        hip_start=hip_start,
        to_camera=to_camera,
        leg=leg,
        thigh_m=thigh,
        shank_m=shank,
        hyperextends=hyper,
    )
    flexion = 1.0 - x_cam / full_range
    thigh_dir = {}
    for side in ("left", "right"):
        d = joints[f"knee_{side}"] - joints[f"hip_{side}"]
        thigh_dir[side] = d / np.linalg.norm(d, axis=1, keepdims=True)
    lost = None
    if rng.random() < 0.03:
        start = rng.uniform(3, 28)
        lost = (start, start + rng.uniform(1.5, 4.0))
    near_side = "left" if to_camera[2, 2] > 0 else "right"
    views = _observe(rng, cameras, joints, near_side, flexion, thigh_dir, lost, times)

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


def _full_range(thigh: float, shank: float) -> float:
    """Sled travel from a 90-degree knee to a 170-degree knee with the ankle 45 degrees off the rail."""
    rest = math.hypot(thigh, shank)
    reach = math.sqrt(thigh**2 + shank**2 - 2 * thigh * shank * math.cos(math.radians(170)))
    # |rest * u + s * r| = reach with the angle between u (ankle->hip) and r (rail) of 45 degrees
    c = math.cos(math.radians(45.0))
    return -rest * c + math.sqrt((rest * c) ** 2 - rest**2 + reach**2)


def generate_cohort(out: Path, *, seed: int, spec: CohortSpec | None = None) -> dict[str, object]:
    """Write a cohort folder (``cohort.json`` + bundles) and ``ground_truth.json``.

    Returns the ground-truth document.
    """
    spec = spec or CohortSpec()
    rng = np.random.default_rng(seed)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cameras = _rig(rng)
    to_camera, hip_start = _machine_frame(rng)
    machine = Machine()
    truth_machine = {
        "moving_mass_fraction": float(rng.uniform(0.8, 0.9)),
        "friction_n": float(rng.uniform(20, 40)),
        "viscous_ns_per_m": float(rng.uniform(10, 25)),
    }
    patients = []
    plan = []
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
