"""Synthetic leg-press cohorts with their truth, in two families (``tuning`` and ``held_out``).

An independent simulator of the reference paper's protocol: it imports nothing of the
estimator (``tests/test_synth.py`` checks it with ``estimation`` made unimportable), and
computes its truth from its own simulation.
"""

from .cohort import DEMO_RECOVERIES, CohortSpec, Recovery, generate_cohort
from .families import FAMILIES, HELD_OUT, TUNING, Family

__all__ = ["DEMO_RECOVERIES", "FAMILIES", "HELD_OUT", "TUNING", "CohortSpec", "Family", "Recovery", "generate_cohort"]
