"""``mackopt lst`` and ``mackopt lst-map`` (in-process ``main``): Malik case 6 from the
command line (docs/references.md, "Local spatial stability (LLST)"), JSON output, the
second-viscosity notations
(``--lambda-mu`` in Mack's, ``--bulk-viscosity`` standard), exit codes for bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mackopt.cli import main

MALIK = 0.2534048 - 0.0024921j
TUMIN = 0.2534420 - 0.0027738j
CASE6 = [
    "lst",
    "--mach",
    "4.5",
    "--T0",
    "611.11",
    "--Pr",
    "0.70",
    "--sutherland-S",
    "110.33",
    "--R",
    "1500",
    "--omega",
    "0.23",
    "--lambda-mu",
    "mack",
]


def test_lst_json_targeted_meets_malik(capsys):
    assert main([*CASE6, "--guess", "0.25-0.002j", "--N", "120", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    (m,) = doc["modes"]
    assert abs(m["alpha_r"] - MALIK.real) < 5e-5 and abs(m["alpha_i"] - MALIK.imag) < 5e-5
    assert m["mode"] == "second" and m["converged_in_N"] is True
    assert m["c"] == pytest.approx(0.9076, abs=1e-3)
    assert doc["input"]["Te"] == pytest.approx(121.01, abs=0.01)
    visc = doc["bulk_viscosity"]
    assert visc["name"] == "mack" and visc["lambda_over_mu"] == pytest.approx(2 / 15)
    assert visc["mu_b_over_mu"] == pytest.approx(0.8) and visc["mack_ratio"] == pytest.approx(1.2)


def _alpha(capsys, args):
    assert main([*args, "--guess", "0.25-0.002j", "--N", "80", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    return complex(doc["modes"][0]["alpha_r"], doc["modes"][0]["alpha_i"]), doc["bulk_viscosity"]


def test_lambda_mu_is_macks_notation_and_bulk_viscosity_is_standard(capsys):
    """``--lambda-mu 1.2`` is Malik's setting (Mack's notation, Stokes = 0), the same as
    ``--lambda-mu mack`` and ``--bulk-viscosity 0.8``; ``--lambda-mu 0``, ``stokes``,
    ``--bulk-viscosity 0`` and no option are Stokes (Tumin 2007's value on case 6)."""
    base = [a for a in CASE6 if a not in ("--lambda-mu", "mack")]
    mack = [
        _alpha(capsys, [*base, *opt])
        for opt in (
            ["--lambda-mu", "1.2"],
            ["--lambda-mu", "mack"],
            ["--bulk-viscosity", "0.8"],
            ["--bulk-viscosity", "mack"],
        )
    ]
    for a, visc in mack:
        assert abs(a - mack[0][0]) < 1e-10
        assert abs(a.real - MALIK.real) < 5e-5 and abs(a.imag - MALIK.imag) < 5e-5
        assert visc["name"] == "mack" and visc["mu_b_over_mu"] == pytest.approx(0.8)
    assert mack[0][1]["given_as"].startswith("--lambda-mu 1.2 (Mack's notation")
    stokes_opts = ([], ["--lambda-mu", "0"], ["--lambda-mu", "stokes"], ["--bulk-viscosity", "0"])
    stokes = [_alpha(capsys, [*base, *opt]) for opt in stokes_opts]
    for a, visc in stokes:
        assert abs(a - stokes[0][0]) < 1e-10
        assert (
            abs(a - TUMIN) < 5e-5
        )  # Stokes: Tumin (2007), docs/references.md, "Local spatial stability (LLST)"
        assert visc["name"] == "stokes" and visc["lambda_over_mu"] == pytest.approx(-2 / 3)
        assert visc["mack_ratio"] == pytest.approx(0.0, abs=1e-12)
        assert visc["mu_b_over_mu"] == pytest.approx(0.0, abs=1e-12)
    assert stokes[0][1]["given_as"] == "default (Stokes)"
    # a custom value is reported in all three notations
    a, visc = _alpha(capsys, [*base, "--bulk-viscosity", "2"])
    assert visc["name"] == "custom" and visc["lambda_over_mu"] == pytest.approx(4 / 3)
    assert visc["mack_ratio"] == pytest.approx(3.0)


def test_lambda_mu_help_and_bad_values(capsys):
    with pytest.raises(SystemExit):
        main(["lst", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "MACK'S NOTATION" in text and "Malik's setting is 1.2" in text
    assert "lambda/mu = 2 (X - 1)/3" in text and "--bulk-viscosity" in text
    base = [a for a in CASE6 if a not in ("--lambda-mu", "mack")]
    # -2/3 is Stokes only in the standard notation: in Mack's it is a negative bulk viscosity
    assert main([*base, "--lambda-mu", "-0.6667"]) == 2
    err = capsys.readouterr().err
    assert "negative bulk viscosity" in err and "Mack's notation" in err
    assert main([*base, "--bulk-viscosity", "-0.1"]) == 2
    assert "negative bulk viscosity" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:  # the two notations are mutually exclusive
        main([*base, "--lambda-mu", "1.2", "--bulk-viscosity", "0.8"])
    assert exc.value.code == 2


def test_lst_text_full_spectrum_lists_second_mode(capsys):
    assert main([*CASE6, "--N", "80"]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("second"))
    ar, ai = float(line.split()[1]), float(line.split()[2])
    assert abs(ar - MALIK.real) < 5e-5 and abs(ai - MALIK.imag) < 5e-5


@pytest.mark.parametrize(
    "change, word",
    [
        (("--mach", "0"), "Mach"),
        (("--mach", "-1"), "Mach"),
        (("--N", "5"), "N must"),
        (("--R", "10"), "too small"),
        (("--guess", "2+1j"), "no mode near"),
    ],
)
def test_lst_bad_input_exit_2(capsys, change, word):
    args = list(CASE6)
    if change[0] in args:
        args[args.index(change[0]) + 1] = change[1]
    else:
        args += list(change)
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("mackopt: error:") and word in err


def test_lst_negative_temperature_exit_2(capsys):
    args = list(CASE6)
    i = args.index("--T0")
    args[i : i + 2] = ["--Te", "-50"]
    assert main(args) == 2
    assert "temperature" in capsys.readouterr().err


def test_lst_map_writes_outputs(tmp_path, capsys):
    out = tmp_path / "m"
    rc = main(
        [
            "lst-map",
            "--case",
            "paper",
            "--out",
            str(out),
            "--n-x",
            "6",
            "--n-F",
            "8",
            "--N",
            "48",
            "--jobs",
            "1",
            "--json",
        ]
    )
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    for name in doc["files"]:
        assert (out / name).stat().st_size > 1000
    data = json.loads((out / "lst_map.json").read_text())
    assert len(data["F"]) == 8 and len(data["x_delta0"]) == 6
    assert doc["max_envelope_N"] > 0
    assert doc["bulk_viscosity"]["name"] == "stokes" and doc["wall_disturbance"] == "adiabatic"
    assert doc["branch_jumps"]["unresolved"] == 0
    assert 0.05 <= doc["F_max_N_at_end"] <= 0.5 and 0.05 <= doc["F_max_N_at_x867"] <= 0.5
    assert data["meta"]["bulk_viscosity"]["mu_b_over_mu"] == pytest.approx(0.0, abs=1e-12)


def test_lst_map_on_a_base_flow_file(tmp_path, capsys):
    """``--base-flow DIR``: the map on the stations of DIR/base.npz (here the similarity
    state of the coarse mesh, written as 'mackopt flow base' writes it: the envelope must
    then be the similarity map's), and a base flow of another case is refused by name."""
    from mackopt.flow.ns.mesh import Mesh, mesh_profile
    from mackopt.flow.ns.operator import NSOperator

    op = NSOperator(Mesh.build(mesh_profile("coarse")))
    bdir = tmp_path / "base"
    bdir.mkdir()
    np.savez(
        bdir / "base.npz",
        z=op.initial_guess(),
        Q=op.q_sim,
        profile="coarse",
        case="paper",
        flow_case="paper",
    )
    common = ["--case", "paper", "--n-x", "6", "--n-F", "8", "--N", "48", "--jobs", "1", "--json"]
    assert main(["lst-map", "--out", str(tmp_path / "a"), "--base-flow", str(bdir), *common]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["base_flow"]["stations"] == int(np.sum((op.mesh.x > 0) & (op.mesh.x <= 1910.2)))
    assert main(["lst-map", "--out", str(tmp_path / "b"), *common]) == 0
    ref = json.loads(capsys.readouterr().out)
    assert ref["base_flow"] == "similarity"
    assert doc["max_envelope_N"] == pytest.approx(ref["max_envelope_N"], rel=0.05)
    np.savez(
        bdir / "base.npz", z=op.initial_guess(), profile="coarse", case="paper", flow_case="other"
    )
    assert main(["lst-map", "--out", str(tmp_path / "c"), "--base-flow", str(bdir), *common]) == 2
    assert "'other'" in capsys.readouterr().err


def test_flow_pse_writes_resumable_results(tmp_path, capsys):
    """``mackopt flow pse`` on DIR/base.npz (the coarse mesh's similarity state, as 'flow
    base' writes it): the PSE per frequency in DIR/pse/pse.json with the LLST beside it,
    a second call skips what is there, a frequency without a second mode at the start is
    recorded as an error (the run goes on), and bad options exit 2."""
    from mackopt.flow.ns.mesh import Mesh, mesh_profile
    from mackopt.flow.ns.operator import NSOperator

    op = NSOperator(Mesh.build(mesh_profile("coarse")))
    out = tmp_path / "f"
    out.mkdir()
    np.savez(
        out / "base.npz",
        z=op.initial_guess(),
        Q=op.q_sim,
        profile="coarse",
        case="paper",
        flow_case="paper",
    )
    args = ["flow", "pse", "--profile", "coarse", "--out", str(out), "--x-range", "1000", "1900"]
    assert main([*args, "--omegas", "0.237,0.2", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    e = doc["frequencies"]["0.237"]
    x = np.array(e["x"])
    assert x[0] >= 1000.0 and x[-1] <= 1900.0 and np.all(np.diff(x) > 0)
    assert np.isclose(np.diff(x)[0], 3 * np.diff(op.mesh.x)[0])
    from mackopt.flow.stability.pse import ns_pse

    ref = ns_pse(op, op.full_state(op.initial_guess()), 0.237, (1000.0, 1900.0))  # the same
    np.testing.assert_allclose(e["growth_rate_p_wall"], ref.growth_rate(), rtol=1e-12)
    # plausibility: the second mode peaks where the LLST's does (measured 5.0e-3 at 1624 on
    # this coarse mesh's derivatives; 5.5e-3 at 1609 on the default mesh, docs/flow-ns.md)
    assert 0.004 < e["max_rate"] < 0.007 and 1400.0 < e["x_max_rate"] < 1800.0
    assert e["N_end"] > 1.0 and len(e["llst_sigma"]) == x.size
    assert "second" in doc["frequencies"]["0.2"]["error"]
    assert (out / "pse" / "pse.png").stat().st_size > 1000
    assert main([*args, "--omegas", "0.237"]) == 0
    assert "skipped" in capsys.readouterr().err
    # records of other software versions are refused (rc 2, one line) unless accepted
    pse = out / "pse" / "pse.json"
    good = json.loads(pse.read_text())
    stale = json.loads(pse.read_text())
    stale["versions"]["scipy"] = "0.1"
    pse.write_text(json.dumps(stale))
    assert main([*args, "--omegas", "0.237"]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if "error" in ln]
    assert len(err) == 1 and "scipy 0.1" in err[0] and "--resume-anyway" in err[0]
    assert main([*args, "--omegas", "0.237", "--resume-anyway"]) == 0
    assert "skipped" in capsys.readouterr().err
    # a damaged entry is computed again (the same numbers); a damaged file is set aside
    bad = json.loads(json.dumps(good))
    bad["frequencies"]["0.237"]["growth_rate_p_wall"] = bad["frequencies"]["0.237"]["x"][:-1]
    pse.write_text(json.dumps(bad))
    assert main([*args, "--omegas", "0.237"]) == 0
    assert "frequency 0.237: 'growth_rate_p_wall' has" in capsys.readouterr().err
    again = json.loads(pse.read_text())["frequencies"]["0.237"]
    assert again["growth_rate_p_wall"] == good["frequencies"]["0.237"]["growth_rate_p_wall"]
    # results of other settings are never overwritten
    assert main([*args[:-2], "1000", "1800", "--omegas", "0.237"]) == 2
    err = capsys.readouterr().err
    assert "other settings (x_range [1000.0, 1900.0]; this run: x_range [1000.0, 1800.0])" in err
    pse.write_text('{"x_range": [1000.0, 19')
    assert main([*args, "--omegas", "0.2"]) == 0
    assert "pse.json.corrupt" in capsys.readouterr().err
    assert (out / "pse" / "pse.json.corrupt").exists()
    # --similarity: the similarity layer itself at the mesh's columns, no base flow read
    sim = tmp_path / "s"
    assert (
        main(
            [
                "flow",
                "pse",
                "--similarity",
                "--profile",
                "coarse",
                "--out",
                str(sim),
                "--x-range",
                "1000",
                "1900",
                "--omegas",
                "0.237",
                "--json",
            ]
        )
        == 0
    )
    es = json.loads(capsys.readouterr().out)["frequencies"]["0.237"]
    from mackopt.flow.case import paper_case
    from mackopt.flow.stability.pse import similarity_pse

    rs = similarity_pse(paper_case(), 0.237, es["x"])
    np.testing.assert_allclose(es["growth_rate_p_wall"], rs.growth_rate(), rtol=1e-12)
    assert not (sim / "base.npz").exists()
    assert main(["flow", "base", "--similarity", "--profile", "coarse", "--out", str(sim)]) == 2
    assert main([*args, "--pse-every", "0"]) == 2
    assert (
        main(["flow", "pse", "--profile", "coarse", "--out", str(out), "--x-range", "1900", "1000"])
        == 2
    )
