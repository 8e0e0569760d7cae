"""Cohort folders: ``cohort.json`` (validated by ``COHORT_SCHEMA``) and each patient's trial bundles."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import InputError
from .schemas import COHORT_SCHEMA, check
from .trial_json import load_json


@dataclass(frozen=True)
class CohortBundle:
    """One trial bundle of a cohort folder (a folder holding trial.json, or a zip) and its patient."""

    path: Path
    patient: str


def read_cohort(folder: Path) -> tuple[list[dict[str, Any]], list[CohortBundle]]:
    """Validate ``cohort.json`` and list each patient's trial bundles, sorted by path."""
    folder = Path(folder)
    try:
        data = (folder / "cohort.json").read_bytes()
    except FileNotFoundError:
        raise InputError("is missing from the cohort folder", file="cohort.json") from None
    doc = load_json(data, file="cohort.json")
    check(doc, COHORT_SCHEMA, file="cohort.json")
    bundles, seen = [], set()
    for k, patient in enumerate(doc["patients"]):
        if patient["id"] in seen:
            raise InputError(f"id {patient['id']!r} appears twice", file="cohort.json", field=f"patients[{k}]")
        seen.add(patient["id"])
        base = folder / patient["id"]
        if base.is_dir():
            paths = sorted({p.parent for p in base.rglob("trial.json")} | set(base.rglob("*.zip")))
            bundles += [CohortBundle(path=p, patient=patient["id"]) for p in paths]
    return doc["patients"], bundles
