"""The core's upload unpacking: per-kind member limits, checked on the headers and while streaming."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest

from estimation import InputError, UploadLimits, extract_upload
from tests.conftest import zip_folder


def _lie_about_size(archive: Path, member: str, claimed: int) -> None:
    """Rewrite ``member``'s size in the central directory (a zip bomb's trick: a small header, a large body)."""
    data = bytearray(archive.read_bytes())
    position = 0
    while (position := data.find(b"PK\x01\x02", position)) != -1:
        name_length = struct.unpack_from("<H", data, position + 28)[0]
        if bytes(data[position + 46 : position + 46 + name_length]) == member.encode():
            struct.pack_into("<I", data, position + 24, claimed)  # "uncompressed size"
            break
        position += 4
    archive.write_bytes(bytes(data))


def test_it_unpacks_a_bundle_within_its_limits(trial_bundle: Path, tmp_path: Path) -> None:
    folder = extract_upload(zip_folder(trial_bundle, tmp_path / "b.zip"), tmp_path / "out", limits=UploadLimits())
    assert sorted(p.name for p in folder.iterdir()) == sorted(p.name for p in trial_bundle.iterdir())


def test_it_refuses_a_member_whose_header_understates_its_size(trial_bundle: Path, tmp_path: Path) -> None:
    """Regression: the CRC error of such a member escaped as BadZipFile (a 500); it is the member's error now."""
    archive = zip_folder(trial_bundle, tmp_path / "bomb.zip")
    _lie_about_size(archive, "keypoints.csv", 100)
    with pytest.raises(InputError, match="keypoints.csv: is damaged in the zip"):
        extract_upload(archive, tmp_path / "out", limits=UploadLimits())
    assert (tmp_path / "out" / "keypoints.csv").stat().st_size <= 100  # zipfile stops at the declared size


def test_it_refuses_a_member_over_its_limit_from_the_header(trial_bundle: Path, tmp_path: Path) -> None:
    archive = zip_folder(trial_bundle, tmp_path / "b.zip")
    with pytest.raises(InputError, match="keypoints.csv: is larger than its 146 kB limit"):
        extract_upload(archive, tmp_path / "out", limits=UploadLimits(table_bytes=150_000))
    assert not (tmp_path / "out" / "keypoints.csv").exists()  # refused before a byte was written


def test_it_names_the_clients_zip_not_the_servers_copy(trial_bundle: Path, tmp_path: Path) -> None:
    archive = tmp_path / "upload.zip"
    archive.write_bytes(b"not a zip")
    with pytest.raises(InputError, match="^visit-3.zip: is neither a folder nor a zip file$"):
        extract_upload(archive, tmp_path / "out", limits=UploadLimits(), name="visit-3.zip")


def test_a_video_gets_the_large_limit_and_a_table_the_small_one(trial_bundle: Path, tmp_path: Path) -> None:
    limits = UploadLimits(table_bytes=1, video_bytes=2)
    assert (limits.for_kind("video"), limits.for_kind("stereo_video"), limits.for_kind("keypoints")) == (2, 2, 1)
