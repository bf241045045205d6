"""models/stage_impulse.py: a finished impulse run kept without its restart state."""

from __future__ import annotations

import json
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
