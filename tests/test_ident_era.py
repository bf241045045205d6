"""ERA: exact recovery, the impulse-scaling convention against python-control, errors."""

from __future__ import annotations

import control
import numpy as np
import pytest

from mackopt.ident import IdentError, era, markov_parameters, order_for_error
from mackopt.ident.era import hankel_sizes, remove_negative_real, stabilize


def _random_discrete(n: int, q: int, p: int, seed: int, dt: float, radius=(0.5, 0.95)):
    """Random stable discrete system with poles of modulus in ``radius`` (block diagonal
    rotations scaled, in a random basis), D = 0."""
    rng = np.random.default_rng(seed)
    blocks = []
    while sum(b.shape[0] for b in blocks) < n:
        r = rng.uniform(*radius)
        if n - sum(b.shape[0] for b in blocks) >= 2:
            th = rng.uniform(0.1, 2.5)
            blocks.append(r * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]))
        else:
            blocks.append(np.array([[r]]))
    from scipy.linalg import block_diag

    T = rng.standard_normal((n, n))
    A = T @ block_diag(*blocks) @ np.linalg.inv(T)
    return control.ss(A, rng.standard_normal((n, p)), rng.standard_normal((q, n)), 0, dt)


@pytest.mark.parametrize(("n", "q", "p"), [(6, 1, 1), (8, 3, 2), (5, 2, 3)])
def test_full_order_recovery_and_hsv_equal_python_control(n, q, p):
    dt, N = 0.1, 60
    sys = _random_discrete(n, q, p, seed=n + q + p, dt=dt)
    Y = control.impulse_response(sys, np.arange(N) * dt).outputs.reshape(q, p, N)
    res = era(Y, dt, order=n)
    h_true = Y * dt  # unit-area impulse: the data are Markov parameters / dt
    h = markov_parameters(res.sys, N)
    assert np.max(np.abs(h - h_true)) <= 1e-8 * np.max(np.abs(h_true))
    assert res.sys.dt == dt and res.order == n and not res.unstable
    # same Hankel blocks -> the same singular values as python-control's ERA, which builds
    # its Hankel matrix from Y (not dt * Y)
    ref, S = control.eigensys_realization(Y, n, m=res.rows, n=res.cols, dt=dt)
    assert res.hsv.shape == S.shape
    np.testing.assert_allclose(res.hsv, dt * S, rtol=0, atol=1e-10 * res.hsv[0])
    # and the same model (up to a change of basis): equal Markov parameters
    np.testing.assert_allclose(markov_parameters(ref, N), h, rtol=0, atol=1e-9 * np.abs(h).max())
    # the automatic order finds the true order on exact data
    assert era(Y, dt).order == n


def test_impulse_scaling_convention_pinned_against_python_control():
    """Y = response to a unit-area impulse (u[0] = 1/dt); B scaled by dt; D = dt * Y[0].

    python-control's eigensys_realization scales B by dt too but sets D = Y[0] unscaled, so
    the two agree exactly when Y[0] = 0 and differ by the factor dt on D otherwise.
    """
    dt, N = 0.25, 50
    A = np.array([[0.8, 0.3], [-0.3, 0.8]])
    B, C = np.array([[1.0], [0.5]]), np.array([[1.0, -2.0]])
    for D in (0.0, 0.7):
        sys = control.ss(A, B, C, D, dt)
        t = np.arange(N) * dt
        Y = control.impulse_response(sys, t).outputs
        ours = era(Y, dt, order=2).sys
        np.testing.assert_allclose(control.impulse_response(ours, t).outputs, Y, atol=1e-10)
        assert ours.D[0, 0] == pytest.approx(D, abs=1e-12)
        ref, _ = control.eigensys_realization(Y, 2, dt=dt)
        assert ref.D[0, 0] == pytest.approx(D / dt, abs=1e-12)  # python-control: Y[0]
        # B (hence everything but D) agrees: same Markov parameters from k = 1 on
        np.testing.assert_allclose(
            markov_parameters(ref, N)[..., 1:], markov_parameters(ours, N)[..., 1:], atol=1e-10
        )


def test_hankel_sizes_use_the_data_and_respect_the_cap():
    assert hankel_sizes(4000, 1, 1) == (1999, 2000)
    m, n = hankel_sizes(4000, 6, 2, max_dim=2000)
    assert 6 * m <= 2000 and 2 * n <= 2000 and m + n <= 3999
    m, n = hankel_sizes(101, 2, 2)
    assert m + n == 100


def test_too_few_samples_for_the_order_and_bad_data():
    y = 0.9 ** np.arange(10)
    with pytest.raises(IdentError, match="too few samples for order 6"):
        era(y, 0.1, order=6)
    with pytest.raises(IdentError, match="NaN"):
        era(np.r_[y[:5], np.nan, y[6:]], 0.1)
    with pytest.raises(IdentError, match="numerical rank 1"):
        era(y, 0.1, order=3)  # a first-order response has rank 1
    with pytest.raises(IdentError, match="needs 12 samples"):
        era(y, 0.1, rows=6, cols=5)
    with pytest.raises(IdentError, match="dt must be"):
        era(y, 0.0)
    with pytest.raises(IdentError, match="identically zero"):
        era(np.zeros(20), 0.1)


def _unstable_case():
    """Discrete data with one unstable real mode (z = 1.05) and a stable pair."""
    dt, N = 0.1, 40
    A = np.diag([1.05, 0.0, 0.0])
    A[1:, 1:] = 0.7 * np.array([[np.cos(0.8), -np.sin(0.8)], [np.sin(0.8), np.cos(0.8)]])
    sys = control.ss(A, [[1.0], [1.0], [0.0]], [[0.2, 1.0, 1.0]], 0, dt)
    return sys, markov_parameters(sys, N) / dt, dt


def test_unstable_modes_reported_removed_or_reflected_with_stated_error():
    sys, Y, dt = _unstable_case()
    kept = era(Y, dt, order=3)
    assert len(kept.unstable) == 1 and abs(kept.unstable[0] - 1.05) < 1e-8
    assert kept.action == "kept" and kept.error_after < 1e-10
    with pytest.raises(IdentError, match=r"1 unstable mode\(s\): 1\.05"):
        era(Y, dt, order=3, unstable="error")
    rem = era(Y, dt, order=3, unstable="remove")
    assert rem.order == 2 and rem.action == "removed"
    assert np.all(np.abs(np.linalg.eigvals(rem.sys.A)) < 1)
    # the removed part is exactly the unstable mode's contribution 0.2 * 1.05^(k-1)
    stable = control.ss(sys.A[1:, 1:], sys.B[1:], sys.C[:, 1:], 0, dt)
    np.testing.assert_allclose(
        markov_parameters(rem.sys, 40), markov_parameters(stable, 40), atol=1e-10
    )
    h = Y * dt
    expected = np.linalg.norm(h - markov_parameters(stable, 40)) / np.linalg.norm(h)
    assert rem.error_after == pytest.approx(expected, rel=1e-8)
    ref = era(Y, dt, order=3, unstable="reflect")
    ev = np.sort(np.abs(np.linalg.eigvals(ref.sys.A)))
    np.testing.assert_allclose(ev, np.sort([0.7, 0.7, 1 / 1.05]), rtol=1e-10)
    assert ref.action == "reflected" and ref.error_after > 0


def test_negative_real_modes_removed_with_error_stated():
    dt, N = 0.1, 40
    sys = control.ss(np.diag([0.9, -0.5]), [[1.0], [1.0]], [[1.0, 0.01]], 0, dt)
    Y = markov_parameters(sys, N) / dt
    res = remove_negative_real(era(Y, dt, order=2), Y * dt)
    assert res.order == 1 and len(res.negative_real) == 1
    assert res.sys.A[0, 0] == pytest.approx(0.9, rel=1e-10)
    assert 0 < res.error_after < 0.02
    assert stabilize(res, Y * dt, "error").action == "unconvertible modes removed"


def test_order_for_error_is_the_smallest_order_meeting_the_target():
    dt = 0.1
    sys = _random_discrete(8, 1, 1, seed=3, dt=dt)
    Y = markov_parameters(sys, 80) / dt
    res = order_for_error(Y, dt, 1e-3)
    assert res.error_after <= 1e-3
    below = era(Y, dt, order=res.order - 1, rows=res.rows, cols=res.cols)
    assert below.error_after > 1e-3
    with pytest.raises(IdentError, match="no ERA order"):
        order_for_error(Y, dt, 1e-3, max_order=1)


def test_order_for_error_target_holds_after_unstable_modes_are_removed():
    """A small growing mode in the record: the order that fits it exactly is unstable, and
    removing that mode brings the error back; with ``unstable="remove"`` the target is
    checked on the model returned, so that order does not count as meeting it."""
    dt, n = 1.0, 60
    k = np.arange(n)
    stable = 0.9**k * np.cos(0.5 * k)
    growing = 0.05 * 1.01**k * np.cos(1.7 * k)
    Y = (stable + growing)[None, None, :] / dt
    kept = order_for_error(Y, dt, 1e-3, unstable="keep")
    assert kept.error_after <= 1e-3
    assert np.abs(np.linalg.eigvals(np.asarray(kept.sys.A))).max() > 1
    # what removing the growing mode leaves: the stable part's fit, far above the target
    removed_after = stabilize(kept, Y * dt, "remove").error_after
    assert removed_after > 0.05
    with pytest.raises(IdentError, match="no ERA order"):
        order_for_error(Y, dt, 1e-3, unstable="remove")
    ok = order_for_error(Y, dt, 1.5 * removed_after, unstable="remove")
    assert ok.error_after <= 1.5 * removed_after
    assert np.abs(np.linalg.eigvals(np.asarray(ok.sys.A))).max() < 1


def test_hankel_memory_bounds_the_measured_peak_and_guards_the_run(monkeypatch):
    """The memory estimate of ERA against the peak that tracemalloc measures (NumPy and the
    LAPACK workspace scipy allocates through NumPy): at least the peak, at most 3x it; with
    less memory available than the estimate, ERA refuses up front with the estimate."""
    import importlib
    import tracemalloc

    era_mod = importlib.import_module("mackopt.ident.era")  # the package's era is the function

    sysd = _random_discrete(6, 1, 1, seed=3, dt=1.0)
    h = markov_parameters(sysd, 1201)
    tracemalloc.start()
    era(h, 1.0, order=6, rows=600, cols=600)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    est = era_mod.hankel_memory(600, 600)
    assert peak <= est <= 3 * peak
    monkeypatch.setattr(era_mod, "available_memory", lambda: est / 2)
    with pytest.raises(IdentError, match=r"need about .* GiB, more than"):
        era(h, 1.0, order=6, rows=600, cols=600)
