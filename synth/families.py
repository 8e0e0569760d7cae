"""The two families of synthetic cohorts: one to tune the estimator on, one held out to report on.

They differ in physics and capture, not only in seed (docs/methods.md lists which constants
were tuned on which):

============================  =====================================  ==========================================
                              ``tuning``                             ``held_out``
============================  =====================================  ==========================================
machine                       Body Masters MD-122 geometry           a heavier sled, steeper rail, 2.4:1 pulleys
friction                      Coulomb (tanh) + viscous               Stribeck: breakaway, then Coulomb + viscous
push profile                  minimum jerk                           asymmetric (fast rise, long deceleration)
failed pushes                 sometimes the last, 55-80 % of range   often the last, sometimes mid-set, 30-80 %
pace over the weeks           fixed per patient                      faster and less fatigue as weeks pass
hips                          ride rigidly with the sled             0.8-1.0x the travel, lagging, pelvis tilts
camera                        yawed, pitched 6-14 degrees            pitched 12-22, rolled 3-8 degrees
stereo pair                   horizontal baseline                    3-cm vertical offset, 1-degree misalignment
frame times                   gamma intervals, 3 % dropped           periodic jitter, bursts of dropped frames
keypoint noise                white jitter, AR(1) drift              jitter correlated across joints, slow drift
============================  =====================================  ==========================================
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Family:
    """The knobs that make a family."""

    name: str
    #: Machine geometry written to trial.json (the clinic knows it); friction and moving mass are hidden.
    machine: dict[str, float]
    stribeck: bool
    profile: str
    failed_last: float
    failed_mid: float
    failed_range: tuple[float, float]
    weekly_pace: bool
    hip_gain: tuple[float, float]
    hip_lag_s: tuple[float, float]
    pelvic_tilt_deg: tuple[float, float]
    pitch_deg: tuple[float, float]
    roll_deg: tuple[float, float]
    vertical_baseline_m: tuple[float, float]
    rig_misalignment_rad: float
    periodic_frames: bool
    correlated_jitter: bool
    #: Where the resting leg's foot is: carried with the seat (both families), or standing still on
    #: the floor beside the machine (a robustness check: ``dataclasses.replace(family, ...)``).
    resting_foot_on_floor: bool = False


_MD122 = {
    "name": "Body Masters MD-122",
    "sled_mass_kg": 32.0,
    "pulley_inertia_kgm2": 0.015,
    "r1_m": 0.045,
    "r2_m": 0.09,
    "alpha_deg": 20.0,
    "beta_deg": 15.0,
    "encoder_counts_per_rev": 40000.0,
}

TUNING = Family(
    name="tuning",
    machine=_MD122,
    stribeck=False,
    profile="min_jerk",
    failed_last=0.25,
    failed_mid=0.0,
    failed_range=(0.55, 0.8),
    weekly_pace=False,
    hip_gain=(1.0, 1.0),
    hip_lag_s=(0.0, 0.0),
    pelvic_tilt_deg=(0.0, 0.0),
    pitch_deg=(6.0, 14.0),
    roll_deg=(0.0, 0.0),
    vertical_baseline_m=(0.0, 0.0),
    rig_misalignment_rad=0.002,
    periodic_frames=False,
    correlated_jitter=False,
)

HELD_OUT = Family(
    name="held_out",
    machine={
        "name": "Incline plate-loaded press",
        "sled_mass_kg": 45.0,
        "pulley_inertia_kgm2": 0.03,
        "r1_m": 0.05,
        "r2_m": 0.12,
        "alpha_deg": 10.0,
        "beta_deg": 25.0,
        "encoder_counts_per_rev": 8192.0,
    },
    stribeck=True,
    profile="asymmetric",
    failed_last=0.45,
    failed_mid=0.04,
    failed_range=(0.3, 0.8),
    weekly_pace=True,
    hip_gain=(0.8, 1.0),
    hip_lag_s=(0.03, 0.09),
    pelvic_tilt_deg=(4.0, 10.0),
    pitch_deg=(12.0, 22.0),
    roll_deg=(3.0, 8.0),
    vertical_baseline_m=(0.02, 0.035),
    rig_misalignment_rad=0.017,
    periodic_frames=True,
    correlated_jitter=True,
)

FAMILIES = {f.name: f for f in (TUNING, HELD_OUT)}
