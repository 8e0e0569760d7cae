"""The interface every estimation method implements, track to force to count."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np

from ..io import TrialData
from ..kinematics import TrackEstimate
from ..machine import Machine
from ..smoothing import Track


class Method(ABC):
    """A whole estimation method: the sled's track from keypoints, plate force from it, and its count.

    Implementations are stateless; :mod:`estimation.methods` holds one instance of each.
    """

    name: ClassVar[str]
    #: Whether the method's force model has parameters that trials with a force plate can fit
    #: (friction, moving mass): the cohort run then fits them leave-one-patient-out.
    fits_machine: ClassVar[bool] = False
    #: How far inside the window the peak force is looked for (s): 0 takes the whole window.
    peak_edge_s: ClassVar[float] = 0.0

    @abstractmethod
    def track(self, data: TrialData, window: tuple[float, float]) -> TrackEstimate:
        """The sled's displacement, velocity and acceleration on a uniform grid over ``window``."""

    @abstractmethod
    def force(self, track: Track, *, machine: Machine, patient_mass_kg: float, weight_mass_kg: float) -> np.ndarray:
        """Foot-plate force (N) on the track's grid."""

    @abstractmethod
    def count(self, track: Track) -> int:
        """Repetitions over the window, estimating the machine's count (:mod:`estimation.repetitions`)."""
