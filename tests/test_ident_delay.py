"""Dead-time estimation and removal: analytic delays, delay-free ROMs, the order effect."""

from __future__ import annotations

import control
import numpy as np
import pytest

from mackopt.ident import DelayConfig, IdentError, d2c, era, estimate_delay, shift
from mackopt.ident.delay import sensor_delays
from mackopt.ident.era import order_for_error
from mackopt.ident.synthetic import delayed_impulse
from mackopt.synthesis.testcases import h2_norm

S = control.tf("s")


def _rel_h2(G, rom) -> float:
    return h2_norm(control.parallel(G, -rom)) / h2_norm(G)


@pytest.mark.parametrize("tau", [3.0, 7.31, 12.05, 20.99])
@pytest.mark.parametrize("reldeg", [1, 2])
def test_onset_delay_within_one_sample(tau, reldeg):
    dt = 0.1
    num = (S**2 + 0.4 * S + 0.3) if reldeg == 1 else (S + 0.4)
    G = control.ss(num / ((S**2 + 0.3 * S + 1.0) * (S + 0.8)))
    y = delayed_impulse(G, 1200, dt, tau)
    est = estimate_delay(y, dt)
    assert 0 <= est.samples - tau / dt <= 1 + 1e-9  # within one sample, never early


@pytest.mark.parametrize("seed", [0, 1])
def test_delay_free_rom_matches_true_transfer_within_one_percent(seed):
    """Known dead time (a whole number of samples), relative degree 1: the delay is found
    exactly and the order-n ROM of the shifted data matches G within 1 % (H2)."""
    rng = np.random.default_rng(seed)
    dt, k_tau = 0.05, int(rng.integers(100, 400))
    w0, z = rng.uniform(0.8, 1.2), rng.uniform(0.05, 0.15)
    G = control.ss((S**2 + 0.5 * S + 0.2) / ((S**2 + 2 * z * w0 * S + w0**2) * (S + 1.0)))
    y = delayed_impulse(G, k_tau + int(120 / dt), dt, k_tau * dt)
    est = estimate_delay(y, dt)
    assert est.samples == k_tau
    res = era(shift(y, est.samples), dt, order=3)
    rom = d2c(res.sys, "foh")
    rom = control.ss(rom.A, rom.B, rom.C, 0)
    assert _rel_h2(G, rom) < 0.01


def test_dead_time_removal_halves_the_order_for_the_same_error():
    """Lightly damped narrow-band system with 500 samples of dead time (the paper's
    130-vs-220 effect): at the same error the delay-free ROM has at most half the order."""
    dt, k_tau = 0.2, 500
    G = control.ss(0.01 * S**2 / ((S**2 + 0.1 * S + 1.0) * (S**2 + 0.11 * S + 1.21)))
    y = delayed_impulse(G, k_tau + 1000, dt, k_tau * dt)
    est = estimate_delay(y, dt)
    assert abs(est.samples - k_tau) <= 1
    removed = order_for_error(shift(y, est.samples), dt, 1e-2)
    full = order_for_error(y, dt, 1e-2)
    assert removed.error_after <= 1e-2 and full.error_after <= 1e-2
    assert removed.order == 4  # the true order
    assert 2 * removed.order <= full.order


def test_response_never_above_noise_is_an_error():
    rng = np.random.default_rng(0)
    noise = 1e-3 * rng.standard_normal(2000)
    with pytest.raises(IdentError, match="never rises above the noise"):
        estimate_delay(noise, 0.1)
    # a real response in the same noise is found; with a known noise level as well
    G = control.ss(1.0 / (S**2 + 0.4 * S + 1.0))
    y = delayed_impulse(G, 2000, 0.1, 10.0) + noise
    assert abs(estimate_delay(y, 0.1).tau - 10.0) < 0.5
    with pytest.raises(IdentError, match="noise_std"):
        estimate_delay(y, 0.1, DelayConfig(noise_std=1.0))
    with pytest.raises(IdentError, match="identically zero"):
        estimate_delay(np.zeros(100), 0.1)
    with pytest.raises(IdentError, match="NaN"):
        estimate_delay(np.r_[y[:10], np.nan], 0.1)


def test_xcorr_gives_the_relative_delay_of_shifted_copies():
    G = control.ss(1.0 / (S**2 + 0.2 * S + 1.0))
    a = delayed_impulse(G, 1500, 0.1, 5.0)
    b = delayed_impulse(G, 1500, 0.1, 5.0 + 3.7)
    est = estimate_delay(b, 0.1, DelayConfig(method="xcorr"), reference=a)
    assert est.samples == 37
    with pytest.raises(IdentError, match="reference"):
        estimate_delay(b, 0.1, DelayConfig(method="xcorr"))


def test_section_4_1_bookkeeping():
    # feedback: tau_zu = tau_zy + tau_yu; the common part tau_zy is removed, Tzu keeps tau_yu
    fb = sensor_delays("z1", "feedback", tau_zy=120, tau_zu=135, tau_yu=15)
    assert (fb.removed, fb.kept_zy, fb.kept_zu, fb.residual) == (120, 0, 15, 0)
    assert fb.consistent_with_setup
    # feedforward: tau_zy = tau_uy + tau_zu; tau_zu is removed, Tzy keeps tau_uy
    ff = sensor_delays("z1", "feedforward", tau_zy=150, tau_zu=110, tau_yu=None)
    assert (ff.removed, ff.kept_zy, ff.kept_zu, ff.residual) == (110, 40, 0, None)
    assert ff.consistent_with_setup
    assert not sensor_delays("z1", "feedback", 140, 135, 15).consistent_with_setup
    with pytest.raises(IdentError, match="cannot remove"):
        shift(np.zeros(10), 9)


def test_energy_onset_skips_a_small_early_bump():
    """A 1 %-amplitude bump at t = 0..10 before the main response at k = 200: the onset
    (1e-3 threshold) sees the bump, the energy onset (budget 1e-3 of the energy) does not;
    the energy it drops is within the budget and one more sample would exceed it."""
    from mackopt.ident.delay import energy_onset

    y = np.zeros(600)
    y[:10] = 0.01
    k = np.arange(400)
    y[200:] = np.exp(-k / 40.0) * np.sin(0.3 * k + 0.2)
    assert estimate_delay(y, 1.0).samples == 0
    e = energy_onset(y, 1e-3)
    E = np.sum(y**2)
    assert 195 <= e <= 201
    assert np.sum(y[:e] ** 2) <= 1e-3 * E < np.sum(y[: e + 1] ** 2)
    assert energy_onset(np.zeros(5), 1e-3) == 0
