"""The machine model: eq. 3 on an analytic trajectory, the complete model, and the fit."""

from __future__ import annotations

import math

import numpy as np
from numpy.testing import assert_allclose

from estimation.force import FitSample, G, fit_machine, machine_force, paper_force
from estimation.machine import Machine
from synth import TUNING
from synth.physics import true_force


def test_it_applies_equation_3_to_a_known_trajectory() -> None:
    machine = Machine()
    t = np.linspace(0, 10, 2001)
    amplitude, omega = 0.2, 2.5
    acceleration = amplitude * omega**2 * np.cos(omega * t)  # x = A (1 - cos wt)
    m, mw = 78.0, 39.0
    force = paper_force(acceleration, machine=machine, patient_mass_kg=m, weight_mass_kg=mw)
    inertia = m + 32.0 + 0.015 / 0.045**2
    static = 2.0 * mw * G + (m + 32.0) * G * math.sin(math.radians(15))
    expected = (inertia * acceleration + static) / math.cos(math.radians(35))
    assert_allclose(force, expected, rtol=1e-12)
    # At rest the plate carries the stack through the 2:1 pulley plus the body's weight along the rail.
    assert_allclose(
        paper_force(np.zeros(1), machine=machine, patient_mass_kg=m, weight_mass_kg=mw),
        static / math.cos(math.radians(35)),
        rtol=1e-12,
    )


def test_it_adds_the_weight_stacks_inertia_in_the_complete_model() -> None:
    machine = Machine()
    a = np.array([1.0])
    with_stack = machine_force(a, np.zeros(1), machine=machine, patient_mass_kg=78.0, weight_mass_kg=39.0)
    eq3 = paper_force(a, machine=machine, patient_mass_kg=78.0, weight_mass_kg=39.0)
    # With phi = 1 and no friction the models differ by m_w (r2/r1)^2 a / cos(alpha + beta).
    assert_allclose(with_stack - eq3, 39.0 * 4.0 / math.cos(math.radians(35)), rtol=1e-12)


def test_it_fits_friction_and_moving_mass_from_exact_force() -> None:
    machine = Machine()
    rng = np.random.default_rng(0)
    samples = []
    for _ in range(6):
        t = np.linspace(0, 35, 1401)
        x = 0.18 * (1 - np.cos(rng.uniform(2.0, 3.0) * t))
        v, a = np.gradient(x, t), np.gradient(np.gradient(x, t), t)
        mass, weight = rng.uniform(60, 95), rng.uniform(20, 45)
        # The simulator's own dynamics (written apart from the estimator's) on the same geometry.
        hidden = {"moving_mass_fraction": 0.83, "friction_n": 27.0, "viscous_ns_per_m": 14.0}
        force = true_force(t, x, TUNING, patient_mass_kg=mass, weight_mass_kg=weight, hidden=hidden)
        samples.append(FitSample(a, v, force, mass, weight))
    fitted = fit_machine(samples, machine)
    # Noise-free data: the linear least squares recovers the truth to a small ridge bias.
    assert_allclose(fitted.moving_mass_fraction, 0.83, atol=1e-3)
    assert_allclose(fitted.friction_n, 27.0, atol=0.5)
    assert_allclose(fitted.viscous_ns_per_m, 14.0, atol=0.5)
