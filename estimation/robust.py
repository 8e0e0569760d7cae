"""Tukey's biweight, the reweighting both robust fits of the default method use.

Hampel, Ronchetti, Rousseeuw & Stahel, *Robust Statistics*, 1986: with the tuning
constant 4.685 the biweight keeps 95 % efficiency on Gaussian data.
"""

from __future__ import annotations

import numpy as np

TUKEY_C = 4.685


def tukey_weights(standardised: np.ndarray) -> np.ndarray:
    """Biweight ``(1 - (u / c)^2)^2`` for ``|u| < c``, else 0, of residuals over their robust scale."""
    u = np.asarray(standardised) / TUKEY_C
    return np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 2, 0.0)
