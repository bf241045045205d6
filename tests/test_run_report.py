"""``mackopt run`` (batch -> LQG -> full-model evaluation -> report) and ``mackopt compare``
on the Ginzburg-Landau problems; the numbers of result.json recomputed independently."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import control
import numpy as np
import pytest

from mackopt.analysis.closedloop import (
    evaluate_controller,
    evaluate_frequency_response,
    split_response,
)
from mackopt.analysis.margins import loop_margins
from mackopt.cli import main
from mackopt.flow.models.ginzburg_landau import GinzburgLandau, GLConfig
from mackopt.lti import h2_norm
from mackopt.problems import ProblemError, load_problem_file
from mackopt.synthesis.baselines import h2_problem
from mackopt.synthesis.verify import verify

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS = ROOT / "problems"
FIGURES = ("sensitivity.png", "h2.png", "controller_bode.png", "noise_psd.png", "noise_along_x.png")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """`mackopt run problems/gl_<setup>.toml --starts 2 --jobs 1` for both set-ups."""
    base = tmp_path_factory.mktemp("run")
    out = {}
    for setup in ("feedforward", "feedback"):
        d = base / setup
        argv = ["run", str(PROBLEMS / f"gl_{setup}.toml"), "--starts", "2", "--jobs", "1"]
        assert main([*argv, "--out", str(d), "-q"]) == 0
        out[setup] = d
    return out


def _doc(d: Path) -> dict:
    return json.loads((d / "result.json").read_text())


def _K(doc: dict) -> control.StateSpace:
    c = doc["controller"]
    return control.ss(c["A"], c["B"], c["C"], c["D"])


@pytest.mark.parametrize("setup", ["feedforward", "feedback"])
def test_run_writes_the_report(runs, setup):
    d = runs[setup]
    figs = (*FIGURES, "nyquist.png")  # feedforward: the true loop on the full model
    for name in ("report.md", "result.json", "batch.json", "summary.json", *figs):
        assert (d / name).is_file(), name
    for name in figs:
        assert (d / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = (d / "report.md").read_text()
    head = text.split("\n## ")[0]  # the report opens with its figures
    assert all(f"]({name})" in head for name in figs)
    assert "Table 2" in text and "LQG" in text and "```text" in text
    doc = _doc(d)
    assert doc["format"] == "mackopt-result/1" and doc["setup"] == setup
    assert doc["verified"] is True and doc["batch"]["starts"] == 2
    assert doc["family"]["sensors"] == ["z1"] and sorted(doc["figures"]) == sorted(figs)
    assert doc["full_model"]["states"] == 440 and len(doc["full_model"]["profile"]["x"]) == 49
    assert (doc["margins"] is None) == (setup == "feedforward")
    assert doc["full_model"]["margins"]["closed_loop_stable"] is True
    print(f"{setup}: timings {doc['timings']}")


@pytest.mark.parametrize("setup", ["feedforward", "feedback"])
def test_result_numbers_recomputed(runs, setup):
    """result.json against closedloop/margins/verify on the controller it holds."""
    doc = _doc(runs[setup])
    K = _K(doc)
    pf = load_problem_file(PROBLEMS / f"gl_{setup}.toml")
    # ROM: the requirements and the objective
    v = verify(pf.problem, K)
    assert v.verified
    for r in doc["requirements"]:
        assert r["value"] == pytest.approx(v.norms[r["name"]], rel=1e-6)
    assert doc["objective"] == pytest.approx(h2_norm(pf.problem.plant.closed_loop_channel(K, "z1")))
    # full model: a fresh GL model from the stored config
    cfg = dict(doc["full_model"]["config"])
    cfg["x_z"], cfg["sensors"] = tuple(cfg["x_z"]), tuple(cfg["sensors"])
    ev = evaluate_controller(GinzburgLandau(GLConfig(**cfg)).state_space(), K, setup)
    full = doc["full_model"]["evaluation"]
    assert ev.stable and full["stable"]
    assert full["h2_ratio"]["z1"] == pytest.approx(ev.h2_ratio["z1"], rel=1e-8)
    assert full["hinf_KS"] == pytest.approx(ev.hinf_KS, rel=1e-6)
    assert full["h2_ratio"]["z1"] < 0.5
    if setup == "feedback":  # the full model's true loop: modulus margin = 1/||S||inf
        mm = float(doc["full_model"]["margins"]["modulus_margin"])
        assert mm == pytest.approx(1 / ev.hinf_S, rel=1e-6)
    # the profile along x brackets the sensor and agrees with it in size
    prof = doc["full_model"]["profile"]
    xz = cfg["x_z"][0]
    i = int(np.searchsorted(prof["x"], xz))
    lo, hi = sorted([prof["open"][i - 1], prof["open"][i]])
    assert 0.8 * lo < ev.h2_open["z1"] < 1.25 * hi
    # LQG: the Riccati optimum of the channels Zall and KS
    lqg = doc["lqg"]
    plant = pf.problem.plant
    KL = _K(lqg)
    plant.add_channel("LQG", ["w", "n"], ["z1", "u"])
    J_opt = h2_problem(plant, ["Zall", "KS"]).optimal_norm()
    assert h2_norm(plant.closed_loop_channel(KL, "LQG")) == pytest.approx(J_opt, rel=1e-6)
    assert lqg["rom"]["h2_closed"]["z1"] == pytest.approx(
        h2_norm(plant.closed_loop_channel(KL, "z1")), rel=1e-8
    )
    if setup == "feedback":  # margins of L = -Tyu K with the ROM set's own Tyu
        m = loop_margins(pf.romset.models["Tyu"], K)
        for key in ("gain_margin_db", "phase_margin", "modulus_margin", "delay_margin"):
            assert float(doc["margins"][key]) == pytest.approx(m[key], rel=1e-6), key
        assert doc["margins"]["modulus_margin"] == pytest.approx(1 / v.norms["WS_S"] / 2, 1e-6)


def test_compare_feedback_and_feedforward(runs, tmp_path, capsys):
    a, b = runs["feedback"] / "result.json", runs["feedforward"] / "result.json"
    assert main(["compare", str(a), str(b), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    rows = [ln for ln in out.splitlines() if ln.startswith("| feed")]
    assert len(rows) == 4, out  # structured and LQG of each run
    assert (tmp_path / "compare.md").is_file()
    assert (tmp_path / "compare_h2.png").read_bytes()[:4] == b"\x89PNG"


def test_compare_rejects_another_problem(runs, tmp_path, capsys):
    """A result of problems/minimal.toml (an LFT plant, no sensors) next to a GL result."""
    for name in ("minimal.toml", "minimal_plant.npz"):
        shutil.copy(PROBLEMS / name, tmp_path / name)
    other = tmp_path / "minimal_out"
    argv = ["run", str(tmp_path / "minimal.toml"), "--starts", "1", "--jobs", "1", "-q"]
    assert main([*argv, "--out", str(other)]) == 0
    gl = runs["feedback"] / "result.json"
    assert main(["compare", str(gl), str(other / "result.json")]) == 2
    err = capsys.readouterr().err
    assert "cannot be compared" in err and "minimal" in err and "gl_feedback" in err
    assert main(["compare", str(gl), str(runs["feedback"] / "summary.json")]) == 2
    assert "not a result of `mackopt run`" in capsys.readouterr().err


@pytest.mark.parametrize("setup", ["feedforward", "feedback"])
def test_sensor_noise_on_the_state_space(runs, setup):
    """[robustness] sensor_noise = 0.5, noise_band = 4 of the GL problems: result.json's
    full-model numbers (exact band integrals, frequency-limited Gramians) against the
    trapezoid rule on 2001 frequencies in [0, 4] of the 440-state model's response (Schur
    form, backward stable) closed by the frequency-data algebra: the uncontrolled r.m.s. of
    y, the noise r.m.s. (0.5 of it), u and z1 from w and from the noise; nominal values <= the
    full-band H2 norms; the noise section of report.md."""
    doc = _doc(runs[setup])
    nd = doc["robustness"]["sensor_noise"]
    assert nd["band"] == 4.0 and nd["band_source"] == "[robustness].noise_band"
    assert nd["reference"] == "full model"
    pf = load_problem_file(PROBLEMS / f"gl_{setup}.toml")
    g = GinzburgLandau(pf.full_model.config)
    om = np.linspace(0.0, 4.0, 2001)
    Tzw, Tzu, Tyw, Tyu = split_response(g.frequency_response(om, "schur"))
    trap = lambda p: np.trapezoid(p, om) / np.pi  # noqa: E731
    y0 = np.sqrt(trap(np.abs(Tyw[:, 0, 0]) ** 2))
    assert nd["y_open_rms"] == pytest.approx(y0, rel=1e-5)
    sigma = nd["noise_rms"]
    assert sigma == pytest.approx(0.5 * y0, rel=1e-5)
    phi = np.pi * sigma**2 / 4.0
    for label, c in (("structured", doc["controller"]), ("lqg", doc["lqg"]["controller"])):
        e = nd["controllers"][label]["full"]
        fr = evaluate_frequency_response(om, Tzw, Tzu, Tyw, Tyu, _K({"controller": c}), setup)
        ks2 = np.abs(fr.KS[:, 0, 0]) ** 2
        ref = {
            "u_rms_noise": np.sqrt(phi * trap(ks2)),
            "u_rms": np.sqrt(trap(ks2 * np.abs(Tyw[:, 0, 0]) ** 2)),
            "z_noise": np.sqrt(phi * trap(np.abs(Tzu[:, 0, 0]) ** 2 * ks2)),
            "z": np.sqrt(trap(np.abs(fr.T_closed[:, 0, 0]) ** 2)),
        }
        rel = {k: abs(e[k] / ref[k] - 1) for k in ("u_rms_noise", "u_rms")}
        rel["z"] = abs(e["z_rms"]["z1"] / ref["z"] - 1)
        print(f"{setup} {label}: relative to the trapezoid rule", rel)
        assert e["stable"] is True
        assert e["u_rms_noise"] == pytest.approx(ref["u_rms_noise"], rel=1e-5)
        assert e["u_rms"] == pytest.approx(ref["u_rms"], rel=1e-5)
        assert e["z_rms_noise"]["z1"] == pytest.approx(ref["z_noise"], rel=1e-5)
        assert e["z_rms"]["z1"] == pytest.approx(ref["z"], rel=1e-5)
        full = doc["full_model"]["evaluation"] if label == "structured" else doc["lqg"]["full"]
        assert e["z_rms"]["z1"] <= full["h2_closed"]["z1"]  # the band is part of the integral
        assert e["z_rms_noisy"]["z1"] > e["z_rms"]["z1"]
        prof = nd["profile"]
        assert prof["x"] == doc["full_model"]["profile"]["x"]
        assert np.all(np.array(prof[f"{label}_noisy"]) >= np.array(prof[label]))
        print(
            f"{setup} {label}: u r.m.s. {e['u_rms']:.4g} -> {e['u_rms_noisy']:.4g} with noise "
            f"(sigma {sigma:.4g}); z1 {e['z_rms']['z1']:.4g} -> {e['z_rms_noisy']['z1']:.4g}"
        )
    text = (runs[setup] / "report.md").read_text()
    assert "## Noisy estimation sensor" in text and "| LQG | full (ginzburg-landau) |" in text


def test_run_resumes_without_lqg_and_full_model(runs, tmp_path, capsys):
    d = tmp_path / "ff"
    shutil.copytree(runs["feedforward"], d)
    argv = ["run", str(PROBLEMS / "gl_feedforward.toml"), "--starts", "2", "--jobs", "1"]
    assert main([*argv, "--out", str(d), "--no-lqg", "--no-full-model", "--json"]) == 0
    cap = capsys.readouterr()
    assert "resuming" in cap.err
    doc = _doc(d)
    assert doc["batch"]["resumed"] == 2 and doc["lqg"] is None and doc["full_model"] is None
    assert json.loads(cap.out)["objective"] == doc["objective"]  # one JSON object on stdout
    assert "nyquist.png" not in doc["figures"]  # feedforward without the full model: no loop


def _variant(tmp_path: Path, setup: str, old: str, new: str) -> Path:
    text = (PROBLEMS / f"gl_{setup}.toml").read_text()
    text = text.replace('romset = "../models/', f'romset = "{(ROOT / "models").as_posix()}/')
    assert old in text
    path = tmp_path / f"gl_{setup}.toml"
    path.write_text(text.replace(old, new))
    return path


def test_bad_problem_inputs(tmp_path, capsys):
    # a ROM set that lacks a sensor the problem asks for
    p = _variant(tmp_path, "feedback", 'setup = "feedback"', 'setup = "feedback"\nsensors = ["z2"]')
    assert main(["run", str(p), "--starts", "1", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "[plant].sensors: unknown sensor 'z2'" in err and "the ROM set has z1" in err
    p = _variant(tmp_path, "feedback", 'channel = "z1"', 'channel = "z3"')
    with pytest.raises(ProblemError, match=r"\[\[requirement\]\]\[0\]\.channel.*'z3'"):
        load_problem_file(p)
    # a full model that does not match the ROM set
    tail = '[full_model]\nkind = "ginzburg-landau"'
    for extra, match in (
        ('\nsensors = ["a"]', r"\[full_model\]\.sensors.*\['z1'\] are not among"),
        ('\nsetup = "feedforward"', r"\[full_model\]\.setup: is 'feedforward'"),
        ("\nx_y = -5.0", r"\[full_model\]: invalid Ginzburg-Landau model.*downstream"),
        ("\nx_yy = 0.3", r"\[full_model\]\.x_yy: unknown key \(did you mean 'x_y'\?\)"),
    ):
        p = _variant(tmp_path, "feedback", tail, tail + extra)
        with pytest.raises(ProblemError, match=match):
            load_problem_file(p)
    p = _variant(tmp_path, "feedback", tail, '[full_model]\nkind = "frequency-data"')
    with pytest.raises(ProblemError, match=r"\[full_model\]\.path: required for kind"):
        load_problem_file(p)  # the frequency-data errors: tests/test_run_frd.py


def test_compare_designs_on_subsets_of_one_rom_set(tmp_path, capsys):
    """Designs on different sensor subsets of one ROM set (the paper's Fb1z and Fb3z on the
    synthetic six-sensor set) are of one family: compare lines them up on the union of
    their sensors, '-' where a design has no such sensor."""
    text = (PROBLEMS / "synthetic_fb6z.toml").read_text()
    text = text.replace('romset = "../models/', f'romset = "{(ROOT / "models").as_posix()}/')
    head, _, rest = text.partition("[[requirement]]")
    tail = rest[rest.index('name = "WS_S"') :]
    outs = {}
    for tag, zs in (("fb1z", ["z6"]), ("fb3z", ["z1", "z4", "z6"])):
        reqs = "".join(f'[[requirement]]\nkind = "h2"\nchannel = "{z}"\n' for z in zs)
        plant = head.replace('setup = "feedback"', f'setup = "feedback"\nsensors = {zs!r}')
        path = tmp_path / f"{tag}.toml"
        path.write_text(
            plant.replace('"synthetic_fb6z"', f'"s_{tag}"') + reqs + "\n[[requirement]]\n" + tail
        )
        outs[tag] = tmp_path / tag
        argv = ["run", str(path), "--starts", "1", "--jobs", "1", "-q", "--out", str(outs[tag])]
        assert main(argv) == 0
        fam = _doc(outs[tag])["family"]
        assert fam["sensors"] == zs and fam["set_sensors"] == [f"z{i}" for i in range(1, 7)]
    a, b = (str(outs[t] / "result.json") for t in ("fb1z", "fb3z"))
    assert main(["compare", a, b]) == 0
    out = capsys.readouterr().out
    head_line = next(ln for ln in out.splitlines() if ln.startswith("| result"))
    assert [c.strip() for c in head_line.split("|")][6:9] == [
        "H2 ratio z1 (ROM / full)",
        "H2 ratio z4 (ROM / full)",
        "H2 ratio z6 (ROM / full)",
    ]
    row1 = next(ln for ln in out.splitlines() if ln.startswith("| fb1z | structured"))
    cells = [c.strip() for c in row1.split("|")]
    assert cells[6] == cells[7] == "-" and cells[8] != "-"
