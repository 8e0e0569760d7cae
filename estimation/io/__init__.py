"""Reading what clinics send: trial bundles, calibrations, keypoints, sensor logs and cohort folders.

Every reader raises :class:`~estimation.errors.InputError` naming the file, row and field.
"""

from .archive import MAX_UNZIPPED_BYTES, BundleSource, extract_bundle
from .bundle import TrialData, load_bundle, validate_bundle, video_bundle_keypoints
from .calibration import Camera, load_calibration, parse_calibration
from .cohort import CohortBundle, read_cohort
from .tables import JOINT_INDEX, JOINTS, Keypoints
from .trial_json import TrialSpec, load_json, machine_from_dict, parse_pose_regions, parse_trial_json
from .upload import UploadLimits, extract_upload, member_kind, refuse_unnamed
from .writers import write_csv, write_keypoints_csv

__all__ = [
    "JOINTS",
    "JOINT_INDEX",
    "MAX_UNZIPPED_BYTES",
    "BundleSource",
    "Camera",
    "CohortBundle",
    "Keypoints",
    "TrialData",
    "TrialSpec",
    "UploadLimits",
    "extract_bundle",
    "extract_upload",
    "load_bundle",
    "load_calibration",
    "load_json",
    "machine_from_dict",
    "member_kind",
    "parse_calibration",
    "parse_pose_regions",
    "parse_trial_json",
    "read_cohort",
    "refuse_unnamed",
    "validate_bundle",
    "video_bundle_keypoints",
    "write_csv",
    "write_keypoints_csv",
]
