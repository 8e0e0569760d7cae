"""Writing a trial as C3D, the biomechanics tools' exchange format (Visual3D, OpenSim, Mokka).

C3D holds points sampled at one rate and analog channels at an integer multiple of it
(the C3D User Guide, Motion Lab Systems, "the analog sample rate must be a whole multiple of
the video frame rate"). A camera's frame times and a sensor's sample times are irregular, so
both are resampled, linearly, onto the file's uniform grids; each channel's native rate is
said in its description. The file is written by ``ezc3d`` (Michaud & Begon, JOSS 2021).

A missing point carries residual -1 (the User Guide's "invalid" sample), every analog channel
an explicit SCALE 1 and OFFSET 0 (the values are stored as floats, in their own units), and the
repetitions go to the EVENT group.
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
#: How far a triangulated hip may lie from the fitted rail line (m) and beyond the travelled range
#: along it to be written: half a pelvis width (about 0.18 m) plus triangulation error. Farther,
#: a two-view triangulation went wrong (depth tens of metres off), and the frame is left missing.
PLAUSIBLE_OFF_RAIL_M = 0.3
#: The label of the estimate's point: the hips' midpoint on the fitted rail.
RAIL_POINT = "HIP_RAIL"


@dataclass(frozen=True)
class C3DEvent:
    """A moment of the trial (s, on the camera clock): C3D's EVENT group, grouped by ``context``."""

    label: str
    context: str
    time_s: float
    description: str = ""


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
    events: tuple[C3DEvent, ...] | list[C3DEvent] = (),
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
    events : sequence of C3DEvent
        Written to the EVENT group, their times from the first frame (the file's time zero).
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
        data[:3, k, :] = (_resample_points(times, np.asarray(xyz, dtype=float), grid) * 1000.0).T
        data[3, k, :] = 1.0
    c3d["data"]["points"] = data
    # Residual -1 marks a missing point for every reader; 0, a valid one with no residual computed.
    c3d["data"]["meta_points"]["residuals"] = np.where(np.isnan(data[:1]), -1.0, 0.0)
    parameters["ANALOG"]["RATE"]["value"] = [analog_rate]
    parameters["ANALOG"]["LABELS"]["value"] = [a.label for a in analogs]
    parameters["ANALOG"]["UNITS"]["value"] = [a.unit for a in analogs]
    described = [f"{a.description} (recorded near {a.native_rate_hz:.1f} Hz, resampled)".strip() for a in analogs]
    parameters["ANALOG"]["DESCRIPTIONS"]["value"] = described
    parameters["ANALOG"]["SCALE"]["value"] = [1.0] * len(analogs)
    parameters["ANALOG"]["OFFSET"]["value"] = [0] * len(analogs)
    signals = np.zeros((1, len(analogs), analog_grid.size))
    for k, channel in enumerate(analogs):
        signals[0, k] = np.interp(analog_grid, channel.time_s, channel.values)
    c3d["data"]["analogs"] = signals
    for event in events:
        since_start = float(event.time_s - times[0])
        minutes = int(since_start // 60)
        c3d.add_event(
            [minutes, since_start - 60 * minutes],
            context=event.context,
            label=event.label,
            description=event.description,
        )
    c3d.add_parameter("ACLPRESS", "START_TIME_S", [float(times[0])])
    c3d.add_parameter("ACLPRESS", "DESCRIPTION", [description or "AclPress trial"])
    c3d.write(str(path))
    return C3DLayout(point_rate, analog_rate, frames, float(times[0]))


def trial_channels(
    result: dict,
    *,
    encoder: tuple[np.ndarray, np.ndarray] | None,
    force_plate: tuple[np.ndarray, np.ndarray] | None,
) -> tuple[np.ndarray, dict[str, np.ndarray], list[AnalogChannel], list[C3DEvent]]:
    """A result document as C3D points, analog channels and events, with the trial's sensor logs.

    Points: :data:`RAIL_POINT`, the estimate (:func:`rail_positions`), and the raw two-view
    triangulations of the hips (``hip_left``, ``hip_right``) only where they lie within
    :data:`PLAUSIBLE_OFF_RAIL_M` of the rail and its travelled range. The sensors are moved to the
    camera clock with the result's ``clock_offset_s`` (sensor time minus camera time), and the
    encoder's counts become sled displacement with the machine the run used. The camera's estimated
    displacement and force go along as analog channels, so a tool can compare them with the
    machine's. Events: each counted repetition's start (context ``Counted``), and each push the
    rule does not count or the table flags incomplete (context ``Incomplete``).

    Raises
    ------
    ValueError
        The result has no ``geometry.trajectories`` (a run from before they were recorded).
    """
    block = (result.get("geometry") or {}).get("trajectories")
    if not block or len(block["time_s"]) < 2:
        raise ValueError("this result holds no per-frame joint positions; process the trial again to export it")
    times = np.asarray(block["time_s"], dtype=float)
    raw = {
        name: np.array([p if p is not None else [np.nan] * 3 for p in series], dtype=float).reshape(-1, 3)
        for name, series in block.items()
        if name != "time_s"
    }
    line = _rail_line(result)
    rail = rail_positions(result, times, raw) if line is not None else None
    if rail is None:
        points = raw
    else:
        points = {RAIL_POINT: rail} | {name: _plausible(xyz, line, rail) for name, xyz in raw.items()}
    analogs = _camera_channels(result) + _sensor_channels(result, encoder, force_plate)
    return times, points, analogs, repetition_events(result)


def _sensor_channels(
    result: dict, encoder: tuple[np.ndarray, np.ndarray] | None, force_plate: tuple[np.ndarray, np.ndarray] | None
) -> list[AnalogChannel]:
    """The encoder (as sled displacement through the run's machine) and the plate, on the camera clock."""
    offset = float(result.get("clock_offset_s") or 0.0)
    channels = []
    if encoder is not None:
        used = {k: v for k, v in (result.get("machine") or {}).items() if k in ("r1_m", "encoder_counts_per_rev")}
        t, counts = encoder
        shown = encoder_displacement(counts, Machine(**used))
        channels.append(AnalogChannel("DISP_ENCODER", "m", t - offset, shown, "sled displacement from the encoder"))
    if force_plate is not None:
        t, force = force_plate
        channels.append(AnalogChannel("FORCE_PLATE", "N", t - offset, force, "foot-plate normal force"))
    return channels


def _rail_line(result: dict) -> tuple[np.ndarray, np.ndarray] | None:
    """The fitted rail's ``(origin, unit direction)`` (m), or ``None`` where the result has no line."""
    line = (result.get("geometry") or {}).get("line")
    if not line:
        return None
    return np.asarray(line["origin_m"], dtype=float), np.asarray(line["direction"], dtype=float)


def rail_positions(result: dict, times: np.ndarray, raw: dict[str, np.ndarray]) -> np.ndarray | None:
    """The hips' midpoint on the fitted rail at ``times`` (m, the calibration's world frame), or ``None``.

    The estimated displacement ``d(t)`` (what the force is computed from) placed on the rail line
    ``origin + s direction``: ``s = sign * d(t) + c``, the sign and the offset ``c`` (a median) those
    of the raw hips' midpoint projected on the line. ``None`` where the result has no line (the
    paper's method fits a plane) or no frame has both hips.
    """
    line = _rail_line(result)
    hips = [raw[name] for name in ("hip_left", "hip_right") if name in raw]
    if line is None or len(hips) != 2:
        return None
    origin, direction = line
    along = (0.5 * (hips[0] + hips[1]) - origin) @ direction
    shown = np.array([np.nan if v is None else v for v in result["displacement"]["estimated_m"]], dtype=float)
    known = np.isfinite(shown)
    if known.sum() < 2:
        return None
    d = np.interp(times, np.asarray(result["displacement"]["time_s"], dtype=float)[known], shown[known])
    both = np.isfinite(along) & np.isfinite(d)
    if both.sum() < 2:
        return None
    sign = 1.0 if np.cov(along[both], d[both])[0, 1] >= 0 else -1.0
    s = sign * d + float(np.median(along[both] - sign * d[both]))
    return origin + s[:, None] * direction


def _plausible(xyz: np.ndarray, line: tuple[np.ndarray, np.ndarray], rail: np.ndarray) -> np.ndarray:
    """``xyz`` where it lies near the rail line and its travelled range; missing (nan) elsewhere."""
    origin, direction = line
    along = (xyz - origin) @ direction
    off = np.linalg.norm((xyz - origin) - along[:, None] * direction, axis=1)
    travelled = (rail - origin) @ direction
    low, high = np.nanmin(travelled) - PLAUSIBLE_OFF_RAIL_M, np.nanmax(travelled) + PLAUSIBLE_OFF_RAIL_M
    with np.errstate(invalid="ignore"):
        near = (off <= PLAUSIBLE_OFF_RAIL_M) & (along >= low) & (along <= high)
    return np.where(near[:, None], xyz, np.nan)


def repetition_events(result: dict) -> list[C3DEvent]:
    """Each push of the result's repetition table at its start: ``Counted`` or ``Incomplete``."""
    events = []
    for number, rep in enumerate(result.get("repetitions") or [], start=1):
        counted = bool(rep.get("counted")) and "incomplete" not in (rep.get("flags") or ())
        context = "Counted" if counted else "Incomplete"
        events.append(C3DEvent("Push start", context, float(rep["start_s"]), f"repetition {number}"))
    return events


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
