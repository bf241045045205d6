"""Killed runs and stale records, by injection: worker processes and drivers killed with
SIGKILL in the middle of their work, half-written records, records of other software
versions. The references are uninterrupted runs of the same computations."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from _fake_solver import FakeFactory
from _small_flow import OMEGAS, run
from _small_flow import model as small_model
from test_multistart import make_problem, solutions

from mackopt.cli import build_parser, main
from mackopt.errors import BatchError, StaleRecordsError
from mackopt.flow.ns.impulse import load_impulse
from mackopt.flow.ns.resolvent_sweep import load_gains
from mackopt.flow.ns.sweep import run_sweep
from mackopt.synthesis.multistart import batch_versions, record_path, run_batch
from mackopt.synthesis.requirements import SolverOptions

ROOT = Path(__file__).resolve().parent.parent
TESTS = Path(__file__).resolve().parent
EXAMPLES = ROOT / "problems"


def _env() -> dict:
    path = os.pathsep.join([str(ROOT), str(TESTS), os.environ.get("PYTHONPATH", "")])
    return dict(os.environ, PYTHONPATH=path)


def _kill_when(proc: subprocess.Popen, ready, timeout: float = 60.0) -> None:
    """SIGKILL ``proc`` as soon as ``ready()``; fail if it ends first."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if ready():
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
            assert proc.returncode == -signal.SIGKILL
            return
        if proc.poll() is not None:
            pytest.fail(f"the run ended before it was killed: {proc.stderr.read()}")
        time.sleep(0.02)
    proc.kill()
    pytest.fail("the run never reached the point of the kill")


@contextlib.contextmanager
def _killing_holders(holds: Path):
    """While inside, SIGKILL every process that writes its pid to ``holds/*.pid``
    (``FakeFactory(hold_on=...)``); yields the names of the pid files met, in order."""
    holds.mkdir()
    stop = threading.Event()
    killed: list[str] = []

    def killer() -> None:
        while not stop.is_set():
            for f in sorted(holds.glob("*.pid")):
                if f.name not in killed:
                    killed.append(f.name)
                    try:
                        os.kill(int(f.read_text()), signal.SIGKILL)
                    except ProcessLookupError:
                        pass  # already ended with the pool of a worker killed before
            time.sleep(0.02)

    thread = threading.Thread(target=killer, daemon=True)
    thread.start()
    try:
        yield killed
    finally:
        stop.set()
        thread.join()


def _npz(path: Path, skip: tuple[str, ...] = ()) -> dict:
    with np.load(path, allow_pickle=False) as d:
        return {k: np.array(d[k]) for k in d.files if k not in skip}


def _assert_same(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for k in a:
        assert np.array_equal(a[k], b[k]), k


# ---------------------------------------------------------------------------- batches


def test_killed_worker_start_is_rerun_or_recorded_as_crashed(tmp_path):
    """Start 1's worker is killed once (the start is run again and gives the uninterrupted
    result), start 3's worker on both tries (recorded as crashed); the batch goes on, the
    summary says which, and a rerun with ``retry_errors`` completes the same best."""
    problem = make_problem()
    holds = tmp_path / "holds"
    factory = FakeFactory(hold_on=((1, 1), (3, 2)), hold_dir=str(holds))
    with _killing_holders(holds) as killed:
        res = run_batch(
            problem, 6, seed=5, jobs=2, out_dir=tmp_path / "b", progress=False,
            solver_factory=factory,
        )  # fmt: skip
    assert sorted(killed) == ["start_1.1.pid", "start_3.1.pid", "start_3.2.pid"]
    s = res.summary
    assert s["crashed"] == [3] and 1 in s["rerun_after_crash"] and 3 not in s["rerun_after_crash"]
    assert [r["status"] for r in res.records] == ["ok"] * 3 + ["error"] + ["ok"] * 2
    assert res.records[3]["crashed"] is True and "worker process died" in res.records[3]["error"]
    local = run_batch(problem, 6, seed=5, jobs=1, progress=False, solver_factory=FakeFactory())
    ok = [0, 1, 2, 4, 5]
    assert [solutions(res)[k] for k in ok] == [solutions(local)[k] for k in ok]
    again = run_batch(
        problem, 6, seed=5, jobs=1, out_dir=tmp_path / "b", progress=False,
        solver_factory=FakeFactory(), retry_errors=True,
    )  # fmt: skip
    assert again.summary["crashed"] == [] and solutions(again) == solutions(local)
    assert again.best_verified["start"] == local.best_verified["start"]


def test_lost_dask_worker_has_its_start_run_on_another(tmp_path):
    """A Dask worker process killed (SIGKILL) in the middle of start 2: the scheduler runs
    the start again on a live worker, and the batch ends with every start's uninterrupted
    result."""
    distributed = pytest.importorskip("distributed")
    problem = make_problem()
    holds = tmp_path / "holds"
    local = run_batch(problem, 5, seed=3, jobs=1, progress=False, solver_factory=FakeFactory())
    with (
        _killing_holders(holds) as killed,
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
    ):
        res = run_batch(
            problem, 5, seed=3, scheduler=cluster.scheduler_address,
            out_dir=tmp_path / "b", progress=False,
            solver_factory=FakeFactory(hold_on=((2, 1),), hold_dir=str(holds)),
        )  # fmt: skip
    assert killed == ["start_2.1.pid"]
    assert [r["status"] for r in res.records] == ["ok"] * 5
    assert solutions(res) == solutions(local)


def _result_doc(d: Path) -> dict:
    """result.json of a run without its timings and the batch's run-dependent keys."""
    doc = json.loads((d / "result.json").read_text())
    doc.pop("timings", None)
    for key in ("wall_time_s", "resumed", "out_dir"):
        doc["batch"].pop(key, None)
    return doc


def test_killed_run_driver_after_the_batch_resumes_to_the_same_result(tmp_path):
    """`mackopt run` killed (SIGKILL) after its batch, during the evaluation and report: the
    rerun resumes the batch from its records (the record is not rewritten) and writes the
    result of an uninterrupted run."""
    text = (EXAMPLES / "gl_feedback.toml").read_text()
    text = text.replace('romset = "../models/', f'romset = "{(ROOT / "models").as_posix()}/')
    p = tmp_path / "gl_feedback.toml"
    p.write_text(text)
    args = ["run", str(p), "--starts", "1", "--jobs", "1", "-q"]
    assert main([*args, "--out", str(tmp_path / "ref")]) == 0
    out = tmp_path / "k"
    code = (
        f"import sys; from mackopt.cli import main; sys.exit(main({[*args, '--out', str(out)]!r}))"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code], env=_env(), stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    _kill_when(proc, lambda: len(list((out / "starts").glob("*.json"))) == 1)
    assert not (out / "result.json").exists()
    record = (out / "starts" / "start_0000.json").read_bytes()
    assert main([*args, "--out", str(out)]) == 0
    assert (out / "starts" / "start_0000.json").read_bytes() == record  # resumed, not rerun
    _assert_same_doc(_result_doc(out), _result_doc(tmp_path / "ref"))


def _assert_same_doc(a, b, path: str = "") -> None:
    """The same JSON document: keys, texts, flags and list lengths equal, numbers to 1e-9
    relative (the two batches ran in different processes, where the last bits of a
    floating-point result may differ with the memory alignment of its arrays)."""
    if isinstance(a, dict) and isinstance(b, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            _assert_same_doc(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list) and isinstance(b, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same_doc(x, y, f"{path}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        assert a == pytest.approx(b, rel=1e-9, abs=1e-12), path
    else:
        assert a == b, path


def test_killed_synth_driver_resumes_to_the_same_best(tmp_path):
    for name in ("minimal.toml", "minimal_plant.npz"):
        shutil.copy(EXAMPLES / name, tmp_path / name)
    args = ["synth", str(tmp_path / "minimal.toml"), "--starts", "6", "--jobs", "1", "-q"]
    code = (
        "import sys; from _fake_solver import FakeFactory; from mackopt.cli import main; "
        f"sys.exit(main({[*args, '--out', str(tmp_path / 'k')]!r}, "
        "solver_factory=FakeFactory(delay=0.4)))"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code], env=_env(), stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    starts = tmp_path / "k" / "starts"
    _kill_when(proc, lambda: len(list(starts.glob("start_*.json"))) >= 2)
    n_before = len(list(starts.glob("start_*.json")))
    assert 2 <= n_before < 6 and not (tmp_path / "k" / "summary.json").exists()
    factory = FakeFactory()
    assert main([*args, "--out", str(tmp_path / "k")], solver_factory=factory) == 0
    assert factory.calls == list(range(n_before, 6))
    assert main([*args, "--out", str(tmp_path / "ref")], solver_factory=FakeFactory()) == 0
    k, ref = (json.loads((tmp_path / d / "summary.json").read_text()) for d in ("k", "ref"))
    assert k["best_verified"]["controller"] == ref["best_verified"]["controller"]
    assert k["summary"]["best_objective"] == ref["summary"]["best_objective"]
    assert k["summary"]["resumed"] == n_before


# ---------------------------------------------------------------------------- flow drivers


@pytest.mark.parametrize(
    ("kind", "ready", "final"),
    [
        ("sweep", lambda d: len(list((d / "freq").glob("w_*e*[0-9].npz"))) >= 2, "responses.npz"),
        ("resolvent", lambda d: len(list((d / "freq").glob("g_*e*[0-9].npz"))) >= 2, None),
        ("impulse", lambda d: (d / "impulse" / "state.npz").exists(), "impulse/impulse.npz"),
    ],
)
def test_killed_flow_driver_resumes_to_the_files_of_an_uninterrupted_run(
    tmp_path, kind, ready, final
):
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, str(TESTS / "_small_flow.py"), kind, str(out), "0.3"],
        env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    _kill_when(proc, lambda: ready(out))
    if kind == "impulse":  # killed between two checkpoints
        assert not (out / "impulse" / "impulse.npz").exists()
    else:  # killed between two frequencies
        n = len([f for f in (out / "freq").glob("*.npz") if not f.name.endswith(".tmp.npz")])
        assert 2 <= n < len(OMEGAS) and not (out / "responses.npz").exists()
    run(kind, str(out))  # the rerun resumes
    run(kind, str(tmp_path / "ref"))  # uninterrupted
    if kind == "sweep":
        _assert_same(_npz(out / final), _npz(tmp_path / "ref" / final))
    elif kind == "resolvent":
        a, b = load_gains(out), load_gains(tmp_path / "ref")
        assert a["omegas"] == b["omegas"] == OMEGAS and a["gains"] == b["gains"]
    else:
        skip = ("t_lu", "t_steps")
        _assert_same(_npz(out / final, skip), _npz(tmp_path / "ref" / final, skip))
    assert not list(out.rglob("*.tmp*")) and not list(out.rglob("*.corrupt*"))


# ---------------------------------------------------------------------------- corrupt files


def test_half_written_records_are_named_set_aside_and_recomputed(tmp_path):
    problem = make_problem()
    kw = dict(seed=2, jobs=1, out_dir=tmp_path / "b")
    first = run_batch(problem, 4, progress=False, solver_factory=FakeFactory(), **kw)
    p1, p2 = record_path(tmp_path / "b", 1), record_path(tmp_path / "b", 2)
    p3 = record_path(tmp_path / "b", 3)
    p1.write_text(p1.read_text()[: len(p1.read_text()) // 2])  # truncated
    p2.write_text('{"start": 2, "status": "running"}')  # not a finished record
    rec3 = json.loads(p3.read_text())
    rec3["controller"]["B"] = rec3["controller"]["B"][:-1]  # a row lost
    p3.write_text(json.dumps(rec3))
    lines: list[str] = []
    factory = FakeFactory()
    again = run_batch(problem, 4, progress=lines.append, solver_factory=factory, **kw)
    assert factory.calls == [1, 2, 3] and solutions(again) == solutions(first)
    warned = [s for s in lines if s.startswith("warning:")]
    assert len(warned) == 3 and str(p1) in warned[0] and str(p2) in warned[1]
    assert str(p3) in warned[2] and "controller B has shape" in warned[2]
    assert (p1.parent / "start_0001.json.corrupt").exists()
    # an unreadable batch.json: the records' versions are unknown
    (tmp_path / "b" / "batch.json").write_text('{"format": "mackopt-ba')
    with pytest.raises(StaleRecordsError, match="batch.json is unreadable .* versions of the"):
        run_batch(problem, 4, progress=False, solver_factory=FakeFactory(), **kw)
    factory = FakeFactory()
    kept = run_batch(problem, 4, progress=False, solver_factory=factory, resume_anyway=True, **kw)
    assert factory.calls == [] and solutions(kept) == solutions(first)

    # a frequency file cut in half and a temporary file of an interrupted write
    run("sweep", str(tmp_path / "s"))
    ref = _npz(tmp_path / "s" / "responses.npz")
    victim = sorted((tmp_path / "s" / "freq").glob("w_*.npz"))[2]
    data = victim.read_bytes()
    victim.write_bytes(data[: len(data) // 2])
    (victim.parent / (victim.name[:-4] + ".tmp.npz")).write_bytes(data[:100])
    lines = []
    run_sweep(small_model(), OMEGAS, tmp_path / "s", log=lines.append)
    assert any(s.startswith("warning:") and str(victim) in s for s in lines)
    assert "1 of 6 frequencies to compute" in "\n".join(lines)
    _assert_same(_npz(tmp_path / "s" / "responses.npz"), ref)
    assert not list((tmp_path / "s" / "freq").glob("*.tmp.npz"))

    # a truncated impulse checkpoint: the run starts afresh and gives the same samples
    run("impulse", str(tmp_path / "i"))
    ref = load_impulse(tmp_path / "i" / "impulse" / "impulse.npz")
    state = tmp_path / "i2" / "impulse" / "state.npz"
    state.parent.mkdir(parents=True)
    state.write_bytes((tmp_path / "i" / "impulse" / "impulse.npz").read_bytes()[:300])
    run("impulse", str(tmp_path / "i2"))
    assert (state.parent / "state.npz.corrupt").exists()
    got = load_impulse(tmp_path / "i2" / "impulse" / "impulse.npz")
    assert np.array_equal(got["Y"], ref["Y"])


# ---------------------------------------------------------------------------- stale records


def _tamper(path: Path, key: str, version: str) -> None:
    doc = json.loads(path.read_text())
    doc["versions"][key] = version
    path.write_text(json.dumps(doc))


def test_records_of_other_versions_are_refused_in_one_line(tmp_path, capsys):
    for name in ("minimal.toml", "minimal_plant.npz"):
        shutil.copy(EXAMPLES / name, tmp_path / name)
    out = tmp_path / "o"
    args = ["synth", str(tmp_path / "minimal.toml"), "--starts", "3", "--jobs", "1", "-q"]
    args += ["--out", str(out)]
    assert main(args, solver_factory=FakeFactory()) == 0
    v = batch_versions()
    assert set(v) == {"mackopt", "casadi", "ipopt", "python-control", "numpy", "scipy"}
    assert v["ipopt"].count(".") == 2  # read from the IPOPT library
    meta = json.loads((out / "batch.json").read_text())
    assert meta["versions"] == v and meta["options"]["tol"] == SolverOptions().tol
    _tamper(out / "batch.json", "casadi", "0.0.1")
    capsys.readouterr()
    factory = FakeFactory()
    assert main(args, solver_factory=factory) == 2
    err = capsys.readouterr().err
    assert err == (
        f"mackopt: error: records in {out} were made with casadi 0.0.1, this is casadi "
        f"{v['casadi']}: start afresh with --fresh or accept them with --resume-anyway\n"
    )
    assert factory.calls == []
    assert main([*args, "--resume-anyway"], solver_factory=factory) == 0
    assert factory.calls == [] and "resuming anyway" in capsys.readouterr().err
    assert json.loads((out / "batch.json").read_text())["versions"] == v
    assert main([*args, "--fresh"], solver_factory=factory) == 0
    assert factory.calls == [0, 1, 2]
    # another solver option is another batch, and the message names the option
    problem = make_problem()
    run_batch(problem, 2, jobs=1, out_dir=tmp_path / "b", progress=False,
              solver_factory=FakeFactory())  # fmt: skip
    problem.options = SolverOptions(tol=1e-3)
    with pytest.raises(BatchError, match=r"solver options: tol 1e-0\d there, 0.001 here"):
        run_batch(problem, 2, jobs=1, out_dir=tmp_path / "b", progress=False,
                  solver_factory=FakeFactory())  # fmt: skip

    # a sweep directory of another numpy
    run("sweep", str(tmp_path / "s"))
    _tamper(tmp_path / "s" / "meta.json", "numpy", "1.0")
    model = small_model()
    with pytest.raises(StaleRecordsError, match=r"made with numpy 1\.0, this is numpy"):
        run_sweep(model, OMEGAS, tmp_path / "s", log=False)
    info = run_sweep(model, OMEGAS, tmp_path / "s", log=False, resume_anyway=True)
    assert info["computed"] == []
    info = run_sweep(model, OMEGAS, tmp_path / "s", log=False, fresh=True)
    assert len(info["computed"]) == len(OMEGAS)


@pytest.mark.parametrize(
    "argv",
    [["synth", "p.toml"], ["run", "p.toml"], ["flow", "responses"], ["flow", "impulse"]],
)
def test_resuming_commands_take_fresh_and_resume_anyway(argv, capsys):
    parser = build_parser()
    assert parser.parse_args([*argv, "--fresh"]).fresh is True
    assert parser.parse_args([*argv, "--resume-anyway"]).resume_anyway is True
    with pytest.raises(SystemExit) as exc:
        parser.parse_args([*argv, "--fresh", "--resume-anyway"])
    assert exc.value.code == 2 and "not allowed with" in capsys.readouterr().err


def test_interrupted_batch_ends_its_worker_pool_at_once(tmp_path):
    """Ctrl-C (SIGINT to the driver) once the first starts of a process-pool batch are
    written: run_batch raises KeyboardInterrupt at once, without waiting for the starts in
    flight (3 s each), and its worker processes are gone within 1 s."""
    import multiprocessing

    problem = make_problem()
    before = {p.pid for p in multiprocessing.active_children()}
    starts = tmp_path / "b" / "starts"
    sent: list[float] = []

    def interrupt() -> None:
        deadline = time.perf_counter() + 120
        while not list(starts.glob("start_*.json")) and time.perf_counter() < deadline:
            time.sleep(0.02)
        sent.append(time.perf_counter())
        os.kill(os.getpid(), signal.SIGINT)

    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    thread = threading.Thread(target=interrupt, daemon=True)
    try:
        thread.start()
        with pytest.raises(KeyboardInterrupt):
            run_batch(
                problem,
                8,
                seed=0,
                jobs=2,
                out_dir=tmp_path / "b",
                progress=False,
                solver_factory=FakeFactory(delay=3.0),
            )
        stopped = time.perf_counter()
    finally:
        thread.join(130)
        signal.signal(signal.SIGINT, old)
    assert sent and stopped - sent[0] < 1.5
    deadline = time.perf_counter() + 1.0  # the starts in flight would need up to 3 s
    left = {0}
    while left and time.perf_counter() < deadline:
        left = {p.pid for p in multiprocessing.active_children()} - before
        time.sleep(0.05)
    assert not left
