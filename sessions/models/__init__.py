"""The sessions app's models: sessions, trials and their files, and the estimation runs."""

from .records import LAST_WEEK, Session, Trial, TrialFile, TrialQuerySet, UploadKey, trial_file_path
from .runs import EstimationRun

__all__ = [
    "LAST_WEEK",
    "EstimationRun",
    "Session",
    "Trial",
    "TrialFile",
    "TrialQuerySet",
    "UploadKey",
    "trial_file_path",
]
