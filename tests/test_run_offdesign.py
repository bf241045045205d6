"""``mackopt run`` with ``[[robustness.off_design]]``: designs judged on full models at
other flow conditions (the paper's figures 10 and 12), checked against the state-space
evaluation (closed-loop eigenvalues, Lyapunov H2, exact margins by
:func:`~mackopt.analysis.margins.loop_margins`) of the Ginzburg-Landau model whose
parameters (advection speed U, mu0) the off-design data were computed with; the
problem-file errors."""

from __future__ import annotations

import json
from pathlib import Path

import control
import numpy as np
import pytest

from mackopt.analysis.closedloop import evaluate_controller, minimal_model
from mackopt.analysis.margins import loop_margins
from mackopt.cli import main
from mackopt.flow.models.ginzburg_landau import GinzburgLandau, GLConfig
from mackopt.formats.responses import save_responses
from mackopt.problems import ProblemError, load_problem_file

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS, MODELS = ROOT / "problems", ROOT / "models"
PROBE_X = np.linspace(-15.0, 20.0, 15)
OM = np.linspace(0.0, 6.0, 1201)
Y = {"feedback": "y_fb", "feedforward": "y_ff"}
#: off-design GL models (U - 5 % makes the default model globally unstable: mu0 is near
#: the absolute-instability threshold mu_t = U^2 / (4 |1 + c_d i|^2) + ...)
CONDITIONS = {"U+5%": {"U": 2.1}, "mu0-5%": {"mu0": 0.361}}


def _dressed(**changes: float):
    """GL with ``changes`` of its parameters (actuator and disturbance where the default
    has them) and Gaussian sensors y_ff, y_fb, z1 (the default's branch II) and the
    probes."""
    nominal = GinzburgLandau(GLConfig())
    g = GinzburgLandau(GLConfig(**changes))
    pos = {"y_ff": -7.0, "y_fb": 0.0, "z1": nominal.config.x_branch}
    xs = [*pos.values(), *PROBE_X]
    g.C = (np.array([g.gaussian(x) for x in xs]) * g.wq[None]).astype(complex)
    names = [*pos, *(f"probe{k}" for k in range(PROBE_X.size))]
    A, B, C = g.real_matrices()
    sys = control.ss(A, B, C, np.zeros((C.shape[0], 2)), inputs=["w", "u"], outputs=names)
    return g, names, pos, minimal_model(sys)


def _problem(folder: Path, setup: str, off: str) -> Path:
    text = (PROBLEMS / f"gl_{setup}.toml").read_text()
    text = text.replace('romset = "../models/', f'romset = "{MODELS.as_posix()}/')
    head = text.split("[full_model]")[0]
    path = folder / f"gl_{setup}_off.toml"
    path.write_text(
        head + '[full_model]\nkind = "frequency-data"\npath = "nominal.npz"\n\n' + off + "\n"
    )
    return path


OFF = "\n".join(f'[[robustness.off_design]]\nname = "{n}"\npath = "{n}.npz"\n' for n in CONDITIONS)


@pytest.fixture(scope="module")
def off(tmp_path_factory):
    base = tmp_path_factory.mktemp("off")
    out = {"base": base, "models": {}}
    for name, changes in {"nominal": {}, **CONDITIONS}.items():
        g, names, pos, small = _dressed(**changes)
        T = g.frequency_response(OM, "schur")
        save_responses(base / f"{name}.npz", OM, T, names, ["w", "u"], PROBE_X, pos, "gl", name)
        out["models"][name] = small
        out["names"] = names
    for setup in ("feedback", "feedforward"):
        p = _problem(base, setup, OFF)
        d = base / setup
        assert main(["run", str(p), "--starts", "2", "--jobs", "1", "--out", str(d), "-q"]) == 0
        out[setup] = json.loads((d / "result.json").read_text())
        out[setup + "_dir"] = d
    return out


def _K(c: dict) -> control.StateSpace:
    return control.ss(c["A"], c["B"], c["C"], c["D"])


@pytest.mark.parametrize("setup", ["feedback", "feedforward"])
def test_off_design_agrees_with_state_space(off, setup):
    """Per condition and controller: the loop verdict = the closed-loop eigenvalues', the
    Table 2 quantity over the nominal uncontrolled z1 and the amplification (= the H2 ratio
    at z1, the span of one sensor) = Lyapunov within the quadrature error (1e-4); feedback
    margins on the data = the exact crossings of the state-space loop (grid step 0.005;
    the modulus margin within 1e-3, its raw sample minimum an upper bound); the nominal row
    = [full_model]'s."""
    doc = off[setup]
    od = doc["robustness"]["off_design"]
    assert [c["name"] for c in od["conditions"]] == list(CONDITIONS)
    assert od["reference"] == "z1" and od["span"] == ["z1"]
    zs = off["names"][2:]
    nom = evaluate_controller(
        off["models"]["nominal"], _K(doc["controller"]), setup, y=Y[setup], z=zs
    )
    assert od["reference_open"] == pytest.approx(nom.h2_open["z1"], rel=1e-4)
    assert od["nominal"]["controllers"]["K"]["table2"] == pytest.approx(
        doc["full_model"]["evaluation"]["table2"]["closed"], rel=1e-12
    )
    for c in od["conditions"]:
        sys = off["models"][c["name"]]
        assert c["open_ratio_to_nominal"] == pytest.approx(
            evaluate_controller(sys, _K(doc["controller"]), setup, y=Y[setup], z=zs).h2_open["z1"]
            / nom.h2_open["z1"],
            rel=1e-4,
        )
        for lab, part in (("K", doc), ("LQG", doc["lqg"])):
            K = _K(part["controller"])
            ref = evaluate_controller(sys, K, setup, y=Y[setup], z=zs)
            e = c["controllers"][lab]
            assert e["stable"] is bool(ref.stable)
            if not ref.stable:
                continue
            assert e["table2"] == pytest.approx(ref.h2_closed["z1"] / nom.h2_open["z1"], rel=1e-4)
            assert e["amplification"] == pytest.approx(ref.h2_ratio["z1"], rel=1e-4)
            assert e["h2_ratio_end"] == pytest.approx(ref.h2_ratio["z1"], rel=1e-4)
            if setup == "feedforward":
                assert e["margins"] is None
                continue
            iu, iy = 1, list(sys.output_labels).index("y_fb")
            G = control.ss(sys.A, sys.B[:, [iu]], sys.C[[iy], :], 0)
            ex = loop_margins(G, K)
            m = e["margins"]
            assert m["method"] == "samples"
            for key in ("gain_margin", "phase_margin"):
                if np.isfinite(ex[key]):
                    assert m[key] == pytest.approx(ex[key], rel=1e-3), key
                else:
                    assert m[key] == "inf", key
            mm = ex["modulus_margin"]
            assert m["modulus_margin"] == pytest.approx(mm, rel=1e-3)
            assert mm * (1 - 1e-9) <= m["modulus_margin_samples"] <= mm * (1 + 1e-3)
            nm = od["nominal"]["controllers"][lab]["margins"]["modulus_margin"]
            assert m["change_from_nominal"]["modulus_margin"] == pytest.approx(
                m["modulus_margin"] / nm - 1, rel=1e-9
            )
    d = off[setup + "_dir"]
    figs = ["h2_off_design.png"] + (["nyquist_off_design.png"] if setup == "feedback" else [])
    for f in figs:
        assert f in doc["figures"] and (d / f).read_bytes()[:4] == b"\x89PNG"
    text = (d / "report.md").read_text()
    assert "## Off-design conditions" in text and "| U+5% | K |" in text


def test_off_design_changes_the_loop(off):
    """The off-design data are another plant: the feedback loop's margins and the H2 ratio
    move away from nominal by more than the grid's error (the study is not a copy)."""
    od = off["feedback"]["robustness"]["off_design"]
    nominal = od["nominal"]["controllers"]["K"]
    for c in od["conditions"]:
        e = c["controllers"]["K"]
        assert abs(e["margins"]["change_from_nominal"]["modulus_margin"]) > 1e-3
        assert abs(e["amplification"] / nominal["amplification"] - 1) > 1e-3


def test_off_design_bad_input(off, tmp_path):
    """Errors name the key, the condition and the file."""
    base = off["base"]

    def load(text):
        return load_problem_file(_problem(base, "feedback", text))

    one = '[[robustness.off_design]]\nname = "U+5%"\npath = "U+5%.npz"\n'
    pf = load(one)
    assert list(pf.robustness.off_design) == ["U+5%"]
    assert pf.robustness.off_design["U+5%"].path == (base / "U+5%.npz").resolve()
    with pytest.raises(ProblemError, match=r"off_design\[1\]\.name: 'U\+5%' is given twice"):
        load(one + one)
    with pytest.raises(ProblemError, match=r"off_design\[0\]\.name: required"):
        load('[[robustness.off_design]]\npath = "U+5%.npz"\n')
    with pytest.raises(ProblemError, match=r"off_design\[0\]\.path: responses file .*nope"):
        load('[[robustness.off_design]]\nname = "x"\npath = "nope.npz"\n')
    with pytest.raises(ProblemError, match=r"off_design\[0\]\.kind: only 'frequency-data'"):
        load('[[robustness.off_design]]\nname = "x"\nkind = "ginzburg-landau"\npath = "a"\n')
    with pytest.raises(ProblemError, match=r"off_design\[0\]\.speed: unknown key"):
        load('[[robustness.off_design]]\nname = "x"\npath = "U+5%.npz"\nspeed = 1\n')
    with pytest.raises(ProblemError, match=r"\[robustness\]\.off_design: expected an array"):
        load('[robustness]\noff_design = "U+5%.npz"\n')


def test_compare_shows_the_off_design_columns(off, tmp_path, capsys):
    """`mackopt compare` adds one column per condition: Table 2 / amplification of each
    controller, the numbers of result.json."""
    a, b = off["feedback_dir"] / "result.json", off["feedforward_dir"] / "result.json"
    assert main(["compare", str(a), str(b), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    head = next(ln for ln in out.splitlines() if ln.startswith("| result"))
    assert "U+5%: Table 2 / amplification" in head and "mu0-5%: Table 2 / amplification" in head
    rows = [ln for ln in out.splitlines() if ln.startswith("| feed")]
    assert len(rows) == 4
    e = off["feedback"]["robustness"]["off_design"]["conditions"][0]["controllers"]["K"]
    cell = f"{e['table2']:.4g} / {e['amplification']:.4g}"
    assert cell in rows[0], (cell, rows[0])
