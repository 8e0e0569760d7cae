"""A patient's results as an HL7 FHIR R4 transaction for the electronic record (``GET /api/v1/patients/{id}/fhir/``).

Built with ``fhir.resources``' R4B models (FHIR 4.3.0, R4's technical correction; Bundle, Patient,
Observation, Device and CodeSystem are R4's), so every resource is validated as it is made.

A ``transaction`` Bundle: each entry is a conditional update keyed on a stable identifier
(``PUT Observation?identifier=urn:aclpress:observation|trial-12-peak-force-estimated``), so a FHIR
server that receives it creates the Patient and Observations the first time and updates the same
resources on every re-export. References between entries use their ``urn:uuid`` full URLs, which
the server rewrites to the resources it resolved (FHIR R4, Bundle "Transaction Processing Rules").

Codes: the metrics are defined in the CodeSystem the bundle carries (``urn:aclpress:metric``, each
concept with its definition). LOINC and SNOMED CT were searched for each: no concept matches
leg-press repetitions, peak foot-plate force, sled displacement range or repetition symmetry
exactly, so none is claimed; the tested leg is SNOMED CT's body structure. The camera's estimate
and the machine's measure are Observations of their own Devices (``Observation.device``). An
estimated peak's 95 % interval is two components. Values are rounded to their resolution.
"""

from __future__ import annotations

import uuid
from typing import Any

from fhir.resources.R4B.bundle import Bundle
from fhir.resources.R4B.codesystem import CodeSystem
from fhir.resources.R4B.device import Device
from fhir.resources.R4B.observation import Observation
from fhir.resources.R4B.patient import Patient as FhirPatient
from fhir.resources.R4B.procedure import Procedure

from estimation import percent_symmetry
from patients.models import Patient

from .models import Trial

#: The canonical URL of the project's CodeSystem of metrics (the bundle carries the CodeSystem).
METRIC_SYSTEM = "urn:aclpress:metric"
OBSERVATION_SYSTEM = "urn:aclpress:observation"
DEVICE_SYSTEM = "urn:aclpress:device"
UCUM = "http://unitsofmeasure.org"
SNOMED = "http://snomed.info/sct"
#: SNOMED CT body structures of the tested leg.
LEG_SITES = {"left": ("32153003", "Left lower limb structure"), "right": ("62175007", "Right lower limb structure")}
#: Metric code -> (display, definition, UCUM code, unit shown, decimals kept).
METRICS = {
    "repetitions": (
        "Leg-press repetitions in the test window",
        "Pushes the instrumented machine's rule counts in the test window (Kim et al. 2018, sec. III-E).",
        "{repetitions}",
        "repetitions",
        0,
    ),
    "peak-force": (
        "Peak foot-plate force",
        "The largest foot-plate normal force in the test window, in newtons.",
        "N",
        "N",
        1,
    ),
    "displacement-range": (
        "Sled displacement range",
        "The sled's largest less its smallest displacement in the test window, in metres.",
        "m",
        "m",
        3,
    ),
    "repetition-symmetry": (
        "Repetition symmetry between legs",
        "100 x the smaller over the larger leg's repetitions of one session at one load (eq. 4).",
        "%",
        "%",
        1,
    ),
}
#: Component codes of the same CodeSystem: (display, definition).
COMPONENTS = {
    "load-fraction-bw": ("Stack load", "The weight stack as a percentage of the patient's body weight."),
    "interval-low": ("95 % interval, lower bound", "The lower bound of the estimate's 95 % prediction interval."),
    "interval-high": ("95 % interval, upper bound", "The upper bound of the estimate's 95 % prediction interval."),
}
SOURCES = {
    "estimated": "camera estimate: stereo keypoints and the machine model (AclPress {version}, {method} method)",
    "measured": "instrumented measure: the machine's encoder and force plate, the paper's rules",
}


def _uuid_url(kind: str, key: str) -> str:
    """A stable ``urn:uuid`` per resource (UUID5 of its kind and key): the same in every export."""
    return f"urn:uuid:{uuid.uuid5(uuid.NAMESPACE_URL, f'aclpress:{kind}:{key}')}"


def _entry(kind: str, key: str, resource: Any, search: str) -> dict:
    """A transaction entry: the resource, and its conditional update (``PUT Type?search``)."""
    return {
        "fullUrl": _uuid_url(kind, key),
        "resource": resource.model_dump(mode="json", exclude_none=True),
        "request": {"method": "PUT", "url": f"{resource.get_resource_type()}?{search}"},
    }


def _range(result: dict, field: str) -> float | None:
    values = [v for v in result["displacement"].get(field) or [] if v is not None]
    return max(values) - min(values) if values else None


def _quantity(metric: str, value: float) -> dict:
    _, _, code, unit, decimals = METRICS[metric]
    return {
        "value": round(value, decimals) if decimals else round(value),
        "unit": unit,
        "system": UCUM,
        "code": code,
    }


def _component(code: str, quantity: dict) -> dict:
    display = COMPONENTS[code][0]
    return {
        "code": {"coding": [{"system": METRIC_SYSTEM, "code": code, "display": display}]},
        "valueQuantity": quantity,
    }


def _load_component(load: float | None) -> list[dict]:
    if load is None:
        return []
    return [_component("load-fraction-bw", {"value": round(100 * load, 1), "unit": "%", "system": UCUM, "code": "%"})]


def code_system() -> dict:
    """The transaction entry of the CodeSystem that defines every metric and component code."""
    concepts = [{"code": c, "display": d[0], "definition": d[1]} for c, d in METRICS.items()]
    concepts += [{"code": c, "display": d[0], "definition": d[1]} for c, d in COMPONENTS.items()]
    resource = CodeSystem(
        url=METRIC_SYSTEM,
        name="AclPressMetric",
        title="AclPress leg-press metrics",
        status="active",
        content="complete",
        caseSensitive=True,
        description="What AclPress measures on a leg press after ACL reconstruction, by camera or by the machine.",
        concept=concepts,
    )
    return _entry("codesystem", METRIC_SYSTEM, resource, f"url={METRIC_SYSTEM}")


def _device_key(trial: Trial, side: str) -> str:
    """The Device that made a trial's ``estimated`` or ``measured`` values: the pipeline version or the machine."""
    if side == "estimated":
        return f"camera-estimate-{trial.current_run.pipeline_version}"
    return f"machine-{trial.machine_id or 'unknown'}"


def _device(trial: Trial, side: str) -> Device:
    identifier = [{"system": DEVICE_SYSTEM, "value": _device_key(trial, side)}]
    if side == "estimated":
        return Device(
            identifier=identifier,
            deviceName=[{"name": "AclPress camera estimate", "type": "manufacturer-name"}],
            version=[{"value": trial.current_run.pipeline_version}],
            type={"text": "stereo camera beside a leg press, with AclPress's estimation pipeline"},
        )
    name = trial.machine.name if trial.machine is not None else "instrumented leg press"
    return Device(
        identifier=identifier,
        deviceName=[{"name": name, "type": "user-friendly-name"}],
        type={"text": "leg press with a sled encoder and a foot-plate force sensor"},
    )


def _device_entries(trials: list[Trial]) -> list[dict]:
    """A Device per pipeline version (the camera estimate) and per machine (the instrumented measure)."""
    found: dict[str, dict] = {}
    for trial in trials:
        for side in SOURCES:
            key = _device_key(trial, side)
            if key not in found:
                found[key] = _entry("device", key, _device(trial, side), f"identifier={DEVICE_SYSTEM}|{key}")
    return list(found.values())


def _devices_of(trial: Trial) -> dict[str, str]:
    """The full URL of the Device behind each source of a trial (the same URL its entry carries)."""
    return {side: _uuid_url("device", _device_key(trial, side)) for side in SOURCES}


def _observation(
    patient_url: str, key: str, metric: str, value: float, device_url: str, method: str, effective: str, **more: Any
) -> dict:
    display = METRICS[metric][0]
    resource = Observation(
        identifier=[{"system": OBSERVATION_SYSTEM, "value": key}],
        status="final",
        category=[
            {"coding": [{"system": "http://terminology.hl7.org/CodeSystem/observation-category", "code": "exam"}]}
        ],
        code={"coding": [{"system": METRIC_SYSTEM, "code": metric, "display": display}], "text": display},
        subject={"reference": patient_url},
        effectiveDateTime=effective,
        valueQuantity=_quantity(metric, value),
        method={"text": method},
        device={"reference": device_url},
        **more,
    )
    return _entry("observation", key, resource, f"identifier={OBSERVATION_SYSTEM}|{key}")


def _method(run, side: str) -> str:
    return SOURCES[side].format(version=run.pipeline_version, method=run.method)


def _interval(run) -> list[dict]:
    if run.peak_force_low_n is None or run.peak_force_high_n is None:
        return []
    return [
        _component("interval-low", _quantity("peak-force", run.peak_force_low_n)),
        _component("interval-high", _quantity("peak-force", run.peak_force_high_n)),
    ]


def _trial_entries(patient_url: str, trial: Trial) -> list[dict]:
    """Repetitions, peak force and displacement range of one trial, estimated and measured."""
    run, date = trial.current_run, trial.session.date.isoformat()
    document = run.document()
    site = _leg_site(trial.leg)
    values = {
        "repetitions": (run.reps_estimated, run.reps_measured),
        "peak-force": (run.peak_force_estimated_n, run.peak_force_measured_n),
        "displacement-range": (_range(document, "estimated_m"), _range(document, "measured_m")),
    }
    made_by = _devices_of(trial)
    entries = []
    for metric, pair in values.items():
        for side, value in zip(("estimated", "measured"), pair, strict=True):
            if value is None:
                continue
            components = _load_component(trial.load_fraction_bw)
            if metric == "peak-force" and side == "estimated":
                components += _interval(run)
            key = f"trial-{trial.pk}-{metric}-{side}"
            more = {"bodySite": site, "component": components or None}
            entries.append(
                _observation(patient_url, key, metric, value, made_by[side], _method(run, side), date, **more)
            )
    return entries


def _symmetry_entries(patient_url: str, key: str, load: float | None, left: Trial, right: Trial) -> list:
    """Eq. 4's repetition symmetry of one session at one load, estimated and measured."""
    entries = []
    for side, column in (("estimated", "reps_estimated"), ("measured", "reps_measured")):
        value = percent_symmetry(getattr(right.current_run, column), getattr(left.current_run, column))
        if value is None:
            continue
        name, date = f"{key}-repetition-symmetry-{side}", left.session.date.isoformat()
        device = _devices_of(left)[side]
        method = _method(left.current_run, side)
        more = {"component": _load_component(load) or None}
        entries.append(_observation(patient_url, name, "repetition-symmetry", value, device, method, date, **more))
    return entries


PROCEDURE_SYSTEM = "urn:aclpress:procedure"


def _surgery_entry(patient_url: str, patient: Patient) -> list[dict]:
    """The reconstruction as a completed Procedure on its date, where the patient's record has one.

    The code is text only: no SNOMED CT or LOINC code is claimed that this project has not checked.
    The body site is the involved leg's.
    """
    if patient.surgery_date is None:
        return []
    key = f"patient-{patient.pk}-acl-reconstruction"
    procedure = Procedure(
        identifier=[{"system": PROCEDURE_SYSTEM, "value": key}],
        status="completed",
        code={"text": "Anterior cruciate ligament reconstruction"},
        subject={"reference": patient_url},
        performedDateTime=patient.surgery_date.isoformat(),
        bodySite=[_leg_site(patient.involved_leg)] if patient.involved_leg else None,
    )
    return [_entry("procedure", key, procedure, f"identifier={PROCEDURE_SYSTEM}|{key}")]


def _leg_site(leg: str) -> dict:
    code, display = LEG_SITES[leg]
    return {"coding": [{"system": SNOMED, "code": code, "display": display}]}


def patient_bundle(patient: Patient) -> dict:
    """The FHIR ``transaction`` Bundle of one patient's processed trials, as JSON-ready data."""
    identifier = {"system": f"urn:aclpress:clinic:{patient.clinic_id}:patient", "value": patient.code}
    search = f"identifier={identifier['system']}|{patient.code}"
    patient_entry = _entry("patient", str(patient.pk), FhirPatient(identifier=[identifier]), search)
    trials = list(
        Trial.objects.filter(session__patient=patient, status=Trial.DONE, current_run__isnull=False)
        .select_related("session", "current_run", "machine")
        .order_by("session__week", "processed_at")
    )
    entries = [
        code_system(),
        *_device_entries(trials),
        patient_entry,
        *_surgery_entry(patient_entry["fullUrl"], patient),
    ]
    pairs: dict[tuple[int, float | None], dict[str, Trial]] = {}
    for trial in trials:
        entries += _trial_entries(patient_entry["fullUrl"], trial)
        pairs.setdefault((trial.session_id, trial.load_fraction_bw), {})[trial.leg] = trial  # the last processed
    for (session_id, load), legs in pairs.items():
        if len(legs) == 2:
            key = f"session-{session_id}-load-{load}"
            entries += _symmetry_entries(patient_entry["fullUrl"], key, load, legs["left"], legs["right"])
    return Bundle(type="transaction", entry=entries).model_dump(mode="json", exclude_none=True)
