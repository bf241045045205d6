"""models/stage_impulse.py: a finished impulse run kept without its restart state."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from mackopt.flow.impulse import load_impulse

MODELS = Path(__file__).resolve().parents[1] / "models"


@pytest.fixture()
def stage_impulse():
    sys.path.insert(0, str(MODELS))
    try:
        import stage_impulse as st
    finally:
        sys.path.pop(0)
    return st


def _run(root: Path, fingerprint: str = "abc", dt: float = 2.0) -> Path:
    d = root / "flow-run" / "impulse"
    d.mkdir(parents=True)
    rng = np.random.default_rng(0)
    np.savez(
        d / "impulse.npz", Y=rng.normal(size=(3, 2, 50)), q_last=rng.normal(size=(2, 1000)),
        dt=dt, t_lu=1.0, t_steps=2.0, outputs=np.array(["y_fb", "z1", "p0"]),
        inputs=np.array(["w", "u"]), probe_x=np.array([100.0]),
        sensor_names=np.array(["y_fb", "z1"]), sensor_x=np.array([885.7, 933.2]),
        case="paper", profile="default", fingerprint=fingerprint, meta="{}",
    )  # fmt: skip
    (d / "impulse.json").write_text(json.dumps({"samples": 50}))
    np.savez(d / "data-feedback.npz", y=np.zeros(3))
    return d.parent


def test_staged_run_reads_as_the_run_without_its_state(tmp_path, stage_impulse):
    run = _run(tmp_path)
    dst = stage_impulse.stage(run, tmp_path / "staging")
    assert dst == tmp_path / "staging" / "flow-run" / "impulse"
    a, b = load_impulse(run / "impulse" / "impulse.npz"), load_impulse(dst / "impulse.npz")
    assert set(a) == set(b)
    for k in a:
        assert np.array_equal(np.asarray(a[k]), np.asarray(b[k])), k
    with np.load(dst / "impulse.npz") as d:
        assert "q_last" not in d.files
    assert (dst / "impulse.json").is_file() and (dst / "data-feedback.npz").is_file()
    assert not (dst / "data-feedforward.npz").exists()
    stage_impulse.stage(run, tmp_path / "staging")  # the same run again: allowed


def test_unfinished_or_other_run_is_refused(tmp_path, stage_impulse):
    run = _run(tmp_path)
    (run / "impulse" / "impulse.npz").unlink()  # a run in progress has only state.npz
    with pytest.raises(SystemExit, match="not a finished"):
        stage_impulse.stage(run, tmp_path / "staging")
    other = _run(tmp_path / "b")
    stage_impulse.stage(other, tmp_path / "staging")
    third = _run(tmp_path / "c", fingerprint="xyz")
    with pytest.raises(SystemExit, match="another run"):
        stage_impulse.stage(third, tmp_path / "staging")


STAGING = MODELS / "staging"
STAGED = sorted(p.parent.parent for p in STAGING.glob("*/impulse/impulse.npz"))


@pytest.fixture(scope="module")
def default_unknowns() -> int:
    """Unknowns of the current default profile (32 sponge cells)."""
    from mackopt.flow.mesh import Mesh, mesh_profile
    from mackopt.flow.ns2d import NSOperator

    cfg = mesh_profile("default")
    assert cfg.nx_sponge == 32
    return NSOperator(Mesh.build(cfg)).n


@pytest.mark.skipif(not STAGED, reason="no staged impulse runs")
@pytest.mark.parametrize("run", STAGED, ids=lambda p: p.name)
def test_staged_runs_match_the_shipped_layout(run, default_unknowns):
    """Each staged run (current default) has the shipped data's outputs, inputs, probes
    and sensor positions, so make_mack45.py can replace the shipped files."""
    from mackopt.flow.sweep import load_responses

    imp = load_impulse(run / "impulse" / "impulse.npz")
    meta = json.loads(str(imp["meta"]))  # load_impulse keeps every array but q_last
    ref = load_responses(MODELS / "mack45_responses.npz")
    assert imp["profile"] == "default" and meta["n"] == default_unknowns
    assert imp["outputs"] == ref["outputs"] and imp["inputs"] == ref["inputs"]
    assert np.allclose(imp["probe_x"], ref["probe_x"])
    assert np.allclose(imp["sensor_x"], ref["sensor_x"])
    m = re.fullmatch(r"flow-paper-default-s32(?:-(U|rho)([+-]\d+))?", run.name)
    assert m, run.name
    if m[1]:  # an off-design run: its flow case's label, e.g. "paper[U-5%]"
        assert imp["case"] == f"paper[{m[1]}{int(m[2]):+d}%]"
    else:
        assert imp["case"] == "paper" and imp["dt"] == 2.0


def test_staged_nominal_run_agrees_with_direct_solves():
    """Issue 5's two paths on the current default: the transform of the staged nominal run
    against direct sparse LU solves at 20 frequencies (`mackopt flow responses --profile
    default --f-range 0.02 0.4 20 --probes 60`, staged beside it), with the bounds of the
    shipped data's test: within 2e-4 of each channel's peak at the sensors and 1e-3 at the
    probes, and pointwise within 1 % at the sensors in the amplified band F in [0.2, 0.3]."""
    from mackopt.flow.impulse import frequency_responses
    from mackopt.flow.sweep import load_responses

    run = STAGING / "flow-paper-default-s32" / "impulse" / "impulse.npz"
    direct = STAGING / "flow-paper-default-s32-direct-responses.npz"
    if not (run.is_file() and direct.is_file()):
        pytest.skip("nominal run or its direct solves not staged")
    imp, d = load_impulse(run), load_responses(direct)
    assert d["profile"] == "default" and d["outputs"] == imp["outputs"]
    Ti = frequency_responses(imp, d["omegas"])
    peak = np.abs(frequency_responses(imp, np.linspace(0.01, 0.5, 99))).max(axis=0)
    err = np.abs(Ti - d["T"]) / peak
    sensors = [i for i, o in enumerate(d["outputs"]) if not o.startswith("probe")]
    assert d["omegas"].size == 20
    assert err[:, sensors].max() < 2e-4
    assert err.max() < 1e-3
    band = (d["omegas"] >= 0.2) & (d["omegas"] <= 0.3)
    rel = np.abs(Ti - d["T"])[band][:, sensors] / np.abs(d["T"])[band][:, sensors]
    assert rel.max() < 0.01
