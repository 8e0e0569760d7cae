"""AclPress estimation core: stereo keypoints to leg-press displacement, force, repetitions and symmetry.

Django-free and pure: functions on numpy arrays and trial bundles. The public API:

- :func:`run_trial` - one trial bundle to its result document (the worker's entry point);
- :func:`run_cohort` - a cohort folder to Table I and the progress trends;
- :func:`load_bundle`, :func:`estimate_kinematics`, :func:`build_result` - the steps of ``run_trial``;
- :class:`Machine`, :class:`InputError`.

Methods follow Kim et al., "Automated Camera-Based Estimation of Rehabilitation Criteria
Following ACL Reconstruction" (2018); see ``docs/methods.md``.
"""

__version__ = "0.1.0"

from .bundle import TrialData, load_bundle
from .errors import InputError
from .machine import Machine
from .pipeline import METHODS, build_result, estimate_kinematics, run_trial

__all__ = [
    "METHODS",
    "InputError",
    "Machine",
    "TrialData",
    "build_result",
    "estimate_kinematics",
    "load_bundle",
    "run_trial",
]
