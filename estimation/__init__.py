"""AclPress estimation core: stereo keypoints to leg-press displacement, force, repetitions and symmetry.

Django-free and pure: functions on numpy arrays and trial bundles. The platform imports
only what this module exports:

- :func:`run_trial` - one trial bundle to its result document (the worker's entry point);
- :func:`run_cohort` - a cohort folder to Table I and the progress trends;
- :func:`load_bundle`, :func:`estimate_kinematics`, :func:`build_result`, :func:`measure` - the steps of ``run_trial``;
- :func:`validate_bundle`, :func:`extract_bundle`, :func:`extract_upload` (with :class:`UploadLimits`),
  :func:`refuse_unnamed`, :func:`member_kind`, :func:`read_cohort`, :func:`read_time_series` - checking and
  reading what a clinic uploads;
- :func:`parse_calibration`, :func:`parse_pose_regions` - the machine profile's files and fields;
- :class:`TrialSummary`, :func:`table_one`, :func:`cohort_trends`, :func:`patient_weeks` - the summaries,
  and :func:`trend_text` - a trend in one line;
- :func:`limb_symmetry_index`, :func:`minimal_detectable_change`,
  :func:`percent_symmetry` - return-to-sport criteria and eq. 4's symmetry;
- :func:`change_agreement` (:class:`ChangeAgreement`) - how an estimate's within-series change follows a reference's;
- :func:`trial_channels`, :func:`write_c3d` - a trial as C3D;
- :func:`calibrate_machine` (:class:`CalibrationTrial`, :class:`MachineFit`), :func:`with_fit`,
  :func:`fitted_fields` - a machine calibrated from a clinic's instrumented trials;
- :class:`Machine`, :class:`TrialSpec`, :class:`TrialData`, :class:`InputError`, :data:`METHODS`.

The package's folders follow the method: ``io/`` reads what clinics send, the numeric steps
(``geometry``, ``displacement``, ``smoothing``, ``force``, ``repetitions``, ``trends``,
``scoring``) are modules of their own, ``methods/`` composes them into the ``paper`` and
``default`` methods, ``result`` and ``summary`` write the documents, ``pose/`` turns video
into keypoints and ``tools/`` holds the command line, the synthetic cohorts and the
benchmarks. Methods follow Kim et al., "Automated Camera-Based Estimation of Rehabilitation
Criteria Following ACL Reconstruction" (2018); see ``docs/methods.md`` and ``docs/architecture.md``.
"""

__version__ = "0.1.0"

from .change import ChangeAgreement, change_agreement
from .cohort import run_cohort
from .criteria import (
    DetectableChange,
    ThresholdStatus,
    limb_symmetry_index,
    lsi_interval,
    lsi_mdc95,
    minimal_detectable_change,
    threshold_status,
)
from .errors import InputError
from .io import (
    TrialData,
    TrialSpec,
    UploadLimits,
    extract_bundle,
    extract_upload,
    load_bundle,
    load_json,
    member_kind,
    parse_calibration,
    parse_pose_regions,
    read_cohort,
    refuse_unnamed,
    validate_bundle,
)
from .io.c3d import AnalogChannel, C3DEvent, C3DLayout, trial_channels, write_c3d
from .io.tables import read_time_series
from .machine import Machine
from .machine_fit import FITTED_FIELDS, CalibrationTrial, MachineFit, calibrate_machine, fitted_fields, with_fit
from .methods import METHODS
from .pipeline import estimate_kinematics, run_trial
from .repetitions import percent_symmetry
from .result import build_result, measure
from .summary import TREND_LOAD_BW, TrialSummary, cohort_trends, patient_weeks, same_load, table_one
from .trends import trend_text

__all__ = [
    "FITTED_FIELDS",
    "METHODS",
    "TREND_LOAD_BW",
    "AnalogChannel",
    "C3DEvent",
    "C3DLayout",
    "CalibrationTrial",
    "ChangeAgreement",
    "DetectableChange",
    "InputError",
    "Machine",
    "MachineFit",
    "ThresholdStatus",
    "TrialData",
    "TrialSpec",
    "TrialSummary",
    "UploadLimits",
    "build_result",
    "calibrate_machine",
    "change_agreement",
    "cohort_trends",
    "estimate_kinematics",
    "extract_bundle",
    "extract_upload",
    "fitted_fields",
    "limb_symmetry_index",
    "load_bundle",
    "load_json",
    "lsi_interval",
    "lsi_mdc95",
    "measure",
    "member_kind",
    "minimal_detectable_change",
    "parse_calibration",
    "parse_pose_regions",
    "patient_weeks",
    "percent_symmetry",
    "read_cohort",
    "read_time_series",
    "refuse_unnamed",
    "run_cohort",
    "run_trial",
    "same_load",
    "table_one",
    "threshold_status",
    "trend_text",
    "trial_channels",
    "validate_bundle",
    "with_fit",
    "write_c3d",
]
