"""Exports (FHIR, the PDF report, and all of them scoped and audited): each read back with its format's library."""

from __future__ import annotations

import datetime
import io
import json
import os
import subprocess
from pathlib import Path

import pytest
from django.test import Client
from fhir.resources.R4B.bundle import Bundle
from pypdf import PdfReader

from patients.models import AuditEvent, Patient
from sessions.criteria import clinic_default_peak
from sessions.progress import PEAK_SHORT
from sessions.report import PEAK_NAMES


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


def _fhir(clinic_world) -> bytes:
    response = clinic_world["client"](clinic_world["owner"]).get(
        f"/api/v1/patients/{clinic_world['patient_a'].pk}/fhir/"
    )
    assert response.status_code == 200
    assert response["Content-Type"].startswith("application/fhir+json")
    return response.content


def _of_type(bundle: Bundle, kind: str) -> list:
    return [e.resource for e in bundle.entry if e.resource.__resource_type__ == kind]


def _codes_defined_and_references_inside(bundle: Bundle) -> None:
    """Every code the bundle uses its CodeSystem defines; every Observation points at its Patient and a Device."""
    (codes,) = _of_type(bundle, "CodeSystem")
    assert all(c.definition for c in codes.concept)
    observations = _of_type(bundle, "Observation")
    urls = {
        kind: {e.fullUrl for e in bundle.entry if e.resource.__resource_type__ == kind}
        for kind in ("Patient", "Device")
    }
    assert all(o.subject.reference in urls["Patient"] for o in observations)
    assert all(o.device.reference in urls["Device"] for o in observations)
    used = {c.code for o in observations for c in o.code.coding}
    used |= {c.code for o in observations for p in o.component or [] for c in p.code.coding}
    assert used <= {c.code for c in codes.concept}


def test_it_exports_a_fhir_transaction_that_fhir_resources_reads_back(clinic_world, two_weeks) -> None:
    """Regression: a ``collection`` Bundle, which a FHIR server stores as one opaque document."""
    bundle = Bundle.model_validate_json(_fhir(clinic_world))
    assert bundle.type == "transaction"
    assert all(e.request.method == "PUT" and "?" in e.request.url for e in bundle.entry)  # conditional updates
    (patient,) = _of_type(bundle, "Patient")
    assert [i.value for i in patient.identifier] == ["P01"] and patient.name is None  # pseudonymous: the code only
    _codes_defined_and_references_inside(bundle)
    observations = _of_type(bundle, "Observation")
    # 4 trials x 3 metrics x (estimated, measured), and 2 sessions x symmetry x (estimated, measured)
    assert len(observations) == 4 * 3 * 2 + 2 * 2
    assert {o.valueQuantity.code for o in observations} == {"{repetitions}", "N", "m", "%"}


def _devices(bundle: Bundle) -> dict:
    return {e.fullUrl: e.resource for e in bundle.entry if e.resource.__resource_type__ == "Device"}


def _components(observation) -> dict[str, float]:
    return {p.code.coding[0].code: float(p.valueQuantity.value) for p in observation.component}


def test_its_fhir_observations_carry_the_runs_values_devices_and_intervals(clinic_world, two_weeks) -> None:
    run = two_weeks["left1"].current_run
    # As a calibrated machine's run carries it (the test machine is not calibrated): a 95 % interval.
    run.peak_force_low_n, run.peak_force_high_n = 0.9 * run.peak_force_estimated_n, 1.1 * run.peak_force_estimated_n
    run.save(update_fields=["peak_force_low_n", "peak_force_high_n"])
    bundle = Bundle.model_validate_json(_fhir(clinic_world))
    by_key = {o.identifier[0].value: o for o in _of_type(bundle, "Observation")}
    devices = _devices(bundle)
    peak = by_key[f"trial-{two_weeks['left1'].pk}-peak-force-estimated"]
    assert (peak.valueQuantity.code, peak.valueQuantity.system) == ("N", "http://unitsofmeasure.org")
    assert float(peak.valueQuantity.value) == pytest.approx(run.peak_force_estimated_n, abs=0.05)  # to 0.1 N
    assert peak.method.text.startswith("camera estimate")
    assert devices[peak.device.reference].version[0].value == run.pipeline_version
    assert str(peak.effectiveDateTime) == "2026-01-05"
    assert peak.bodySite.coding[0].code == "32153003"  # SNOMED CT left lower limb
    parts = _components(peak)
    assert parts["load-fraction-bw"] == 50.0
    assert parts["interval-low"] == pytest.approx(run.peak_force_low_n, abs=0.05)
    assert parts["interval-high"] == pytest.approx(run.peak_force_high_n, abs=0.05)
    reps = by_key[f"trial-{two_weeks['left1'].pk}-repetitions-measured"]
    assert reps.valueQuantity.value == run.reps_measured and reps.method.text.startswith("instrumented measure")
    assert devices[reps.device.reference].deviceName[0].name == "MD-122"
    assert peak.device.reference != reps.device.reference


def _apply_transaction(store: dict, bundle: dict) -> dict[str, int]:
    """FHIR's conditional update on an in-memory server: no match creates, one match updates, more is a 412.

    References to an entry's ``fullUrl`` are rewritten to the resolved resource, as a server does.
    """
    resolved, outcome = {}, {"created": 0, "updated": 0}
    for entry in bundle["entry"]:
        kind, search = entry["request"]["url"].split("?")
        name, wanted = search.split("=", 1)
        key = "url" if name == "url" else "identifier"
        matches = [
            rid
            for (rtype, rid), resource in store.items()
            if rtype == kind
            and (
                resource.get("url") == wanted
                if key == "url"
                else any(f"{i['system']}|{i['value']}" == wanted for i in resource.get("identifier", []))
            )
        ]
        assert len(matches) <= 1, f"412: {entry['request']['url']} matches {len(matches)}"
        rid = matches[0] if matches else f"{kind}-{len(store) + 1}"
        outcome["updated" if matches else "created"] += 1
        resolved[entry["fullUrl"]] = f"{kind}/{rid}"
        store[(kind, rid)] = entry["resource"]
    for resource in store.values():
        for field in ("subject", "device"):
            if field in resource:
                resource[field]["reference"] = resolved.get(resource[field]["reference"], resource[field]["reference"])
    return outcome


def test_a_second_fhir_export_updates_and_creates_nothing(clinic_world, two_weeks) -> None:
    """Regression: a re-export could not update anything without the integrator's own conditional updates."""
    store: dict = {}
    first = _apply_transaction(store, json.loads(_fhir(clinic_world)))
    assert first == {"created": len(store), "updated": 0}
    second = _apply_transaction(store, json.loads(_fhir(clinic_world)))
    assert second == {"created": 0, "updated": len(store)}
    observations = [r for (kind, _), r in store.items() if kind == "Observation"]
    assert all(o["subject"]["reference"].startswith("Patient/") for o in observations)
    assert all(o["device"]["reference"].startswith("Device/") for o in observations)


def test_the_fhir_bundle_carries_the_surgery_as_a_procedure(clinic_world, two_weeks) -> None:
    assert _of_type(Bundle.model_validate_json(_fhir(clinic_world)), "Procedure") == []  # no date, no Procedure
    Patient.objects.filter(pk=clinic_world["patient_a"].pk).update(surgery_date=datetime.date(2025, 11, 3))
    bundle = Bundle.model_validate_json(_fhir(clinic_world))
    (procedure,) = _of_type(bundle, "Procedure")
    (patient_entry,) = [e for e in bundle.entry if e.resource.__resource_type__ == "Patient"]
    assert procedure.status == "completed" and str(procedure.performedDateTime) == "2025-11-03"
    assert procedure.subject.reference == patient_entry.fullUrl
    assert procedure.bodySite[0].coding[0].code == "32153003"  # the involved leg: left lower limb structure
    _codes_defined_and_references_inside(bundle)


def test_the_fhir_bundle_validates_under_the_npm_fhir_validator(clinic_world, two_weeks, tmp_path) -> None:
    """The R4 (4.0.1) structure definitions the npm ``fhir`` package bundles; ``make fhir-validator`` installs it."""
    modules = Path(
        os.environ.get("ACLPRESS_NODE_MODULES", Path.home() / ".cache" / "aclpress" / "npm" / "node_modules")
    )
    if not (modules / "fhir").is_dir():
        pytest.fail(f"the npm fhir validator is missing in {modules}: run `make fhir-validator`")
    Patient.objects.filter(pk=clinic_world["patient_a"].pk).update(surgery_date=datetime.date(2025, 11, 3))
    bundle = tmp_path / "bundle.json"
    bundle.write_bytes(_fhir(clinic_world))  # with the surgery's Procedure
    script = (
        "const {Fhir} = require('fhir'); const fs = require('fs');"
        "const result = new Fhir().validate(JSON.parse(fs.readFileSync(process.argv[1])), {errorOnUnexpected: true});"
        "console.log(JSON.stringify(result));"
    )
    done = subprocess.run(
        ["node", "-e", script, str(bundle)],
        capture_output=True,
        text=True,
        env=dict(os.environ, NODE_PATH=str(modules)),
    )
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    errors = [m for m in result["messages"] if m["severity"] == "error"]
    assert errors == [] and result["valid"], result["messages"][:10]


def test_it_makes_a_vector_pdf_report_with_the_criteria_and_sessions(clinic_world, two_weeks) -> None:
    patient = clinic_world["patient_a"]
    response = clinic_world["client"](clinic_world["owner"]).get(f"/api/v1/patients/{patient.pk}/report.pdf")
    assert response.status_code == 200 and response["Content-Type"] == "application/pdf"
    reader = PdfReader(io.BytesIO(response.content))
    text = " ".join(page.extract_text() for page in reader.pages)
    for expected in ("patient P01", "Clinic A", "Return-to-sport criteria", "LSI", "MDC95", "2026-01-12", "Sessions"):
        assert expected in text, expected
    # The table and charts show the peak the report charts: the clinic's default.
    peak = clinic_default_peak([patient.clinic_id])
    assert "Repetitions, normalised" in text and f"{PEAK_SHORT[peak]}, normalised" in text
    assert "LSI, repetitions" in text and "clinic's threshold 90 %" in text  # the criterion charted, its key
    assert f"Peak force charted and tabled: {PEAK_NAMES[peak]}" in " ".join(text.split())
    prefix = "peak_force" if peak == "window" else "repeatable_peak"
    for trial in (two_weeks["left1"], two_weeks["left2"]):  # the charted (involved) leg's numbers, as the table rounds
        run = trial.current_run
        estimated, measured = getattr(run, f"{prefix}_estimated_n"), getattr(run, f"{prefix}_measured_n")
        assert f"{estimated:.0f}" in text and f"{measured:.0f}" in text
    left, right = two_weeks["left2"].current_run, two_weeks["right2"].current_run
    assert f"LSI {100 * left.reps_estimated / right.reps_estimated:.0f} % in week 2" in text
    assert all(not page.images for page in reader.pages)  # the charts are drawn, not pasted as pictures


def test_the_patient_and_trial_pages_link_the_exports(clinic_world, two_weeks) -> None:
    client = Client()
    client.force_login(clinic_world["owner"])
    patient, trial = clinic_world["patient_a"], two_weeks["left1"]
    page = client.get(f"/patients/{patient.pk}/").content.decode()
    assert f"/api/v1/patients/{patient.pk}/report.pdf" in page and f"/api/v1/patients/{patient.pk}/fhir/" in page
    assert f"/api/v1/trials/{trial.pk}/c3d/" in client.get(f"/trials/{trial.pk}/").content.decode()
    assert "/api/v1/cohort/redcap/" in client.get("/cohort/").content.decode()
