"""``trial.json`` and its ``machine`` and ``pose_regions`` blocks, validated by their schemas."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from typing import Any

from ..errors import InputError
from ..machine import Machine
from .archive import check_member_name
from .schemas import MACHINE_SCHEMA, POSE_REGIONS_SCHEMA, TRIAL_SCHEMA, check

Region = tuple[int, int, int, int]


@dataclass(frozen=True)
class TrialSpec:
    """The validated content of ``trial.json``: what was recorded and which files hold it."""

    leg: str
    patient_mass_kg: float | None = None
    load_fraction_bw: float | None = None
    weight_mass_kg: float | None = None
    window_s: tuple[float, float] | None = None
    joint: str = "hip_mid"
    machine: Machine = field(default_factory=Machine)
    calibration: str | None = None
    views: dict[str, str] | None = None
    stereo_video: str | None = None
    frame_times: str | None = None
    keypoints: str | dict[str, str] | None = None
    encoder: str | None = None
    force_plate: str | None = None
    align_clocks: bool = False
    #: ``True`` or the largest lag (s) to search between views of cameras not started together;
    #: ``False``: the views share their frame times (:mod:`estimation.view_sync`).
    synchronize_views: bool | float = False
    image_size: tuple[int, int] | None = None
    patient_id: str | None = None
    week: int | None = None
    pose_regions: dict[str, Region] | None = None

    @property
    def videos(self) -> dict[str, str]:
        """Video file per camera name, or ``{"stereo": file}`` for a side-by-side stream."""
        return {"stereo": self.stereo_video} if self.stereo_video else dict(self.views or {})

    def named_files(self) -> dict[str, str]:
        """Each file trial.json names, with its kind (``video``, ``stereo_video``, ``keypoints``, ...)."""
        named = {"trial.json": "trial_json"}
        for kind in ("calibration", "frame_times", "encoder", "force_plate", "stereo_video"):
            if getattr(self, kind):
                named[getattr(self, kind)] = kind
        if isinstance(self.keypoints, str):
            named[self.keypoints] = "keypoints"
        named.update({name: "video" for name in (self.views or {}).values()})
        return named

    def named_folders(self) -> tuple[str, ...]:
        """Folders trial.json names (OpenPose's per-view JSON folders), each ending in ``/``."""
        folders = self.keypoints.values() if isinstance(self.keypoints, dict) else ()
        return tuple(folder.rstrip("/") + "/" for folder in folders)

    def unnamed(self, members: list[str]) -> list[str]:
        """The members of a bundle that trial.json does not name, sorted."""
        files, folders = self.named_files(), self.named_folders()
        return sorted(m for m in members if m not in files and not m.startswith(folders))


def _refuse_constant(name: str) -> float:
    raise ValueError(f"{name} is not a JSON number")


def load_json(data: bytes, *, file: str) -> Any:
    """Parse UTF-8 JSON (a BOM allowed; ``NaN`` and ``Infinity`` refused), naming the line of an error."""
    try:
        return json.loads(data.decode("utf-8-sig"), parse_constant=_refuse_constant)
    except UnicodeDecodeError as exc:
        raise InputError(f"is not UTF-8 text (byte {exc.start})", file=file) from exc
    except json.JSONDecodeError as exc:
        raise InputError(f"is not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})", file=file) from exc
    except ValueError as exc:
        raise InputError(f"is not valid JSON ({exc})", file=file) from exc
    except RecursionError:
        # The decoder recurses per nested array or object; no bundle file nests more than a few levels.
        raise InputError("nests arrays or objects too deeply to be read", file=file) from None


def machine_from_dict(
    block: dict[str, Any] | None, *, base: Machine | None = None, file: str = "trial.json"
) -> Machine:
    """A :class:`Machine` from a JSON ``machine`` block; fields left out keep ``base``'s value.

    Raises
    ------
    InputError
        A field of the wrong type or out of its physical range (``MACHINE_SCHEMA``), or a
        foot plate nearly parallel to the rail.
    """
    machine = base or Machine()
    if block is None:
        return machine
    check(block, MACHINE_SCHEMA, file=file, prefix="machine")
    changes = {k: (v if k == "name" else float(v)) for k, v in block.items() if k in MACHINE_SCHEMA["properties"]}
    machine = replace(machine, **changes)
    if math.cos(machine.alpha + machine.beta) < 0.1:
        raise InputError(
            "alpha_deg + beta_deg must stay well below 90 degrees (the foot plate would be parallel to the rail)",
            file=file,
            field="machine",
        )
    return machine


def parse_pose_regions(value: Any, *, file: str) -> dict[str, Region] | None:
    """``{"camera": [x0, y0, x1, y1], ...}``: where on each view the patient's machine is (pixels)."""
    if value is None:
        return None
    check(value, POSE_REGIONS_SCHEMA, file=file, prefix="pose_regions")
    for camera, box in value.items():
        if box[0] >= box[2] or box[1] >= box[3]:
            raise InputError(
                POSE_REGIONS_SCHEMA["additionalProperties"]["x-message"], file=file, field=f"pose_regions.{camera}"
            )
    return {str(camera): tuple(int(v) for v in box) for camera, box in value.items()}


def _bundle_paths(doc: dict[str, Any]) -> None:
    """Every file or folder trial.json names must stay inside the bundle."""
    names = [doc.get(k) for k in ("calibration", "stereo_video", "frame_times", "encoder", "force_plate")]
    for key in ("views", "keypoints"):
        value = doc.get(key)
        names += list(value.values()) if isinstance(value, dict) else [value]
    for name in names:
        if name is not None:
            check_member_name(name, "trial.json")


def parse_trial_json(data: bytes, *, machine: Machine | None = None) -> TrialSpec:
    """Validate ``trial.json`` against ``TRIAL_SCHEMA`` and the rules that relate its fields.

    Parameters
    ----------
    data : bytes
        The file's content.
    machine : Machine, optional
        Stored machine profile whose values fill fields the ``machine`` block leaves out.
    """
    doc = load_json(data, file="trial.json")
    if isinstance(doc, dict):
        doc = {k: v for k, v in doc.items() if v is not None}  # null is the same as left out
    check(doc, TRIAL_SCHEMA, file="trial.json")
    window = doc.get("window_s")
    if window is not None and window[0] >= window[1]:
        raise InputError(TRIAL_SCHEMA["properties"]["window_s"]["x-message"], file="trial.json", field="window_s")
    _bundle_paths(doc)
    masses = ("patient_mass_kg", "load_fraction_bw", "weight_mass_kg")
    number = {k: float(doc[k]) if k in doc else None for k in masses}
    size = doc.get("image_size")
    return TrialSpec(
        leg=doc["leg"],
        **number,
        window_s=(float(window[0]), float(window[1])) if window is not None else None,
        joint=doc.get("joint", "hip_mid"),
        machine=machine_from_dict(doc.get("machine"), base=machine),
        calibration=doc.get("calibration"),
        views=doc.get("views"),
        stereo_video=doc.get("stereo_video"),
        frame_times=doc.get("frame_times"),
        keypoints=doc.get("keypoints"),
        encoder=doc.get("encoder"),
        force_plate=doc.get("force_plate"),
        align_clocks=doc.get("align_clocks", False),
        synchronize_views=doc.get("synchronize_views", False),
        image_size=(int(size[0]), int(size[1])) if size is not None else None,
        patient_id=doc.get("patient_id"),
        week=int(doc["week"]) if "week" in doc else None,
        pose_regions=parse_pose_regions(doc.get("pose_regions"), file="trial.json"),
    )
