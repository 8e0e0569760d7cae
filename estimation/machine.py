"""Leg-press machine parameters: the ``machine`` block of trial.json.

The symbols follow the reference paper (Kim et al. 2018, section III-D, eq. 1-3):
``m_s`` sled mass, ``I`` combined pulley inertia, ``r_1`` and ``r_2`` pulley radii,
``alpha`` foot-plate angle to vertical, ``beta`` rail angle to horizontal.

Three optional fields go beyond the paper; they are written by ``fit-machine``
(:func:`estimation.force.fit_machine`) from trials that have a force plate and are
used only by the ``default`` method:

``friction_n``
    Coulomb friction of sled and pulleys along the rail, in newtons.
``viscous_ns_per_m``
    Viscous friction coefficient, in N s / m.
``moving_mass_fraction``
    Fraction of the patient's mass that moves with the sled (the legs rotate about
    the fixed feet, so not all of the body accelerates with the sled).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from .errors import InputError


@dataclass(frozen=True)
class Machine:
    """Dynamic-model parameters of one leg press (SI units, angles in degrees)."""

    name: str = "Body Masters MD-122"
    sled_mass_kg: float = 32.0
    pulley_inertia_kgm2: float = 0.015
    r1_m: float = 0.045
    r2_m: float = 0.09
    alpha_deg: float = 20.0
    beta_deg: float = 15.0
    encoder_counts_per_rev: float = 40000.0
    friction_n: float = 0.0
    viscous_ns_per_m: float = 0.0
    moving_mass_fraction: float = 1.0

    @property
    def alpha(self) -> float:
        return math.radians(self.alpha_deg)

    @property
    def beta(self) -> float:
        return math.radians(self.beta_deg)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


_POSITIVE = {"sled_mass_kg", "r1_m", "r2_m", "encoder_counts_per_rev"}
_NON_NEGATIVE = {"pulley_inertia_kgm2", "friction_n", "viscous_ns_per_m"}


def machine_from_dict(
    block: dict[str, Any] | None,
    *,
    base: Machine | None = None,
    file: str = "trial.json",
) -> Machine:
    """Build a :class:`Machine` from a JSON block, field by field.

    Parameters
    ----------
    block : dict or None
        The ``machine`` object of trial.json; fields left out keep ``base``'s value.
    base : Machine, optional
        Stored profile to start from (the web app's machine); the documented
        defaults when omitted.
    file : str
        File name used in error messages.

    Raises
    ------
    InputError
        A field of the wrong type or out of its physical range.
    """
    machine = base or Machine()
    if block is None:
        return machine
    if not isinstance(block, dict):
        raise InputError("must be an object", file=file, field="machine")
    known = {f.name for f in fields(Machine)}
    changes: dict[str, Any] = {}
    for key, value in block.items():
        if key not in known:
            continue
        where = f"machine.{key}"
        if key == "name":
            if not isinstance(value, str):
                raise InputError("must be a string", file=file, field=where)
            changes[key] = value
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise InputError(f"must be a finite number, got {value!r}", file=file, field=where)
        value = float(value)
        if key in _POSITIVE and value <= 0:
            raise InputError(f"must be positive, got {value}", file=file, field=where)
        if key in _NON_NEGATIVE and value < 0:
            raise InputError(f"must not be negative, got {value}", file=file, field=where)
        if key in ("alpha_deg", "beta_deg") and not -80.0 <= value <= 80.0:
            raise InputError(f"must be between -80 and 80 degrees, got {value}", file=file, field=where)
        if key == "moving_mass_fraction" and not 0.0 <= value <= 1.5:
            raise InputError(f"must be between 0 and 1.5, got {value}", file=file, field=where)
        changes[key] = value
    machine = replace(machine, **changes)
    if math.cos(machine.alpha + machine.beta) < 0.1:
        raise InputError(
            "alpha_deg + beta_deg must stay well below 90 degrees (the foot plate would be parallel to the rail)",
            file=file,
            field="machine",
        )
    return machine
