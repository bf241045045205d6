"""Tracked H-infinity peaks (mackopt.synthesis.peaks) against analytic and second-method
references."""

from __future__ import annotations

import dataclasses

import casadi as ca
import control
import numpy as np
import pytest

from mackopt.lti import hinf_norm
from mackopt.synthesis import ControllerStructure, Requirement, SynthesisProblem, SynthesisSolver
from mackopt.synthesis.peaks import ModalResponse, local_peaks, response_on
from mackopt.synthesis.plant import romset_plant
from mackopt.synthesis.testcases import random_lft, small_noise_amplifier
from mackopt.synthesis.weighting import weighted_channel_plant


@pytest.mark.parametrize("zeta", [0.3, 0.05, 0.002])
def test_local_peak_of_second_order_resonance_is_analytic(zeta):
    # |G| of wn^2/(s^2 + 2 zeta wn s + wn^2) peaks at wn sqrt(1 - 2 zeta^2) with value
    # 1/(2 zeta sqrt(1 - zeta^2))
    wn = 3.0
    G = control.ss(control.tf([wn**2], [1.0, 2 * zeta * wn, wn**2]))
    grid = np.geomspace(0.1, 30, 40)  # far too coarse to see the narrow peak by itself
    peaks = local_peaks(G, grid, threshold=1.0, max_peaks=3)
    assert len(peaks) == 1
    w, g = peaks[0]
    assert w == pytest.approx(wn * np.sqrt(1 - 2 * zeta**2), rel=1e-7)
    assert g == pytest.approx(1 / (2 * zeta * np.sqrt(1 - zeta**2)), rel=1e-9)
    assert g == pytest.approx(hinf_norm(G)[0], rel=1e-7)  # SLICOT ab13dd


def test_local_peaks_finds_every_resonance_above_threshold():
    zs = [(1.0, 0.02), (4.0, 0.05), (9.0, 0.3)]
    G = sum((control.tf([w**2], [1, 2 * z * w, w**2]) for w, z in zs), control.tf([0], [1]))
    G = control.ss(G)
    peaks = local_peaks(G, np.geomspace(0.1, 50, 30), threshold=2.0, max_peaks=5)
    found = sorted(peaks)
    assert len(found) == 2  # the third resonance peaks below 2
    # second method: brute-force maximization on a very fine grid around each peak
    for (w, g), (wn, z) in zip(found, zs[:2], strict=True):
        fine = np.linspace(wn * (1 - 10 * z), wn * (1 + 10 * z), 200001)
        resp = response_on(G, fine)
        k = int(np.argmax(resp))
        assert w == pytest.approx(fine[k], abs=2 * (fine[1] - fine[0]))
        assert g == pytest.approx(resp[k], rel=1e-9)
        assert g >= resp[k]


def test_modal_response_matches_hessenberg_frequency_blocks():
    plant = random_lft(9, 2, 2, 1, 1, seed=3)
    mr = ModalResponse(plant)
    assert mr.ok
    omega = np.array([0.0, 0.3, 1.7, 12.0])
    P = mr.numeric(omega)
    blk = plant.frequency_blocks(omega)
    nz, nw = plant.nz, plant.nw
    np.testing.assert_allclose(P[:, :nz, :nw], blk["P11"], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(P[:, :nz, nw:], blk["P12"], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(P[:, nz:, :nw], blk["P21"], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(P[:, nz:, nw:], blk["P22"], rtol=1e-10, atol=1e-12)
    # the symbolic blocks evaluate to the same numbers
    w = ca.SX.sym("w")
    P11, P12, P21, P22 = mr.sx_blocks(w)
    f = ca.Function("P12", [w], [P12.re, P12.im])
    re, im = (np.array(v) for v in f(1.7))
    np.testing.assert_allclose(re + 1j * im, blk["P12"][2], rtol=1e-10, atol=1e-12)


def _tracked_problem():
    plant = romset_plant(small_noise_amplifier())
    st = ControllerStructure("tridiagonal", 3, 1, 1, strictly_proper=True)
    reqs = [
        Requirement("h2", "z1"),
        Requirement("hinf", "S", role="constraint", bound=1.0, left_weight=0.5),
    ]
    return SynthesisProblem(plant, st, reqs, controller_stable=True)


def test_tracked_slot_is_the_exact_squared_gain_and_stationary_at_a_peak():
    prob = _tracked_problem()
    solver = SynthesisSolver(prob)
    assert len(solver._tracks) == 1
    tr = solver._tracks[0]
    theta = solver.initial_point(0, seed=1)
    K = solver.controller(theta)
    cl = weighted_channel_plant(prob.plant, tr.req).closed_loop(K)
    fn = solver._track_function(ModalResponse(weighted_channel_plant(prob.plant, tr.req)))[0]
    # value: (level - |G|^2)/norm against python-control's response
    for w in (0.3, 1.1, 2.5):
        lev, nb = 2.0, 2.0
        out = np.array(fn(theta, 1.0, w, lev, nb)).ravel()
        g = abs(complex(np.asarray(cl(1j * w)).ravel()[0]))
        assert out[0] == pytest.approx((lev - g**2) / nb, rel=1e-10, abs=1e-12)
    # at an exact local maximum, df/dr = 0 and d2f/dr2 < 0
    peaks = local_peaks(cl, solver.grid, 0.0, 3)
    wp = next(w for w, _ in peaks if w > 0)
    _, df, ddf = np.array(fn(theta, 1.0, wp, 1.0, 1.0)).ravel()
    assert abs(df) < 1e-6 * abs(ddf)
    assert ddf < 0


def test_tracked_constraint_lands_on_its_tightened_bound():
    # on a grid far too coarse for the resonances (30 points), tracking puts the exact norm
    # of the active constraint on the tightened bound b (1 - rtol), not between grid points
    prob = _tracked_problem()
    rtol = 1e-4
    opts = dataclasses.replace(prob.options, grid_points=30, hinf_rtol=rtol)
    prob = dataclasses.replace(prob, options=opts)
    solver = SynthesisSolver(prob)
    res = [solver.solve(solver.initial_point(k, seed=0)) for k in range(2)]
    best = min(res, key=lambda r: (not r.verified, r.objective))
    assert best.verified
    assert any(h.get("tracked") for h in best.history)
    S = prob.plant.closed_loop_channel(best.controller, "S")
    exact = 0.5 * hinf_norm(S)[0]  # SLICOT ab13dd, independent of the NLP
    assert exact == pytest.approx(1.0 - rtol, rel=1e-6)
    # second method: no tracking, a dense grid and the cluster refinement
    fine = dataclasses.replace(prob.options, grid_points=400, track_peaks=0)
    s_fine = SynthesisSolver(dataclasses.replace(prob, options=fine))
    ref = min(
        (s_fine.solve(s_fine.initial_point(k, seed=0)) for k in range(2)),
        key=lambda r: (not r.verified, r.objective),
    )
    assert ref.verified
    assert best.objective == pytest.approx(ref.objective, rel=2e-3)


def test_lifted_and_eliminated_controller_responses_agree():
    # two ways of putting K(jw) on the grid: lifted unknowns X_k = (jw I - Ak)^-1 Bk with
    # bilinear constraints, or symbolic elimination; same NLP, so the same verified optimum
    # (a coarse grid and a tight tolerance: both end on the tracked, tightened bound)
    prob = _tracked_problem()
    out = []
    for lift in (True, False):
        opts = dataclasses.replace(prob.options, hinf_lift=lift, grid_points=30, hinf_rtol=1e-4)
        s = SynthesisSolver(dataclasses.replace(prob, options=opts))
        res = [s.solve(s.initial_point(k, seed=0)) for k in range(2)]
        out.append(min(res, key=lambda r: (not r.verified, r.objective)))
    assert out[0].verified and out[1].verified
    assert out[0].objective == pytest.approx(out[1].objective, rel=1e-6)


def test_stalled_tracked_round_with_a_verified_iterate_is_reseeded_and_converges():
    """A tracked round cut short (here by ``max_iter``: warm rounds get half of it) whose
    iterate is verified goes on warm with tracks seeded again from that iterate's exact
    peaks, instead of falling back to grid refinement; it then converges to the optimum
    the same start reaches with the default iteration limit."""
    prob = _tracked_problem()
    # without the guard and the rescaled re-solves, which let this round converge
    base = dataclasses.replace(
        prob.options, grid_points=30, hinf_rtol=1e-4, stability_guard=False, rescale_rounds=0
    )
    short = SynthesisSolver(
        dataclasses.replace(prob, options=dataclasses.replace(base, max_iter=30))
    )
    res = short.solve(short.initial_point(3, seed=0))
    stalled = res.history[1]
    assert stalled["status"] == "Maximum_Iterations_Exceeded" and stalled["verified"]
    assert "reseed" in stalled and "fallback" not in stalled
    assert res.ipopt_status == "Solve_Succeeded" and res.verified
    ref_solver = SynthesisSolver(dataclasses.replace(prob, options=base))
    ref = ref_solver.solve(ref_solver.initial_point(3, seed=0))
    assert ref.verified
    assert res.objective == pytest.approx(ref.objective, rel=1e-4)
    S = prob.plant.closed_loop_channel(res.controller, "S")
    assert 0.5 * hinf_norm(S)[0] <= 1.0 * (1 + 1e-4)  # SLICOT ab13dd


def test_warm_resolve_keeps_the_scalings_of_the_solve_it_continues():
    """A warm re-solve starts from the previous solution, expressed in that solve's
    scalings (epigraph level, certificate): recomputing them at the new controller would
    make the warm point infeasible (measured on the paper-size problem: violation 110 at
    the first iterate, divergences), so ``_p_scaling`` entries are kept."""
    prob = _tracked_problem()
    solver = SynthesisSolver(prob)
    theta0 = solver.initial_point(0, seed=0)
    slots = solver.grid_slots(solver.grid[: solver.n_base])
    x0, p0 = solver._warm(theta0, slots, {})
    lbx, ubx, lbg, ubg = solver._bounds({})
    sol, st = solver._call(False, True, dict(x0=x0, p=p0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg))
    assert st["return_status"] == "Solve_Succeeded"
    theta = sol["x"][: prob.structure.n_params]
    _, p1 = solver._warm(theta, slots, {})
    assert solver._p_scaling.any() and not solver._p_scaling.all()
    g = ca.Function("g", [solver.nlp["x"], solver.nlp["p"]], [solver.nlp["g"]])

    def violation(p):
        v = np.array(g(sol["x"], p)).ravel()
        return float(np.max(np.maximum(lbg - v, v - ubg), initial=0.0))

    kept = np.where(solver._p_scaling, p0, p1)
    assert violation(kept) == pytest.approx(violation(p0), abs=1e-12)
    assert violation(kept) < 1e-6
    assert violation(p1) > 1e3 * max(violation(kept), 1e-9)  # the rescaled point is not
