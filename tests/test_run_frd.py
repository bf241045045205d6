"""``mackopt run`` with ``[full_model] kind = "frequency-data"``: the designs judged on a
``responses.npz`` by algebra (mackopt.analysis.flowdata), checked against the state-space
evaluation (closed-loop eigenvalues, Lyapunov H2, exact H-infinity) of the same
Ginzburg-Landau model the data were computed from; the undetermined and unstable verdicts;
the shipped example; the errors of bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import control
import numpy as np
import pytest

from mackopt.analysis.closedloop import evaluate_controller, minimal_model
from mackopt.analysis.fullmodel import frequency_data_evaluation, load_full_model, loop_plant
from mackopt.cli import main
from mackopt.flow.models.ginzburg_landau import GinzburgLandau, GLConfig
from mackopt.formats.responses import load_responses, save_responses
from mackopt.problems import ProblemError, load_problem_file
from mackopt.report.run import write_report

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS, MODELS = ROOT / "problems", ROOT / "models"
PROBE_X = np.linspace(-15.0, 20.0, 15)
OM = np.linspace(0.0, 6.0, 1201)  # fine: the quadrature error at z1 is ~3e-6
Y = {"feedback": "y_fb", "feedforward": "y_ff"}


def _dressed_gl():
    """The default GL model (the shipped ROM sets' model, 440 states) with Gaussian sensors
    y_ff (x = -7), y_fb (x = 0), z1 (branch II) and the probes: names, positions, the model."""
    g = GinzburgLandau(GLConfig())
    pos = {"y_ff": -7.0, "y_fb": 0.0, "z1": g.config.x_branch}
    xs = [*pos.values(), *PROBE_X]
    g.C = (np.array([g.gaussian(x) for x in xs]) * g.wq[None]).astype(complex)
    names = [*pos, *(f"probe{k}" for k in range(PROBE_X.size))]
    return g, names, pos


def _problem(folder: Path, setup: str, full_model: str, name: str = "") -> Path:
    """problems/gl_<setup>.toml as ``folder/<name>`` (default its own name; ROM set by
    absolute path) with another [full_model] table."""
    text = (PROBLEMS / f"gl_{setup}.toml").read_text()
    text = text.replace('romset = "../models/', f'romset = "{MODELS.as_posix()}/')
    head = text.split("[full_model]")[0]
    path = folder / (name or f"gl_{setup}.toml")
    path.write_text(head + "[full_model]\n" + full_model + "\n")
    return path


@pytest.fixture(scope="module")
def frd(tmp_path_factory):
    """responses.npz of the dressed GL model on OM; `mackopt run --starts 2 --jobs 1` of
    both GL problems with it as the full model; the state-space reference model."""
    base = tmp_path_factory.mktemp("frd")
    g, names, pos = _dressed_gl()
    T = g.frequency_response(OM, "schur")
    save_responses(base / "fine.npz", OM, T, names, ["w", "u"], PROBE_X, pos, "gl", "n=220")
    A, B, C = g.real_matrices()
    sys = control.ss(A, B, C, np.zeros((C.shape[0], 2)), inputs=["w", "u"], outputs=names)
    out = {"base": base, "small": minimal_model(sys), "names": names}
    for setup in ("feedback", "feedforward"):
        p = _problem(base, setup, 'kind = "frequency-data"\npath = "fine.npz"')
        d = base / setup
        argv = ["run", str(p), "--starts", "2", "--jobs", "1", "--out", str(d), "-q"]
        assert main(argv) == 0
        out[setup] = d
    return out


def _doc(d: Path) -> dict:
    return json.loads((d / "result.json").read_text())


def _K(c: dict) -> control.StateSpace:
    return control.ss(c["A"], c["B"], c["C"], c["D"])


@pytest.mark.parametrize("setup", ["feedback", "feedforward"])
def test_frequency_data_agrees_with_state_space(frd, setup):
    """Structured and LQG controllers of result.json: the verdict equals the closed-loop
    eigenvalues', local H2 at z1 by quadrature equals Lyapunov (1e-4; measured <= 4e-6),
    along x every probe is at most its Lyapunov value (the grid band is a part of the
    integral) and equal to it (1e-3) downstream of the actuator, grid peaks of S and KS within
    1e-3 below the exact norms, the Table 2 quantity = the ratio at z1 (one sensor)."""
    d = frd[setup]
    doc = _doc(d)
    fm = doc["full_model"]
    assert fm["kind"] == "frequency-data" and fm["grid"]["n"] == OM.size
    assert fm["measurement"] == Y[setup] and doc["warnings"] == []
    assert doc["table2_rom"]["closed"] == pytest.approx(doc["rom"]["h2_ratio"]["z1"])
    zs = frd["names"][2:]
    for part, ev, key in (
        (doc, fm["evaluation"], "structured"),
        (doc["lqg"], doc["lqg"]["full"], "lqg"),
    ):
        ref = evaluate_controller(frd["small"], _K(part["controller"]), setup, y=Y[setup], z=zs)
        assert ref.stable and ev["stable"] is True and ev["verdict"] == "stable"
        assert ev["h2_open"]["z1"] == pytest.approx(ref.h2_open["z1"], rel=1e-4)
        assert ev["h2_closed"]["z1"] == pytest.approx(ref.h2_closed["z1"], rel=1e-4)
        assert ev["h2_ratio"]["z1"] == pytest.approx(ref.h2_ratio["z1"], rel=1e-4)
        assert ref.hinf_S * (1 - 1e-3) <= ev["hinf_S"] <= ref.hinf_S * (1 + 1e-6)
        assert ref.hinf_KS * (1 - 1e-3) <= ev["hinf_KS"] <= ref.hinf_KS * (1 + 1e-6)
        assert ev["table2"]["closed"] == pytest.approx(ref.h2_ratio["z1"], rel=1e-4)
        prof = fm["profile"]
        assert prof["x"] == pytest.approx(PROBE_X) and prof[f"{key}_stable"] is True
        for name, vals in (("open", ref.h2_open), (key, ref.h2_closed)):
            data = np.array(prof[name])
            exact = np.array([vals[f"probe{k}"] for k in range(PROBE_X.size)])
            assert np.all(data <= exact * (1 + 1e-4))
            down = PROBE_X >= -3.0  # downstream of the actuator: fast decay in omega
            assert np.abs(data[down] / exact[down] - 1).max() < 1e-3
    if setup == "feedback":
        assert fm["evaluation"]["stability"]["winding"] == 0
    else:  # y blind to u: stable iff K is; the true loop through y_ff checked by Nyquist
        assert fm["evaluation"]["true_loop"]["verdict"] == "stable"
    figs = ["sensitivity.png", "nyquist.png", "h2.png", "h2_along_x.png", "controller_bode.png"]
    figs += ["nyquist_full.png"] if setup == "feedback" else []
    assert sorted(doc["figures"]) == sorted(figs)
    for name in figs:
        assert (d / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = (d / "report.md").read_text()
    assert "## Full model from frequency data" in text and "| stable |" in text


def test_shipped_example(frd):
    """problems/gl_feedback_frd.toml loads models/gl_responses.npz (< 300 kB, 201
    frequencies in [0, 4]); on it the fixture's feedback controller gets the state-space
    verdict and H2 ratio at z1 (1e-4)."""
    path = MODELS / "gl_responses.npz"
    assert path.stat().st_size < 300e3
    pf = load_problem_file(PROBLEMS / "gl_feedback_frd.toml")
    assert pf.full_model.kind == "frequency-data" and pf.full_model.path == path.resolve()
    fm = load_full_model(pf.full_model)
    K = _K(_doc(frd["feedback"])["controller"])
    d, ev = frequency_data_evaluation(fm, K, ["z1"], loop_plant(pf.problem.plant))
    ref = evaluate_controller(frd["small"], K, "feedback", y="y_fb", z=["z1"])
    assert d["stable"] is True and ev.omegas.size == 201 and ev.omegas[-1] == pytest.approx(4)
    assert d["h2_ratio"]["z1"] == pytest.approx(ref.h2_ratio["z1"], rel=1e-4)


def test_table2_span_of_all_the_sets_sensors(frd):
    """A design on a subset of the sensors gets the paper's Table 2 quantity over the span of
    the given span sensors (sorted by x), normalized by the first of them, and the largest
    value over the sensors used over the same reference (``table2_used``)."""
    pf = load_problem_file(PROBLEMS / "gl_feedback_frd.toml")
    fm = load_full_model(pf.full_model)
    K = _K(_doc(frd["feedback"])["controller"])
    G = loop_plant(pf.problem.plant)
    d, ev = frequency_data_evaluation(fm, K, ["z1"], G, span_sensors=["probe9", "probe2"])
    i2, i9 = ev.names.index("probe2"), ev.names.index("probe9")
    assert ev.x[i2] < ev.x[i9]
    t2 = d["table2"]
    assert t2["reference"] == "probe2" and t2["x_range"] == [ev.x[i2], ev.x[i9]]
    sel = (ev.x >= ev.x[i2]) & (ev.x <= ev.x[i9])
    assert t2["closed"] == pytest.approx(np.max(ev.h2_closed[sel]) / ev.h2_open[i2], rel=1e-12)
    iz = ev.names.index("z1")
    used = d["table2_used"]
    assert used["closed"] == pytest.approx(ev.h2_closed[iz] / ev.h2_open[i2], rel=1e-12)
    assert d["n_factor_saving"]["probe9"] == pytest.approx(ev.n_factor_saving[i9], rel=1e-12)
    iend = int(np.argmax(ev.x))
    assert d["n_factor_saving_end"]["name"] == ev.names[iend]
    T_o, T_c = np.abs(ev.T_open[:, iend]), np.abs(ev.T_closed[:, iend])
    assert d["n_factor_saving_end"]["saving"] == pytest.approx(
        np.log(T_o.max() / T_c.max()), rel=1e-9
    )
    d0, _ = frequency_data_evaluation(fm, K, ["z1"], G)  # default: the problem's sensors
    assert d0["table2"]["reference"] == "z1" and d0["table2_used"]["closed"] == pytest.approx(
        d0["h2_ratio"]["z1"], rel=1e-12
    )


def test_short_grid_is_undetermined_with_warnings(frd, tmp_path, capsys):
    """Data on [0, 0.3] only (the ROM band reaches 1.5): the ROM's loop gain beyond the grid
    contradicts the small-gain closure, so the verdict is undetermined (not 'stable'), the
    values are flagged, and warnings name the file (stderr, report.md, result.json)."""
    r = load_responses(frd["base"] / "fine.npz")
    k = r["omegas"] <= 0.3 + 1e-12
    sx = dict(zip(r["sensor_names"], r["sensor_x"], strict=True))
    args = (r["outputs"], r["inputs"], r["probe_x"], sx)
    save_responses(frd["base"] / "short.npz", r["omegas"][k], r["T"][k], *args)
    table = 'kind = "frequency-data"\npath = "short.npz"'
    p = _problem(frd["base"], "feedback", table, "gl_feedback_short.toml")
    d = tmp_path / "fb"
    shutil.copytree(frd["feedback"], d)  # the batch resumes: only the report is new
    argv = ["run", str(p), "--starts", "2", "--jobs", "1", "--out", str(d), "-q"]
    assert main(argv) == 0
    doc = _doc(d)
    ev = doc["full_model"]["evaluation"]
    assert doc["batch"]["resumed"] == 2
    assert ev["stable"] is None and ev["meaningful"] is False
    assert any("small-gain closure" in r and "ROM's loop gain" in r for r in ev["reasons"])
    assert ev["h2_closed"]["z1"] is not None  # computed, flagged
    warn = " ".join(doc["warnings"])
    assert "short.npz" in warn and "holds" in warn and "misses part of the ROM band" in warn
    assert "undetermined" in warn
    err = capsys.readouterr().err  # printed even with -q
    assert err.count("mackopt: warning: ") == len(doc["warnings"]) >= 3
    text = (d / "report.md").read_text()
    assert "**Warnings:**" in text and "| undetermined |" in text


def test_unstable_loop_gets_no_closed_loop_values(frd, tmp_path):
    """-g/(s + 1) destabilizes the GL loop for g = 1 and 3 (closed-loop eigenvalues): the
    same verdict from the data, and write_report gives no closed-loop values of the full
    model (null) nor its closed-loop curves."""
    p = frd["base"] / "gl_feedback.toml"
    pf = load_problem_file(p)
    fm = load_full_model(pf.full_model)
    G = loop_plant(pf.problem.plant)
    for gain in (0.3, 1.0, 3.0):
        K = control.ss([[-1.0]], [[1.0]], [[-gain]], [[0.0]])
        ref = evaluate_controller(frd["small"], K, "feedback", y="y_fb", z=["z1"])
        d, _ = frequency_data_evaluation(fm, K, ["z1"], G)
        assert d["stable"] is ref.stable, gain
        if not ref.stable:
            assert d["h2_closed"]["z1"] is None and d["hinf_S"] is None
            assert d["table2"]["closed"] is None and d["table2"]["open"] == pytest.approx(1)
    c = {"A": [[-1.0]], "B": [[1.0]], "C": [[-3.0]], "D": [[0.0]]}
    rec = {"start": 0, "controller": c, "objective": None, "verified": False}
    batch = SimpleNamespace(best_verified=None, best_unverified=rec, summary={"starts": 1})
    doc = write_report(pf, batch, tmp_path, lqg=False)
    e = doc["full_model"]["evaluation"]
    assert e["verdict"] == "UNSTABLE" and e["h2_closed"] == {"z1": None}
    assert doc["full_model"]["profile"]["structured"] is None
    assert "nyquist_full.png" in doc["figures"]
    assert "closed loop UNSTABLE: no closed-loop values" in (tmp_path / "report.md").read_text()


def test_compare_frequency_data_results(frd, tmp_path, capsys):
    a, b = frd["feedback"] / "result.json", frd["feedforward"] / "result.json"
    assert main(["compare", str(a), str(b), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    rows = [ln for ln in out.splitlines() if ln.startswith("| feed")]
    assert len(rows) == 4 and all("frequency-data: stable" in r for r in rows), out
    other = json.loads(a.read_text())  # the same result on another ROM set's sensors
    other["family"]["sensors"], other["problem"] = ["z2"], "other"
    other["family"]["set_sensors"] = ["z2"]
    (tmp_path / "other.json").write_text(json.dumps(other))
    assert main(["compare", str(a), str(tmp_path / "other.json")]) == 2
    err = capsys.readouterr().err
    assert "cannot be compared" in err and "'other'" in err and "sensors ['z2']" in err


def test_bad_frequency_data(frd, tmp_path):
    """Errors name the file, the key and the problem."""
    r = load_responses(frd["base"] / "fine.npz")
    sx = dict(zip(r["sensor_names"], r["sensor_x"], strict=True))

    def data(name, outputs=None, sensor_x=None, rows=None):
        rows = list(range(len(r["outputs"]))) if rows is None else rows
        outs = [r["outputs"][i] for i in rows] if outputs is None else outputs
        save_responses(
            tmp_path / name,
            r["omegas"],
            r["T"][:, rows],
            outs,
            r["inputs"],
            r["probe_x"],
            sx if sensor_x is None else sensor_x,
        )

    def load(setup, table):
        return load_problem_file(_problem(tmp_path, setup, table))

    fd = 'kind = "frequency-data"\n'
    with pytest.raises(
        ProblemError,
        match=r"\[full_model\]\.path: responses file .*nope\.npz"
        r" does not exist",
    ):
        load("feedback", fd + 'path = "nope.npz"')
    with pytest.raises(ProblemError, match=r"\[full_model\]\.path: required"):
        load("feedback", fd)
    (tmp_path / "text.npz").write_text("not an npz")
    with pytest.raises(ProblemError, match=r"\.path: cannot load .*text\.npz: not a responses"):
        load("feedback", fd + 'path = "text.npz"')
    with pytest.raises(ProblemError, match=r"\[full_model\]\.n: only used with kind = 'ginz"):
        load("feedback", fd + 'path = "fine.npz"\nn = 60')
    with pytest.raises(ProblemError, match=r"\[full_model\]\.path: only used with kind = 'fre"):
        load("feedback", 'kind = "ginzburg-landau"\npath = "fine.npz"')
    # wrong set-up: no y_fb for feedback (y_ff only is fine for feedforward)
    keep = [i for i, o in enumerate(r["outputs"]) if o != "y_fb"]
    data("no_yfb.npz", rows=keep)
    with pytest.raises(
        ProblemError,
        match=r"no_yfb\.npz has no measurement 'y_fb' for the "
        r"feedback set-up \(outputs: y_ff, z1 and probes\)",
    ):
        load("feedback", fd + 'path = "no_yfb.npz"')
    assert load("feedforward", fd + 'path = "no_yfb.npz"').full_model.setup == "feedforward"
    # the ROM set's sensor is missing, or elsewhere
    outs = [("z9" if o == "z1" else o) for o in r["outputs"]]
    data("no_z1.npz", outputs=outs, sensor_x={**sx, "z9": sx.pop("z1")})
    sx = dict(zip(r["sensor_names"], r["sensor_x"], strict=True))
    with pytest.raises(
        ProblemError,
        match=r"performance sensors \['z9'\] \(and 15 probes\); "
        r"the ROM set's \['z1'\] are not among them",
    ):
        load("feedback", fd + 'path = "no_z1.npz"')
    data("moved.npz", sensor_x={**sx, "z1": 5.0})
    with pytest.raises(
        ProblemError,
        match=r"sensor 'z1' is at x = 8\.24621 in the ROM set but "
        r"at x = 5 in .*moved\.npz",
    ):
        load("feedback", fd + 'path = "moved.npz"')


def test_rom_set_with_six_sensors_and_data_with_three(tmp_path):
    """problems/synthetic_fb6z.toml (z1..z6) against data holding z1..z3 only."""
    text = (PROBLEMS / "synthetic_fb6z.toml").read_text()
    text = text.replace('romset = "../models/', f'romset = "{MODELS.as_posix()}/')
    om = np.linspace(0.0, 1.0, 11)
    outs = ["y_fb", "z1", "z2", "z3"]
    save_responses(tmp_path / "three.npz", om, np.ones((11, 4, 2)), outs, ["w", "u"])
    p = tmp_path / "fb6.toml"
    p.write_text(text + '\n[full_model]\nkind = "frequency-data"\npath = "three.npz"\n')
    with pytest.raises(
        ProblemError,
        match=r"fb6\.toml: \[full_model\]\.path: .*three\.npz has "
        r"the performance sensors \['z1', 'z2', 'z3'\]; the ROM set's "
        r"\['z4', 'z5', 'z6'\] are not among them",
    ):
        load_problem_file(p)


def _mutate(doc, rng):
    """One seeded damage of a result document: an entry deleted, or replaced by a value
    of another type (string, number, list, None, table), at a random depth."""
    node, path = doc, []
    while isinstance(node, (dict, list)) and node and (not path or rng.random() < 0.6):
        key = rng.choice(list(node)) if isinstance(node, dict) else int(rng.integers(len(node)))
        parent, node = node, node[key]
        path.append(key)
    if not path:
        return doc
    pick = int(rng.integers(6))
    if pick == 0 and isinstance(parent, dict):
        del parent[path[-1]]
    else:
        parent[path[-1]] = ["x", 1.5, [1, "a"], None, {"k": 1}, True][pick]
    return doc


def test_fuzz_result_files_for_compare(frd, tmp_path, capsys):
    """120 seeded damages of a real result.json: `mackopt compare` either compares (rc 0)
    or gives one error line naming the file (rc 2); never a traceback."""
    a = frd["feedback"] / "result.json"
    base = a.read_text()
    codes = []
    for seed in range(120):
        rng = np.random.default_rng(seed)
        doc = json.loads(base)
        for _ in range(int(rng.integers(1, 4))):
            doc = _mutate(doc, rng)
        bad = tmp_path / f"bad{seed}.json"
        bad.write_text(json.dumps(doc))
        rc = main(["compare", str(a), str(bad), "--out", str(tmp_path / "cmp")])
        err = capsys.readouterr().err.strip()
        assert rc in (0, 2), (seed, err)
        if rc == 2:
            assert len(err.splitlines()) == 1 and str(bad) in err, (seed, err)
        codes.append(rc)
    assert codes.count(2) >= 30 and codes.count(0) >= 10, codes
