"""Multi-start batches with a fake solver: storage, resume, failures, pools, Dask."""

from __future__ import annotations

import json
import re

import control
import numpy as np
import pytest
from _fake_solver import FakeFactory

from mackopt.errors import BatchError
from mackopt.synthesis.multistart import (
    decode_problem,
    encode_problem,
    problem_fingerprint,
    record_path,
    run_batch,
)
from mackopt.synthesis.plant import LFTPlant
from mackopt.synthesis.requirements import Requirement, SynthesisProblem
from mackopt.synthesis.structures import ControllerStructure

SOLUTION_KEYS = ("start", "status", "origin", "theta0", "theta", "objective", "verified")


def make_problem(bound: float = 5.0, name: str = "toy") -> SynthesisProblem:
    """A 2-state plant with a dynamic weight (StateSpace: does not pickle by itself)."""
    plant = LFTPlant(
        A=[[-1.0, 1.0], [0.0, -2.0]],
        B1=[[1.0, 0.0], [0.0, 0.0]],
        B2=[[0.0], [1.0]],
        C1=[[1.0, 0.0], [0.0, 0.0]],
        C2=[[1.0, 0.0]],
        D11=np.zeros((2, 2)),
        D12=[[0.0], [0.2]],
        D21=[[0.0, 0.1]],
        D22=[[0.0]],
    )
    plant.add_channel("Zd", [0], [0])
    reqs = [
        Requirement("h2", "P", left_weight=control.tf([1.0], [1.0, 1.0])),
        Requirement("hinf", "Zd", role="constraint", bound=bound),
    ]
    return SynthesisProblem(plant, ControllerStructure("tridiagonal", 2), reqs, name=name)


def solutions(result) -> list[tuple]:
    return [tuple(json.dumps(r.get(k)) for k in SOLUTION_KEYS) for r in result.records]


@pytest.fixture(scope="module")
def problem() -> SynthesisProblem:
    return make_problem()


def test_problem_pickles_through_encoding(problem):
    back = decode_problem(encode_problem(problem))
    assert problem_fingerprint(back) == problem_fingerprint(problem)
    W = back.requirements[0].left_weight
    assert isinstance(W, control.StateSpace)
    assert np.isclose(complex(W(1j)), 1 / (1 + 1j))


def test_fingerprint_tracks_content_not_name(problem):
    fp = problem_fingerprint(problem)
    assert problem_fingerprint(make_problem(name="other")) == fp
    assert problem_fingerprint(make_problem(bound=4.0)) != fp


def test_records_written_as_each_start_finishes(problem, tmp_path):
    lines: list[str] = []

    def progress(line: str) -> None:
        lines.append(line)
        m = re.match(r"\[\s*(\d+)/5\] start (\d+): ", line)
        assert m, line
        assert record_path(tmp_path, int(m.group(2))).is_file()  # on disk before the log

    res = run_batch(
        problem,
        5,
        seed=3,
        jobs=1,
        out_dir=tmp_path,
        progress=progress,
        solver_factory=FakeFactory(),
    )
    assert len(lines) == 5
    assert re.fullmatch(
        r"\[ ?1/5\] start 0: objective \S+ (NOT )?verified.* \(0\.0 s\); elapsed .+", lines[0]
    )
    assert sorted(p.name for p in (tmp_path / "starts").iterdir()) == [
        f"start_{k:04d}.json" for k in range(5)
    ]
    assert not list(tmp_path.rglob("*.tmp"))
    rec = json.loads(record_path(tmp_path, 2).read_text())
    assert rec["start"] == 2 and rec["status"] == "ok" and rec["origin"] == "random"
    assert set(rec["controller"]) == {"A", "B", "C", "D"}
    assert (tmp_path / "batch.json").is_file() and (tmp_path / "summary.json").is_file()
    s = res.summary
    assert s["starts"] == 5 and s["succeeded"] == 5 and s["wall_time_s"] > 0
    assert res.n_verified == s["verified"] == sum(r["verified"] for r in res.records)


def test_resume_loads_finished_starts(problem, tmp_path):
    f1 = FakeFactory()
    first = run_batch(
        problem, 4, seed=1, jobs=1, out_dir=tmp_path, progress=False, solver_factory=f1
    )
    assert f1.calls == [0, 1, 2, 3]
    f2 = FakeFactory()
    lines: list[str] = []
    second = run_batch(
        problem, 6, seed=1, jobs=1, out_dir=tmp_path, progress=lines.append, solver_factory=f2
    )
    assert f2.calls == [4, 5]
    assert lines[0].startswith("resuming") and "4 of 6" in lines[0]
    assert lines[1].startswith("[5/6] start 4")
    assert solutions(second)[:4] == solutions(first)
    assert second.summary["resumed"] == 4 and second.summary["ran"] == 2
    f3 = FakeFactory()
    third = run_batch(
        problem, 6, seed=1, jobs=1, out_dir=tmp_path, progress=False, solver_factory=f3
    )
    assert f3.calls == [] and solutions(third) == solutions(second)


def test_other_batch_in_same_dir_is_an_error(problem, tmp_path):
    run_batch(
        problem, 2, seed=0, jobs=1, out_dir=tmp_path, progress=False, solver_factory=FakeFactory()
    )
    with pytest.raises(BatchError, match="different batch.*problem"):
        run_batch(
            make_problem(bound=4.0),
            2,
            seed=0,
            jobs=1,
            out_dir=tmp_path,
            progress=False,
            solver_factory=FakeFactory(),
        )
    with pytest.raises(BatchError, match="differs in: seed"):
        run_batch(
            problem,
            2,
            seed=1,
            jobs=1,
            out_dir=tmp_path,
            progress=False,
            solver_factory=FakeFactory(),
        )


def test_exception_in_one_start_is_recorded(problem, tmp_path):
    lines: list[str] = []
    res = run_batch(
        problem,
        4,
        jobs=1,
        out_dir=tmp_path,
        progress=lines.append,
        solver_factory=FakeFactory(raise_on=(2,)),
    )
    rec = res.records[2]
    assert rec["status"] == "error" and rec["verified"] is False and rec["objective"] is None
    assert rec["error"] == "ValueError: fake failure in start 2" and "Traceback" in rec["traceback"]
    assert "start 2: error: ValueError: fake failure in start 2" in lines[2]
    assert [r["status"] for r in res.records] == ["ok", "ok", "error", "ok"]
    assert res.summary["succeeded"] == 3 and res.summary["errors"] == 1
    again = FakeFactory()
    run_batch(problem, 4, jobs=1, out_dir=tmp_path, progress=False, solver_factory=again)
    assert again.calls == []  # an error is a finished start...
    res = run_batch(
        problem,
        4,
        jobs=1,
        out_dir=tmp_path,
        progress=False,
        solver_factory=again,
        retry_errors=True,
    )
    assert again.calls == [2] and res.records[2]["status"] == "ok"  # ...unless retried


def test_same_seed_same_results_initial_controllers_first(problem):
    K = control.ss([[-1.0, 0.0], [0.0, -3.0]], [[1.0], [1.0]], [[0.5, -0.5]], [[0.0]])
    kw = dict(jobs=1, progress=False, initial=[K])
    a = run_batch(problem, 4, seed=7, solver_factory=FakeFactory(), **kw)
    b = run_batch(problem, 4, seed=7, solver_factory=FakeFactory(), **kw)
    c = run_batch(problem, 4, seed=8, solver_factory=FakeFactory(), **kw)
    assert solutions(a) == solutions(b)
    assert solutions(a)[0] == solutions(c)[0]  # the given controller
    assert solutions(a)[1:] != solutions(c)[1:]
    assert [r["origin"] for r in a.records] == ["initial", "random", "random", "random"]
    theta_k = problem.structure.params_from_ss(K)
    assert np.allclose(a.records[0]["theta0"], theta_k)
    with pytest.raises(BatchError, match="initial controllers count as starts"):
        run_batch(problem, 1, initial=[K, K], jobs=1, progress=False, solver_factory=FakeFactory())


def test_best_verified_and_unverified(problem):
    res = run_batch(problem, 5, jobs=1, progress=False, solver_factory=FakeFactory())
    objs = [r["objective"] for r in res.records]
    ver = [r for r in res.records if r["verified"]]
    assert res.best is res.best_verified
    assert res.best["objective"] == min(r["objective"] for r in ver)
    none = run_batch(
        problem, 3, jobs=1, progress=False, solver_factory=FakeFactory(verify_below=-1.0)
    )
    assert none.best_verified is None and none.best is None and none.n_verified == 0
    assert none.best_unverified["objective"] == min(objs[:3])
    assert none.best_controller() is None
    assert none.best_controller(verified_only=False).nstates == 2


def test_solver_build_error_aborts(problem, tmp_path):
    with pytest.raises(RuntimeError, match="cannot build"):
        run_batch(
            problem,
            2,
            jobs=1,
            out_dir=tmp_path,
            progress=False,
            solver_factory=FakeFactory(build_error="cannot build"),
        )
    assert not list(tmp_path.glob("starts/*.json"))


def test_process_pool_builds_one_solver_per_worker(problem, tmp_path):
    local = run_batch(problem, 6, seed=2, jobs=1, progress=False, solver_factory=FakeFactory())
    lines: list[str] = []
    pooled = run_batch(
        problem,
        6,
        seed=2,
        jobs=2,
        out_dir=tmp_path,
        progress=lines.append,
        solver_factory=FakeFactory(delay=0.05),
    )
    assert solutions(pooled) == solutions(local)
    assert pooled.summary["backend"] == "process-pool" and len(lines) == 6
    pids = {r["verification"]["pid"] for r in pooled.records}
    builds = {r["verification"]["build_id"] for r in pooled.records}
    assert len(builds) == len(pids) <= 2  # one solver per worker process
    assert all(int(r["worker"].split(":")[-1]) in pids for r in pooled.records)


def test_process_pool_survives_a_dying_worker(problem, tmp_path):
    res = run_batch(
        problem,
        6,
        seed=2,
        jobs=2,
        out_dir=tmp_path,
        progress=False,
        solver_factory=FakeFactory(crash_on=(3,), raise_on=(1,)),
    )
    status = [r["status"] for r in res.records]
    assert status == ["ok", "error", "ok", "error", "ok", "ok"]
    assert "worker process died" in res.records[3]["error"]
    assert "fake failure" in res.records[1]["error"]
    local = run_batch(problem, 6, seed=2, jobs=1, progress=False, solver_factory=FakeFactory())
    ok = [k for k in range(6) if status[k] == "ok"]
    assert [solutions(res)[k] for k in ok] == [solutions(local)[k] for k in ok]


def test_dask_local_cluster(problem, tmp_path):
    distributed = pytest.importorskip("distributed")
    local = run_batch(problem, 6, seed=4, jobs=1, progress=False, solver_factory=FakeFactory())
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        lines: list[str] = []
        res = run_batch(
            problem,
            6,
            seed=4,
            scheduler=cluster.scheduler_address,
            out_dir=tmp_path,
            progress=lines.append,
            solver_factory=FakeFactory(raise_on=(5,)),
        )
        assert res.summary["backend"] == "dask" and len(lines) == 6
        assert [r["status"] for r in res.records] == ["ok"] * 5 + ["error"]
        assert solutions(res)[:5] == solutions(local)[:5]
        builds = {r["verification"]["build_id"] for r in res.records[:5]}
        assert len(builds) <= 2  # cached per worker process
        again = run_batch(
            problem,
            6,
            seed=4,
            scheduler=cluster.scheduler_address,
            out_dir=tmp_path,
            progress=False,
            solver_factory=FakeFactory(),
        )
        assert again.summary["ran"] == 0 and solutions(again) == solutions(res)


def test_pool_solver_build_error_and_repeated_crashes_abort(problem, tmp_path):
    with pytest.raises(RuntimeError, match="cannot build"):  # re-raised from the worker
        run_batch(
            problem,
            3,
            jobs=2,
            out_dir=tmp_path,
            progress=False,
            solver_factory=FakeFactory(build_error="cannot build"),
        )
    assert not list(tmp_path.glob("starts/*.json"))
    with pytest.raises(BatchError, match="worker processes died in 3 starts"):
        run_batch(
            problem, 5, jobs=2, progress=False, solver_factory=FakeFactory(crash_on=tuple(range(5)))
        )


def test_progress_line_names_a_run_away_controller_pole():
    from mackopt.synthesis.multistart import _format_line

    rec = {
        "start": 3,
        "status": "ok",
        "objective": 1.02,
        "verified": False,
        "ipopt_status": "Maximum_Iterations_Exceeded",
        "time_s": 12.0,
        "notes": ["controller pole magnitude 39 rad/s > 10 x the plant band ..."],
    }
    line = _format_line(rec, 4, 8)
    assert "NOT verified (Maximum_Iterations_Exceeded)" in line
    assert "controller_poles" in line
    rec["notes"] = []
    assert "controller_poles" not in _format_line(rec, 4, 8)
    rec["ran_away"] = True  # records that carry the flag
    assert "ran away" in _format_line(rec, 4, 8)
