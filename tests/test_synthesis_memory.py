"""The memory estimate of a synthesis problem (mackopt.synthesis.memory): the channel sizes
it counts against the eliminated-Gramian formulation's own reduction, the estimate against
the measured resident memory of a solver, and the batch refused up front when its workers
would not fit."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from test_multistart import make_problem

from mackopt.errors import BatchError
from mackopt.synthesis import memory
from mackopt.synthesis.multistart import run_batch
from mackopt.synthesis.nlp import SynthesisSolver
from mackopt.synthesis.plant import romset_plant
from mackopt.synthesis.requirements import Requirement, SynthesisProblem
from mackopt.synthesis.structures import ControllerStructure
from mackopt.synthesis.testcases import synthetic_noise_amplifier

ROOT = Path(__file__).resolve().parents[1]


def test_channel_states_are_the_eliminated_formulations_reduction():
    """On a ROM set (block-structured: each sensor's channel couples few of the states), the
    states counted for each h2 requirement are those the eliminated-Gramian formulation
    keeps after its structural reduction of the symbolic closed loop, for a full and a
    sparse (tridiagonal) controller; the hinf channels are counted the same way."""
    rs = synthetic_noise_amplifier(n_sensors=3, setup="feedback", orders="small", seed=0)
    plant = romset_plant(rs)
    reqs = [Requirement("h2", s, name=f"h2:{s}") for s in rs.sensors]
    reqs.append(Requirement("hinf", "S", role="constraint", bound=2.0))
    for kind in ("full", "tridiagonal"):
        st = ControllerStructure(kind, order=3, ny=1, nu=1, strictly_proper=True)
        prob = SynthesisProblem(plant, st, reqs)
        got = [memory.channel_states(prob, i) for i in range(len(reqs))]
        solver = SynthesisSolver(prob)
        assert got[:3] == list(solver._elim.sizes)
        assert got[3] <= plant.nx + 3 and all(n < plant.nx for n in got[:3])


_MEASURE = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    from mackopt.synthesis.memory import estimate_bytes
    from mackopt.synthesis.nlp import SynthesisSolver
    from mackopt.synthesis.plant import LFTPlant
    from mackopt.synthesis.requirements import Requirement, SolverOptions, SynthesisProblem
    from mackopt.synthesis.structures import ControllerStructure

    n = int(sys.argv[1])
    rng = np.random.default_rng(0)
    A = rng.normal(size=(n, n)) / np.sqrt(n)
    A -= (np.max(np.linalg.eigvals(A).real) + 0.5) * np.eye(n)
    z = np.zeros((1, 1))
    v = lambda *s: rng.normal(size=s)
    plant = LFTPlant(A, v(n, 1), v(n, 1), v(1, n), v(1, n), z, z, z, z)
    reqs = [Requirement("h2", "P"), Requirement("hinf", "P", role="constraint", bound=100.0)]
    st = ControllerStructure("full", order=2, ny=1, nu=1, strictly_proper=True)
    prob = SynthesisProblem(plant, st, reqs, options=SolverOptions(max_iter=3))
    def status(key):  # kB fields of /proc/self/status
        for line in open("/proc/self/status"):
            if line.startswith(key + ":"):
                return float(line.split()[1]) * 1024.0

    with open("/proc/self/clear_refs", "w") as fh:
        fh.write("5")  # resets the peak (VmHWM) to the current resident memory
    before = status("VmRSS")
    solver = SynthesisSolver(prob)
    solver.solve(solver.initial_point(0, 0))
    after = status("VmHWM")
    print(json.dumps({"estimate": estimate_bytes(prob), "measured": after - before}))
    """
)


@pytest.mark.skipif(
    not Path("/proc/self/clear_refs").exists(), reason="needs Linux's resettable peak memory"
)
def test_estimate_bounds_the_measured_memory_of_a_solver():
    """A 300-state plant with an h2 objective and an hinf constraint on one channel: the
    estimate lies between 0.8 and 3 times the peak growth of the resident memory over the
    build and three IPOPT iterations (the peak reset after the imports; measured 185 MB for
    320 states, estimate 267 MB)."""
    run = subprocess.run(
        [sys.executable, "-c", _MEASURE, "300"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    doc = json.loads(run.stdout.strip().splitlines()[-1])
    ratio = doc["estimate"] / doc["measured"]
    assert 0.8 <= ratio <= 3.0, doc


def test_batch_that_does_not_fit_is_refused_before_any_start(monkeypatch, tmp_path):
    problem = make_problem()
    each = memory.estimate_bytes(problem)
    assert each > memory._PER_REQUIREMENT * len(problem.requirements)
    monkeypatch.setattr(memory, "available_memory", lambda: 2.5 * each)
    with pytest.raises(BatchError, match=r"3 solver process\(es\) .* use jobs = 2 \(--jobs 2\)"):
        run_batch(problem, 4, jobs=3, out_dir=tmp_path / "b", progress=False)
    assert not list((tmp_path / "b").glob("starts/start_*.json"))
    monkeypatch.setattr(memory, "available_memory", lambda: 0.5 * each)
    with pytest.raises(BatchError, match="use a smaller problem"):
        run_batch(problem, 1, jobs=1, progress=False)
    monkeypatch.setattr(memory, "available_memory", lambda: np.inf)
    assert run_batch(problem, 1, jobs=1, progress=False).n_verified == 1
