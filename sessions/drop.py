"""The upload page's one drop: a bundle zip, trial.json with its files, or videos with a calibration.

A therapist drops what the camera wrote. A zip goes in as a bundle; trial.json and the files it
names go in as single files, matched by name; videos (or a keypoints table) with a calibration and
no trial.json get one written from the form's leg and load and the patient's body mass. Everything
then goes through the same validator as every other upload (:func:`sessions.bundles.accept_upload`).
The session is the patient's session of that date, or of that programme week, or a new one.
"""

from __future__ import annotations

import datetime
import json
from pathlib import PurePath

from django.core.files.uploadedfile import SimpleUploadedFile, UploadedFile

from estimation import InputError, load_json
from patients.models import Patient

from .bundles import SINGLE_FILES, named_file
from .models import LAST_WEEK, Session

#: File endings the drop reads as a camera calibration and as a video.
CALIBRATION_ENDINGS = (".conf", ".toml", ".qca.txt")
VIDEO_ENDINGS = (".mp4", ".avi", ".mov", ".mkv", ".webm")
#: Sensor and keypoint tables recognised by their usual names in a drop without trial.json.
TABLE_NAMES = {"keypoints.csv": "keypoints", "encoder.csv": "encoder", "force_plate.csv": "force_plate"}


def session_for_date(patient: Patient, date: datetime.date) -> Session:
    """The patient's session on ``date``, else the one of its programme week, else a new one.

    The programme week counts from the patient's first session (week 1 when there is none): a
    date 15 days after week 1's is week 3.
    """
    same_day = patient.sessions.filter(date=date).order_by("week").first()
    if same_day is not None:
        return same_day
    first = patient.sessions.order_by("date").first()
    week = 1 if first is None else first.week + (date - first.date).days // 7
    if week < 1:
        raise InputError(
            f"{date.isoformat()} is before the programme's week 1 ({first.date.isoformat()})", field="date"
        )
    if week > LAST_WEEK:
        raise InputError(f"{date.isoformat()} falls in programme week {week}, after week {LAST_WEEK}", field="date")
    session, _ = Session.objects.get_or_create(
        patient=patient, week=week, defaults={"date": date, "body_mass_kg": patient.mass_kg}
    )
    return session


def _name(upload: UploadedFile) -> str:
    return PurePath(upload.name or "").name


def classify_drop(
    files: list[UploadedFile], *, leg: str | None, load: float | None, mass_kg: float | None
) -> tuple[UploadedFile | None, dict[str, UploadedFile]]:
    """``(bundle, single files)`` for :func:`~sessions.bundles.accept_upload`, or an :class:`InputError`.

    One zip is a bundle. With a trial.json, each other file goes to the field whose file trial.json
    names. Otherwise a trial.json is written: ``leg`` and ``load`` are then required.
    """
    if not files:
        raise InputError("drop a bundle zip, or videos and their calibration", field="files")
    zips = [f for f in files if _name(f).lower().endswith(".zip")]
    if zips:
        if len(files) > 1:
            raise InputError("a bundle zip goes alone: drop it without other files", field="files")
        return zips[0], {}
    by_name = {_name(f): f for f in files}
    if "trial.json" in by_name:
        return None, _named_by_trial_json(by_name)
    return None, _with_written_trial_json(by_name, leg=leg, load=load, mass_kg=mass_kg)


def _named_by_trial_json(by_name: dict[str, UploadedFile]) -> dict[str, UploadedFile]:
    document = by_name["trial.json"]
    try:
        doc = load_json(document.read(), file="trial.json")  # the bundle's own reader, its errors
    finally:
        document.seek(0)
    files = {"trial_json": document}
    if not isinstance(doc, dict):
        raise InputError("must be a JSON object", file="trial.json")
    for field, path in SINGLE_FILES.items():
        value = named_file(doc, path)
        if value is not None and PurePath(value).name in by_name:
            files[field] = by_name[PurePath(value).name]
    unused = sorted(set(by_name) - {_name(f) for f in files.values()})
    if unused:
        raise InputError(f"trial.json names none of {', '.join(unused)}", file="trial.json")
    return files


def _sorted_drop(by_name: dict[str, UploadedFile]) -> tuple[str, list[str], dict[str, str]]:
    """The drop's calibration, videos and tables by name, or an :class:`InputError` naming what does not fit."""
    calibrations = [n for n in by_name if n.lower().endswith(CALIBRATION_ENDINGS)]
    videos = sorted(n for n in by_name if n.lower().endswith(VIDEO_ENDINGS))
    tables = {field: n for n, field in TABLE_NAMES.items() if n in by_name}
    unknown = sorted(set(by_name) - set(calibrations) - set(videos) - set(tables.values()))
    if unknown:
        raise InputError(f"not a video, calibration or trial table: {', '.join(unknown)}", field="files")
    if len(calibrations) != 1:
        raise InputError("drop one camera calibration (.conf, .toml or .qca.txt) with the videos", field="files")
    if len(videos) > 2:
        raise InputError(f"drop one stereo video or two views, not {len(videos)} videos", field="files")
    if not videos and "keypoints" not in tables:
        raise InputError("drop the videos (or keypoints.csv) with the calibration", field="files")
    return calibrations[0], videos, tables


def _with_written_trial_json(
    by_name: dict[str, UploadedFile], *, leg: str | None, load: float | None, mass_kg: float | None
) -> dict[str, UploadedFile]:
    calibration, videos, tables = _sorted_drop(by_name)
    if leg not in ("left", "right"):
        raise InputError("choose the leg tested: the drop has no trial.json to say it", field="leg")
    if load is None:
        raise InputError("choose the load: the drop has no trial.json to say it", field="load")
    doc: dict = {"format": "aclpress-trial/1", "leg": leg, "load_fraction_bw": load, "calibration": calibration}
    files = {"calibration": by_name[calibration]}
    if mass_kg:
        doc |= {"patient_mass_kg": mass_kg, "weight_mass_kg": round(load * mass_kg, 1)}
    if len(videos) == 1:
        doc["stereo_video"], files["stereo_video"] = videos[0], by_name[videos[0]]
    elif len(videos) == 2:
        left, right = _left_right(videos)
        doc["views"] = {"left": left, "right": right}
        files |= {"left_video": by_name[left], "right_video": by_name[right]}
    for field, name in tables.items():
        doc[field], files[field] = name, by_name[name]
    files["trial_json"] = SimpleUploadedFile("trial.json", json.dumps(doc).encode(), "application/json")
    return files


def _left_right(videos: list[str]) -> tuple[str, str]:
    """The two views by their names (``left``/``right`` in them), else in name order."""
    lefts = [v for v in videos if "left" in v.lower()]
    rights = [v for v in videos if "right" in v.lower()]
    if len(lefts) == 1 and len(rights) == 1 and lefts != rights:
        return lefts[0], rights[0]
    return videos[0], videos[1]
