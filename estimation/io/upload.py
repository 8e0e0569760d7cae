"""What a clinic uploads, unpacked under per-member limits: small tables, large videos, nothing unnamed.

A zip is checked before a byte is written: trial.json is read first (under the table limit),
every member must be a file it names, and each member's declared size must fit the limit of
its kind. Extraction then streams each member and stops at its limit whatever the header
claims, so a zip bomb costs at most the limit in disk and nothing in memory. What desktop
systems add on their own (``__MACOSX/``, ``.DS_Store``, ``Thumbs.db``) is skipped.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError
from .archive import MAX_UNZIPPED_BYTES, BundleSource, describe_size
from .trial_json import TrialSpec, parse_trial_json

_VIDEO_KINDS = frozenset({"video", "stereo_video"})
#: What desktop systems add to a zip on their own: skipped, never stored, never an error.
_OS_CLUTTER = frozenset({".DS_Store", "Thumbs.db", "desktop.ini"})


def _clutter(member: str) -> bool:
    return member.startswith("__MACOSX/") or member.rsplit("/", 1)[-1] in _OS_CLUTTER


@dataclass(frozen=True)
class UploadLimits:
    """Byte limits of one upload: per table or JSON member, per video, and for the unpacked whole."""

    table_bytes: int = 16 * 1024**2
    video_bytes: int = 4 * 1024**3
    total_bytes: int = MAX_UNZIPPED_BYTES

    def for_kind(self, kind: str) -> int:
        return self.video_bytes if kind in _VIDEO_KINDS else self.table_bytes


def refuse_unnamed(trial: TrialSpec, members: list[str], *, file: str) -> None:
    """An :class:`InputError` listing the members trial.json does not name."""
    unnamed = trial.unnamed(members)
    if unnamed:
        shown = ", ".join(unnamed[:5]) + (f" and {len(unnamed) - 5} more" if len(unnamed) > 5 else "")
        raise InputError(f"holds files that trial.json does not name: {shown}; remove them or name them", file=file)


def member_kind(trial: TrialSpec, name: str) -> str:
    """The kind of a named member: its entry in :meth:`TrialSpec.named_files`, or ``keypoints`` in a folder."""
    return trial.named_files().get(name, "keypoints")


def extract_upload(archive: Path, destination: Path, *, limits: UploadLimits, name: str | None = None) -> Path:
    """Unpack an uploaded bundle zip into ``destination`` under ``limits``; returns ``destination``.

    Parameters
    ----------
    archive : Path
        The zip as received.
    destination : Path
        An empty folder to unpack into.
    limits : UploadLimits
        Per-member and total byte limits.
    name : str, optional
        The client's name for the zip, used in errors (the server's temporary name means nothing to them).

    Raises
    ------
    InputError
        A member trial.json does not name, a member over its kind's limit, or anything
        :class:`~estimation.io.archive.BundleSource` refuses.
    """
    destination = Path(destination)
    with BundleSource(Path(archive), max_bytes=limits.total_bytes, name=name) as source:
        members = [m for m in source.member_names() if not _clutter(m)]
        if source.member_size("trial.json") > limits.table_bytes:
            raise InputError(f"is larger than its {describe_size(limits.table_bytes)} limit", file="trial.json")
        trial = parse_trial_json(source.read("trial.json"))
        refuse_unnamed(trial, members, file=source.name)
        for member in members:
            limit = limits.for_kind(member_kind(trial, member))
            if source.member_size(member) > limit:
                raise InputError(f"is larger than its {describe_size(limit)} limit", file=member)
        for member in members:
            target = destination / member
            target.parent.mkdir(parents=True, exist_ok=True)
            source.extract_to(member, target, limit=limits.for_kind(member_kind(trial, member)))
    return destination
