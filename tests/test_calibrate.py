"""The calibration from other patients' instrumented trials, on analytic cases whose answer is known."""

from __future__ import annotations

import math
from dataclasses import replace
from functools import partial

import numpy as np
import pytest
from numpy.testing import assert_allclose

from estimation.calibrate import (
    Instrumented,
    force_at_rest,
    interior_peak,
    leave_one_patient_out,
    peak_features,
)
from estimation.force import machine_force
from estimation.machine import Machine
from estimation.predictive import leave_one_group_out, prediction_interval, weighted_lstsq
from estimation.smoothing import Track

MACHINE = Machine()
MASSES = {"patient_mass_kg": 70.0, "weight_mass_kg": 30.0}


def _push_track(period: float, phase: float, *, delay: float = 0.0, lag: float = 0.0, step: float = 0.05) -> Track:
    """Repetitions ``x = sum a (1 - cos(w (t - phase)))`` of two frequencies, with exact derivatives.

    ``delay`` reads them late; ``lag`` passes them through a first-order lag of that time constant
    (``y + lag y' = x``: each frequency scaled by ``1 / (1 + i w lag)``). Two frequencies, 3.7 apart,
    so that a delay and a lag are told apart: at one frequency they are the same correction.
    """
    t = np.arange(0.0, 35.0, step)
    x, v, a = np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
    for amplitude, w in ((0.2, 2 * math.pi / period), (0.03, 3.7 * 2 * math.pi / period)):
        z = amplitude * np.exp(1j * w * (t - phase - delay)) / (1 + 1j * w * lag)
        x += amplitude - z.real
        v += -(1j * w * z).real
        a += (w**2 * z).real
    return Track(t, x, x, v, a)


def _sample(
    patient: str, k: int, *, lag: float, gain: float, peak_gain: float, offset: float = 0.0, tissue_s: float = 0.0
) -> Instrumented:
    """A trial whose camera reads ``1 / gain`` of the sled's travel, ``lag`` late, through a lag of ``tissue_s``."""
    mass, weight = 60.0 + 5 * k, 20.0 + 3 * k
    sled = _push_track(2.0 + 0.1 * k, 0.3 * k)
    camera = _push_track(2.0 + 0.1 * k, 0.3 * k, delay=lag, lag=tissue_s)
    camera = Track(camera.time_s, *(v / gain for v in (camera.displacement_m, camera.smoothed_m,
                                                        camera.velocity_mps, camera.acceleration_mps2)))  # fmt: skip
    force = machine_force(
        sled.acceleration_mps2, sled.velocity_mps, machine=MACHINE, patient_mass_kg=mass, weight_mass_kg=weight
    )
    rest = force_at_rest(MACHINE, mass, weight)
    # The plate's peak: the model's dynamic part, times ``peak_gain`` (what smoothing would have cut).
    peak = rest + offset + peak_gain * (interior_peak(sled.time_s, force) - rest)
    return Instrumented(patient, MACHINE, camera, sled.displacement_m, force, peak, mass, weight)


def test_the_force_at_rest_is_the_stack_and_the_body_along_the_rail() -> None:
    rest = force_at_rest(MACHINE, 78.0, 39.0)
    # The stack through the 2:1 pulleys plus sled and body along a 15-degree rail, over cos(35 deg).
    expected = (2.0 * 39.0 * 9.80665 + (78.0 + 32.0) * 9.80665 * math.sin(math.radians(15))) / math.cos(
        math.radians(35)
    )
    assert rest == pytest.approx(expected, rel=1e-12)


def test_the_interior_peak_skips_the_outermost_knot_spans() -> None:
    t = np.arange(0.0, 10.0, 0.05)
    force = np.full(t.size, 500.0)
    force[0], force[-1], force[100] = 9e9, 9e9, 800.0  # edge spikes a spline's ends can make
    assert interior_peak(t, force) == 800.0
    assert interior_peak(t, force, edge_s=0.0) == 9e9


def test_it_recovers_a_known_lag_gain_and_peak_model_from_the_other_patients() -> None:
    # Five patients of three trials: the peak model's seven coefficients need ten trials besides
    # the patient's own.
    samples = [
        _sample(f"P{p}", k, lag=0.06, gain=1.0 / 0.9, peak_gain=1.25, offset=80.0) for p in range(5) for k in range(3)
    ]
    fitted = leave_one_patient_out(samples, {"P0", "P1", "P2", "P3"})
    for patient, machine in fitted.items():
        # A 60-ms delay of a track on a 50-ms grid: read late by linear interpolation, or read at a
        # grid point and led by the rest, which the least squares finds a little better. Either
        # way the delay at low frequencies (delay plus lead) is 60 ms, to the 5-ms grid, and the
        # corrected track is the sled's to the interpolation's error, h^2 / 8 max|x''|.
        assert machine.track_lag_s + machine.track_lead_s == pytest.approx(0.06, abs=0.005)
        assert machine.track_gain == pytest.approx(1.0 / 0.9, rel=0.005)
        for sample in (s for s in samples if s.patient == patient):
            track = sample.track.corrected(
                lag_s=machine.track_lag_s, lead_s=machine.track_lead_s, gain=machine.track_gain
            )
            bound = 0.05**2 / 8 * np.max(np.abs(track.acceleration_mps2))
            inner = slice(4, -4)  # the advance holds the track's last value at its end
            assert_allclose(track.smoothed_m[inner], sample.displacement_m[inner], atol=bound)
        low, high = machine.peak_interval_log
        assert low <= 1e-9 and high >= -1e-9 and high - low < 0.1  # exact data: zero to round-off


def test_it_tells_soft_tissue_that_lags_from_a_delay() -> None:
    samples = [
        _sample(f"P{p}", k, lag=0.0, gain=1.0 / 0.9, peak_gain=1.25, tissue_s=0.07) for p in range(4) for k in range(3)
    ]
    fitted = leave_one_patient_out(samples, {"P0", "P1", "P2", "P3"})
    for machine in fitted.values():
        # A first-order lag of 70 ms: no delay, the lead its time constant. The 50-ms grid's
        # central difference of the acceleration is the only approximation (1 %).
        assert machine.track_lag_s == pytest.approx(0.0, abs=1e-9)
        assert machine.track_lead_s == pytest.approx(0.07, rel=0.01)
        assert machine.track_gain == pytest.approx(1.0 / 0.9, rel=0.005)


def test_the_lead_undoes_a_first_order_lag() -> None:
    sled = _push_track(2.3, 0.4)
    camera = _push_track(2.3, 0.4, lag=0.07).corrected(lead_s=0.07)
    # Position and velocity exactly (the derivatives are analytic). The acceleration's lead takes
    # the central difference of the acceleration on the 50-ms grid, whose error at frequency w is
    # (w h)^2 / 6 of the jerk w^3 a: bounded by summing 0.07 x that over the two frequencies
    # (amplitudes 0.2 and 0.03 m); the two ends are one-sided differences and are left out.
    assert_allclose(camera.smoothed_m, sled.smoothed_m, atol=1e-12)
    assert_allclose(camera.velocity_mps, sled.velocity_mps, atol=1e-12)
    w = 2 * math.pi / 2.3
    bound = 0.07 * sum(amp * (k * w) ** 3 * (k * w * 0.05) ** 2 / 6 for amp, k in ((0.2, 1.0), (0.03, 3.7)))
    inner = slice(1, -1)
    assert_allclose(camera.acceleration_mps2[inner], sled.acceleration_mps2[inner], atol=bound)


def _modelled_peak(sample: Instrumented, machine: Machine) -> float:
    """The calibrated peak of ``sample`` under ``machine``, as the result document computes it."""
    track = sample.track.corrected(lag_s=machine.track_lag_s, lead_s=machine.track_lead_s, gain=machine.track_gain)
    masses = {"patient_mass_kg": sample.patient_mass_kg, "weight_mass_kg": sample.weight_mass_kg}
    rest = force_at_rest(machine, **masses)
    features = peak_features(track, rest, force_of=partial(_force_of, machine=machine, **masses))
    return float(rest + features @ np.asarray(machine.peak_model))


def _force_of(track: Track, **model) -> np.ndarray:
    return machine_force(track.acceleration_mps2, track.velocity_mps, **model)


def test_the_peak_model_reproduces_the_plates_peaks_of_a_patient_it_never_saw() -> None:
    samples = [
        _sample(f"P{p}", k, lag=0.06, gain=1.0 / 0.9, peak_gain=1.25, offset=80.0) for p in range(5) for k in range(3)
    ]
    machine = leave_one_patient_out(samples, {"P0"})["P0"]
    for sample in (s for s in samples if s.patient == "P0"):
        modelled = _modelled_peak(sample, machine)
        # Exact tracks, a plate peak 80 N + 1.25 x the model's: within 1 % (the 50-ms grid samples the peak).
        assert modelled == pytest.approx(sample.peak_force_n, rel=0.01)


def _scrambled(sample: Instrumented) -> Instrumented:
    """The same trial with nonsense sensors: reversed encoder, tripled and reversed plate."""
    return replace(
        sample, displacement_m=sample.displacement_m[::-1], force_n=3.0 * sample.force_n[::-1], peak_force_n=1.0
    )


def test_a_patients_own_trials_never_enter_their_calibration() -> None:
    samples = [_sample(f"P{p}", k, lag=0.06, gain=1.1, peak_gain=1.2) for p in range(3) for k in range(3)]
    before = leave_one_patient_out(samples, {"P0", "P1", "P2"})
    after = leave_one_patient_out([_scrambled(s) if s.patient == "P0" else s for s in samples], {"P0", "P1", "P2"})
    assert after["P0"] == before["P0"]  # bit for bit: P0's sensors are not read for P0
    assert after["P1"] != before["P1"]  # while they do teach the other patients


class TestPeakFeatures:
    def test_they_read_the_uniform_twins_push_and_return_where_the_track_has_one(self) -> None:
        steady = _push_track(2.0, 0.3)
        sharp = replace(
            _push_track(2.0, 0.3), uniform=replace(steady, acceleration_mps2=0.5 * steady.acceleration_mps2)
        )
        rest = force_at_rest(MACHINE, 70.0, 30.0)
        force_of = partial(_force_of, machine=MACHINE, **MASSES)
        features = peak_features(sharp, rest, force_of=force_of)
        alone = peak_features(steady, rest, force_of=force_of)
        assert features.shape == (7,)
        assert_allclose(features[:5], alone[:5], rtol=0, atol=0)  # the track's own five
        assert_allclose(alone[5:], alone[1:3], rtol=0, atol=0)  # no twin: the track is its own
        inside = (sharp.time_s >= 0.4) & (sharp.time_s <= sharp.time_s[-1] - 0.4)
        rising = inside & (sharp.uniform.velocity_mps >= 0)
        assert features[5] == pytest.approx(np.max(force_of(sharp.uniform)[rising]) - rest, rel=1e-12)
        assert features[5] < features[1]  # half the acceleration, a lower dynamic peak

    def test_they_read_the_peak_on_the_fine_twin(self) -> None:
        coarse, fine = _push_track(2.0, 0.3, step=0.05), _push_track(2.0, 0.3, step=0.001)
        rest, force_of = force_at_rest(MACHINE, 70.0, 30.0), partial(_force_of, machine=MACHINE, **MASSES)
        read = peak_features(replace(coarse, fine=fine), rest, force_of=force_of)
        assert_allclose(read, peak_features(fine, rest, force_of=force_of), rtol=0, atol=0)
        assert read[1] > peak_features(coarse, rest, force_of=force_of)[1]  # it peaks between the 50-ms points


def _scattered_cohort(seed: int, *, sigma: float) -> tuple[list[Instrumented], dict[str, Machine]]:
    """Six patients with three trials, each plate peak the model's times a log-normal factor; and their fits."""
    rng = np.random.default_rng(seed)
    samples = [
        _sample(f"P{p}", 3 * p + j, lag=0.0, gain=1.0, peak_gain=1.25, offset=80.0) for p in range(6) for j in range(3)
    ]
    samples = [replace(s, peak_force_n=s.peak_force_n * math.exp(rng.normal(0.0, sigma))) for s in samples]
    return samples, leave_one_patient_out(samples, {s.patient for s in samples})


def test_the_peaks_interval_holds_a_new_patients_peaks_95_percent_of_the_time() -> None:
    # Regression: the interval was the quantiles of the fit's own residuals, which the seven
    # coefficients shrink; on five-patient cohorts it held the true peak in only 78-86 % of trials.
    # Here each plate peak is the model's times a log-normal factor (sigma 0.1), every trial of
    # its own shape, and each patient's interval is scored on that patient's own peaks. 20 seeded
    # cohorts of six patients with three trials: 360 trials, so a coverage of 95 % reads within
    # about 2.3 points (two binomial standard errors; the bound allows 3). It reads 92.8 % (93.6 %
    # before the fit was weighted by 1 / peak, the test below); the fit's own residuals' quantiles
    # read 68.9 %, and the quantiles of the leave-one-patient-out residuals 84.4 % (15 residuals:
    # their extremes hold a new draw about 14 / 16 of the time).
    held, total = 0, 0
    for seed in range(20):
        samples, fitted = _scattered_cohort(seed, sigma=0.1)
        for sample in samples:
            machine = fitted[sample.patient]
            modelled = _modelled_peak(sample, machine)
            low, high = machine.peak_interval_log
            held += int(modelled * math.exp(low) <= sample.peak_force_n <= modelled * math.exp(high))
            total += 1
    assert held / total == pytest.approx(0.95, abs=0.03)


def test_the_peak_model_is_unbiased_in_ratio_on_a_new_patient() -> None:
    # Regression: the peak model was fitted by ordinary least squares, unbiased in newtons; but a
    # peak's error is stated as estimate / plate - 1, whose mean is then about the ratios' variance
    # above zero (Jensen's inequality; +1.1 % on the held-out benchmark, +3.5 % on a five-patient
    # cohort). Each plate peak here is the model's times a log-normal factor (sigma 0.2), 20
    # seeded cohorts of six patients with three trials, each patient's peaks modelled without
    # them: 360 ratios, whose mean has a standard error of about 1 point. The weighted fit reads
    # +0.07 %, the ordinary one +2.85 %; the bound is the 1.5 points.
    ratios = []
    for seed in range(20):
        samples, fitted = _scattered_cohort(100 + seed, sigma=0.2)
        ratios += [_modelled_peak(s, fitted[s.patient]) / s.peak_force_n for s in samples]
    assert np.mean(ratios) - 1.0 == pytest.approx(0.0, abs=0.015)


class TestWeightedLstsq:
    def test_it_solves_the_weighted_normal_equations(self) -> None:
        rng = np.random.default_rng(5)
        features, target, weights = rng.normal(size=(30, 4)), rng.normal(size=30), rng.uniform(0.1, 3.0, 30)
        expected = np.linalg.solve(features.T @ (weights[:, None] * features), features.T @ (weights * target))
        assert_allclose(weighted_lstsq(features, target, weights), expected, rtol=1e-10)  # two exact solutions
        assert_allclose(weighted_lstsq(features, target, np.ones(30)), np.linalg.lstsq(features, target)[0], rtol=1e-12)

    def test_with_an_intercept_and_weights_one_over_the_target_its_mean_ratio_is_one(self) -> None:
        # The intercept's normal equation is sum((fit - y) / y) = 0: mean(fit / y) = 1, to round-off.
        rng = np.random.default_rng(6)
        x = rng.uniform(0.0, 1.0, (40, 2))
        target = np.exp(rng.normal(1.0 + x @ [0.5, -0.3], 0.3))
        features = np.column_stack([np.ones(40), x])
        fit = features @ weighted_lstsq(features, target, 1.0 / target)
        assert np.mean(fit / target) == pytest.approx(1.0, abs=1e-12)

    def test_it_names_weights_it_cannot_use(self) -> None:
        with pytest.raises(ValueError, match="must be positive"):
            weighted_lstsq(np.ones((3, 1)), np.ones(3), np.array([1.0, 0.0, 1.0]))


class TestPredictionInterval:
    def test_it_holds_a_new_normal_draw_95_percent_of_the_time_even_from_five(self) -> None:
        # 4,000 seeded samples of five and one more draw each: 95 % within 0.7 points (two binomial
        # standard errors). The five's own extremes would hold it (5 - 1) / (5 + 1) = 67 % of the time.
        rng = np.random.default_rng(12)
        draws = rng.normal(3.0, 2.0, (4000, 6))
        held = [low <= row[5] <= high for row in draws for low, high in [prediction_interval(row[:5])]]
        assert np.mean(held) == pytest.approx(0.95, abs=0.007)

    def test_it_is_the_mean_plus_minus_students_t_times_the_spread(self) -> None:
        # n = 4, s = 1 (values -1.5..1.5 step 1 have variance 5/3; scaled to 1): t(0.975, 3) = 3.182446.
        sample = np.array([-1.5, -0.5, 0.5, 1.5]) / math.sqrt(5 / 3) + 10.0
        low, high = prediction_interval(sample)
        assert_allclose([low, high], [10.0 - 3.182446 * math.sqrt(1.25), 10.0 + 3.182446 * math.sqrt(1.25)], rtol=1e-6)

    def test_it_names_what_it_cannot_use(self) -> None:
        with pytest.raises(ValueError, match="at least 2 finite"):
            prediction_interval(np.array([1.0, np.nan, 2.0]))


def test_leave_one_group_out_predicts_each_group_from_the_others_alone() -> None:
    # y = 2 + 3 x exactly, but group "b"'s rows are shifted by 10: the others predict b on the line
    # (to round-off), and b's shift moves the line that predicts a and c.
    x = np.arange(9.0)
    groups = np.repeat(["a", "b", "c"], 3)
    y = 2.0 + 3.0 * x + np.where(groups == "b", 10.0, 0.0)
    features = np.column_stack([np.ones_like(x), x])
    predicted = leave_one_group_out(features, y, groups)
    assert_allclose(predicted[groups == "b"], 2.0 + 3.0 * x[groups == "b"], atol=1e-9)
    assert np.all(np.abs(predicted[groups != "b"] - (2.0 + 3.0 * x[groups != "b"])) > 0.5)
    # A group whose absence leaves fewer rows than coefficients gets no prediction.
    lonely = leave_one_group_out(features[:4], y[:4], np.array(["a", "a", "a", "b"]))
    assert np.isnan(lonely[:3]).all() and np.isfinite(lonely[3])
