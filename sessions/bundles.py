"""Trial bundles in and out of storage: validate an upload whole, store it, lay it out for a worker.

Nothing is stored until the estimation core's validator has read every file; the trial and
its files are then created in one transaction, so a bad upload leaves nothing half-made.
"""

from __future__ import annotations

import hashlib
import shutil
from collections.abc import Iterable
from contextlib import contextmanager
from pathlib import Path

from django.conf import settings
from django.core.files import File
from django.core.files.uploadedfile import UploadedFile
from django.db import transaction

from estimation import (
    InputError,
    UploadLimits,
    extract_upload,
    load_json,
    member_kind,
    refuse_unnamed,
    validate_bundle,
)
from patients.models import Machine

from .models import Session, Trial, TrialFile
from .scratch import scratch_dir

#: Single-file upload fields and the trial.json field that names each file.
SINGLE_FILES = {
    "calibration": ("calibration",),
    "left_video": ("views", "left"),
    "right_video": ("views", "right"),
    "stereo_video": ("stereo_video",),
    "frame_times": ("frame_times",),
    "keypoints": ("keypoints",),
    "encoder": ("encoder",),
    "force_plate": ("force_plate",),
}
#: A single-file field's bundle-member kind, where the two differ (the limits go by kind).
_FIELD_KIND = {"left_video": "video", "right_video": "video"}
_CHUNK = 1024 * 1024


def upload_limits() -> UploadLimits:
    """The settings' per-member limits: small for tables and JSON, large for videos."""
    return UploadLimits(
        table_bytes=settings.ACLPRESS_MAX_TABLE_BYTES,
        video_bytes=settings.ACLPRESS_MAX_UPLOAD_BYTES,
        total_bytes=settings.ACLPRESS_MAX_UNZIPPED_BYTES,
    )


def _copy(source: Iterable[bytes], target: Path, limit: int, label: str) -> None:
    written = 0
    with open(target, "wb") as out:
        for chunk in source:
            written += len(chunk)
            if written > limit:
                raise InputError(f"is larger than its {limit / (1024 * 1024):g} MB limit", file=label)
            out.write(chunk)


def named_file(doc: dict, path: tuple[str, ...]) -> str | None:
    """The file name trial.json gives at ``path`` (``("views", "left")``), or ``None``."""
    value = doc
    for key in path:
        value = value.get(key) if isinstance(value, dict) else None
    return value if isinstance(value, str) else None


def unpack_upload(
    folder: Path, *, bundle: UploadedFile | None = None, files: dict[str, UploadedFile] | None = None
) -> Path:
    """Write an upload (a bundle zip, or ``trial_json`` and single files) as a bundle folder.

    Errors name the client's own files (``visit-3.zip``, not the server's temporary name).
    """
    limits = upload_limits()
    files = files or {}
    if bundle is not None:
        if files:
            raise InputError("send either a bundle zip or single files, not both", field="bundle")
        zip_limit = limits.video_bytes + limits.table_bytes
        if bundle.size > zip_limit:
            raise InputError(f"is larger than its {zip_limit // 1024**2} MB limit", file=bundle.name)
        if hasattr(bundle, "temporary_file_path"):
            archive = Path(bundle.temporary_file_path())  # already on disk: read it in place, no second copy
        else:
            archive = folder.parent / "upload.zip"
            _copy(bundle.chunks(_CHUNK), archive, zip_limit, bundle.name)
        folder.mkdir(parents=True, exist_ok=True)
        return extract_upload(archive, folder, limits=limits, name=bundle.name)
    if "trial_json" not in files:
        raise InputError("is required (or send a bundle zip)", field="trial_json")
    folder.mkdir(parents=True, exist_ok=True)
    _copy(files["trial_json"].chunks(_CHUNK), folder / "trial.json", limits.table_bytes, "trial.json")
    doc = load_json((folder / "trial.json").read_bytes(), file="trial.json")
    if not isinstance(doc, dict):
        raise InputError("must be a JSON object", file="trial.json")
    for field, upload in files.items():
        if field == "trial_json":
            continue
        if field not in SINGLE_FILES:
            raise InputError("is not a trial file field", field=field)
        name = named_file(doc, SINGLE_FILES[field])
        if name is None:
            raise InputError(
                f"a {field} file was sent but trial.json names none",
                file="trial.json",
                field=".".join(SINGLE_FILES[field]),
            )
        target = folder / name
        target.parent.mkdir(parents=True, exist_ok=True)
        limit = limits.for_kind(_FIELD_KIND.get(field, field))
        _copy(upload.chunks(_CHUNK), target, limit, upload.name or name)
    return folder


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        while block := handle.read(_CHUNK):
            digest.update(block)
    return digest.hexdigest()


@contextmanager
def machine_calibration(machine: Machine | None):
    """The machine's stored calibration as a local file (``None`` when it has none)."""
    if machine is None or not machine.calibration:
        yield None
        return
    with scratch_dir("calibration") as tmp:
        target = Path(tmp) / ("calibration" + Path(machine.calibration.name).suffix)  # the suffix picks the format
        with machine.calibration.open("rb") as src:
            _copy(src.chunks(_CHUNK), target, settings.ACLPRESS_MAX_UPLOAD_BYTES, target.name)
        yield target


def store_bundle(session: Session, folder: Path, *, machine: Machine | None = None) -> Trial:
    """Validate an unpacked bundle and create its trial and files in one transaction."""
    with machine_calibration(machine) as calibration:
        parsed = validate_bundle(
            folder, machine=machine.as_estimation_machine() if machine else None, calibration=calibration
        )
    paths = sorted(p for p in folder.rglob("*") if p.is_file() and not p.is_symlink())
    refuse_unnamed(parsed, [p.relative_to(folder).as_posix() for p in paths], file="the bundle")
    with transaction.atomic():
        trial = Trial.objects.create(
            session=session,
            leg=parsed.leg,
            load_fraction_bw=parsed.load_fraction_bw,
            weight_mass_kg=parsed.weight_mass_kg,
            machine=machine,
        )
        for path in paths:
            name = path.relative_to(folder).as_posix()
            record = TrialFile(
                trial=trial,
                kind=member_kind(parsed, name),
                name=name,
                original_name=path.name,
                size=path.stat().st_size,
                sha256=_sha256(path),
            )
            with open(path, "rb") as handle:
                record.file.save(Path(name).name, File(handle), save=False)
            record.save()
    return trial


def accept_upload(
    session: Session,
    *,
    machine: Machine | None = None,
    bundle: UploadedFile | None = None,
    files: dict[str, UploadedFile] | None = None,
) -> Trial:
    """An upload through the API or a page, to a stored trial (or an :class:`InputError`)."""
    with scratch_dir("upload") as tmp:
        folder = unpack_upload(Path(tmp) / "bundle", bundle=bundle, files=files)
        return store_bundle(session, folder, machine=machine)


def import_path(session: Session, path: Path, *, machine: Machine | None = None) -> Trial:
    """A bundle folder or zip on disk (management commands) to a stored trial."""
    path = Path(path)
    if path.is_dir():
        return store_bundle(session, path, machine=machine)
    with scratch_dir("import") as tmp:
        folder = extract_upload(path, Path(tmp) / "bundle", limits=upload_limits(), name=path.name)
        return store_bundle(session, folder, machine=machine)


def bundle_files(trial: Trial) -> list[TrialFile]:
    """The trial's bundle files (not its overlays): one query, shared by the run's steps."""
    return list(trial.files.exclude(kind=TrialFile.OVERLAY))


def in_place(trial: Trial, files: list[TrialFile]) -> Path | None:
    """The stored trial's own folder, when it already is its bundle: storage on this disk, every file
    under its bundle name (``trial_file_path``; storage renames only on a clash). ``None`` otherwise."""
    root = f"clinic-{trial.session.patient.clinic_id}/trial-{trial.pk}"
    storage = TrialFile._meta.get_field("file").storage
    if not files or any(record.file.name != f"{root}/{record.name}" for record in files):
        return None
    try:
        return Path(storage.path(root))
    except NotImplementedError:  # object storage (S3): no local path
        return None


def materialize(trial: Trial, folder: Path, files: list[TrialFile] | None = None) -> Path:
    """The stored trial as a bundle folder for the estimation core: read in place where it can be,
    else its files copied into ``folder``."""
    files = bundle_files(trial) if files is None else files
    if (own := in_place(trial, files)) is not None:
        return own
    for record in files:
        target = folder / record.name
        target.parent.mkdir(parents=True, exist_ok=True)
        with record.file.open("rb") as src, open(target, "wb") as dst:
            shutil.copyfileobj(src, dst, _CHUNK)
    return folder


def store_overlays(trial: Trial, paths: list[Path]) -> None:
    """Replace the trial's overlay frames (skeleton drawn) with those of the run that just worked."""
    if not paths:
        return
    with transaction.atomic():
        trial.files.filter(kind="overlay").delete()
        for path in paths:
            record = TrialFile(
                trial=trial,
                kind="overlay",
                name=f"overlays/{path.name}",
                original_name=path.name,
                size=path.stat().st_size,
                sha256=_sha256(path),
            )
            with open(path, "rb") as handle:
                record.file.save(path.name, File(handle), save=False)
            record.save()
