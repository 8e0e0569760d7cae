"""JSON Schemas of trial.json, its ``machine`` block and cohort.json, with the sentence of each rule.

Each document is checked by one schema (``jsonschema``, draft 2020-12). A rule's sentence
is carried in the schema itself under ``x-message`` (a string, or a dict from the failing
keyword to a string, ``"*"`` for any other); ``{value!r}`` is the offending value. The first
failure becomes an :class:`~estimation.errors.InputError` naming the file and the field's
dotted path, e.g. ``trial.json: machine.r1_m: must be positive, got 0.0``.

Rules that relate two values (``start < end``, a path inside the bundle) are checked in
code after the schema, by the readers.
"""

from __future__ import annotations

from typing import Any

import jsonschema

from ..errors import InputError

# jsonschema counts neither true nor false as a number.
_NUMBER = {"type": "number"}


def _positive(upper: float) -> dict[str, Any]:
    return {
        **_NUMBER,
        "exclusiveMinimum": 0,
        "maximum": upper,
        "x-message": {
            "maximum": f"must be at most {upper}, got {{value}}",
            "*": "must be a positive number, got {value!r}",
        },
    }


def _bounded(low: float, high: float, unit: str = "") -> dict[str, Any]:
    return {**_NUMBER, "minimum": low, "maximum": high, "x-message": f"must be between {low:g} and {high:g}{unit}"}


_FILE_NAME = {"type": "string", "pattern": r"\S", "x-message": "must be a file name"}
_FINITE = {"x-message": "must be a finite number, got {value!r}"}

MACHINE_SCHEMA: dict[str, Any] = {
    "type": "object",
    "x-message": "must be an object",
    "properties": {
        "name": {"type": "string", "x-message": "must be a string"},
        **{
            key: {
                **_NUMBER,
                "exclusiveMinimum": 0,
                "x-message": {"exclusiveMinimum": "must be positive, got {value}", **_FINITE},
            }
            for key in ("sled_mass_kg", "r1_m", "r2_m", "encoder_counts_per_rev")
        },
        **{
            key: {**_NUMBER, "minimum": 0, "x-message": {"minimum": "must not be negative, got {value}", **_FINITE}}
            for key in ("pulley_inertia_kgm2", "friction_n", "viscous_ns_per_m")
        },
        **{
            key: {
                **_NUMBER,
                "minimum": -80,
                "maximum": 80,
                "x-message": {"type": _FINITE["x-message"], "*": "must be between -80 and 80 degrees, got {value}"},
            }
            for key in ("alpha_deg", "beta_deg")
        },
        "track_lag_s": {
            **_NUMBER,
            "minimum": -0.5,
            "maximum": 0.5,
            "x-message": {"type": _FINITE["x-message"], "*": "must be between -0.5 and 0.5 s, got {value}"},
        },
        "track_lead_s": {
            **_NUMBER,
            "minimum": 0.0,
            "maximum": 0.5,
            "x-message": {"type": _FINITE["x-message"], "*": "must be between 0 and 0.5 s, got {value}"},
        },
        "track_gain": {
            **_NUMBER,
            "minimum": 0.5,
            "maximum": 1.5,
            "x-message": {"type": _FINITE["x-message"], "*": "must be between 0.5 and 1.5, got {value}"},
        },
        "moving_mass_fraction": {
            **_NUMBER,
            "minimum": 0,
            "maximum": 1.5,
            "x-message": {"type": _FINITE["x-message"], "*": "must be between 0 and 1.5, got {value}"},
        },
        "rail_depth_m": _positive(100.0),
        "rail_depth_spread_m": _bounded(0.0, 100.0, " m"),
    },
}

POSE_REGIONS_SCHEMA: dict[str, Any] = {
    "type": "object",
    "x-message": "must map camera names to [x0, y0, x1, y1]",
    "additionalProperties": {
        "type": "array",
        "minItems": 4,
        "maxItems": 4,
        "items": {"type": "integer", "minimum": 0},
        "x-message": "must be [x0, y0, x1, y1] in whole pixels with x0 < x1 and y0 < y1",
    },
}

TRIAL_FORMAT = "aclpress-trial/1"
JOINT_CHOICES = ("hip_mid", "hip_left", "hip_right")

TRIAL_SCHEMA: dict[str, Any] = {
    "type": "object",
    "x-message": "must hold a JSON object",
    "required": ["format", "leg"],
    "properties": {
        "format": {"const": TRIAL_FORMAT, "x-message": f"must be {TRIAL_FORMAT!r}, got {{value!r}}"},
        "leg": {"enum": ["left", "right"], "x-message": "must be 'left' or 'right', got {value!r}"},
        "patient_mass_kg": _positive(400.0),
        "load_fraction_bw": _positive(3.0),
        "weight_mass_kg": _positive(500.0),
        "window_s": {
            "type": "array",
            "minItems": 2,
            "maxItems": 2,
            "items": _NUMBER,
            "x-message": "must be [start, end] in seconds with start < end",
        },
        "joint": {
            "enum": list(JOINT_CHOICES),
            "x-message": f"must be one of {', '.join(JOINT_CHOICES)}, got {{value!r}}",
        },
        "machine": MACHINE_SCHEMA,
        "calibration": _FILE_NAME,
        "stereo_video": _FILE_NAME,
        "frame_times": _FILE_NAME,
        "encoder": _FILE_NAME,
        "force_plate": _FILE_NAME,
        "views": {
            "type": "object",
            "minProperties": 2,
            "additionalProperties": _FILE_NAME,
            "x-message": "must map two or more camera names to video files",
        },
        "keypoints": {
            "type": ["string", "object"],
            "pattern": r"\S",
            "additionalProperties": {"type": "string", "x-message": "must be a folder name"},
            "x-message": "must be a file name",
        },
        "align_clocks": {"type": "boolean", "x-message": "must be true or false"},
        "synchronize_views": {
            "type": ["boolean", "number"],
            "exclusiveMinimum": 0,
            "maximum": 2,
            "x-message": "must be true, false or the largest lag to search in seconds (over 0, at most 2)",
        },
        "image_size": {
            "type": "array",
            "minItems": 2,
            "maxItems": 2,
            "items": {"type": "integer", "minimum": 1},
            "x-message": "must be [width, height] in pixels",
        },
        "week": {"type": "integer", "minimum": 1, "x-message": "must be a whole number from 1"},
        "patient_id": {"type": "string", "x-message": "must be a string"},
        "pose_regions": POSE_REGIONS_SCHEMA,
    },
}

COHORT_FORMAT = "aclpress-cohort/1"

COHORT_SCHEMA: dict[str, Any] = {
    "type": "object",
    "required": ["format", "patients"],
    "x-message": f"must be {COHORT_FORMAT!r}",
    "properties": {
        "format": {"const": COHORT_FORMAT, "x-message": f"must be {COHORT_FORMAT!r}"},
        "patients": {
            "type": "array",
            "minItems": 1,
            "x-message": "must be a non-empty list",
            "items": {
                "type": "object",
                "required": ["id", "group"],
                "x-message": "needs a string id",
                "properties": {
                    "id": {"type": "string", "minLength": 1, "x-message": "needs a string id"},
                    "group": {"enum": ["aclr", "control"], "x-message": "group must be 'aclr' or 'control'"},
                    "involved_leg": {"enum": ["left", "right", None], "x-message": "must be 'left', 'right' or null"},
                    "surgery_weeks_before_week1": {
                        "type": "integer",
                        "minimum": 0,
                        "maximum": 520,
                        "x-message": "must be a whole number of weeks from 0 to 520",
                    },
                },
            },
        },
    },
}

_VALIDATORS = {
    id(schema): jsonschema.Draft202012Validator(schema)
    for schema in (TRIAL_SCHEMA, MACHINE_SCHEMA, POSE_REGIONS_SCHEMA, COHORT_SCHEMA)
}


def _sentence(error: jsonschema.ValidationError) -> str:
    message = error.schema.get("x-message") if isinstance(error.schema, dict) else None
    if isinstance(message, dict):
        message = message.get(error.validator, message.get("*"))
    if message is None:
        return error.message
    return message.format(value=error.instance)


def _location(error: jsonschema.ValidationError, prefix: str | None) -> str | None:
    """The field's dotted path, list indices in brackets: ``patients[2].group``."""
    path = prefix or ""
    for step in error.absolute_path:
        path += f"[{step}]" if isinstance(step, int) else f".{step}" if path else str(step)
    return path or None


def check(document: Any, schema: dict[str, Any], *, file: str, prefix: str | None = None) -> None:
    """Raise the :class:`InputError` of ``document``'s first failure against ``schema``, if any.

    Parameters
    ----------
    document : JSON value
        The parsed document (or block of one).
    schema : dict
        One of this module's schemas.
    file : str
        The file named in the error.
    prefix : str, optional
        The block's own field name (``"machine"``, ``"pose_regions"``) when a block is checked alone.
    """
    # The shallowest failure first: a wrong block is named before what is wrong inside it.
    errors = sorted(_VALIDATORS[id(schema)].iter_errors(document), key=lambda e: len(e.absolute_path))
    if not errors:
        return
    error = errors[0]
    if error.validator == "required":
        missing = next(k for k in error.validator_value if k not in error.instance)
        node = error.schema.get("properties", {}).get(missing, {})
        path = _location(error, prefix)
        field = f"{path}.{missing}" if path else missing
        message = node.get("x-message", "is required")
        message = "is required" if isinstance(message, dict) or "{value" in message else message
        raise InputError(message, file=file, field=field)
    raise InputError(_sentence(error), file=file, field=_location(error, prefix))
