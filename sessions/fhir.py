"""A patient's results as an HL7 FHIR R4 Bundle for the electronic record (``GET /api/v1/patients/{id}/fhir/``).

Built with ``fhir.resources``' R4B models (FHIR 4.3.0, R4's technical correction: Bundle, Patient
and Observation are R4's), so every resource is validated as it is made. The Patient carries only
the pseudonymous code. Each processed trial gives an Observation per metric and source: the
camera's estimate and, where the machine was instrumented, its measure, told apart by
``method``. Symmetry is a session's (both legs at one load), as in the paper (eq. 4).
"""

from __future__ import annotations

import uuid
from typing import Any

from fhir.resources.R4B.bundle import Bundle
from fhir.resources.R4B.observation import Observation
from fhir.resources.R4B.patient import Patient as FhirPatient

from estimation import percent_symmetry
from patients.models import Patient

from .models import Trial

#: The project's own code system for its metrics (no LOINC code exists for leg-press repetitions).
METRIC_SYSTEM = "urn:aclpress:metric"
UCUM = "http://unitsofmeasure.org"
#: SNOMED CT body structures of the tested leg.
LEG_SITES = {"left": ("32153003", "Left lower limb structure"), "right": ("62175007", "Right lower limb structure")}
#: Metric code -> (display, UCUM code, unit shown).
METRICS = {
    "repetitions": ("Leg-press repetitions in the test window", "{repetitions}", "repetitions"),
    "peak-force": ("Peak foot-plate force", "N", "N"),
    "displacement-range": ("Sled displacement range", "m", "m"),
    "repetition-symmetry": ("Repetition symmetry between legs, 100 x min / max", "%", "%"),
}
METHODS = {
    "estimated": "camera estimate (AclPress {version}, {method} method): stereo keypoints, machine model",
    "measured": "instrumented measure: the machine's encoder and force plate, the paper's rules",
}


def _uuid_url(kind: str, key: str) -> str:
    """A stable ``urn:uuid`` per resource, so a re-export updates rather than duplicates."""
    return f"urn:uuid:{uuid.uuid5(uuid.NAMESPACE_URL, f'aclpress:{kind}:{key}')}"


def _range(result: dict, field: str) -> float | None:
    values = [v for v in result["displacement"].get(field) or [] if v is not None]
    return round(max(values) - min(values), 4) if values else None


def _observation(
    patient_url: str, key: str, metric: str, value: float, side: str, method: str, effective: str, **more: Any
) -> dict:
    display, code, unit = METRICS[metric]
    body = {
        "resourceType": "Observation",
        "identifier": [{"system": "urn:aclpress:observation", "value": key}],
        "status": "final",
        "category": [
            {"coding": [{"system": "http://terminology.hl7.org/CodeSystem/observation-category", "code": "exam"}]}
        ],
        "code": {"coding": [{"system": METRIC_SYSTEM, "code": metric, "display": display}], "text": display},
        "subject": {"reference": patient_url},
        "effectiveDateTime": effective,
        "valueQuantity": {"value": value, "unit": unit, "system": UCUM, "code": code},
        "method": {"text": method},
    }
    return Observation(**(body | more)).model_dump(mode="json", exclude_none=True)


def _load_component(load: float | None) -> list[dict]:
    if load is None:
        return []
    code = {"coding": [{"system": METRIC_SYSTEM, "code": "load-fraction-bw", "display": "Stack load"}]}
    quantity = {"value": round(100 * load, 1), "unit": "% body weight", "system": UCUM, "code": "%"}
    return [{"code": code, "valueQuantity": quantity}]


def _method(run, side: str) -> str:
    return METHODS[side].format(version=run.pipeline_version, method=run.method)


def _trial_entries(patient_url: str, trial: Trial) -> list[dict]:
    """Repetitions, peak force and displacement range of one trial, estimated and measured."""
    run, date = trial.current_run, trial.session.date.isoformat()
    document = run.document()
    code, display = LEG_SITES[trial.leg]
    common = {
        "bodySite": {"coding": [{"system": "http://snomed.info/sct", "code": code, "display": display}]},
        "component": _load_component(trial.load_fraction_bw) or None,
    }
    values = {
        "repetitions": (run.reps_estimated, run.reps_measured),
        "peak-force": (run.peak_force_estimated_n, run.peak_force_measured_n),
        "displacement-range": (_range(document, "estimated_m"), _range(document, "measured_m")),
    }
    entries = []
    for metric, pair in values.items():
        for side, value in zip(("estimated", "measured"), pair, strict=True):
            if value is None:
                continue
            key = f"trial-{trial.pk}-{metric}-{side}"
            note = {}
            if metric == "peak-force" and side == "estimated" and run.peak_force_low_n is not None:
                note = {
                    "note": [{"text": f"95 % interval {run.peak_force_low_n:.0f} to {run.peak_force_high_n:.0f} N"}]
                }
            resource = _observation(patient_url, key, metric, value, side, _method(run, side), date, **common, **note)
            entries.append({"fullUrl": _uuid_url("observation", key), "resource": resource})
    return entries


def _symmetry_entries(patient_url: str, key: str, load: float | None, left: Trial, right: Trial) -> list[dict]:
    """Eq. 4's repetition symmetry of one session at one load, estimated and measured."""
    entries = []
    for side, column in (("estimated", "reps_estimated"), ("measured", "reps_measured")):
        value = percent_symmetry(getattr(right.current_run, column), getattr(left.current_run, column))
        if value is None:
            continue
        name, date = f"{key}-repetition-symmetry-{side}", left.session.date.isoformat()
        resource = _observation(
            patient_url,
            name,
            "repetition-symmetry",
            round(value, 2),
            side,
            _method(left.current_run, side),
            date,
            component=_load_component(load) or None,
        )
        entries.append({"fullUrl": _uuid_url("observation", name), "resource": resource})
    return entries


def patient_bundle(patient: Patient) -> dict:
    """The FHIR ``collection`` Bundle of one patient's processed trials, as JSON-ready data."""
    patient_url = _uuid_url("patient", str(patient.pk))
    identifier = {"system": f"urn:aclpress:clinic:{patient.clinic_id}:patient", "value": patient.code}
    entries = [{"fullUrl": patient_url, "resource": FhirPatient(identifier=[identifier]).model_dump(mode="json")}]
    trials = (
        Trial.objects.filter(session__patient=patient, status=Trial.DONE, current_run__isnull=False)
        .select_related("session", "current_run")
        .order_by("session__week", "processed_at")
    )
    pairs: dict[tuple[int, float | None], dict[str, Trial]] = {}
    for trial in trials:
        entries += _trial_entries(patient_url, trial)
        pairs.setdefault((trial.session_id, trial.load_fraction_bw), {})[trial.leg] = trial  # the last processed
    for (session_id, load), legs in pairs.items():
        if len(legs) == 2:
            entries += _symmetry_entries(
                patient_url, f"session-{session_id}-load-{load}", load, legs["left"], legs["right"]
            )
    return Bundle(type="collection", entry=entries).model_dump(mode="json", exclude_none=True)
