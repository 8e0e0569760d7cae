"""Writing a trial as C3D, the biomechanics tools' exchange format (Visual3D, OpenSim, Mokka).

C3D holds points sampled at one rate and analog channels at an integer multiple of it
(the C3D User Guide, Motion Lab Systems, "the analog sample rate must be a whole multiple of
the video frame rate"). A camera's frame times and a sensor's sample times are irregular, so
both are resampled, linearly, onto the file's uniform grids; each channel's native rate is
said in its description. The file is written by ``ezc3d`` (Michaud & Begon, JOSS 2021).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import ezc3d
import numpy as np

from ..machine import Machine
from ..scoring import encoder_displacement

#: C3D's convention for point coordinates (every reader above expects millimetres).
POINT_UNIT = "mm"


@dataclass(frozen=True)
class AnalogChannel:
    """One sensor series for the file: irregular samples, resampled onto the analog grid."""

    label: str
    unit: str
    time_s: np.ndarray
    values: np.ndarray
    description: str = ""

    @property
    def native_rate_hz(self) -> float:
        return 1.0 / float(np.median(np.diff(self.time_s)))


@dataclass(frozen=True)
class C3DLayout:
    """What was written: the grids' rates and lengths and the first frame's time."""

    point_rate_hz: float
    analog_rate_hz: float
    frames: int
    start_time_s: float


def _resample_points(times: np.ndarray, points: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Linear interpolation of (n, 3) points at ``grid``; a grid time next to a missing frame stays missing."""
    out = np.full((grid.size, 3), np.nan)
    finite = np.all(np.isfinite(points), axis=1)
    index = np.clip(np.searchsorted(times, grid, side="right") - 1, 0, times.size - 2)
    weight = np.clip((grid - times[index]) / (times[index + 1] - times[index]), 0.0, 1.0)[:, None]
    both = finite[index] & finite[index + 1]
    out[both] = ((1.0 - weight) * points[index] + weight * points[index + 1])[both]
    return out


def write_c3d(
    path: Path | str,
    *,
    point_times: np.ndarray,
    points: dict[str, np.ndarray],
    analogs: list[AnalogChannel],
    description: str = "",
) -> C3DLayout:
    """Write triangulated joints as C3D points and sensor series as analog channels.

    Parameters
    ----------
    path : path-like
        The ``.c3d`` file to write.
    point_times : ndarray, shape (n,)
        Camera frame times (s), increasing; the point rate is the nearest whole number to their
        median rate (at least 1 Hz).
    points : dict of str to ndarray, shape (n, 3)
        Each joint's position in metres (``nan`` for a missing frame), written in millimetres; a
        grid time next to a missing frame is a missing point (residual -1).
    analogs : list of AnalogChannel
        Sensor series on the camera clock. The analog rate is the smallest whole multiple of the
        point rate at or above the fastest channel's median rate; outside a channel's recording
        its edge value is held.
    description : str
        Goes to the file's ``ACLPRESS:DESCRIPTION`` parameter.

    Returns
    -------
    C3DLayout
    """
    times = np.asarray(point_times, dtype=float)
    if times.ndim != 1 or times.size < 2 or np.any(np.diff(times) <= 0):
        raise ValueError("point_times must hold two or more increasing times")
    point_rate = max(1.0, float(np.round(1.0 / np.median(np.diff(times)))))
    frames = int(np.floor((times[-1] - times[0]) * point_rate)) + 1
    grid = times[0] + np.arange(frames) / point_rate
    fastest = max((a.native_rate_hz for a in analogs), default=point_rate)
    per_frame = max(1, int(np.ceil(fastest / point_rate - 1e-9)))
    analog_rate = point_rate * per_frame
    analog_grid = times[0] + np.arange(frames * per_frame) / analog_rate

    c3d = ezc3d.c3d()
    parameters = c3d["parameters"]
    parameters["POINT"]["RATE"]["value"] = [point_rate]
    parameters["POINT"]["LABELS"]["value"] = list(points)
    parameters["POINT"]["UNITS"]["value"] = [POINT_UNIT]
    data = np.zeros((4, len(points), frames))
    for k, xyz in enumerate(points.values()):
        # ezc3d writes a NaN coordinate as C3D's missing point (residual -1) and reads it back as NaN.
        data[:3, k, :] = (_resample_points(times, np.asarray(xyz, dtype=float), grid) * 1000.0).T
        data[3, k, :] = 1.0
    c3d["data"]["points"] = data
    parameters["ANALOG"]["RATE"]["value"] = [analog_rate]
    parameters["ANALOG"]["LABELS"]["value"] = [a.label for a in analogs]
    parameters["ANALOG"]["UNITS"]["value"] = [a.unit for a in analogs]
    described = [f"{a.description} (recorded near {a.native_rate_hz:.1f} Hz, resampled)".strip() for a in analogs]
    parameters["ANALOG"]["DESCRIPTIONS"]["value"] = described
    signals = np.zeros((1, len(analogs), analog_grid.size))
    for k, channel in enumerate(analogs):
        signals[0, k] = np.interp(analog_grid, channel.time_s, channel.values)
    c3d["data"]["analogs"] = signals
    c3d.add_parameter("ACLPRESS", "START_TIME_S", [float(times[0])])
    c3d.add_parameter("ACLPRESS", "DESCRIPTION", [description or "AclPress trial"])
    c3d.write(str(path))
    return C3DLayout(point_rate, analog_rate, frames, float(times[0]))


def trial_channels(
    result: dict,
    *,
    encoder: tuple[np.ndarray, np.ndarray] | None,
    force_plate: tuple[np.ndarray, np.ndarray] | None,
) -> tuple[np.ndarray, dict[str, np.ndarray], list[AnalogChannel]]:
    """A result document's joints and a trial's sensor logs as C3D points and analog channels.

    The sensors are moved to the camera clock with the result's ``clock_offset_s`` (sensor time
    minus camera time) and the encoder's counts become sled displacement with the machine the run
    used. The camera's estimated displacement and force go along as analog channels, so a tool
    can compare them with the machine's.

    Raises
    ------
    ValueError
        The result has no ``geometry.trajectories`` (a run from before they were recorded).
    """
    block = (result.get("geometry") or {}).get("trajectories")
    if not block or len(block["time_s"]) < 2:
        raise ValueError("this result holds no per-frame joint positions; process the trial again to export it")
    points = {
        name: np.array([p if p is not None else [np.nan] * 3 for p in series], dtype=float).reshape(-1, 3)
        for name, series in block.items()
        if name != "time_s"
    }
    offset = float(result.get("clock_offset_s") or 0.0)
    analogs = _camera_channels(result)
    if encoder is not None:
        used = {k: v for k, v in (result.get("machine") or {}).items() if k in ("r1_m", "encoder_counts_per_rev")}
        machine = Machine(**used)
        t, counts = encoder
        shown = encoder_displacement(counts, machine)
        analogs.append(AnalogChannel("DISP_ENCODER", "m", t - offset, shown, "sled displacement from the encoder"))
    if force_plate is not None:
        t, force = force_plate
        analogs.append(AnalogChannel("FORCE_PLATE", "N", t - offset, force, "foot-plate normal force"))
    return np.asarray(block["time_s"], dtype=float), points, analogs


def _camera_channels(result: dict) -> list[AnalogChannel]:
    """The result's estimated displacement and force, where they have two finite samples."""
    channels = []
    series = (("displacement", "estimated_m", "DISP_CAMERA", "m"), ("force", "estimated_n", "FORCE_CAMERA", "N"))
    for key, field, label, unit in series:
        values = np.array([np.nan if v is None else v for v in result[key][field]], dtype=float)
        times = np.asarray(result[key]["time_s"], dtype=float)
        ok = np.isfinite(values)
        if ok.sum() >= 2:
            channels.append(AnalogChannel(label, unit, times[ok], values[ok], f"camera estimate of the sled {key}"))
    return channels
