"""Synthesis engine against exact answers (docs/references.md, "Control-theory checks with exact
answers") and bad input."""

from __future__ import annotations

import casadi as ca
import control
import numpy as np
import pytest

from mackopt.errors import StructureError
from mackopt.synthesis import (
    ControllerStructure,
    LFTPlant,
    PlantError,
    Requirement,
    RequirementError,
    SolverOptions,
    SynthesisProblem,
    SynthesisSolver,
    h2_norm,
    hinf_norm,
    noise_amplifier_plant,
)
from mackopt.synthesis.eliminated import EliminatedH2
from mackopt.synthesis.gramian import GramianH2
from mackopt.synthesis.nlp import closed_loop_sx, modal_plant
from mackopt.synthesis.plant import romset_plant
from mackopt.synthesis.testcases import random_lft, small_noise_amplifier
from mackopt.synthesis.weighting import weighted_channel_plant


def _best(solver: SynthesisSolver, n: int, seed: int = 0):
    results = [solver.solve(solver.initial_point(k, seed)) for k in range(n)]
    ok = [r for r in results if r.verified]
    assert ok, [r.verification.messages for r in results]
    return min(ok, key=lambda r: r.objective)


# --------------------------------------------------------------------------- exact optima
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_full_order_h2_reaches_riccati_optimum(seed):
    """docs/references.md, "Control-theory checks with exact answers": full-order, full-structure
    H2 synthesis = control.h2syn (sb10hd)."""
    plant = random_lft(nx=3, nw=2, nz=2, nu=1, ny=1, seed=seed)
    K_opt = control.h2syn(plant.open_loop(), 1, 1)
    ref = h2_norm(plant.closed_loop(K_opt))
    st = ControllerStructure("full", plant.nx, 1, 1, strictly_proper=True)
    prob = SynthesisProblem(plant, st, [Requirement("h2", "P")])
    best = _best(SynthesisSolver(prob), 3, seed)
    assert best.objective >= ref * (1 - 1e-6)  # nothing beats the Riccati optimum
    assert best.objective == pytest.approx(ref, rel=1e-3)


def test_gramian_and_eliminated_formulations_agree():
    """The two H2 formulations are two methods for the same optimum."""
    plant = random_lft(nx=3, nw=2, nz=2, nu=1, ny=1, seed=4)
    ref = h2_norm(plant.closed_loop(control.h2syn(plant.open_loop(), 1, 1)))
    st = ControllerStructure("full", 3, 1, 1, strictly_proper=True)
    vals = {}
    for form in ("gramian", "eliminated", "gramian-full"):
        prob = SynthesisProblem(
            plant, st, [Requirement("h2", "P")], options=SolverOptions(formulation=form)
        )
        vals[form] = _best(SynthesisSolver(prob), 2, 0).objective
    for v in vals.values():
        assert v == pytest.approx(ref, rel=1e-3)


def test_full_order_hinf_never_below_hinfsyn_and_within_2_percent():
    """docs/references.md, "Control-theory checks with exact answers": the structured H-infinity
    optimum is >= hinfsyn's gamma and approaches it."""
    plant = random_lft(nx=2, nw=2, nz=2, nu=1, ny=1, seed=3)
    _, _, gamma, _ = control.hinfsyn(plant.open_loop(), 1, 1)
    st = ControllerStructure("full", 2, 1, 1, strictly_proper=False)
    prob = SynthesisProblem(plant, st, [Requirement("hinf", "P")])
    results = [SynthesisSolver(prob).solve(th) for th in _starts(prob, 4)]
    verified = [r for r in results if r.verified]
    assert verified
    for r in verified:
        assert r.objective >= gamma * (1 - 1e-4)
    assert min(r.objective for r in verified) <= 1.02 * gamma


def _starts(prob, n):
    s = SynthesisSolver(prob)
    return [s.initial_point(k, 0) for k in range(n)]


def test_parrott_static_feedthrough():
    """docs/references.md, "Control-theory checks with exact answers": min over static Dk of ||D11
    + D12 Dk D21|| is Parrott's bound."""
    rng = np.random.default_rng(7)
    D11 = rng.normal(size=(3, 3))
    D12 = rng.normal(size=(3, 1))
    D21 = rng.normal(size=(1, 3))
    e = np.zeros((0, 0))
    plant = LFTPlant(
        e,
        np.zeros((0, 3)),
        np.zeros((0, 1)),
        np.zeros((3, 0)),
        np.zeros((1, 0)),
        D11,
        D12,
        D21,
        np.zeros((1, 1)),
    )
    P12 = D12 @ np.linalg.pinv(D12)
    P21 = np.linalg.pinv(D21) @ D21
    parrott = max(
        np.linalg.norm((np.eye(3) - P12) @ D11, 2), np.linalg.norm(D11 @ (np.eye(3) - P21), 2)
    )
    st = ControllerStructure("static", 0, 1, 1, strictly_proper=False)
    prob = SynthesisProblem(plant, st, [Requirement("hinf", "P")])
    best = _best(SynthesisSolver(prob), 3)
    assert best.objective >= parrott * (1 - 1e-6)
    assert best.objective == pytest.approx(parrott, rel=2e-3)


def test_infeasible_bound_is_reported_not_returned():
    """|S(j inf)| = 1 for a strictly proper K: the bound ||S|| < 0.9 cannot hold."""
    rs = small_noise_amplifier()
    plant = romset_plant(rs)
    st = ControllerStructure("tridiagonal", 3, 1, 1, strictly_proper=True)
    reqs = [Requirement("h2", "z2"), Requirement("hinf", "S", role="constraint", bound=0.9)]
    prob = SynthesisProblem(plant, st, reqs, options=SolverOptions(max_iter=150))
    solver = SynthesisSolver(prob)
    r = solver.solve(solver.initial_point(0, 0))
    assert not r.verified
    assert r.constraints["hinf:S"] > 0.9
    assert any("hinf:S" in m for m in r.verification.messages)


# --------------------------------------------------------------------------- the paper's set-up
def test_noise_amplifier_feedback_verified_and_better_than_open_loop():
    rs = small_noise_amplifier()
    plant = romset_plant(rs)
    open_loop = {z: h2_norm(_open(plant, z)) for z in ("z1", "z2")}
    st = ControllerStructure("tridiagonal", 3, 1, 1, strictly_proper=True)
    WKS = control.tf([1.0], [1.0, 0.2])  # a low-frequency KS weight
    reqs = [
        Requirement("h2", "z1"),
        Requirement("h2", "z2"),
        Requirement("hinf", "S", role="constraint", bound=1.0, left_weight=0.5),
        Requirement("hinf", "KS", role="constraint", bound=1.0, left_weight=WKS),
    ]
    prob = SynthesisProblem(plant, st, reqs, controller_stable=True)
    best = _best(SynthesisSolver(prob), 3)
    K = best.controller
    # independent checks of what verification reports
    assert np.max(np.linalg.eigvals(K.A).real) < 0
    S = plant.closed_loop_channel(K, "S")
    assert hinf_norm(S)[0] == pytest.approx(best.constraints["hinf:S"] / 0.5, rel=1e-6)
    assert hinf_norm(S)[0] <= 2 * (1 + 1e-3)
    assert best.objective < max(open_loop.values())
    z2 = h2_norm(plant.closed_loop_channel(K, "z2"))
    assert z2 == pytest.approx(best.verification.norms["h2:z2"], rel=1e-9)
    assert best.objective == pytest.approx(
        max(best.verification.norms["h2:z1"], best.verification.norms["h2:z2"])
    )


def _open(plant, z):
    return plant.closed_loop_channel(control.ss([], [], [], [[0.0]]), z)


def test_gramian_fixed_block_is_exact():
    """Structured Gramian (fixed part precomputed) at the warm start equals the Lyapunov H2."""
    rs = small_noise_amplifier()
    plant = romset_plant(rs)
    st = ControllerStructure("tridiagonal", 3, 1, 1, True)
    th = ca.SX.sym("th", st.n_params)
    Ak, Bk, Ck, Dk = st.matrices(th)
    req = Requirement("h2", "z2")
    prob = SynthesisProblem(plant, st, [req])
    theta0 = SynthesisSolver(prob).initial_point(0, 0)
    wp = modal_plant(weighted_channel_plant(plant, req))
    A, B, C, _ = closed_loop_sx(wp, Ak, Bk, Ck, Dk, True)
    g_struct = GramianH2(A, B, C, th, structured=True)
    g_full = GramianH2(A, B, C, th, structured=False)
    assert len(g_struct.fixed_entries) > 0
    assert g_struct.nv < g_full.nv
    ref = h2_norm(plant.closed_loop_channel(st.to_ss(theta0), "z2")) ** 2
    for g in (g_struct, g_full):
        p0, s, q = g.warm_start(theta0)
        f = ca.Function("J", [th, g.p, g.s], [g.cost])
        assert float(f(theta0, p0, s)) == pytest.approx(ref, rel=1e-8)
        res = ca.Function("r", [th, g.p, g.s, g.q], [g.residual])(theta0, p0, s, q)
        assert np.max(np.abs(np.array(res))) < 1e-8


@pytest.mark.parametrize(("kind", "sp"), [("tridiagonal", True), ("full", False), ("pid", False)])
def test_eliminated_gradient_and_hessian_match_finite_differences(kind, sp):
    rs = small_noise_amplifier()
    plant = romset_plant(rs)
    st = ControllerStructure(kind, 3, 1, 1, sp)
    th = ca.SX.sym("th", st.n_params)
    Ak, Bk, Ck, Dk = st.matrices(th)
    chans = []
    for z in ("z1", "z2"):
        wp = weighted_channel_plant(plant, Requirement("h2", z))
        A, B, C, _ = closed_loop_sx(wp, Ak, Bk, Ck, Dk, sp)
        chans.append((A, B, C))
    ev = EliminatedH2(chans, th)
    t0 = SynthesisSolver(SynthesisProblem(plant, st, [Requirement("h2", "z1")])).initial_point(1, 0)
    J, G = (v.copy() for v in ev.evaluate(t0))
    H = ev.hessian(t0).copy()
    Gfd, Hfd = np.zeros_like(G), np.zeros_like(H)
    for k in range(t0.size):
        e = np.zeros(t0.size)
        e[k] = 1e-6 * max(1.0, abs(t0[k]))
        Jp, Gp = (v.copy() for v in ev.evaluate(t0 + e))
        Jm, Gm = (v.copy() for v in ev.evaluate(t0 - e))
        Gfd[:, k] = (Jp - Jm) / (2 * e[k])
        Hfd[:, :, k] = (Gp - Gm) / (2 * e[k])
    assert np.max(np.abs(G - Gfd)) <= 1e-6 * np.max(np.abs(G))
    assert np.max(np.abs(H - Hfd)) <= 1e-5 * np.max(np.abs(H))
    ref = h2_norm(plant.closed_loop_channel(st.to_ss(t0), "z1")) ** 2
    assert J[0] == pytest.approx(ref, rel=1e-10)


# --------------------------------------------------------------------------- structures
@pytest.mark.parametrize("kind", ["full", "tridiagonal", "modal"])
def test_structure_realizes_a_given_controller(kind):
    K = control.ss(control.tf([1.0, 0.3, 2.0], [1.0, 0.4, 1.5, 0.2]))
    st = ControllerStructure(kind, 3, 1, 1, strictly_proper=True)
    theta = st.params_from_ss(K)
    w = np.logspace(-2, 2, 25)
    np.testing.assert_allclose(st.to_ss(theta)(1j * w), K(1j * w), rtol=1e-8)


def test_pid_structure_is_pid_with_filter():
    st = ControllerStructure("pid", 2, 1, 1, strictly_proper=False)
    Kp, Ki, Kd, N = 1.3, 0.4, 0.2, 10.0
    s = 1j * np.logspace(-2, 2, 9)
    ref = Kp + Ki / s + Kd * s * N / (s + N)
    np.testing.assert_allclose(st.to_ss([Kp, Ki, Kd, N])(s), ref, rtol=1e-10)


def test_random_initial_controllers_are_stable_and_deterministic():
    plant = romset_plant(small_noise_amplifier())
    st = ControllerStructure("tridiagonal", 5, 1, 1, True)
    solver = SynthesisSolver(
        SynthesisProblem(plant, st, [Requirement("h2", "z1")], controller_stable=True)
    )
    a, b = solver.initial_point(3, 11), solver.initial_point(3, 11)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, solver.initial_point(4, 11))
    assert np.max(np.linalg.eigvals(st.to_ss(a).A).real) < 0


# --------------------------------------------------------------------------- bad input
def test_bad_input_errors_name_the_problem():
    with pytest.raises(PlantError, match="square"):
        LFTPlant(
            np.ones((2, 3)),
            *[np.zeros((2, 1))] * 2,
            *[np.zeros((1, 2))] * 2,
            *[np.zeros((1, 1))] * 4,
        )
    with pytest.raises(PlantError, match="B1 has 3 rows"):
        LFTPlant(
            np.eye(2),
            np.zeros((3, 1)),
            np.zeros((2, 1)),
            np.zeros((1, 2)),
            np.zeros((1, 2)),
            *[np.zeros((1, 1))] * 4,
        )
    unstable = control.ss([[0.1]], [[1.0]], [[1.0]], [[0.0]])
    stable = control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]])
    with pytest.raises(PlantError, match="unstable"):
        noise_amplifier_plant(stable, [stable], [stable], unstable)
    plant = romset_plant(small_noise_amplifier())
    st = ControllerStructure("tridiagonal", 3, 1, 1, True)
    with pytest.raises(RequirementError, match="unknown channel 'z9'"):
        SynthesisProblem(plant, st, [Requirement("h2", "z9")])
    with pytest.raises(RequirementError, match="imaginary axis"):
        Requirement("hinf", "KS", role="constraint", bound=1.0, left_weight=control.tf([1], [1, 0]))
    with pytest.raises(RequirementError, match="needs a bound"):
        Requirement("hinf", "S", role="constraint")
    with pytest.raises(RequirementError, match="controller structure is 2x1"):
        SynthesisProblem(plant, ControllerStructure("full", 2, 1, 2), [Requirement("h2", "z1")])
    with pytest.raises(StructureError, match="unknown controller structure"):
        ControllerStructure("diagonal", 2)
    with pytest.raises(StructureError, match="integrator"):
        SynthesisProblem(
            plant,
            ControllerStructure("pid", 2, 1, 1, False),
            [Requirement("h2", "z1")],
            controller_stable=True,
        )


def _max_frequency_solver(form: str) -> tuple[SynthesisSolver, ControllerStructure]:
    """Order-3 tridiagonal stable controller on the small noise amplifier, |s| <= 2."""
    st = ControllerStructure("tridiagonal", 3, 1, 1, True)
    opts = SolverOptions(controller_max_frequency=2.0, max_frequency_form=form, max_iter=100)
    prob = SynthesisProblem(
        romset_plant(small_noise_amplifier()),
        st,
        [Requirement("h2", "z2")],
        controller_stable=True,
        options=opts,
    )
    return SynthesisSolver(prob), st


def test_controller_max_frequency_bounds_the_controller_poles():
    """Bounds on Ak from the max-frequency option keep every pole inside |s| <= w_max."""
    solver, st = _max_frequency_solver("box")
    lb, ub = solver.lbx[: st.n_params], solver.ubx[: st.n_params]
    assert np.all(ub[: st.n_a] == pytest.approx(2.0 / 3)) and np.all(np.isinf(ub[st.n_a :]))
    r = solver.solve(solver.initial_point(0, 0))
    assert np.max(np.abs(np.linalg.eigvals(r.controller.A))) <= 2.0 * (1 + 1e-9)
    assert np.all(r.theta[: st.n_a] >= lb[: st.n_a] - 1e-9)


def test_disk_max_frequency_certificate():
    """The disk form: no box bounds on Ak, a warm start that satisfies the certificate
    rho^2 Q - Ak Q Ak' = M M' (Q = I + L L') to rounding, and a solved controller with
    spectral radius <= rho; a bad form is an error."""
    solver, st = _max_frequency_solver("disk")
    assert np.all(np.isinf(solver.ubx[: st.n_a]))
    th0 = solver.initial_point(0, 0)
    x0, _ = solver._warm(th0, solver.grid_slots())
    ltri, rho = solver._disk
    m = len(ltri)
    L, M = np.zeros((3, 3)), np.zeros((3, 3))
    for k, (i, j) in enumerate(ltri):
        L[i, j], M[i, j] = x0[-2 * m + k], x0[-m + k]
    Ak = solver.controller(th0).A
    Q = np.eye(3) + L @ L.T
    assert np.abs(rho**2 * Q - Ak @ Q @ Ak.T - M @ M.T).max() <= 1e-9 * rho**2 * np.abs(Q).max()
    r = solver.solve(th0)
    assert r.verified
    assert np.max(np.abs(np.linalg.eigvals(r.controller.A))) <= 2.0 * (1 + 1e-6)
    with pytest.raises(RequirementError, match="max_frequency_form"):
        SolverOptions(max_frequency_form="circle")


# --------------------------------------------------------------------------- numerics
def test_poles_at_rounding_distance_from_the_axis_are_not_stable():
    """A near-cancellation at s = -1e-14 (measured on a full-order H2 start: the Lyapunov
    'norm' there was 17 % below the Riccati optimum) is not a stable closed loop."""
    from mackopt.lti import stable_poles

    assert stable_poles(np.array([-1.0, -2.0 + 3j, -2.0 - 3j]))[0]
    assert not stable_poles(np.array([-1.0, -1e-14]))[0]
    assert not stable_poles(np.array([-1.0, -0.5]), margin=0.6)[0]
    sys = control.ss(np.diag([-1.0, -1e-14]), np.ones((2, 1)), np.ones((1, 2)), 0)
    assert h2_norm(sys) == np.inf
    assert hinf_norm(sys)[0] == np.inf


def test_eliminated_eigenbasis_and_schur_paths_agree():
    """The eigenbasis Lyapunov solves (default) and the Bartels-Stewart fallback give the
    same values, gradients and Hessians (a second method in the code)."""
    rs = small_noise_amplifier()
    plant = romset_plant(rs)
    st = ControllerStructure("tridiagonal", 4, 1, 1, True)
    th = ca.SX.sym("th", st.n_params)
    Ak, Bk, Ck, Dk = st.matrices(th)
    chans = []
    for z in ("z1", "z2"):
        wp = weighted_channel_plant(plant, Requirement("h2", z))
        chans.append(closed_loop_sx(wp, Ak, Bk, Ck, Dk, True)[:3])
    t0 = SynthesisSolver(SynthesisProblem(plant, st, [Requirement("h2", "z1")])).initial_point(2, 0)
    out = []
    for cond_max in (1e6, 0.0):  # 0: every channel takes the Schur path
        ev = EliminatedH2(chans, th)
        ev.cond_max = cond_max
        J, G = (v.copy() for v in ev.evaluate(t0))
        H = ev.hessian(t0).copy()
        assert all(s is None or s[0].eigenbasis == (cond_max > 0) for s in ev._state)
        out.append((J, G, H))
    for a, b in zip(out[0], out[1], strict=True):
        assert np.max(np.abs(a - b)) <= 1e-8 * np.max(np.abs(b))


def test_nlp_without_the_reserved_slots_is_the_full_nlp_restricted():
    """The base-grid variant (round 0) evaluates exactly the full NLP's rows at the kept
    unknowns; it leaves out the reserved refinement slots instead of padding them."""
    plant = romset_plant(small_noise_amplifier())
    st = ControllerStructure("tridiagonal", 3, 1, 1, True)
    reqs = [
        Requirement("h2", "z1"),
        Requirement("hinf", "S", role="constraint", bound=2.0, name="S"),
    ]
    solver = SynthesisSolver(SynthesisProblem(plant, st, reqs))
    assert solver.n_base < solver.nslots
    nlp_b, kx, kg = solver._variant(False, False)
    assert kx.size < solver.nx and kg.size < solver.ng
    x0, p = solver._warm(solver.initial_point(0, 0), solver.grid_slots())
    full = ca.Function("f", [solver.nlp["x"], solver.nlp["p"]], [solver.nlp["g"]])
    base = ca.Function("b", [nlp_b["x"], nlp_b["p"]], [nlp_b["g"]])
    g_full = np.array(full(x0, p)).ravel()
    g_base = np.array(base(x0[kx], p)).ravel()
    np.testing.assert_allclose(g_base, g_full[kg], rtol=1e-12, atol=1e-12)


def test_divergence_watch_stops_after_patience_iterations():
    from mackopt.synthesis.monitor import DivergenceWatch

    cb = DivergenceWatch("w", 2, 3, 1, limit=10.0, patience=3)
    cb.reset(np.zeros(3), np.zeros(3))
    args = [np.zeros(2), 0.0, None, np.zeros(2), np.zeros(3), np.zeros(1)]
    rets = []
    for g in ([0, 0, 1], [0, 20, 0], [0, 0, -30], [0, 11, 0], [0, 0, 0], *[[50, 0, 0]] * 3):
        args[2] = np.array(g, float)
        rets.append(int(np.array(cb.eval(args)[0])))
    assert rets == [0, 0, 0, 1, 0, 0, 0, 1]
    assert cb.stopped and cb.reason == "Diverged_Infeasibility"


def test_divergence_watch_stops_on_exploding_multipliers():
    from mackopt.synthesis.monitor import DivergenceWatch

    cb = DivergenceWatch("w2", 2, 3, 1, lam_limit=1e7, lam_patience=3)
    cb.reset(np.zeros(3), np.zeros(3))
    args = [np.zeros(2), 0.0, np.zeros(3), np.zeros(2), None, np.zeros(1)]
    rets = []
    for lam in (1.0, 1e8, -1e9, 1e3, 1e8, 1e9, -1e10):
        args[4] = np.array([0.0, lam, 0.0])
        rets.append(int(np.array(cb.eval(args)[0])))
    assert rets == [0, 0, 0, 0, 0, 0, 1]
    assert cb.reason == "Diverged_Multipliers"
    cb.reset(np.zeros(3), np.zeros(3))
    assert not cb.stopped and cb.reason is None


def test_divergence_watch_runaway_stop_waits_for_a_feasible_iterate():
    """``runaway_stop``: after ``runaway_patience`` run-away iterates the solve stops at the
    first one whose constraint violation is below ``runaway_feas``."""
    from mackopt.synthesis.monitor import DivergenceWatch

    cb = DivergenceWatch(
        "w3", 1, 1, 1, runaway=lambda x: x[0] > 10, runaway_patience=2, runaway_feas=1e-3
    )
    cb.reset(np.zeros(1), np.zeros(1))
    rets = []
    for xv, gv in ((20, 0.0), (1, 0.0), (20, 0.0), (20, 0.5), (20, 0.5), (20, 1e-4)):
        args = [np.array([xv], float), 0.0, np.array([gv]), np.zeros(1), np.zeros(1), None]
        rets.append(int(np.array(cb.eval(args)[0])))
    assert rets == [0, 0, 0, 0, 0, 1]
    assert cb.reason == "Stopped_Runaway_Pole"


def test_runaway_controller_pole_is_diagnosed():
    """A stalled solve whose controller pole has run far above the plant band gets a
    diagnosis that names the bound to set (a controller_poles requirement)."""
    plant = romset_plant(small_noise_amplifier())
    st = ControllerStructure("tridiagonal", 2, 1, 1, True)
    solver = SynthesisSolver(SynthesisProblem(plant, st, [Requirement("h2", "z1")]))
    hi = solver.plant_band()[1]
    slow = control.ss(np.diag([-0.5 * hi, -hi]), np.ones((2, 1)), np.ones((1, 2)), 0)
    fast = control.ss(np.diag([-0.5 * hi, -30 * hi]), np.ones((2, 1)), np.ones((1, 2)), 0)
    assert solver._runaway(slow) is None
    msg = solver._runaway(fast)
    assert msg is not None and "controller_poles" in msg and "max_frequency" in msg


@pytest.mark.parametrize("flag", [False, True])
def test_runaway_stop_option_reaches_the_cold_solves_watch(flag):
    plant = romset_plant(small_noise_amplifier())
    st = ControllerStructure("tridiagonal", 2, 1, 1, True)
    prob = SynthesisProblem(
        plant, st, [Requirement("h2", "z1")], options=SolverOptions(runaway_stop=flag)
    )
    solver = SynthesisSolver(prob)
    _, cold_watch = solver._get_solver(False, cold=True, full=False)
    _, warm_watch = solver._get_solver(False, cold=False, full=False)
    assert (cold_watch.runaway is not None) == flag
    assert warm_watch.runaway is None  # warm refinement rounds are never cut short
    if flag:
        hi = solver.plant_band()[1]
        slow = st.params_from_ss(control.ss(control.tf([1.0], [1.0, 1.5 * hi, 0.5 * hi**2])))
        fast = st.params_from_ss(control.ss(control.tf([1.0], [1.0, 31 * hi, 30 * hi**2])))
        assert cold_watch.runaway(slow) is False
        assert cold_watch.runaway(fast) is True


def test_divergence_watch_verified_test_runs_every_few_feasible_iterations():
    """The polish of a run-away stall stops at the first verified iterate: the test is
    called only every ``verified_every`` iterations and only on nearly feasible ones."""
    from mackopt.synthesis.monitor import DivergenceWatch

    cb = DivergenceWatch("w4", 1, 1, 1)
    cb.reset(np.zeros(1), np.zeros(1))
    seen = []

    def verified(x):
        seen.append(float(x[0]))
        return x[0] > 5

    cb.verified, cb.verified_every, cb.verified_feas = verified, 2, 1e-2
    rets = []
    for xv, gv in ((1, 0.0), (9, 0.0), (9, 0.5), (9, 0.0), (9, 0.0)):
        args = [np.array([xv], float), 0.0, np.array([gv]), np.zeros(1), np.zeros(1), None]
        rets.append(int(np.array(cb.eval(args)[0])))
    # iteration 0 tested (x = 1: not verified), 1 skipped, 2 infeasible, 3 skipped, 4 stops
    assert rets == [0, 0, 0, 0, 1] and seen == [1.0, 9.0]
    assert cb.reason == "Stopped_Verified"
    cb.reset(np.zeros(1), np.zeros(1))
    assert cb.iter == 0 and not cb.stopped


def test_until_verified_solve_stops_at_a_verified_start_and_only_that_call():
    """``_call(..., until_verified=True)`` stops IPOPT at its first iterate when the start
    is already verified (status ``Stopped_Verified``, parameters unchanged); the watch is
    cleared for the next call, which runs on."""
    plant = romset_plant(small_noise_amplifier())
    st = ControllerStructure("tridiagonal", 2, 1, 1, True)
    prob = SynthesisProblem(plant, st, [Requirement("h2", "z1")], controller_stable=True)
    solver = SynthesisSolver(prob)
    theta0 = solver.initial_point(0, 0)
    assert solver._verified_iterate(None)(np.r_[theta0, np.zeros(3)])
    x0, p = solver._warm(theta0, solver.grid_slots(solver.grid[: solver.n_base]), {})
    lbx, ubx, lbg, ubg = solver._bounds({})
    args = dict(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    sol, stats = solver._call(False, True, args, full=False, until_verified=True)
    assert stats["return_status"] == "Stopped_Verified"
    assert stats["iter_count"] == 0
    np.testing.assert_allclose(sol["x"][: st.n_params], theta0, rtol=0, atol=1e-12)
    sol, stats = solver._call(False, True, args, full=False)
    assert stats["return_status"] != "Stopped_Verified" and stats["iter_count"] > 5


def test_a_start_reports_its_best_verified_solve():
    """The last solve's controller unless an earlier one was verified and the last is not,
    or is worse (a measured case, a Fb4z start: a verified 0.35663 after its first restart,
    then 0.35997 after the polish)."""
    from types import SimpleNamespace

    from mackopt.synthesis.solution import reported_iterate

    good = SimpleNamespace(verified=True, objective=0.35663)
    worse = SimpleNamespace(verified=True, objective=0.35997)
    bad = SimpleNamespace(verified=False, objective=0.30)
    best = (np.array([1.0]), good, "Maximum_Iterations_Exceeded")
    assert reported_iterate(np.array([2.0]), worse, "Stopped_Verified", best) is best
    assert reported_iterate(np.array([2.0]), bad, "Diverged_Infeasibility", best) is best
    last = reported_iterate(
        np.array([2.0]), SimpleNamespace(verified=True, objective=0.3), "S", best
    )
    assert last[2] == "S" and last[0][0] == 2.0
    assert reported_iterate(np.array([2.0]), bad, "D", None)[1] is bad


def test_grid_gap_is_an_exact_norm_far_above_its_bound():
    """``_grid_gap``: an exact H-infinity constraint norm above GAP_FACTOR times its bound
    (checked against SLICOT's norm of the same closed-loop channel)."""
    from mackopt.lti import hinf_norm
    from mackopt.synthesis.nlp import GAP_FACTOR
    from mackopt.synthesis.verify import verify

    plant = romset_plant(small_noise_amplifier())
    st = ControllerStructure("tridiagonal", 2, 1, 1, True)
    base = SynthesisSolver(SynthesisProblem(plant, st, [Requirement("h2", "z1")]))
    K = base.controller(base.initial_point(0))
    norm = hinf_norm(plant.closed_loop_channel(K, "S"))[0]
    for factor, expect in ((1.5 * GAP_FACTOR, True), (0.7 * GAP_FACTOR, False)):
        req = Requirement("hinf", "S", role="constraint", bound=norm / factor)
        prob = SynthesisProblem(plant, st, [Requirement("h2", "z1"), req])
        solver = SynthesisSolver(prob)
        ver = verify(prob, K)
        assert ver.norms[req.name] == pytest.approx(norm, rel=1e-9)
        assert solver._grid_gap(ver) is expect


def test_a_verified_initial_controller_is_kept_when_no_solve_beats_it(monkeypatch):
    """``solve(keep_initial=True)`` (starts from ``[[starts.initial]]``): when no solve gives
    a verified controller at least as good, the start reports the given one (status
    INITIAL_KEPT, with a note) instead of an unverified solve; without the flag it does
    not. Every controller but the given one is made to fail verification, so that no solve
    can be verified."""
    import dataclasses

    from mackopt.lti import ss_matrices
    from mackopt.synthesis import nlp
    from mackopt.synthesis.multistart import run_batch

    plant = romset_plant(small_noise_amplifier())
    st = ControllerStructure("tridiagonal", 2, 1, 1, True)
    reqs = [
        Requirement("h2", "z1"),
        Requirement("hinf", "S", role="constraint", bound=1.0, left_weight=0.5),
    ]
    solver = SynthesisSolver(SynthesisProblem(plant, st, reqs))
    theta0 = solver.initial_point(0, 0)
    K0 = solver.controller(theta0)
    ref = nlp.verify(solver.problem, K0)
    assert ref.verified  # a small random controller meets |S| < 2
    real = nlp.verify

    def only_k0(problem, K):
        v = real(problem, K)
        pairs = zip(ss_matrices(K), ss_matrices(K0), strict=True)
        same = all(np.shape(a) == np.shape(b) and np.allclose(a, b) for a, b in pairs)
        return v if same else dataclasses.replace(v, verified=False)

    monkeypatch.setattr(nlp, "verify", only_k0)
    kept = solver.solve(theta0, keep_initial=True)
    assert kept.verified and kept.ipopt_status == nlp.INITIAL_KEPT
    np.testing.assert_array_equal(kept.theta, theta0)
    assert kept.objective == pytest.approx(ref.objective, rel=1e-12)
    assert any("initial controller" in n for n in kept.notes)
    plain = solver.solve(theta0)
    assert not plain.verified and plain.ipopt_status != nlp.INITIAL_KEPT
    # the batch passes the flag for the user-given starts only
    lines: list[str] = []
    batch = run_batch(solver.problem, 2, jobs=1, progress=lines.append, initial=[theta0])
    assert [r["ipopt_status"] == nlp.INITIAL_KEPT for r in batch.records] == [True, False]
    assert "verified (the given initial controller" in next(x for x in lines if "start 0" in x)


def test_hermitian_entries_are_the_characteristic_polynomials_coefficients():
    """e_1..e_m of the grid constraints (power sums from the powers up to ceil(m/2), the
    Hermitian products computed on one triangle) against numpy's characteristic polynomial
    of the eigenvalues, and the Hermitian product against numpy's, for m = 1..9."""
    import casadi as ca

    from mackopt.synthesis.cplx import CMat
    from mackopt.synthesis.hinfgrid import hermitian_entries

    rng = np.random.default_rng(7)
    for m in range(1, 10):
        G = rng.normal(size=(m, m + 2)) + 1j * rng.normal(size=(m, m + 2))
        Gc = CMat(ca.SX(G.real), ca.SX(G.imag))
        GG = Gc.hermitian_product(Gc.H())
        np.testing.assert_allclose(
            np.array(ca.DM(GG.re)) + 1j * np.array(ca.DM(GG.im)), G @ G.conj().T, atol=1e-12
        )
        H = np.eye(m) - G @ G.conj().T / np.linalg.norm(G, 2) ** 2 / 2
        e = np.array([float(v) for v in hermitian_entries(CMat(ca.SX(H.real), ca.SX(H.imag)), m)])
        ref = np.poly(np.linalg.eigvalsh(H))[1:] * (-1.0) ** np.arange(1, m + 1)
        np.testing.assert_allclose(e, ref, rtol=1e-11, atol=1e-13)
