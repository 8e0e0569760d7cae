"""The clinics' results as a REDCap longitudinal project: records, data dictionary, arms, events, mapping.

REDCap's import format for a longitudinal project is one row per record and event: ``record_id``,
``redcap_event_name`` (the event's unique name: ``baseline_arm_1``, ``week_N_arm_1``), then one
column per field of the data dictionary. The dictionary is REDCap's 18-column CSV; its first field
is the record id, on the first instrument. Two instruments: ``baseline`` (group, involved leg, body
mass, surgery date), filled once in the baseline event, and ``leg_press``, filled in each week's
event. A field per metric, leg and load present (``reps_est_l50``: repetitions estimated, left leg,
50 % body weight) keeps every number a study may analyse, each in a column of one type. The arms,
events and instrument-event mapping are REDCap's own upload CSVs (Project Setup: "Define My Events"
and "Designate Instruments for My Events"), so a new project is set up from the files alone.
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
BASELINE_FORM, WEEKLY_FORM = "baseline", "leg_press"
BASELINE_EVENT = "baseline_arm_1"
#: Per-trial metrics: field prefix, label, REDCap validation and the run column of each source.
#: Peak forces go to 0.1 N (``number_1dp``): the plate resolves well under a newton, the camera's
#: estimate is good to a few per cent; more digits would only be noise.
TRIAL_METRICS = [
    ("reps", "Repetitions", "integer", {"est": "reps_estimated", "meas": "reps_measured"}),
    ("peak", "Peak force (N)", "number_1dp", {"est": "peak_force_estimated_n", "meas": "peak_force_measured_n"}),
]
SOURCES = {"est": "camera estimate", "meas": "instrumented measure"}
LEGS = {"left": "l", "right": "r"}


def event_name(week: int) -> str:
    return f"week_{week}_arm_1"


def _one_decimal(value: float | None) -> str | None:
    return None if value is None else f"{value:.1f}"


def _field(
    name: str,
    label: str,
    kind: str = "text",
    validation: str = "",
    choices: str = "",
    *,
    form: str = WEEKLY_FORM,
    **more,
) -> dict:
    row = dict.fromkeys(DICTIONARY_COLUMNS, "")
    row |= {"Variable / Field Name": name, "Form Name": form, "Field Type": kind, "Field Label": label}
    row |= {
        "Choices, Calculations, OR Slider Labels": choices,
        "Text Validation Type OR Show Slider Number": validation,
    }
    return row | more


def _load_pct(load: float | None) -> int | None:
    return None if load is None else round(100 * load)


def redcap_export(clinic_ids: list[int]) -> dict[str, str]:
    """The clinics' current patients as REDCap CSVs: ``records``, ``dictionary``, ``arms``, ``events``, ``mapping``."""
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
    baselines: dict[str, dict[str, object]] = {}
    reps: dict[tuple[str, int, int | None], dict[str, Trial]] = defaultdict(dict)
    loads: set[tuple[str, int]] = set()
    for trial in trials:
        patient = trial.session.patient
        record = f"{patient.clinic_id}-{patient.code}" if several else patient.code
        baselines.setdefault(record, _baseline_row(record, patient))
        row = rows.setdefault((record, trial.session.week), _week_row(record, trial.session))
        load = _load_pct(trial.load_fraction_bw)
        if load is None:
            continue
        loads.add((LEGS[trial.leg], load))
        for prefix, _, _, columns in TRIAL_METRICS:
            for source, column in columns.items():
                value = getattr(trial.current_run, column)
                row[f"{prefix}_{source}_{LEGS[trial.leg]}{load}"] = _one_decimal(value) if prefix == "peak" else value
        reps[(record, trial.session.week, load)][trial.leg] = trial  # the last processed of the week counts
    for (record, week, load), legs in reps.items():
        if len(legs) == 2:
            for source, column in TRIAL_METRICS[0][3].items():
                value = percent_symmetry(
                    getattr(legs["right"].current_run, column), getattr(legs["left"].current_run, column)
                )
                rows[(record, week)][f"sym_{source}_{load}"] = _one_decimal(value)
    dictionary = _dictionary(sorted(loads, key=lambda k: (k[1], k[0])))
    names = ["record_id", "redcap_event_name"] + [f["Variable / Field Name"] for f in dictionary[1:]]
    ordered = sorted([*baselines.values(), *rows.values()], key=_record_order)
    weeks = sorted({week for _, week in rows})
    return {
        "records": _csv(names, ordered),
        "dictionary": _csv(DICTIONARY_COLUMNS, dictionary),
        "arms": _csv(["arm_num", "name"], [{"arm_num": 1, "name": "Programme"}]),
        "events": _csv(EVENT_COLUMNS, _events(weeks)),
        "mapping": _csv(["arm_num", "unique_event_name", "form"], _mapping(weeks)),
    }


#: REDCap's event upload columns (Define My Events, "Upload events (CSV)").
EVENT_COLUMNS = ["event_name", "arm_num", "day_offset", "offset_min", "offset_max", "unique_event_name"]


def _events(weeks: list[int]) -> list[dict]:
    """The baseline event, then a week's event for each week any record has (day offsets a week apart)."""
    events = [{"event_name": "Baseline", "arm_num": 1, "day_offset": 0, "offset_min": 0, "offset_max": 0}]
    events[0]["unique_event_name"] = BASELINE_EVENT
    for week in weeks:
        events.append(
            {
                "event_name": f"Week {week}",
                "arm_num": 1,
                "day_offset": 7 * week,
                "offset_min": 0,
                "offset_max": 0,
                "unique_event_name": event_name(week),
            }
        )
    return events


def _mapping(weeks: list[int]) -> list[dict]:
    first = [{"arm_num": 1, "unique_event_name": BASELINE_EVENT, "form": BASELINE_FORM}]
    return first + [{"arm_num": 1, "unique_event_name": event_name(w), "form": WEEKLY_FORM} for w in weeks]


def _record_order(row: dict) -> tuple:
    event = row["redcap_event_name"]
    return (row["record_id"], -1 if event == BASELINE_EVENT else int(event.split("_")[1]))


def _baseline_row(record: str, patient: Patient) -> dict[str, object]:
    return {
        "record_id": record,
        "redcap_event_name": BASELINE_EVENT,
        "group": patient.group,
        "involved_leg": patient.involved_leg or "",
        "body_mass_kg": _one_decimal(patient.mass_kg),
        "surgery_date": patient.surgery_date.isoformat() if patient.surgery_date else None,
    }


def _week_row(record: str, session) -> dict[str, object]:
    return {
        "record_id": record,
        "redcap_event_name": event_name(session.week),
        "session_date": session.date.isoformat(),
        "session_body_mass_kg": _one_decimal(session.body_mass_kg),
    }


def _dictionary(legs_loads: list[tuple[str, int]]) -> list[dict]:
    positive = {"Text Validation Min": "0"}
    fields = [
        _field("record_id", "Patient code (pseudonymous)", form=BASELINE_FORM),
        _field(
            "group",
            "Group",
            "dropdown",
            choices="aclr, ACL reconstruction | control, Control",
            form=BASELINE_FORM,
        ),
        _field("involved_leg", "Involved leg", "dropdown", choices="left, Left | right, Right", form=BASELINE_FORM),
        _field("body_mass_kg", "Body mass (kg)", validation="number_1dp", form=BASELINE_FORM, **positive),
        _field("surgery_date", "Surgery date", validation="date_ymd", form=BASELINE_FORM),
        _field("session_date", "Session date", validation="date_ymd"),
        _field("session_body_mass_kg", "Body mass at this session (kg)", validation="number_1dp", **positive),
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
            fields.append(_field(f"sym_{source}_{load}", text, validation="number_1dp", **limits))
    return fields


def _csv(columns: list[str], rows) -> str:
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: "" if row.get(k) is None else row[k] for k in columns})
    return out.getvalue()
