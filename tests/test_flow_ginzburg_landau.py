"""The linearized Ginzburg-Landau benchmark model (mackopt.flow.models.ginzburg_landau): exact
spectrum, global stability, frequency and impulse responses by two methods each, and the
DATA.npz it writes read and identified by mackopt.ident."""

from __future__ import annotations

import control
import numpy as np
import pytest

from mackopt.errors import FlowError
from mackopt.flow.models.ginzburg_landau import GinzburgLandau, GLConfig, hermite_collocation
from mackopt.formats.identdata import IdentData
from mackopt.ident.data import identify
from mackopt.ident.synthetic import delayed_impulse


@pytest.fixture(scope="module")
def gl() -> GinzburgLandau:
    return GinzburgLandau()


def test_hermite_collocation_is_exact_on_weighted_polynomials():
    b = 0.5
    x, wq, D1, D2 = hermite_collocation(40, b)
    e = np.exp(-(b**2) * x**2 / 2)
    p, dp, d2p = x**3 - 2 * x, 3 * x**2 - 2, 6 * x
    f = e * p
    df = e * (dp - b**2 * x * p)
    d2f = e * (d2p - 2 * b**2 * x * dp + (b**4 * x**2 - b**2) * p)
    assert np.max(np.abs(D1 @ f - df)) < 1e-11 * np.max(np.abs(df))
    assert np.max(np.abs(D2 @ f - d2f)) < 1e-11 * np.max(np.abs(d2f))
    # Gauss-Hermite: int exp(-b^2 x^2) x^4 dx = 3 sqrt(pi) / (4 b^5)
    assert wq @ (np.exp(-(b**2) * x**2) * x**4) == pytest.approx(3 * np.sqrt(np.pi) / (4 * b**5))


def test_exact_eigenvalue_formula_and_branch():
    c = GLConfig()
    # by hand: mu0 - c_u^2 - nu^2/(4 gamma) = 0.06 - 0.68i; h = sqrt(0.02 (1 - i)), Re h > 0
    assert c.mu0 - c.c_u**2 - c.nu**2 / (4 * c.gamma) == pytest.approx(0.06 - 0.68j)
    assert c.h.real > 0 and c.h**2 == pytest.approx(-2 * c.mu2 * c.gamma)
    lam0 = c.exact_eigenvalues(1)[0]
    assert lam0 == pytest.approx(-0.0176887 - 0.6478203j, abs=1e-7)


def test_eigenvalues_match_the_exact_ones(gl):
    """Leading 10 eigenvalues at N = 220: measured max relative error 2.1e-10."""
    lam = gl.eigenvalues()
    exact = gl.exact_eigenvalues(10)
    err = [np.min(np.abs(lam - e)) / abs(e) for e in exact]
    assert max(err) < 1e-8, err
    # the leading ones are exactly the least stable ones of the discrete operator
    np.testing.assert_allclose(lam[:3], exact[:3], rtol=1e-10)


def test_subcritical_case_is_globally_stable(gl):
    """Largest growth rate -0.01769 (exact lambda_0), in the complex and the real form."""
    assert gl.eigenvalues()[0].real == pytest.approx(gl.exact_eigenvalues(1)[0].real, abs=1e-10)
    assert gl.eigenvalues()[0].real < -0.017
    sys = gl.state_space()
    assert sys.nstates == 2 * gl.config.n and sys.ninputs == 2 and sys.noutputs == 2
    poles = sys.poles()
    assert np.max(poles.real) == pytest.approx(gl.exact_eigenvalues(1)[0].real, abs=1e-9)
    # ... yet locally unstable: mu0 + mu2 x^2/2 > 0 near x = 0 (a noise amplifier)
    assert gl.config.mu0 > 0 and gl.config.x_branch == pytest.approx(np.sqrt(68.0))


def _resolvent_error_bound(gl, om) -> float:
    """Normwise forward-error bound of ``C (i omega I - A)^-1 B`` from a backward-stable
    solve (backward error ``n eps``): ``n eps ||C|| ||x|| cond(i omega I - A)``, the
    largest over ``+-omega`` (both enter the real form)."""
    n = gl.A.shape[0]
    eps = np.finfo(float).eps
    bound = 0.0
    for w in np.concatenate([om, -om]):
        M = 1j * w * np.eye(n) - gl.A
        x = np.linalg.solve(M, gl.B)
        kappa = np.linalg.cond(M)
        bound = max(bound, n * eps * np.linalg.norm(gl.C, 2) * np.linalg.norm(x, 2) * kappa)
    return bound


def test_frequency_response_two_methods(gl):
    """Dense solve vs the Schur form (measured 4e-13 to 1.6e-12 relative across OpenBLAS
    kernels, against the two methods' conditioning bound 2.4e-9; the eigenvector basis of
    this non-normal operator has condition number ~1e16 and gave 2e-6 to 5.5e-5) and vs
    python-control on the real 2N form (measured 6.9e-14)."""
    om = np.linspace(0.0, 2.0, 9)
    T = gl.frequency_response(om)
    assert T.shape == (9, 2, 2)
    scale = np.max(np.abs(T))
    bound = 2 * _resolvent_error_bound(gl, om)  # both methods' errors
    assert bound < 1e-8 * scale  # the resolvent is well conditioned on this band
    assert np.max(np.abs(gl.frequency_response(om, "schur") - T)) < bound
    sys = gl.state_space()
    Tc = np.array([sys(1j * w) for w in om])
    assert np.max(np.abs(Tc - T)) < 1e-9 * scale
    # the amplifier: |T_zw| peaks well above |T_yw|
    assert np.max(np.abs(T[:, 1, 0])) > 3 * np.max(np.abs(T[:, 0, 0]))


def test_impulse_responses_vs_control_and_fft(gl):
    dt, n = 0.5, 1400
    g = gl.impulse_responses(dt, n)
    assert g.shape == (2, 2, n)
    t = np.arange(200) * dt
    yc = control.impulse_response(gl.state_space(), T=t).outputs
    assert np.max(np.abs(yc - g[:, :, :200])) < 1e-9 * np.max(np.abs(g))  # measured 7.2e-14
    # trapezoid-weighted Fourier sums of the samples vs T(i omega): O((omega dt)^2)
    om = np.array([0.2, 0.5, 0.8])
    wts = np.full(n, dt)
    wts[0] = dt / 2
    ft = np.einsum("ijk,k,wk->wij", g, wts, np.exp(-1j * om[:, None] * np.arange(n) * dt))
    T = gl.frequency_response(om)
    assert np.max(np.abs(ft - T)) < 3e-3 * np.max(np.abs(T))  # measured 7.9e-4
    # decayed by the end of the record (DATA's requirement)
    assert np.max(np.abs(g[:, :, -n // 10 :])) < 1e-4 * np.max(np.abs(g))


@pytest.mark.parametrize("setup", ["feedback", "feedforward"])
def test_data_npz_is_identified(gl, tmp_path, setup):
    """``write_data`` -> ``IdentData.load`` -> ``identify``; the ROM Tzu of z1 with its removed
    delay matches the model's samples to < 1 % relative H2 (measured: feedback 0.46 %, Tyu
    0.011 %; feedforward 0.021 %)."""
    model = gl if setup == "feedback" else GinzburgLandau(GLConfig.feedforward())
    dt, n = 0.5, 1400
    path = model.write_data(tmp_path / "DATA.npz", dt, n)
    data = IdentData.load(path)
    assert data.sensors == ["z1"] and data.setup == setup
    rs = identify(data).romset
    g = model.impulse_responses(dt, n)
    checks = [("Tzu/z1", g[1, 1], rs.Tzu("z1"))]
    if setup == "feedback":
        checks.append(("Tyu", g[0, 1], rs.Tyu))
    for name, truth, rom in checks:
        y = delayed_impulse(rom, n, dt, rs.delays.get(name, 0.0))
        err = np.linalg.norm(y - truth) / np.linalg.norm(truth)
        assert err < 1e-2, (name, err, rom.nstates)


def test_config_checks():
    with pytest.raises(FlowError, match="downstream"):
        GLConfig(x_y=-5.0)
    with pytest.raises(FlowError, match="mu2"):
        GLConfig(mu2=0.01)
    with pytest.raises(FlowError, match="increasing"):
        GLConfig(x_z=(5.0, 2.0))
    with pytest.raises(FlowError, match="names"):
        GLConfig(x_z=(2.0, 5.0), sensors=("a",))
    ff = GLConfig.feedforward()
    assert ff.setup == "feedforward" and ff.x_y < ff.x_u
    m = GinzburgLandau(GLConfig(x_z=(4.0, 8.0, 12.0), n=60))
    assert m.outputs == ["y", "z1", "z2", "z3"] and m.C.shape == (4, 60)
