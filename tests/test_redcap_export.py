"""The REDCap export: a longitudinal project's five files, checked against REDCap's import rules."""

from __future__ import annotations

import csv
import datetime
import io
import re
import zipfile

import pytest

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
