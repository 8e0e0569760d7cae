"""The C3D export: read back by ezc3d and by the independent ``c3d`` package; its points move like a sled."""

from __future__ import annotations

import c3d as py_c3d
import ezc3d
import numpy as np
from numpy.testing import assert_allclose, assert_array_equal

from estimation import AnalogChannel, read_time_series, write_c3d
from sessions.bundles import import_path


def test_the_c3d_writer_resamples_a_known_motion_exactly() -> None:
    """Linear motion and linear sensor ramps: linear resampling is exact, up to C3D's float32 storage.

    float32 keeps 24 bits, so 2,000 mm is stored to about 1e-4 mm and 500 N to about 3e-5 N.
    """
    rng = np.random.default_rng(5)
    times = np.cumsum(rng.uniform(0.1, 0.15, 60))  # an irregular camera near 8 Hz
    hip = np.stack([0.3 * times, 1.0 + 0.1 * times, 2.0 - 0.05 * times], axis=1)
    hip[10] = np.nan
    force_t = np.arange(times[0] - 1, times[-1] + 1, 1 / 192)
    path = "/tmp/aclpress-test-known-motion.c3d"
    layout = write_c3d(
        path,
        point_times=times,
        points={"hip_left": hip},
        analogs=[AnalogChannel("FORCE_PLATE", "N", force_t, 400.0 + 10.0 * force_t, "plate")],
    )
    c3d = ezc3d.c3d(path)
    parameters = c3d["parameters"]
    assert layout.point_rate_hz == 8.0 and parameters["POINT"]["RATE"]["value"][0] == 8.0
    assert parameters["ANALOG"]["RATE"]["value"][0] == 192.0  # 24 x 8 Hz, the first multiple at or above 192 Hz
    assert parameters["POINT"]["UNITS"]["value"] == ["mm"] and parameters["ANALOG"]["UNITS"]["value"] == ["N"]
    grid = times[0] + np.arange(layout.frames) / 8.0
    points = c3d["data"]["points"][:3, 0, :].T
    gap = (grid > times[9]) & (grid < times[11])
    assert np.all(np.isnan(points[gap])) and not np.any(np.isnan(points[~gap]))
    expected = np.stack([0.3 * grid, 1.0 + 0.1 * grid, 2.0 - 0.05 * grid], axis=1) * 1000.0
    assert_allclose(points[~gap], expected[~gap], atol=1e-3)
    analog_grid = times[0] + np.arange(layout.frames * 24) / 192.0
    assert_allclose(c3d["data"]["analogs"][0, 0], 400.0 + 10.0 * analog_grid, atol=1e-3)


def test_it_exports_a_trial_as_c3d_with_its_sensors(clinic_world, two_weeks, small_cohort) -> None:
    trial = two_weeks["left1"]
    response = clinic_world["client"](clinic_world["owner"]).get(f"/api/v1/trials/{trial.pk}/c3d/")
    assert response.status_code == 200 and response["Content-Disposition"].endswith('.c3d"')
    path = "/tmp/aclpress-test-trial.c3d"
    with open(path, "wb") as handle:
        handle.write(response.content)
    c3d = ezc3d.c3d(path)
    parameters = c3d["parameters"]
    assert parameters["POINT"]["LABELS"]["value"] == ["HIP_RAIL", "hip_left", "hip_right"]
    labels = parameters["ANALOG"]["LABELS"]["value"]
    assert labels == ["DISP_CAMERA", "FORCE_CAMERA", "DISP_ENCODER", "FORCE_PLATE"]
    assert parameters["ANALOG"]["UNITS"]["value"] == ["m", "N", "m", "N"]
    # The plate channel is the trial's own force_plate.csv on the analog grid (synth's clocks agree).
    force_t, force = read_time_series(
        (small_cohort / "P01" / "week01" / "left_50" / "force_plate.csv").read_bytes(),
        file="force_plate.csv",
        value_column="force_n",
    )
    start = parameters["ACLPRESS"]["START_TIME_S"]["value"][0]
    rate = parameters["ANALOG"]["RATE"]["value"][0]
    channel = c3d["data"]["analogs"][0, labels.index("FORCE_PLATE")]
    grid = start + np.arange(channel.size) / rate
    assert_allclose(channel, np.interp(grid, force_t, force), atol=1e-3)  # float32 storage of ~1 kN
    # The raw hips go along where plausible (to 0.1 mm rounding plus resampling between frames).
    hips = c3d["data"]["points"][:3, 1, :].T / 1000.0
    frames = trial.current_run.document()["geometry"]["trajectories"]["hip_left"]
    # Each exported point is the stored frames' linear interpolation at its time: 0.1 mm rounding
    # and float32 millimetres. (Medians of the two disagreed by 3 cm in depth, whose noise is tens
    # of centimetres, once the hips' pixels were steadied: the check now compares point by point.)
    times = np.asarray(trial.current_run.document()["geometry"]["trajectories"]["time_s"])
    seen = np.array([p is not None for p in frames])
    stored = np.array([p for p in frames if p], dtype=float)
    point_times = start + np.arange(hips.shape[0]) / parameters["POINT"]["RATE"]["value"][0]
    expected = np.column_stack([np.interp(point_times, times[seen], stored[:, k]) for k in range(3)])
    exported = np.all(np.isfinite(hips), axis=1)
    assert_allclose(hips[exported], expected[exported], atol=1e-3)


def test_a_trial_without_results_has_no_c3d(clinic_world, trial_bundle) -> None:
    trial = import_path(clinic_world["session_a"], trial_bundle, machine=clinic_world["machine_a"])
    response = clinic_world["client"](clinic_world["owner"]).get(f"/api/v1/trials/{trial.pk}/c3d/")
    assert response.status_code == 409 and response["Content-Type"] == "application/json"


def _both_readers(path: str) -> tuple[dict, dict]:
    """The file as ezc3d and as the independent ``c3d`` package read it: points, residuals, analogs, events."""
    e = ezc3d.c3d(path)
    event = e["parameters"]["EVENT"]
    first = {
        "points": e["data"]["points"][:3].transpose(2, 1, 0),  # frame, point, xyz
        "residuals": e["data"]["meta_points"]["residuals"][0].T,
        "analogs": e["data"]["analogs"][0].T,  # sample, channel
        "events": sorted(zip(event["CONTEXTS"]["value"], event["TIMES"]["value"][1].tolist(), strict=True)),
        "labels": e["parameters"]["POINT"]["LABELS"]["value"],
    }
    with open(path, "rb") as handle:
        reader = py_c3d.Reader(handle)
        frames = list(reader.read_frames())
        times = reader.get("EVENT:TIMES").float_array
        contexts = [c.strip() for c in reader.get("EVENT:CONTEXTS").string_array]
        second = {
            "points": np.stack([points[:, :3] for _, points, _ in frames]),
            "residuals": np.stack([points[:, 3] for _, points, _ in frames]),
            "analogs": np.concatenate([analog.T for _, _, analog in frames]),
            "events": sorted(zip(contexts, times[:, 1].astype(float).tolist(), strict=True)),
            "labels": [label.strip() for label in reader.point_labels],
        }
    return first, second


def test_two_independent_c3d_readers_agree_and_the_rail_point_moves_like_a_sled(clinic_world, two_weeks) -> None:
    """Regression: the points were raw triangulations (depth tens of metres off, jumps of 35-55 cm a frame),
    missing points had residual 0, and there were no events."""
    trial = two_weeks["left1"]
    path = "/tmp/aclpress-test-two-readers.c3d"
    with open(path, "wb") as handle:
        handle.write(clinic_world["client"](clinic_world["owner"]).get(f"/api/v1/trials/{trial.pk}/c3d/").content)
    first, second = _both_readers(path)
    assert first["labels"] == second["labels"] == ["HIP_RAIL", "hip_left", "hip_right"]
    missing = first["residuals"] < 0
    assert_array_equal(missing, second["residuals"] < 0)
    assert np.all(np.isnan(first["points"][missing])) and np.all(second["residuals"][missing] == -1)
    # Valid points agree to float32's resolution of millimetres (2 km is stored to 0.1 mm).
    assert_allclose(first["points"][~missing], second["points"][~missing], atol=0.1)
    assert_allclose(first["analogs"], second["analogs"], rtol=1e-6, atol=1e-6)
    assert [c for c, _ in first["events"]] == [c for c, _ in second["events"]]
    assert_allclose([t for _, t in first["events"]], [t for _, t in second["events"]], atol=1e-5)  # float32 seconds
    repetitions = trial.current_run.document()["repetitions"]
    assert len(first["events"]) == len(repetitions) > 0
    assert {context for context, _ in first["events"]} <= {"Counted", "Incomplete"}
    # The estimate moves like the sled: never faster than 2 m/s (a leg press moves at most about 1 m/s).
    rate = ezc3d.c3d(path)["parameters"]["POINT"]["RATE"]["value"][0]
    rail = first["points"][:, 0, :] / 1000.0
    assert np.isfinite(rail).all(axis=1).mean() > 0.95
    steps = np.linalg.norm(np.diff(rail, axis=0), axis=1)
    assert np.nanmax(steps) * rate < 2.0
