"""Real calibrations as they come: Qualisys .qca.txt files, and videos a few pixels off their calibration."""

from __future__ import annotations

import itertools
import json
import shutil

import numpy as np
import pytest

from estimation import InputError
from estimation.io import video_bundle_keypoints
from estimation.io.calibration import parse_calibration
from estimation.io.tables import JOINT_INDEX
from estimation.pose import video_keypoints
from tests.footage import qca, stereo_bundle


def test_it_reads_the_shipped_qualisys_calibration(footage) -> None:
    """Known values of cam01 in Pose2Sim's Calib.qca.txt: intrinsics in 1/64 px, position in mm."""
    cameras = parse_calibration((footage / "Calib.qca.txt").read_bytes(), name="Calib.qca.txt")
    assert [c.name for c in cameras] == ["cam01", "cam02", "cam03", "cam04"]
    cam01 = cameras[0]
    assert cam01.size == (1088, 1920)  # fov_video 0..1087 x 0..1919: the sensor, not the video's 1080
    np.testing.assert_allclose(cam01.matrix[0, 0], 107599.671875 / 64, rtol=1e-12)
    np.testing.assert_allclose(cam01.matrix[1, 2], 60680.792969 / 64, rtol=1e-12)
    np.testing.assert_allclose(cam01.distortion[:4], [-0.046183, 0.139983, 0.000608, 0.00069], rtol=1e-12)
    # The camera centre -R^T t is the file's position in metres (to rounding of the parsed floats).
    np.testing.assert_allclose(-cam01.rotation.T @ cam01.translation, [1.4602324, -1.9091590, 1.8965059], atol=1e-6)


def test_a_malformed_qualisys_file_is_refused_with_a_sentence() -> None:
    with pytest.raises(InputError, match="Calib.qca.txt: is not a Qualisys calibration"):
        parse_calibration(b"<calibration><cameras>", name="Calib.qca.txt")
    with pytest.raises(InputError, match="camera c1: focalLengthU: is missing"):
        parse_calibration(
            b'<calibration><camera serial="c1"><fov_video left="0" top="0" right="9" bottom="9"/>'
            b"<transform/><intrinsic/></camera></calibration>",
            name="Calib.qca.txt",
        )


def test_the_shipped_pose2sim_calibration_is_accepted_for_its_1080_column_videos(footage, tmp_path) -> None:
    """cam01 and cam02 hold 1080 columns; the calibration gives the sensor's 1088: within the tolerance."""
    bundle = tmp_path / "bundle"
    bundle.mkdir()
    shutil.copy(footage / "Calib.qca.txt", bundle / "Calib.qca.txt")
    for name in ("cam01", "cam02"):
        shutil.copy(footage / f"{name}.mp4", bundle / f"{name}.mp4")
    doc = {"format": "aclpress-trial/1", "leg": "left", "calibration": "Calib.qca.txt"}
    doc["views"] = {name: f"{name}.mp4" for name in ("cam01", "cam02", "cam03", "cam04")}
    for name in ("cam03", "cam04"):
        shutil.copy(footage / f"{name}.mp4", bundle / f"{name}.mp4")
    (bundle / "trial.json").write_text(json.dumps(doc))
    seen = []
    keypoints = video_bundle_keypoints(bundle)
    assert len(keypoints.notes) == 2 and all("1080x1920" in n and "1088x1920" in n for n in keypoints.notes)
    assert keypoints.notes[0].startswith("cam01.mp4: frames are 1080x1920 per view but the calibration is for")
    for name, array in keypoints.views.items():
        seen.append(name)
        assert np.isfinite(array[:, JOINT_INDEX["hip_left"], 0]).mean() >= 0.95, name
    assert sorted(seen) == ["cam01", "cam02", "cam03", "cam04"]


def test_a_calibration_off_by_17_px_is_refused(footage, tmp_path) -> None:
    bundle = stereo_bundle(footage, tmp_path / "bundle")
    toml = (bundle / "calibration.toml").read_text().replace("size = [1088, 1920]", "size = [1105, 1920]")
    (bundle / "calibration.toml").write_text(toml)
    with pytest.raises(
        InputError, match="cam03.mp4: frames are 1088x1920 per view but the calibration is for 1105x1920"
    ):
        video_bundle_keypoints(bundle)


def test_progress_is_reported_for_a_short_video(footage, models, tmp_path) -> None:
    cameras = [c for c in qca(footage) if c.name in ("cam03", "cam04")]
    fractions: list[float] = []
    video_keypoints(
        {c.name: footage / f"{c.name}.mp4" for c in cameras}, cameras, models=models, progress=fractions.append
    )
    assert fractions[-1] == 1.0 and len(fractions) >= 10
    assert all(a <= b for a, b in itertools.pairwise(fractions))  # it only moves forward
