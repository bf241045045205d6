"""Synthesis on plants a control engineer brings: the performance phase stays in the
stabilizing set (the guard), pole-region requirements are hard constraints met at the
solution, run-away starts are classified, and plants that no controller can stabilize are
refused.

References: the full-order H-infinity optimum of COMPleib AC4 (python-control ``hinfsyn``,
certified by SLICOT ab13dd on the plant; models/compleib/PROVENANCE.json), HIFOO 3.501's
order-0 value for AC15 (15.2919; docs/references.md), and closed forms for the one-state
plant below.
"""

from __future__ import annotations

import json
from pathlib import Path

import casadi as ca
import control
import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from mackopt.cli import main
from mackopt.errors import PlantError, RequirementError
from mackopt.lti import hinf_norm
from mackopt.problems.loader import load_problem_file
from mackopt.synthesis import regions
from mackopt.synthesis.guard import StabilityGuard
from mackopt.synthesis.multistart import run_batch
from mackopt.synthesis.nlp import SynthesisSolver
from mackopt.synthesis.plant import LFTPlant
from mackopt.synthesis.regions import PoleRequirement, certificates, region_violation
from mackopt.synthesis.requirements import Requirement, SynthesisProblem
from mackopt.synthesis.structures import ControllerStructure

COMPLEIB = Path(__file__).resolve().parents[1] / "models" / "compleib"
PROVENANCE = json.loads((COMPLEIB / "PROVENANCE.json").read_text())

# z = W (w + u) with W = 1/(s + 1), y = w: the loop 1 + K(s) is best at K = -1, a feedthrough.
# A strictly proper K(s) = -a/(s + a) gives T = W s/(s + a): ||T||inf = 1/(1 + a) and
# ||T||2^2 = 1/(2 (1 + a)), both falling without bound as the pole a runs away.
FEEDTHROUGH = LFTPlant([[-1.0]], [[1.0]], [[1.0]], [[1.0]], [[0.0]], [[0.0]], [[0.0]], [[1.0]],
                       [[0.0]])  # fmt: skip
FIRST_ORDER = ControllerStructure("full", 1, strictly_proper=True)


def _compleib(name: str, kind: str, order: int, *extra) -> SynthesisProblem:
    plant = LFTPlant.from_npz(COMPLEIB / f"{name}.npz")
    s = ControllerStructure(kind, order, ny=plant.ny, nu=plant.nu, strictly_proper=False)
    return SynthesisProblem(plant, s, [Requirement("hinf", "P"), *extra])


def test_guard_is_nan_outside_the_stabilizing_set_with_zero_derivatives():
    # 1/(s - 1) with u = k y: the loop's pole is 1 + k
    A = ca.SX.sym("k")
    acl = ca.Function("acl", [A], [1.0 + A, ca.SX(0, 0)])
    guard = StabilityGuard("g", acl, margin=0.5, controller_margin=None)
    assert float(guard(ca.DM([-2.0]))) == 0.0  # pole -1: stable with margin 0.5
    assert np.isnan(float(guard(ca.DM([-1.2]))))  # pole -0.2: inside the margin
    assert np.isnan(float(guard(ca.DM([0.0]))))  # pole +1
    x = ca.MX.sym("x")
    J = ca.Function("J", [x], [ca.jacobian(guard(x), x)])
    assert float(J(-2.0)) == 0.0
    assert guard.rejected == 2


def test_unstable_plant_reaches_the_full_order_optimum_ac4():
    """AC4 (one unstable pole at 2.58): an order-2 controller from random starts reaches the
    full-order optimum (hinfsyn, certified 0.557290), where without the guard the solve
    left the stabilizing set and the starts reported their initial controllers (gamma
    15-69)."""
    ref = PROVENANCE["plants"]["AC4"]["hinfsyn"]["certified"]
    prob = _compleib("AC4", "full", 2)
    solver = SynthesisSolver(prob)
    best = min((solver.solve(solver.initial_point(k)) for k in range(2)), key=lambda r: r.objective)
    assert best.verified
    cl = prob.plant.closed_loop(best.controller)
    assert hinf_norm(cl)[0] == pytest.approx(best.objective, rel=1e-9)  # SLICOT ab13dd
    assert ref * (1 - 1e-4) <= best.objective <= ref * 1.005


def test_order0_ac15_against_hifoo():
    """AC15, static output feedback from one random start: within 0.5 % of HIFOO 3.501's
    15.2919 or better (hinfstruct: 15.2)."""
    prob = _compleib("AC15", "static", 0)
    solver = SynthesisSolver(prob)
    res = solver.solve(solver.initial_point(0))
    assert res.verified
    assert res.objective <= 15.2919 * 1.005
    assert res.objective >= PROVENANCE["plants"]["AC15"]["hinfsyn"]["certified"]


# the two formulations of a decay or disk region: characteristic polynomial (matrices of
# order <= POLYNOMIAL_MAX_ORDER) and LMI-region certificate (forced with a limit of 0)
FORMS = pytest.mark.parametrize("poly_max", [regions.POLYNOMIAL_MAX_ORDER, 0])


@pytest.mark.parametrize("region", ["decay", "disk"])
def test_polynomial_region_holds_exactly_where_the_eigenvalues_are_inside(region):
    """The characteristic-polynomial conditions (bilinear map of the disk or shift of the
    half-plane, then Lienard-Chipart) against exact eigenvalues, on 600 random matrices of
    orders 1 to 6 with eigenvalues on both sides of the boundary."""
    rng = np.random.default_rng(7)
    for n in range(1, 7):
        v = float(rng.uniform(0.2, 3.0))
        kw = {"min_decay": v} if region == "decay" else {"max_frequency": v}
        X = ca.SX.sym("M", n, n)
        (cert,) = certificates(PoleRequirement("controller_poles", **kw), X, 1.0)
        assert isinstance(cert, regions.PolynomialRegion) and cert.unknowns.numel() == 0
        fun = ca.Function("g", [X], [cert.residual])
        for _ in range(100):
            M = rng.normal(size=(n, n)) * rng.uniform(0.2, 3.0)
            if region == "decay":
                M -= rng.uniform(0.0, 4.0) * np.eye(n)
            ev = np.linalg.eigvals(M)
            dist = ev.real + v if region == "decay" else np.abs(ev) - v
            if np.min(np.abs(dist)) < 1e-6:
                continue  # on the boundary to rounding
            g = np.array(fun(M)).ravel()
            assert bool(np.all(g > 0)) == bool(np.all(dist < 0)), (M, ev, g)


@FORMS
@pytest.mark.parametrize("kind", ["hinf", "h2"])
@pytest.mark.parametrize("a", [5.0, 20.0])
def test_controller_pole_bound_is_active_and_attained(kind, a, poly_max, monkeypatch):
    """With the controller's poles in |s| <= a the optimum is K = -a/(s + a), on the bound:
    ||T||inf = 1/(1 + a) and ||T||2 = (2 (1 + a))^(-1/2) (closed forms above); the solve
    converges onto the bound with either formulation of the disk, and the start is not a
    run-away, also with the bound at 20 times the plant's band (beyond RUNAWAY_FACTOR)."""
    monkeypatch.setattr(regions, "POLYNOMIAL_MAX_ORDER", poly_max)
    exact = 1 / (1 + a) if kind == "hinf" else np.sqrt(1 / (2 * (1 + a)))
    bound = PoleRequirement("controller_poles", max_frequency=a)
    prob = SynthesisProblem(FEEDTHROUGH, FIRST_ORDER, [Requirement(kind, "P"), bound])
    solver = SynthesisSolver(prob)
    assert a <= 5 or a > SynthesisSolver.RUNAWAY_FACTOR * solver.plant_band()[1]
    res = solver.solve(solver.initial_point(0))
    assert res.ipopt_status == "Solve_Succeeded" and res.verified and not res.ran_away
    assert res.objective == pytest.approx(exact, rel=1e-6)
    pole = np.linalg.eigvals(res.controller.A)
    assert np.abs(pole) == pytest.approx([a], rel=1e-6)
    assert res.verification.satisfied["controller_poles"]


@FORMS
def test_closed_loop_decay_is_active_and_attained(poly_max, monkeypatch):
    """1/(s - 1) with u = k (x + n): ||[x; u]||inf from (w, n) is least at a loop pole
    1 + k slower than -3; with ``min_decay = 3`` the optimum is on the bound, k = -4, and
    its value is the exact norm there (either formulation of the half-plane)."""
    monkeypatch.setattr(regions, "POLYNOMIAL_MAX_ORDER", poly_max)
    plant = LFTPlant([[1.0]], [[1.0, 0.0]], [[1.0]], [[1.0], [0.0]], [[1.0]],
                     np.zeros((2, 2)), [[0.0], [1.0]], [[0.0, 1.0]], [[0.0]])  # fmt: skip
    static = ControllerStructure("static", 0, strictly_proper=False)
    free = SynthesisProblem(plant, static, [Requirement("hinf", "P")])
    s0 = SynthesisSolver(free)
    r0 = s0.solve(s0.initial_point(0))
    assert r0.verified and 1 + float(r0.controller.D[0, 0]) > -3  # slower than the bound
    decay = PoleRequirement("poles", min_decay=3.0)
    prob = SynthesisProblem(plant, static, [Requirement("hinf", "P"), decay])
    solver = SynthesisSolver(prob)
    res = solver.solve(solver.initial_point(0))
    assert res.verified and res.ipopt_status == "Solve_Succeeded"
    k = float(res.controller.D[0, 0])
    assert 1 + k == pytest.approx(-3.0, rel=1e-6)
    assert res.objective == pytest.approx(hinf_norm(plant.closed_loop(res.controller))[0])
    assert res.objective > r0.objective


def test_runaway_starts_are_classified_and_counted():
    """Without a bound the strictly proper controller's pole runs away (the infimum is the
    unattained feedthrough K = -1): the start reports a verified controller, flagged
    ``ran_away`` with a note naming the remedy, and the batch counts it."""
    prob = SynthesisProblem(FEEDTHROUGH, FIRST_ORDER, [Requirement("hinf", "P")])
    batch = run_batch(prob, 1, seed=0, jobs=1, progress=False)
    rec = batch.records[0]
    assert rec["verified"] and rec["ran_away"]
    assert any("controller_poles" in n for n in rec["notes"])
    assert batch.summary["ran_away"] == 1
    # the objective fell far below the bounded optimum 1/(1 + 5)
    assert rec["objective"] < 1 / 60


def test_region_violation_measures_each_region():
    req = PoleRequirement("poles", min_decay=1.0, min_damping=0.5, max_frequency=10.0)
    assert region_violation(req, [-2.0, -3 + 1j])[0] <= 0
    assert region_violation(req, [-0.5])[0] == pytest.approx(0.5)  # decay: (-0.5 + 1)/1
    assert region_violation(req, [-20.0])[0] == pytest.approx(1.0)  # |s| 20 against 10
    v, what = region_violation(req, [-1 + 4j])  # damping 1/sqrt(17)
    assert v == pytest.approx(0.5 - 1 / np.sqrt(17)) and "damping" in what


@pytest.mark.parametrize(
    ("kw", "msg"),
    [
        ({"max_frequency": -1.0}, "max_frequency"),
        ({"min_damping": 1.0}, "min_damping"),
        ({"min_decay": -0.1}, "min_decay"),
        ({}, "needs"),
        ({"min_decay": 2.0, "max_frequency": 1.0}, "empty"),
    ],
)
def test_bad_pole_requirements_are_refused(kw, msg):
    with pytest.raises(RequirementError, match=msg):
        PoleRequirement("poles", **kw)


def test_plant_that_no_controller_can_stabilize_is_refused():
    """COMPleib REA4: its unstable mode at 0.6065 is not controllable from u."""
    plant = LFTPlant.from_npz(COMPLEIB / "REA4.npz")
    assert not PROVENANCE["plants"]["REA4"]["open_loop"]["stabilizable"]
    s = ControllerStructure("static", 0, ny=plant.ny, nu=plant.nu, strictly_proper=False)
    with pytest.raises(PlantError, match="not controllable from u"):
        SynthesisProblem(plant, s, [Requirement("hinf", "P")])


def test_plant_file_that_is_not_an_npz_is_one_error(tmp_path):
    bad = tmp_path / "plant.npz"
    bad.write_text("not an archive")
    with pytest.raises(PlantError, match="not a readable .npz"):
        LFTPlant.from_npz(bad)
    cplx = tmp_path / "complex.npz"
    mats = LFTPlant.from_npz(COMPLEIB / "AC4.npz").matrices()
    mats["C1"] = mats["C1"] * (1 + 1j)
    np.savez(cplx, **mats)
    with pytest.raises(PlantError, match="C1 has dtype complex"):
        LFTPlant.from_npz(cplx)


PROBLEM = """[plant]
lft = "{plant}"
[controller]
structure = "{structure}"
order = {order}
strictly_proper = false
[[requirement]]
kind = "hinf"
channel = "P"
{extra}"""


@pytest.mark.parametrize(
    ("plant", "structure", "order", "extra", "key", "message"),
    [
        ("REA4", "static", 0, "", "[plant]", "not controllable from u"),
        ("AC4", "full", 51, "", "[controller].order", "orders above 50"),
        (
            "AC4",
            "full",
            2,
            '[[requirement]]\nkind = "controller_poles"\nmax_frequency = -3.0\n',
            "[[requirement]][1].max_frequency",
            "must be positive",
        ),
        (
            "AC4",
            "full",
            2,
            '[[requirement]]\nkind = "poles"\nmin_damping = 1.5\n',
            "[[requirement]][1].min_damping",
            "must be < 1",
        ),
        (
            "AC4",
            "static",
            0,
            '[[requirement]]\nkind = "controller_poles"\nmax_frequency = 3.0\n',
            "[[requirement]][1].kind",
            "a static controller has no poles",
        ),
    ],
)
def test_bad_problem_files_are_one_error_line(
    tmp_path, capsys, plant, structure, order, extra, key, message
):
    text = PROBLEM.format(
        plant=COMPLEIB / f"{plant}.npz", structure=structure, order=order, extra=extra
    )
    if structure == "static":
        text = text.replace("order = 0\n", "")
    f = tmp_path / "p.toml"
    f.write_text(text)
    assert main(["synth", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0]
    assert f"p.toml: {key}" in err[0] and message in err[0]


def test_pole_requirement_in_a_problem_file(tmp_path):
    f = tmp_path / "p.toml"
    extra = '[[requirement]]\nname = "fast"\nkind = "controller_poles"\nmax_frequency = 3.0\n'
    f.write_text(PROBLEM.format(plant=COMPLEIB / "AC4.npz", structure="full", order=2, extra=extra))
    prob = load_problem_file(f).problem
    assert [r.name for r in prob.pole_requirements] == ["fast"]
    assert prob.pole_requirements[0].regions() == [("disk", 3.0)]
    assert [r.kind for r in prob.requirements] == ["hinf"]


def test_plant_with_feedthrough_from_u_to_y():
    """D22 != 0: y = x + n - 0.5 u on x' = x + w + u, u = k y, so u = g (x + n) with
    g = k/(1 + 0.5 k) (the stabilizing gains g < -1 are k in (-2, -2/3), one interval). The
    design's norm of (w, n) -> [x; u] is checked on that closed loop written out by hand,
    and against the best g found by a scalar search over the stabilizing gains (SLICOT at
    each g)."""
    plant = LFTPlant([[1.0]], [[1.0, 0.0]], [[1.0]], [[1.0], [0.0]], [[1.0]], np.zeros((2, 2)),
                     [[0.0], [1.0]], [[0.0, 1.0]], [[-0.5]])  # fmt: skip
    static = ControllerStructure("static", 0, strictly_proper=False)
    prob = SynthesisProblem(plant, static, [Requirement("hinf", "P")])
    solver = SynthesisSolver(prob)
    res = solver.solve(solver.initial_point(0))
    assert res.verified

    def norm(g: float) -> float:
        cl = control.ss([[1 + g]], [[1.0, g]], [[1.0], [g]], [[0.0, 0.0], [0.0, g]])
        return hinf_norm(cl)[0]

    k = float(res.controller.D[0, 0])
    assert res.objective == pytest.approx(norm(k / (1 + 0.5 * k)), rel=1e-9)
    ref = minimize_scalar(norm, bounds=(-20.0, -1.0 - 1e-6), method="bounded",
                          options={"xatol": 1e-10})  # fmt: skip
    assert res.objective == pytest.approx(ref.fun, rel=1e-6)


def test_start_wall_time_limit_ends_the_start_with_its_best_verified_iterate():
    """``max_wall_s``: AC15 at order 0 needs more than 0.5 s of solves; the start stops at
    the limit (to one IPOPT iteration and the final verification) and reports its best
    verified controller, whose objective is its exact norm, with a note."""
    import dataclasses

    prob = _compleib("AC15", "static", 0)
    prob.options = dataclasses.replace(prob.options, max_wall_s=0.5)
    solver = SynthesisSolver(prob)
    res = solver.solve(solver.initial_point(0))
    assert any("wall-time limit" in n for n in res.notes)
    assert res.time_s < 0.5 + 5.0
    assert res.verified  # the guard keeps the stopped solve's iterate stabilizing
    cl = prob.plant.closed_loop(res.controller)
    assert hinf_norm(cl)[0] == pytest.approx(res.objective, rel=1e-9)
    with pytest.raises(RequirementError, match="max_wall_s"):
        dataclasses.replace(prob.options, max_wall_s=-1.0)


def test_pole_requirements_are_listed_with_the_norms_in_the_report():
    """The report's requirement table holds a pole requirement: its region and its exact
    largest relative violation (K = -2/(s + 2) against |s| <= 5: (2 - 5)/5)."""
    from mackopt.analysis.design import requirement_values

    bound = PoleRequirement("controller_poles", max_frequency=5.0, name="band")
    prob = SynthesisProblem(FEEDTHROUGH, FIRST_ORDER, [Requirement("hinf", "P"), bound])
    K = control.ss([[-2.0]], [[1.0]], [[-2.0]], [[0.0]])
    vals = {v.name: v for v in requirement_values(prob, K, {})}
    assert vals["band"].region == "|s| <= 5" and vals["band"].satisfied
    assert vals["band"].value == pytest.approx(-0.6)
    assert vals["hinf:P"].value == pytest.approx(hinf_norm(prob.plant.closed_loop(K))[0])


def test_start_gain_decades_spreads_the_starts_and_each_stabilizes(tmp_path):
    """``[solver] start_gain_decades``: the random starts of an open-loop unstable plant
    (COMPleib AC4, static) spread over the decades asked for, every one stabilizes the loop
    (closed-loop eigenvalues), the default starts are those drawn without it, and a value
    outside [0, 12] is one error naming the key."""
    import dataclasses

    prob = _compleib("AC4", "static", 0)
    assert np.max(np.linalg.eigvals(prob.plant.A).real) > 0
    wide = dataclasses.replace(
        prob, options=dataclasses.replace(prob.options, start_gain_decades=3.0)
    )
    default = [SynthesisSolver(prob).initial_point(k, 0) for k in range(8)]
    spread = [SynthesisSolver(wide).initial_point(k, 0) for k in range(8)]
    assert all(np.array_equal(a, SynthesisSolver(prob).initial_point(k, 0))
               for k, a in enumerate(default))  # fmt: skip
    for theta in spread:
        K = control.ss([], [], [], theta.reshape(prob.plant.nu, prob.plant.ny))
        ev = np.linalg.eigvals(prob.plant.closed_loop(K).A)
        assert np.max(ev.real) < 0
    sizes = np.array([np.abs(t).max() for t in spread])
    assert sizes.max() / sizes.min() > 10 and sizes.max() > 3 * np.abs(default).max()
    with pytest.raises(RequirementError, match="start_gain_decades"):
        dataclasses.replace(prob.options, start_gain_decades=20.0)
    toml = tmp_path / "p.toml"
    toml.write_text(
        f'[plant]\nlft = "{(COMPLEIB / "AC4.npz").as_posix()}"\n'
        '[controller]\nstructure = "static"\n[[requirement]]\nkind = "hinf"\nchannel = "P"\n'
        "[solver]\nstart_gain_decades = -1\n"
    )
    with pytest.raises(Exception, match=r"\[solver\]\.start_gain_decades"):
        load_problem_file(toml)
