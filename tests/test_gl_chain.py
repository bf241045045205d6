"""The whole chain on the Ginzburg-Landau benchmark: 440-state model ->
impulse data -> ident -> ROM set -> structured synthesis (feedforward, feedback) -> LQG
baseline -> evaluation on the full model (mackopt.analysis.closedloop). Numbers measured on
one core are in docs/ginzburg-landau.md."""

from __future__ import annotations

import json
import time
from pathlib import Path

import control
import numpy as np
import pytest

from mackopt.analysis.closedloop import (
    evaluate_controller,
    evaluate_frequency_response,
    h2_from_frequency_response,
    minimal_model,
    noise_amplifier_model,
    split_response,
)
from mackopt.cli import main
from mackopt.errors import ClosedLoopError
from mackopt.flow.models.ginzburg_landau import GinzburgLandau
from mackopt.formats.romset import RomSet
from mackopt.ident import identify
from mackopt.lti import h2_norm, structural_minimal
from mackopt.problems import ProblemError, load_problem_file
from mackopt.synthesis.baselines import h2_optimal, h2_problem, lqg_from_channels
from mackopt.synthesis.multistart import run_batch

ROOT = Path(__file__).resolve().parent.parent
SETUPS = ("feedback", "feedforward")


def _problem_on(setup: str, romset: Path, folder: Path):
    """problems/gl_<setup>.toml with its ROM set replaced by ``romset``."""
    text = (ROOT / "problems" / f"gl_{setup}.toml").read_text()
    shipped = f'romset = "../models/gl_{setup}.npz"'
    assert shipped in text
    path = folder / f"gl_{setup}.toml"
    path.write_text(text.replace(shipped, f'romset = "{romset.as_posix()}"'))
    return load_problem_file(path)


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    """Per set-up: model, fresh ROM set, best of 2 synthesis starts, full-model evaluation."""
    out = {}
    folder = tmp_path_factory.mktemp("gl")
    for setup in SETUPS:
        t0 = time.perf_counter()
        gl = GinzburgLandau.for_setup(setup)
        res = identify(gl.ident_data(), meta=gl.romset_meta())  # dt 0.5, 1400 samples
        path = res.romset.save(folder / f"gl_{setup}.npz")
        pf = _problem_on(setup, path, folder)
        t1 = time.perf_counter()
        batch = run_batch(pf.problem, 2, seed=0, jobs=1, progress=False)
        t2 = time.perf_counter()
        K = batch.best_controller()
        assert K is not None, [r.get("verification") for r in batch.records]
        ev = evaluate_controller(gl.state_space(), K, setup)
        t3 = time.perf_counter()
        print(
            f"\n{setup}: ident {t1 - t0:.1f} s, synthesis (2 starts) {t2 - t1:.1f} s, "
            f"full-model evaluation {t3 - t2:.1f} s\n{ev.summary()}"
        )
        out[setup] = dict(gl=gl, romset=res.romset, problem=pf.problem, K=K, ev=ev, batch=batch)
    return out


@pytest.mark.parametrize("setup", SETUPS)
def test_shipped_romsets_are_the_identified_ones(chain, setup):
    """models/gl_<setup>.npz (models/make_gl.py) = a fresh identification, model by model
    (frequency responses, 1e-6 relative: realizations may differ by signs)."""
    shipped = RomSet.load(ROOT / "models" / f"gl_{setup}.npz")
    fresh = chain[setup]["romset"]
    assert shipped.setup == fresh.setup == setup and shipped.sensors == fresh.sensors == ["z1"]
    assert shipped.meta["ginzburg_landau"]["x_y"] == chain[setup]["gl"].config.x_y
    assert sorted(shipped.models) == sorted(fresh.models)
    om = np.array([0.0, 0.3, 0.6, 0.9, 2.0])
    for name in fresh.models:
        a = np.array([complex(control.evalfr(fresh.models[name], 1j * w)) for w in om])
        b = np.array([complex(control.evalfr(shipped.models[name], 1j * w)) for w in om])
        assert np.max(np.abs(a - b)) < 1e-6 * np.max(np.abs(a)), name
    assert shipped.delays == pytest.approx(fresh.delays)
    # the shipped problem files load and use them
    pf = load_problem_file(ROOT / "problems" / f"gl_{setup}.toml")
    assert pf.problem.plant.nx == shipped.total_order


def test_feedforward_controller_reduces_z_on_the_full_model(chain):
    """Measured: H2 of z1 2.4580 -> 0.4821 on the 440-state model (ratio 0.196; the ROM
    predicted 0.4870); ||K||inf = 4.995 < 5; the true loop (with the small upstream T_yu
    of the geometry, ||T_yu||inf = 0.081) stays stable, ratio 0.201."""
    c = chain["feedforward"]
    ev = c["ev"]
    assert c["batch"].best_verified is not None
    assert ev.stable and ev.meaningful and ev.controller_stable
    ratio = ev.h2_ratio["z1"]
    print(f"feedforward H2 ratio on the full model: {ratio:.4f}")
    assert ratio < 0.5
    assert ev.h2_open["z1"] == pytest.approx(2.458, rel=1e-3)
    assert ev.hinf_S == pytest.approx(1.0) and ev.hinf_KS < 5.0 * 1.001
    rom = c["batch"].best_verified["objective"]
    assert ev.h2_closed["z1"] == pytest.approx(rom, rel=0.03)
    true_loop = evaluate_controller(c["gl"].state_space(), c["K"], "feedback")
    print(f"feedforward controller in the true loop: ratio {true_loop.h2_ratio['z1']:.4f}")
    assert true_loop.stable and true_loop.h2_ratio["z1"] < 0.5


def test_feedback_controller_keeps_S_below_2_on_the_full_model(chain):
    """Measured: closed loop stable (max Re -0.088), ||S||inf = 1.790 < 2 on the full model
    (ROM 1.793), H2 of z1 2.458 -> 0.775 (ratio 0.315; the ROM predicted 0.816 of 2.340)."""
    c = chain["feedback"]
    ev = c["ev"]
    assert c["batch"].best_verified is not None
    assert ev.stable and ev.max_real < 0 and ev.controller_stable
    print(f"feedback on the full model: ||S||inf = {ev.hinf_S:.4f}, ratio {ev.h2_ratio['z1']:.4f}")
    assert ev.hinf_S < 2.0
    assert ev.hinf_KS < 5.0 * 1.01
    assert ev.h2_ratio["z1"] < 0.5
    rom = evaluate_controller(c["problem"].plant, c["K"], "feedback")
    assert rom.hinf_S == pytest.approx(ev.hinf_S, rel=1e-2)


@pytest.mark.parametrize("setup", SETUPS)
def test_lqg_matches_the_full_order_h2_optimum(chain, setup):
    """LQG on the ROM plant (channels z1 and KS: unit control penalty and sensor noise)
    equals the Riccati H2 optimum of that plant (measured 1e-14) and sb10hd's; on the full
    model its H2 is within 0.6 % (feedback; the ROM's 5 % error of W_y T_zy) and 2e-6
    (feedforward) of the full-order optimum of the 440-state model."""
    c = chain[setup]
    plant = c["problem"].plant
    chans = ["z1", "KS"]
    K = lqg_from_channels(plant, chans, cross_terms=True)
    J_opt = h2_problem(plant, chans).optimal_norm()
    plant.add_channel("LQG", ["w", "n"], ["z1", "u"])
    J = h2_norm(plant.closed_loop_channel(K, "LQG"))
    J_syn = h2_norm(plant.closed_loop_channel(h2_optimal(plant, chans), "LQG"))
    assert J == pytest.approx(J_opt, rel=1e-3) and J_syn == pytest.approx(J_opt, rel=1e-3)
    # the full-order optimum of the full model (on its numerically minimal realization)
    sys = c["gl"].state_space()
    full_min = noise_amplifier_model(minimal_model(sys), setup)
    J_full_opt = h2_problem(full_min, chans).optimal_norm()
    full = noise_amplifier_model(sys, setup)
    full.add_channel("LQG", ["w", "n"], ["z1", "u"])
    J_full = h2_norm(structural_minimal(full.closed_loop_channel(K, "LQG")))
    rel = J_full / J_full_opt - 1
    print(
        f"{setup}: ROM LQG {J:.6f} = optimum {J_opt:.6f}; on the full model {J_full:.6f} vs "
        f"full-order optimum {J_full_opt:.6f} (+{rel:.2e})"
    )
    assert rel > -1e-9  # nothing beats the optimum
    assert rel < (1e-2 if setup == "feedback" else 1e-4)
    ev = evaluate_controller(sys, K, setup)
    assert ev.stable and ev.h2_ratio["z1"] < 1


def test_frequency_data_h2_matches_lyapunov(chain):
    """Local H2 by trapezoid quadrature on 0 <= omega <= 8 (4001 points) = the Lyapunov
    value on the state space, open and closed loop (measured 3e-11 and 3e-10 relative with
    the Schur-form response; asserted 1e-6); the grid peak of |S| approaches ||S||inf from
    below."""
    c = chain["feedback"]
    gl, K, ev = c["gl"], c["K"], c["ev"]
    om = np.linspace(0.0, 8.0, 4001)
    Tzw, Tzu, Tyw, Tyu = split_response(gl.frequency_response(om, "schur"))
    fr = evaluate_frequency_response(om, Tzw, Tzu, Tyw, Tyu, K, "feedback")
    assert fr.T_closed.shape == (om.size, 1, 1)
    print(
        f"quadrature vs Lyapunov: open {fr.h2_open[0] / ev.h2_open['z1'] - 1:+.2e}, closed "
        f"{fr.h2_closed[0] / ev.h2_closed['z1'] - 1:+.2e}; grid peak of |S| "
        f"{fr.peak_S / ev.hinf_S - 1:+.2e} of the exact norm"
    )
    assert fr.h2_open[0] == pytest.approx(ev.h2_open["z1"], rel=1e-6)
    assert fr.h2_closed[0] == pytest.approx(ev.h2_closed["z1"], rel=1e-6)
    assert ev.hinf_S * (1 - 1e-3) <= fr.peak_S <= ev.hinf_S * (1 + 1e-6)
    # feedforward: S = I, KS = K, and the same agreement
    f = chain["feedforward"]
    Tzw, Tzu, Tyw, _ = split_response(f["gl"].frequency_response(om, "schur"))
    ff = evaluate_frequency_response(om, Tzw, Tzu, Tyw, None, f["K"], "feedforward")
    assert ff.h2_closed[0] == pytest.approx(f["ev"].h2_closed["z1"], rel=1e-6)
    assert np.allclose(ff.S, 1.0) and ff.peak_KS <= f["ev"].hinf_KS * (1 + 1e-6)
    # the quadrature itself: 1/(s + 1) has ||.||_2^2 = 1/2
    w = np.linspace(0.0, 2000.0, 200001)
    assert h2_from_frequency_response(w, (1 / (1j * w + 1))[:, None, None])[0] == pytest.approx(
        np.sqrt(0.5), rel=1e-3
    )


def test_bad_inputs(chain, tmp_path):
    gl = chain["feedback"]["gl"]
    sys = gl.state_space()
    # a controller of the wrong size
    K2 = control.ss(-np.eye(2), np.ones((2, 2)), np.ones((1, 2)), np.zeros((1, 2)))
    with pytest.raises(ClosedLoopError, match="2 inputs and 1 outputs.*1 measurement"):
        evaluate_controller(sys, K2)
    with pytest.raises(ClosedLoopError, match="no output 'y2'"):
        evaluate_controller(sys, chain["feedback"]["K"], y="y2")
    with pytest.raises(ClosedLoopError, match="setup"):
        evaluate_controller(sys, chain["feedback"]["K"], "both")
    # a destabilizing controller: reported unstable, norms not computed
    ev = evaluate_controller(sys, control.ss([[-1.0]], [[1.0]], [[-1.0]], [[0.0]]))
    assert not ev.stable and not ev.meaningful and ev.max_real > 0
    assert ev.h2_closed["z1"] == np.inf and ev.hinf_S == np.inf
    assert "unstable" in ev.messages[0] and "UNSTABLE" in ev.summary()
    # frequency data of inconsistent sizes
    om = np.linspace(0, 1, 5)
    T = gl.frequency_response(om, "schur")
    Tzw, Tzu, Tyw, Tyu = split_response(T)
    with pytest.raises(ClosedLoopError, match="T_yu"):
        evaluate_frequency_response(om, Tzw, Tzu, Tyw, None, chain["feedback"]["K"])
    with pytest.raises(ClosedLoopError, match="n_omega"):
        evaluate_frequency_response(om[:4], Tzw, Tzu, Tyw, Tyu, chain["feedback"]["K"])
    # a ROM set whose set-up does not match the problem (feedback needs Tyu)
    ff = tmp_path / "ff.npz"
    chain["feedforward"]["romset"].save(ff)
    with pytest.raises(ProblemError, match="Tyu"):
        _problem_on("feedback", ff, tmp_path)


def test_cli_gl_romset_and_evaluate(chain, tmp_path, capsys):
    out = tmp_path / "fb.npz"
    assert main(["gl", "romset", "--setup", "feedback", "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["total_order"] == RomSet.load(out).total_order == 26
    assert "gl romset" in RomSet.load(out).provenance["command"]
    rec = tmp_path / "summary.json"
    rec.write_text(json.dumps({"best_verified": chain["feedback"]["batch"].best_verified}))
    assert main(["gl", "evaluate", "--setup", "feedback", "--controller", str(rec), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["stable"] is True and doc["hinf_S"] < 2
    assert main(["gl", "evaluate"]) == 2
    assert "needs --controller" in capsys.readouterr().err
