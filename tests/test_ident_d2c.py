"""d2c: exact inverses of python-control's sample_system (FOH, ZOH, Tustin, impulse)."""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.linalg as sla

from mackopt.ident import IdentError, d2c, era
from mackopt.ident.synthetic import delayed_impulse
from mackopt.synthesis.testcases import h2_norm


def _stable_continuous(n: int, q: int, p: int, seed: int, proper: bool = False):
    """Random stable system: complex pairs and a real pole (Re in [-2, -0.1], |Im| < 3) in a
    random basis; D random or zero."""
    rng = np.random.default_rng(seed)
    blocks = [np.array([[-rng.uniform(0.1, 2.0)]])]
    while sum(b.shape[0] for b in blocks) < n:
        a, w = -rng.uniform(0.1, 2.0), rng.uniform(0.2, 3.0)
        blocks.append(np.array([[a, w], [-w, a]]))
    T = rng.standard_normal((n, n))
    A = T @ sla.block_diag(*blocks)[:n, :n] @ np.linalg.inv(T)
    D = rng.standard_normal((q, p)) if proper else np.zeros((q, p))
    return control.ss(A, rng.standard_normal((n, p)), rng.standard_normal((q, n)), D)


def _rel(a, b):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) / max(
        1.0, float(np.max(np.abs(np.asarray(b))))
    )


@pytest.mark.parametrize("method", ["foh", "zoh", "tustin", "impulse"])
@pytest.mark.parametrize("seed", [0, 1])
def test_round_trip_against_sample_system(method, seed):
    sysc = _stable_continuous(7, 2, 3, seed, proper=method != "impulse")
    poles = np.linalg.eigvals(np.asarray(sysc.A))
    dt = 1.0 / np.max(np.abs(poles))  # |Im(pole)| dt < pi: the principal logarithm applies
    sysd = control.sample_system(sysc, dt, method=method)
    back = d2c(sysd, method)
    for key in "ABCD":
        assert _rel(getattr(back, key), getattr(sysc, key)) <= 1e-8, (method, key)
    assert control.isctime(back, strict=True)


def test_foh_of_sampled_impulse_response_converges_like_dt_squared():
    """ERA of samples g(k dt) + FOH d2c: error O((w dt)^2); 'impulse' d2c: exact."""
    s = control.tf("s")
    G = control.ss(2.0 * (s + 0.5) / ((s**2 + 0.2 * s + 1.0) * (s + 1.5)))
    errs = []
    for dt in (0.2, 0.1):
        y = delayed_impulse(G, int(80 / dt), dt)
        sysd = era(y, dt, order=3).sys
        for method in ("foh", "impulse"):
            rom = d2c(sysd, method)
            rom = control.ss(rom.A, rom.B, rom.C, 0)
            err = h2_norm(control.parallel(G, -rom)) / h2_norm(G)
            if method == "impulse":
                assert err < 1e-7
            else:
                errs.append(err)
    assert errs[0] < 0.02 and 3.5 < errs[0] / errs[1] < 4.5  # halving dt: error / 4


def test_modes_without_continuous_equivalent_are_named():
    sysd = control.ss(np.diag([0.5, -0.3]), [[1.0], [1.0]], [[1.0, 1.0]], 0, 0.1)
    with pytest.raises(IdentError, match=r"z = -0\.3"):
        d2c(sysd, "foh")
    with pytest.raises(IdentError, match="numeric sample time"):
        d2c(control.ss(sysd.A, sysd.B, sysd.C, 0, True), "foh")
    with pytest.raises(IdentError, match="method"):
        d2c(control.ss(0.5, 1, 1, 0, 0.1), "euler")


def test_sampled_form_is_the_impulse_invariant_model_and_fits_t0():
    """ERA form 'sampled' (Hankel from h[0]) on samples g(k dt) of a relative-degree-1
    system returns scipy's impulse discretization of it; d2c 'impulse' inverts it exactly."""
    s = control.tf("s")
    G = control.ss((s**2 + 0.3 * s + 0.5) / ((s**2 + 0.2 * s + 1.0) * (s + 2.0)))
    dt = 0.2
    y = delayed_impulse(G, 600, dt)
    assert abs(y[0]) > 0.5  # g(0) = CB != 0
    res = era(y, dt, order=3, form="sampled")
    rom = d2c(res.sys, "impulse")
    # the error system G - rom is a near pole-zero cancellation (both share the poles): its
    # Lyapunov H2 norm is cancellation-limited (2.3e-8 relative with scipy 1.17, true 2e-14
    # by a frequency grid), so it is taken by SLICOT ab13bd (control.system_norm: 2.3e-14)
    err = float(control.system_norm(control.parallel(G, -rom), 2))
    assert err / h2_norm(G) < 1e-10
    ref = control.sample_system(rom, dt, "impulse")
    for key in "ABCD":
        np.testing.assert_allclose(getattr(ref, key), getattr(res.sys, key), atol=1e-12)
