"""Exports (FHIR, C3D, REDCap, the PDF report): each read back with its format's own library, scoped and audited."""

from __future__ import annotations

import csv
import datetime
import io
import re
import zipfile

import c3d as py_c3d
import ezc3d
import numpy as np
import pytest
from django.test import Client
from fhir.resources.R4B.bundle import Bundle
from numpy.testing import assert_allclose, assert_array_equal
from pypdf import PdfReader

from estimation import AnalogChannel, read_time_series, write_c3d
from patients.models import AuditEvent
from sessions.bundles import import_path
from sessions.criteria import clinic_default_peak
from sessions.models import Session, Trial
from sessions.report import PEAK_NAMES
from sessions.tasks import process_trial


def _process(session: Session, bundle, machine) -> Trial:
    trial = import_path(session, bundle, machine=machine)
    trial.queue()
    process_trial(trial.pk)
    trial.refresh_from_db()
    assert trial.status == Trial.DONE, trial.error
    return trial


@pytest.fixture()
def two_weeks(clinic_world, small_cohort) -> dict[str, Trial]:
    """P01's first two weeks with both legs at 50 % body weight, processed by the worker's task (left1, right2...)."""
    weeks = [
        w for w in sorted((small_cohort / "P01").iterdir()) if (w / "left_50").is_dir() and (w / "right_50").is_dir()
    ]
    trials = {}
    for number, folder in enumerate(weeks[:2], start=1):
        session = clinic_world["session_a"] if number == 1 else None
        if session is None:
            session = Session.objects.create(patient=clinic_world["patient_a"], date=datetime.date(2026, 1, 12), week=2)
        for leg in ("left", "right"):
            trials[f"{leg}{number}"] = _process(session, folder / f"{leg}_50", clinic_world["machine_a"])
    return trials


def _exports(clinic_world, trials) -> list[str]:
    patient, trial = clinic_world["patient_a"], trials["left1"]
    return [
        f"/api/v1/patients/{patient.pk}/fhir/",
        f"/api/v1/patients/{patient.pk}/report.pdf",
        f"/api/v1/trials/{trial.pk}/c3d/",
    ]


def test_it_answers_404_to_another_clinic_and_401_to_nobody(clinic_world, two_weeks) -> None:
    outsider, anonymous = clinic_world["client"](clinic_world["outsider"]), clinic_world["client"]()
    for url in _exports(clinic_world, two_weeks):
        assert outsider.get(url).status_code == 404, url
        assert anonymous.get(url).status_code in (401, 403), url
    records = outsider.get("/api/v1/cohort/redcap/?file=records").content.decode()
    assert "P01" not in records  # the outsider's export holds only their own clinic
    assert outsider.get(f"/api/v1/cohort/redcap/?clinic={clinic_world['clinic_a'].pk}").status_code == 404


def test_it_audits_every_export(clinic_world, two_weeks) -> None:
    colleague = clinic_world["client"](clinic_world["colleague"])
    for url in [*_exports(clinic_world, two_weeks), "/api/v1/cohort/redcap/"]:
        assert colleague.get(url).status_code == 200, url
    events = AuditEvent.objects.filter(action=AuditEvent.EXPORT, patient=clinic_world["patient_a"])
    assert sorted(events.values_list("what", flat=True)) == [
        f"C3D of trial {two_weeks['left1'].pk}",
        "FHIR bundle",
        "PDF report",
        "REDCap export",
    ]


def test_it_exports_a_fhir_bundle_that_fhir_resources_reads_back(clinic_world, two_weeks) -> None:
    response = clinic_world["client"](clinic_world["owner"]).get(
        f"/api/v1/patients/{clinic_world['patient_a'].pk}/fhir/"
    )
    assert response.status_code == 200
    assert response["Content-Type"].startswith("application/fhir+json")
    bundle = Bundle.model_validate_json(response.content)
    assert bundle.type == "collection"
    patient = bundle.entry[0].resource
    assert patient.__resource_type__ == "Patient"
    assert [i.value for i in patient.identifier] == ["P01"] and patient.name is None  # pseudonymous: the code only
    observations = [e.resource for e in bundle.entry[1:]]
    assert all(o.subject.reference == bundle.entry[0].fullUrl for o in observations)
    # 4 trials x 3 metrics x (estimated, measured), and 2 sessions x symmetry x (estimated, measured)
    assert len(observations) == 4 * 3 * 2 + 2 * 2
    assert {o.valueQuantity.code for o in observations} == {"{repetitions}", "N", "m", "%"}


def test_its_fhir_observations_carry_the_runs_values_dates_and_methods(clinic_world, two_weeks) -> None:
    url = f"/api/v1/patients/{clinic_world['patient_a'].pk}/fhir/"
    response = clinic_world["client"](clinic_world["owner"]).get(url)
    observations = [e.resource for e in Bundle.model_validate_json(response.content).entry[1:]]
    run = two_weeks["left1"].current_run
    by_key = {o.identifier[0].value: o for o in observations}
    peak = by_key[f"trial-{two_weeks['left1'].pk}-peak-force-estimated"]
    assert (peak.valueQuantity.code, peak.valueQuantity.system) == ("N", "http://unitsofmeasure.org")
    assert float(peak.valueQuantity.value) == pytest.approx(run.peak_force_estimated_n, abs=1e-9)
    assert peak.method.text.startswith("camera estimate")
    assert str(peak.effectiveDateTime) == "2026-01-05"
    assert peak.bodySite.coding[0].code == "32153003"  # SNOMED CT left lower limb
    reps = by_key[f"trial-{two_weeks['left1'].pk}-repetitions-measured"]
    assert reps.valueQuantity.value == run.reps_measured and reps.method.text.startswith("instrumented measure")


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


REDCAP_FILES = ("records", "dictionary", "arms", "events", "mapping")


def _redcap(client, query: str = "") -> dict[str, list[dict]]:
    response = client.get(f"/api/v1/cohort/redcap/{query}")
    assert response.status_code == 200 and response["Content-Type"] == "application/zip"
    archive = zipfile.ZipFile(io.BytesIO(response.content))
    assert sorted(archive.namelist()) == sorted(f"aclpress_redcap_{name}.csv" for name in REDCAP_FILES)
    return {
        name: list(csv.DictReader(io.StringIO(archive.read(f"aclpress_redcap_{name}.csv").decode())))
        for name in REDCAP_FILES
    }


def _obeys(rule: dict, value: str) -> None:
    """A value REDCap's import accepts for this dictionary row (its validation type, limits and choices)."""
    kind = rule["Text Validation Type OR Show Slider Number"]
    if kind == "integer":
        assert str(int(value)) == value, value
    elif kind in ("number", "number_1dp"):
        if kind == "number_1dp":  # REDCap's number_1dp: digits, a point, one digit
            assert re.fullmatch(r"-?[0-9]+\.[0-9]", value), (rule["Variable / Field Name"], value)
        low, high = rule["Text Validation Min"], rule["Text Validation Max"]
        assert float(low or "-inf") <= float(value) <= float(high or "inf"), (rule["Variable / Field Name"], value)
    elif kind == "date_ymd":
        datetime.date.fromisoformat(value)
    elif rule["Field Type"] == "dropdown":
        choices = rule["Choices, Calculations, OR Slider Labels"].split("|")
        assert value in [c.split(",")[0].strip() for c in choices], value


def _designated(files: dict[str, list[dict]]) -> dict[str, set[str]]:
    """Each event's instruments, after checking that the arms, events and mapping agree with the dictionary."""
    forms = list(dict.fromkeys(row["Form Name"] for row in files["dictionary"]))
    arms = {row["arm_num"] for row in files["arms"]}
    events = {row["unique_event_name"]: row for row in files["events"]}
    assert len(events) == len(files["events"]) and all(row["arm_num"] in arms for row in events.values())
    assert all(re.fullmatch(r"[a-z0-9_]+_arm_[0-9]+", name) for name in events)
    mapped: dict[str, set[str]] = {}
    for row in files["mapping"]:
        assert row["unique_event_name"] in events and row["form"] in forms and row["arm_num"] in arms, row
        mapped.setdefault(row["unique_event_name"], set()).add(row["form"])
    assert set(forms) == {form for found in mapped.values() for form in found}  # every instrument is used
    return mapped


def _consistent_project(files: dict[str, list[dict]]) -> None:
    """REDCap's import rules for a longitudinal project: dictionary, arms, events, mapping and records agree."""
    fields = {row["Variable / Field Name"]: row for row in files["dictionary"]}
    assert files["dictionary"][0]["Variable / Field Name"] == "record_id"  # first field of the first form
    assert all(name == name.lower() and name.replace("_", "").isalnum() for name in fields)
    mapped = _designated(files)
    for record in files["records"]:
        event = record["redcap_event_name"]
        assert event in mapped, event
        filled = {k: v for k, v in record.items() if k not in ("record_id", "redcap_event_name") and v != ""}
        for name, value in filled.items():
            assert fields[name]["Form Name"] in mapped[event], (name, event)  # filled only where designated
            _obeys(fields[name], value)


def test_it_exports_a_complete_redcap_longitudinal_project(clinic_world, two_weeks) -> None:
    """Regression: no events or instrument-event mapping, baseline fields repeated every week, 13 decimals.

    No REDCap library works offline, so the import's own rules are checked."""
    files = _redcap(clinic_world["client"](clinic_world["owner"]))
    _consistent_project(files)
    records = files["records"]
    assert list(records[0])[:2] == ["record_id", "redcap_event_name"]
    assert set(records[0]) - {"redcap_event_name"} == {row["Variable / Field Name"] for row in files["dictionary"]}
    assert [(r["record_id"], r["redcap_event_name"]) for r in records] == [
        ("P01", "baseline_arm_1"),
        ("P01", "week_1_arm_1"),
        ("P01", "week_2_arm_1"),
    ]
    baseline, week1 = records[0], records[1]
    assert (baseline["group"], baseline["involved_leg"], baseline["body_mass_kg"]) == ("aclr", "left", "78.1")
    assert week1["group"] == week1["involved_leg"] == week1["body_mass_kg"] == ""  # baseline fields once
    assert [e["unique_event_name"] for e in files["events"]] == ["baseline_arm_1", "week_1_arm_1", "week_2_arm_1"]
    run = two_weeks["right1"].current_run
    assert int(week1["reps_est_r50"]) == run.reps_estimated and int(week1["reps_meas_r50"]) == run.reps_measured
    assert float(week1["peak_est_r50"]) == pytest.approx(run.peak_force_estimated_n, abs=0.05)  # to 0.1 N
    left = two_weeks["left1"].current_run
    expected = 100 * min(left.reps_measured, run.reps_measured) / max(left.reps_measured, run.reps_measured)
    assert float(week1["sym_meas_50"]) == pytest.approx(expected, abs=0.05)  # written to 0.1 %


def test_it_serves_either_redcap_file_alone(clinic_world, two_weeks) -> None:
    client = clinic_world["client"](clinic_world["owner"])
    dictionary = client.get("/api/v1/cohort/redcap/?file=dictionary")
    assert dictionary.status_code == 200 and dictionary["Content-Type"].startswith("text/csv")
    assert dictionary.content.decode().startswith('"Variable / Field Name"') or dictionary.content.startswith(
        b"Variable"
    )
    for name in ("events", "mapping", "arms"):
        one = client.get(f"/api/v1/cohort/redcap/?file={name}")
        assert one.status_code == 200 and one["Content-Disposition"].endswith(f'aclpress_redcap_{name}.csv"')
    assert client.get("/api/v1/cohort/redcap/?file=everything").status_code == 400


def test_it_makes_a_vector_pdf_report_with_the_criteria_and_sessions(clinic_world, two_weeks) -> None:
    patient = clinic_world["patient_a"]
    response = clinic_world["client"](clinic_world["owner"]).get(f"/api/v1/patients/{patient.pk}/report.pdf")
    assert response.status_code == 200 and response["Content-Type"] == "application/pdf"
    reader = PdfReader(io.BytesIO(response.content))
    text = " ".join(page.extract_text() for page in reader.pages)
    for expected in ("patient P01", "Clinic A", "Return-to-sport criteria", "LSI", "MDC95", "2026-01-12", "Sessions"):
        assert expected in text, expected
    assert "Repetitions, normalised" in text and "Peak force, normalised" in text
    # The table shows the peak the report charts: the clinic's default.
    peak = clinic_default_peak([patient.clinic_id])
    assert f"Peak force charted and tabled: {PEAK_NAMES[peak]}" in " ".join(text.split())
    prefix = "peak_force" if peak == "window" else "repeatable_peak"
    for trial in (two_weeks["left1"], two_weeks["left2"]):  # the charted (involved) leg's numbers, as the table rounds
        run = trial.current_run
        estimated, measured = getattr(run, f"{prefix}_estimated_n"), getattr(run, f"{prefix}_measured_n")
        assert f"{estimated:.0f}" in text and f"{measured:.0f}" in text
    left, right = two_weeks["left2"].current_run, two_weeks["right2"].current_run
    assert f"LSI {100 * left.reps_estimated / right.reps_estimated:.1f} % in week 2" in text
    assert all(not page.images for page in reader.pages)  # the charts are drawn, not pasted as pictures


def test_the_patient_and_trial_pages_link_the_exports(clinic_world, two_weeks) -> None:
    client = Client()
    client.force_login(clinic_world["owner"])
    patient, trial = clinic_world["patient_a"], two_weeks["left1"]
    page = client.get(f"/patients/{patient.pk}/").content.decode()
    assert f"/api/v1/patients/{patient.pk}/report.pdf" in page and f"/api/v1/patients/{patient.pk}/fhir/" in page
    assert f"/api/v1/trials/{trial.pk}/c3d/" in client.get(f"/trials/{trial.pk}/").content.decode()
    assert "/api/v1/cohort/redcap/" in client.get("/cohort/").content.decode()


def test_the_redcap_export_takes_the_same_queries_however_many_trials(
    clinic_world, two_weeks, django_assert_num_queries
) -> None:
    """Pinned at 4: the user's clinics, the trials (summary columns only), the patients, the audit insert."""
    client = clinic_world["client"](clinic_world["owner"])
    with django_assert_num_queries(4):
        assert client.get("/api/v1/cohort/redcap/").status_code == 200
    for trial in list(two_weeks.values())[:2]:  # two more trials (copies sharing the runs)
        trial.pk = None
        trial.save()
    with django_assert_num_queries(4):
        assert client.get("/api/v1/cohort/redcap/").status_code == 200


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
