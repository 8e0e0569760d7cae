"""Readers for the CSV and JSON files of a trial bundle.

Every reader takes the file's bytes and its name in the bundle, and raises
:class:`~estimation.errors.InputError` naming the file, row and field.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError

#: Joints the pipeline uses, in array order.
JOINTS: tuple[str, ...] = (
    "hip_left",
    "hip_right",
    "knee_left",
    "knee_right",
    "ankle_left",
    "ankle_right",
    "shoulder_left",
    "shoulder_right",
)
JOINT_INDEX = {name: i for i, name in enumerate(JOINTS)}

# OpenPose keypoint indices of our joints (BODY_25 and COCO-18 layouts).
_OPENPOSE_LAYOUTS = {
    25: {
        "hip_left": 12,
        "hip_right": 9,
        "knee_left": 13,
        "knee_right": 10,
        "ankle_left": 14,
        "ankle_right": 11,
        "shoulder_left": 5,
        "shoulder_right": 2,
    },
    18: {
        "hip_left": 11,
        "hip_right": 8,
        "knee_left": 12,
        "knee_right": 9,
        "ankle_left": 13,
        "ankle_right": 10,
        "shoulder_left": 5,
        "shoulder_right": 2,
    },
}


@dataclass(frozen=True)
class Keypoints:
    """2-D detections of every view at shared frame times.

    Attributes
    ----------
    times : ndarray, shape (n_frames,)
        Frame times in seconds (camera clock), increasing.
    views : dict of str to ndarray, shape (n_frames, len(JOINTS), 3)
        Per view: raw-image ``x, y`` in pixels and confidence; ``nan`` where missing.
    """

    times: np.ndarray
    views: dict[str, np.ndarray]


def _text(data: bytes, file: str) -> str:
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"is not UTF-8 text (byte {exc.start})", file=file) from exc


def _header(reader: csv.reader, required: tuple[str, ...], file: str) -> dict[str, int]:
    try:
        header = next(reader)
    except StopIteration:
        raise InputError("is empty: a header row is required", file=file) from None
    columns = {name.strip(): i for i, name in enumerate(header)}
    missing = [name for name in required if name not in columns]
    if missing:
        raise InputError(
            f"header lacks column {', '.join(missing)} (found: {', '.join(header) or 'nothing'})", file=file
        )
    return columns


def _float(cell: str, file: str, row: int, field: str) -> float:
    try:
        value = float(cell)
    except ValueError:
        raise InputError(f"{cell!r} is not a number", file=file, row=row, field=field) from None
    if not math.isfinite(value):
        raise InputError(f"{cell!r} is not a finite number", file=file, row=row, field=field)
    return value


def _data_rows(reader: csv.reader, need: int, file: str) -> list[tuple[int, list[str]]]:
    """Non-blank rows with their 1-based numbers, each holding at least ``need + 1`` fields."""
    rows = []
    for row_number, row in enumerate(reader, start=1):
        # Blank lines (",,," included) are skipped; the first cell tells most rows apart cheaply.
        if not row or (not row[0].strip() and not "".join(row).strip()):
            continue
        if len(row) <= need:
            raise InputError(f"has {len(row)} fields, expected at least {need + 1}", file=file, row=row_number)
        rows.append((row_number, row))
    return rows


def _numbers(rows: list[tuple[int, list[str]]], index: int, field: str, file: str) -> np.ndarray:
    """One column as floats, converted in one call; a bad cell is then found and named."""
    try:
        values = np.array([row[index] for _, row in rows], dtype=float)
    except ValueError:
        values = None
    if values is None or not np.all(np.isfinite(values)):
        for row_number, row in rows:
            _float(row[index], file, row_number, field)
    return values


def read_time_series(data: bytes, *, file: str, value_column: str) -> tuple[np.ndarray, np.ndarray]:
    """Read a ``time_s,<value_column>`` CSV (encoder, force plate) with strictly increasing time.

    Returns
    -------
    times, values : ndarray
    """
    reader = csv.reader(io.StringIO(_text(data, file)))
    columns = _header(reader, ("time_s", value_column), file)
    it, iv = columns["time_s"], columns[value_column]
    rows = _data_rows(reader, max(it, iv), file)
    times = _numbers(rows, it, "time_s", file)
    bad = np.flatnonzero(np.diff(times) <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        word = "goes backwards" if times[k] < times[k - 1] else "repeats"
        raise InputError(f"time {word} ({times[k]} after {times[k - 1]})", file=file, row=rows[k][0], field="time_s")
    values = _numbers(rows, iv, value_column, file)
    if len(times) < 2:
        raise InputError(f"needs at least two data rows, found {len(times)}", file=file)
    return times, values


def read_frame_times(data: bytes, *, file: str) -> np.ndarray:
    """Read ``frames.csv`` (``frame,time_s``); returns time by frame index 0..n-1."""
    frames, times = read_time_series_by(data, file=file, key="frame", value="time_s")
    order = np.argsort(frames)
    frames, times = frames[order], times[order]
    expected = np.arange(frames.size)
    if not np.array_equal(frames, expected):
        first_bad = int(np.flatnonzero(frames != expected)[0])
        raise InputError(
            f"frame indices must run 0, 1, 2, ... without gaps; frame {first_bad} is missing", file=file, field="frame"
        )
    bad = np.flatnonzero(np.diff(times) <= 0)
    if bad.size:
        raise InputError(f"time does not increase at frame {int(bad[0]) + 1}", file=file, field="time_s")
    return times


def read_time_series_by(data: bytes, *, file: str, key: str, value: str) -> tuple[np.ndarray, np.ndarray]:
    """Read two numeric columns without any ordering rule (used for frames.csv)."""
    reader = csv.reader(io.StringIO(_text(data, file)))
    columns = _header(reader, (key, value), file)
    ik, iv = columns[key], columns[value]
    keys, values = [], []
    for row_number, row in enumerate(reader, start=1):
        if not row or all(not cell.strip() for cell in row):
            continue
        if len(row) <= max(ik, iv):
            raise InputError(f"has {len(row)} fields, expected at least {max(ik, iv) + 1}", file=file, row=row_number)
        k = _float(row[ik], file, row_number, key)
        if k != int(k) or k < 0:
            raise InputError(f"{row[ik]!r} is not a frame index", file=file, row=row_number, field=key)
        keys.append(int(k))
        values.append(_float(row[iv], file, row_number, value))
    if not keys:
        raise InputError("has no data rows", file=file)
    return np.asarray(keys), np.asarray(values)


def read_keypoints_csv(data: bytes, *, file: str, views: tuple[str, ...]) -> Keypoints:
    """Read the contract's ``keypoints.csv``.

    Rows whose ``time_s`` agree to 1 ms form one frame. Joints outside
    :data:`JOINTS` are ignored; a ``view`` the calibration lacks is an error.
    """
    reader = csv.reader(io.StringIO(_text(data, file)))
    columns = _header(reader, ("time_s", "view", "joint", "x_px", "y_px", "confidence"), file)
    it, ivw, ij, ix, iy, ic = (columns[k] for k in ("time_s", "view", "joint", "x_px", "y_px", "confidence"))
    need = max(it, ivw, ij, ix, iy, ic)
    view_index = {v: i for i, v in enumerate(views)}
    rows, joints, view_of = [], [], []
    for row_number, row in _data_rows(reader, need, file):
        joint = JOINT_INDEX.get(row[ij].strip())
        if joint is None:
            continue
        view = view_index.get(row[ivw].strip())
        if view is None:
            raise InputError(
                f"view {row[ivw]!r} is not a camera of the calibration ({', '.join(views)})",
                file=file,
                row=row_number,
                field="view",
            )
        if not row[ix].strip() or not row[iy].strip():
            continue
        if not row[ic].strip():
            row = [*row[:ic], "1", *row[ic + 1 :]]  # no confidence given: a plain detection
        rows.append((row_number, row))
        joints.append(joint)
        view_of.append(view)
    times = _numbers(rows, it, "time_s", file)
    conf = _numbers(rows, ic, "confidence", file)
    outside = np.flatnonzero((conf < 0.0) | (conf > 1.0))
    if outside.size:
        k = int(outside[0])
        raise InputError(f"must be between 0 and 1, got {conf[k]}", file=file, row=rows[k][0], field="confidence")
    x, y = _numbers(rows, ix, "x_px", file), _numbers(rows, iy, "y_px", file)
    detected = conf > 0.0
    records = np.column_stack([np.round(times * 1000.0), view_of, joints, x, y, conf])[detected] if rows else []
    if len(records) == 0:
        raise InputError("holds no detection of a known joint", file=file)
    table = records
    frame_ms, frame_of_row = np.unique(table[:, 0].astype(np.int64), return_inverse=True)
    arrays = {v: np.full((frame_ms.size, len(JOINTS), 3), np.nan) for v in views}
    for v, name in enumerate(views):
        rows = table[:, 1] == v
        arrays[name][frame_of_row[rows], table[rows, 2].astype(int)] = table[rows, 3:6]
    return Keypoints(times=frame_ms / 1000.0, views=arrays)


def read_openpose_frames(frames: list[tuple[str, bytes]]) -> np.ndarray:
    """Read one view's OpenPose ``*_keypoints.json`` files, in frame order.

    Each file may hold several people; the person with the highest summed
    confidence over :data:`JOINTS` is taken (the patient fills the frame).

    Returns
    -------
    ndarray, shape (n_frames, len(JOINTS), 3)
    """
    out = np.full((len(frames), len(JOINTS), 3), np.nan)
    for frame, (name, data) in enumerate(frames):
        try:
            document = json.loads(_text(data, name))
        except json.JSONDecodeError as exc:
            raise InputError(f"is not valid JSON (line {exc.lineno})", file=name) from exc
        people = document.get("people", []) if isinstance(document, dict) else None
        if not isinstance(people, list):
            raise InputError("must hold a 'people' list", file=name, field="people")
        best, best_score = None, -1.0
        for person_number, person in enumerate(people):
            flat = person.get("pose_keypoints_2d") if isinstance(person, dict) else None
            if not isinstance(flat, list) or len(flat) // 3 not in _OPENPOSE_LAYOUTS or len(flat) % 3:
                raise InputError(
                    "pose_keypoints_2d must hold 25 (BODY_25) or 18 (COCO) triplets",
                    file=name,
                    field=f"people[{person_number}].pose_keypoints_2d",
                )
            try:
                points = np.asarray(flat, dtype=float).reshape(-1, 3)
            except (TypeError, ValueError):
                raise InputError(
                    "must hold numbers", file=name, field=f"people[{person_number}].pose_keypoints_2d"
                ) from None
            layout = _OPENPOSE_LAYOUTS[points.shape[0]]
            ours = points[[layout[j] for j in JOINTS]]
            score = float(np.nansum(ours[:, 2]))
            if score > best_score:
                best, best_score = ours, score
        if best is not None:
            best = best.copy()
            best[best[:, 2] <= 0] = np.nan
            out[frame] = best
    return out
