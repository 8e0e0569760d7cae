"""Read access to a bundle folder or zip, safe against what a zip can carry.

Member names may not leave the bundle, links are refused, and both the sizes a zip declares
and the bytes actually written while extracting are capped.
"""

from __future__ import annotations

import zipfile
import zlib
from pathlib import Path, PurePosixPath

from ..errors import InputError

#: Cap on what a zip may decompress to (a 35-s stereo recording is far below it).
MAX_UNZIPPED_BYTES = 8 * 1024**3


def check_member_name(name: str, file: str) -> None:
    """Refuse a bundle path that is absolute, has a drive letter or climbs out with ``..``."""
    pure = PurePosixPath(name.replace("\\", "/"))
    if pure.is_absolute() or ".." in pure.parts or (name[1:2] == ":"):
        raise InputError(f"path {name!r} leaves the bundle", file=file)


class BundleSource:
    """The members of a bundle folder or zip, by their path relative to trial.json."""

    def __init__(self, path: Path, *, max_bytes: int = MAX_UNZIPPED_BYTES, name: str | None = None) -> None:
        self.path = Path(path)
        self.max_bytes = max_bytes
        #: The name errors give the zip: the client's own file name where the caller knows it.
        self.name = name or self.path.name
        self._zip: zipfile.ZipFile | None = None
        self._prefix = ""
        self._extracted = 0
        if self.path.is_dir():
            return
        if not self.path.is_file():
            raise InputError("does not exist", file=str(path))
        try:
            self._zip = zipfile.ZipFile(self.path)
        except zipfile.BadZipFile as exc:
            raise InputError("is neither a folder nor a zip file", file=self.name) from exc
        self._check_zip()

    def _check_zip(self) -> None:
        infos = self._zip.infolist()
        for info in infos:
            check_member_name(info.filename, self.name)
            if (info.external_attr >> 16) & 0o170000 == 0o120000:
                raise InputError(f"member {info.filename!r} is a symbolic link", file=self.name)
        total = sum(info.file_size for info in infos)
        if total > self.max_bytes:
            raise InputError(f"decompresses to {total} bytes, over the {self.max_bytes}-byte limit", file=self.name)
        names = {info.filename for info in infos}
        if "trial.json" not in names:
            nested = [n for n in names if PurePosixPath(n).name == "trial.json" and n.count("/") == 1]
            if len(nested) != 1:
                raise InputError("holds no trial.json at its top level", file=self.name)
            self._prefix = nested[0][: -len("trial.json")]

    @property
    def is_zip(self) -> bool:
        return self._zip is not None

    def close(self) -> None:
        if self._zip is not None:
            self._zip.close()

    def __enter__(self) -> BundleSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def read(self, name: str) -> bytes:
        """A member's bytes; an error naming it when it is missing or unreadable."""
        check_member_name(name, "trial.json")
        if self._zip is not None:
            try:
                return self._zip.read(self._prefix + name)
            except KeyError:
                raise InputError("is named in trial.json but not in the bundle", file=name) from None
        target = self.path / name
        if target.is_symlink():
            raise InputError("is a symbolic link", file=name)
        try:
            return target.read_bytes()
        except FileNotFoundError:
            raise InputError("is named in trial.json but not in the bundle", file=name) from None
        except OSError as exc:
            raise InputError(f"cannot be read ({exc.strerror})", file=name) from exc

    def require(self, name: str) -> None:
        """That ``name`` exists in the bundle, without reading it (videos are large)."""
        check_member_name(name, "trial.json")
        exists = (self.path / name).is_file() if self._zip is None else (self._prefix + name) in self._zip.namelist()
        if not exists:
            raise InputError("is named in trial.json but not in the bundle", file=name)

    def member_names(self) -> list[str]:
        """Every regular file of a zip bundle, relative to its trial.json."""
        if self._zip is None:
            raise ValueError("member_names is for zip bundles")
        return [
            n[len(self._prefix) :] for n in self._zip.namelist() if n.startswith(self._prefix) and not n.endswith("/")
        ]

    def member_size(self, name: str) -> int:
        """The size a zip member's header declares (checked again while extracting)."""
        return self._zip.getinfo(self._prefix + name).file_size

    def extract_to(self, name: str, target: Path, chunk: int = 1024 * 1024, *, limit: int | None = None) -> None:
        """Stream one zip member to ``target``, stopping at the size caps whatever the header claims.

        ``limit`` caps this member on its own, beside the cap on the whole bundle.
        """
        try:
            self._stream(name, target, chunk, limit)
        except (zipfile.BadZipFile, zlib.error, EOFError) as exc:
            # Python's zipfile reads no further than the header's size, then checks the CRC: a
            # member whose header understates its size ends here, as does a damaged one.
            raise InputError(f"is damaged in the zip ({exc})", file=name) from exc

    def _stream(self, name: str, target: Path, chunk: int, limit: int | None) -> None:
        written = 0
        with self._zip.open(self._prefix + name) as src, open(target, "wb") as dst:
            while block := src.read(chunk):
                self._extracted += len(block)
                written += len(block)
                if self._extracted > self.max_bytes:
                    raise InputError(f"decompresses beyond the {self.max_bytes}-byte limit", file=self.name)
                if limit is not None and written > limit:
                    raise InputError(f"is larger than its {describe_size(limit)} limit", file=name)
                dst.write(block)

    def list_folder(self, folder: str) -> list[str]:
        """Names of the files directly inside ``folder`` (a relative bundle path), sorted."""
        check_member_name(folder, "trial.json")
        folder = folder.rstrip("/")
        if self._zip is None:
            base = self.path / folder
            names = sorted(f"{folder}/{p.name}" for p in base.iterdir() if p.is_file()) if base.is_dir() else []
        else:
            prefix = f"{self._prefix}{folder}/"
            names = sorted(
                n[len(self._prefix) :]
                for n in self._zip.namelist()
                if n.startswith(prefix) and "/" not in n[len(prefix) :] and not n.endswith("/")
            )
        if not names:
            raise InputError("is named in trial.json but is not a folder of the bundle", file=folder + "/")
        return names


def describe_size(size: int) -> str:
    """A byte count as people read it: ``16 MB``, ``146 kB``."""
    return f"{size / 1024**2:.4g} MB" if size >= 1024**2 else f"{size / 1024:.0f} kB"


def extract_bundle(archive: Path, destination: Path, *, max_bytes: int = MAX_UNZIPPED_BYTES) -> Path:
    """Unpack a bundle zip into ``destination`` safely; returns the folder holding trial.json."""
    destination = Path(destination)
    with BundleSource(Path(archive), max_bytes=max_bytes) as source:
        for name in source.member_names():
            target = destination / name
            target.parent.mkdir(parents=True, exist_ok=True)
            source.extract_to(name, target)
    return destination
