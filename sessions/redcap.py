"""The clinics' results as a REDCap longitudinal import and its data dictionary (``GET /api/v1/cohort/redcap/``).

REDCap's import format for a longitudinal project is one row per record and event: ``record_id``,
``redcap_event_name`` (the event's unique name, here ``week_N_arm_1``), then one column per field
of the data dictionary. The dictionary is REDCap's 18-column CSV; its first field is the record id.
A field per metric, leg and load present (``reps_est_l50``: repetitions estimated, left leg, 50 %
body weight) keeps every number a study may analyse, each in a column of one type.
"""

from __future__ import annotations

import csv
import io
from collections import defaultdict

from estimation import percent_symmetry
from patients.models import Patient

from .models import Trial

DICTIONARY_COLUMNS = [
    "Variable / Field Name",
    "Form Name",
    "Section Header",
    "Field Type",
    "Field Label",
    "Choices, Calculations, OR Slider Labels",
    "Field Note",
    "Text Validation Type OR Show Slider Number",
    "Text Validation Min",
    "Text Validation Max",
    "Identifier?",
    "Branching Logic (Show field only if...)",
    "Required Field?",
    "Custom Alignment",
    "Question Number (surveys only)",
    "Matrix Group Name",
    "Matrix Ranking?",
    "Field Annotation",
]
FORM = "leg_press"
#: Per-trial metrics: field prefix, label, REDCap validation and the run column of each source.
TRIAL_METRICS = [
    ("reps", "Repetitions", "integer", {"est": "reps_estimated", "meas": "reps_measured"}),
    ("peak", "Peak force (N)", "number", {"est": "peak_force_estimated_n", "meas": "peak_force_measured_n"}),
]
SOURCES = {"est": "camera estimate", "meas": "instrumented measure"}
LEGS = {"left": "l", "right": "r"}


def event_name(week: int) -> str:
    return f"week_{week}_arm_1"


def _field(name: str, label: str, kind: str = "text", validation: str = "", choices: str = "", **more: str) -> dict:
    row = dict.fromkeys(DICTIONARY_COLUMNS, "")
    row |= {"Variable / Field Name": name, "Form Name": FORM, "Field Type": kind, "Field Label": label}
    row |= {
        "Choices, Calculations, OR Slider Labels": choices,
        "Text Validation Type OR Show Slider Number": validation,
    }
    return row | more


def _load_pct(load: float | None) -> int | None:
    return None if load is None else round(100 * load)


def redcap_export(clinic_ids: list[int]) -> tuple[str, str]:
    """The records CSV and the data dictionary CSV of the clinics' current patients."""
    several = len(clinic_ids) > 1
    trials = (
        Trial.objects.filter(
            session__patient__clinic__in=clinic_ids,
            session__patient__archived_at=None,
            status=Trial.DONE,
            current_run__isnull=False,
        )
        .select_related("session__patient", "current_run")
        # Only the summary columns are exported: the result documents and series stay in the database.
        .defer("current_run__result", "current_run__series", "current_run__parameters", "current_run__log")
        .order_by("session__patient__code", "session__week", "processed_at")
    )
    rows: dict[tuple[str, int], dict[str, object]] = {}
    reps: dict[tuple[str, int, int | None], dict[str, Trial]] = defaultdict(dict)
    loads: set[tuple[str, int]] = set()
    for trial in trials:
        patient = trial.session.patient
        record = f"{patient.clinic_id}-{patient.code}" if several else patient.code
        row = rows.setdefault((record, trial.session.week), _record_row(record, trial.session, patient))
        load = _load_pct(trial.load_fraction_bw)
        if load is None:
            continue
        loads.add((LEGS[trial.leg], load))
        for prefix, _, _, columns in TRIAL_METRICS:
            for source, column in columns.items():
                row[f"{prefix}_{source}_{LEGS[trial.leg]}{load}"] = getattr(trial.current_run, column)
        reps[(record, trial.session.week, load)][trial.leg] = trial  # the last processed of the week counts
    for (record, week, load), legs in reps.items():
        if len(legs) == 2:
            for source, column in TRIAL_METRICS[0][3].items():
                value = percent_symmetry(
                    getattr(legs["right"].current_run, column), getattr(legs["left"].current_run, column)
                )
                rows[(record, week)][f"sym_{source}_{load}"] = None if value is None else round(value, 2)
    dictionary = _dictionary(sorted(loads, key=lambda k: (k[1], k[0])))
    names = ["record_id", "redcap_event_name"] + [f["Variable / Field Name"] for f in dictionary[1:]]
    return _csv(names, rows.values()), _csv(DICTIONARY_COLUMNS, dictionary)


def _record_row(record: str, session, patient: Patient) -> dict[str, object]:
    return {
        "record_id": record,
        "redcap_event_name": event_name(session.week),
        "session_date": session.date.isoformat(),
        "group": patient.group,
        "involved_leg": patient.involved_leg or "",
        "body_mass_kg": session.body_mass_kg,
    }


def _dictionary(legs_loads: list[tuple[str, int]]) -> list[dict]:
    fields = [
        _field("record_id", "Patient code (pseudonymous)"),
        _field("session_date", "Session date", validation="date_ymd"),
        _field("group", "Group", "dropdown", choices="aclr, ACL reconstruction | control, Control"),
        _field("involved_leg", "Involved leg", "dropdown", choices="left, Left | right, Right"),
        _field("body_mass_kg", "Body mass (kg)", validation="number", **{"Text Validation Min": "0"}),
    ]
    leg_names = {"l": "left", "r": "right"}
    for leg, load in legs_loads:
        for prefix, label, validation, columns in TRIAL_METRICS:
            for source in columns:
                text = f"{label}, {leg_names[leg]} leg, {load} % BW, {SOURCES[source]}"
                fields.append(
                    _field(
                        f"{prefix}_{source}_{leg}{load}", text, validation=validation, **{"Text Validation Min": "0"}
                    )
                )
    for load in sorted({load for _, load in legs_loads}):
        for source, described in SOURCES.items():
            text = f"Repetition symmetry (%), {load} % BW, {described}"
            limits = {"Text Validation Min": "0", "Text Validation Max": "100"}
            fields.append(_field(f"sym_{source}_{load}", text, validation="number", **limits))
    return fields


def _csv(columns: list[str], rows) -> str:
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: "" if row.get(k) is None else row[k] for k in columns})
    return out.getvalue()
