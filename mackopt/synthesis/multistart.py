"""Multi-start batches of structured synthesis solves: local processes or a Dask cluster.

:func:`run_batch` runs ``n_starts`` independent solves of one :class:`SynthesisProblem`
and keeps the best verified controller, like systune's ``RandomStart``:

* start ``k`` begins at the ``k``-th user-given initial controller, for ``k`` below their
  number, and at the solver's random point ``solver.initial_point(k, seed)`` otherwise, so
  the same problem, seed and initial controllers always give the same starts; a start
  from a user-given controller that passes the exact verification never reports a worse
  (or unverified) one: without a better verified solve it reports that controller;
* ``jobs=1`` runs in this process; ``jobs>1`` (default: all cores) runs a
  process pool (``_env.WorkerPool``; "forkserver" processes, else "spawn"; one BLAS/OpenMP
  thread each) whose workers build the solver once and reuse it;
  ``scheduler="tcp://host:8786"`` runs the starts on a Dask distributed cluster (a
  solver cached per worker process, keyed by the problem fingerprint);
* with ``out_dir``, each finished start is written at once, atomically, to
  ``out_dir/starts/start_0007.json``; ``out_dir/batch.json`` holds the fingerprint of
  the problem (its solver options included), seed, initial controllers and solver, and
  the software versions (:func:`batch_versions`: mackopt, casadi, IPOPT, python-control,
  numpy, scipy); rerunning the same batch resumes it: finished starts are loaded, not
  re-run. Another batch in the directory is a :class:`BatchError`, other software
  versions a :class:`~mackopt.errors.StaleRecordsError` naming what changed
  (``fresh=True`` starts afresh, ``resume_anyway=True`` keeps the records); an
  unreadable record is renamed ``*.corrupt`` with a warning and its start re-run.
  ``out_dir/summary.json`` is written at the end;
* an exception in a start costs that start only: its record gets ``status = "error"``
  and the message. A worker process that dies (killed, or crashing in a start) breaks
  the pool: the starts it had in flight are run again one at a time in a fresh
  one-worker pool (their records get ``rerun_after_crash``), the one that kills its
  worker again is recorded as crashed (``status = "error"``, ``crashed``), and the batch
  goes on; the summary lists both (``crashed``, ``rerun_after_crash``).

Problems are sent to workers as bytes (:func:`encode_problem`): python-control's
StateSpace objects, used for requirement weights, do not pickle by themselves.
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import datetime as _dt
import functools
import hashlib
import io
import json
import logging
import multiprocessing
import os
import pickle
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi
import control
import numpy as np

from mackopt._dask import dask_client, task_tag
from mackopt._env import WorkerPool, environ
from mackopt._progress import Progress, reporter
from mackopt.errors import BatchError, StaleRecordsError
from mackopt.jsonio import write_json_atomic
from mackopt.lti import ss_matrices
from mackopt.records import FLAGS, check_versions, set_aside, software_versions
from mackopt.synthesis import _worker
from mackopt.synthesis.memory import check_batch_memory
from mackopt.synthesis.nlp import SynthesisSolver
from mackopt.synthesis.requirements import SynthesisProblem

logger = logging.getLogger(__name__)

__all__ = [
    "BatchError",
    "BatchResult",
    "ran_away",
    "run_batch",
    "synthesize",
    "controller_from_record",
    "encode_problem",
    "decode_problem",
    "problem_fingerprint",
    "load_records",
    "batch_versions",
    "ipopt_version",
]

FORMAT = "mackopt-batch/1"
_MAX_BLIND_CRASHES = 3


# ---------------------------------------------------------------------------- encoding


class _ProblemPickler(pickle.Pickler):
    """Pickler that turns python-control StateSpace objects into their matrices."""

    def reducer_override(self, obj: Any) -> Any:
        if isinstance(obj, control.StateSpace):
            A, B, C, D = ss_matrices(obj)
            return _worker._rebuild_ss, (A, B, C, D, obj.dt)
        return NotImplemented


def encode_problem(problem: SynthesisProblem) -> bytes:
    """The problem as bytes that any worker process can unpickle."""
    buf = io.BytesIO()
    _ProblemPickler(buf, protocol=pickle.HIGHEST_PROTOCOL).dump(problem)
    return buf.getvalue()


def decode_problem(payload: bytes) -> SynthesisProblem:
    """Inverse of :func:`encode_problem`."""
    return _worker.decode_problem(payload)


def _array_digest(a: Any) -> list:
    arr = np.ascontiguousarray(np.asarray(a, dtype="<f8"))
    return [list(arr.shape), hashlib.sha256(arr.tobytes()).hexdigest()[:32]]


def _weight_digest(W: Any) -> list | None:
    if W is None:
        return None
    return [_array_digest(M) for M in ss_matrices(W)]


def problem_fingerprint(problem: SynthesisProblem) -> str:
    """SHA-256 of everything that determines the solves of ``problem``.

    Plant matrices, channels, structure, requirements (weights included), objective
    combination, controller stability and solver options (``print_level`` excepted). The
    problem's name and signal names do not count.
    """
    p = problem.plant
    opts = dataclasses.asdict(problem.options)
    opts.pop("print_level", None)
    desc = {
        "plant": {k: _array_digest(v) for k, v in p.matrices().items()},
        "channels": {
            name: [list(ch.w_idx), list(ch.z_idx)] for name, ch in sorted(p.channels.items())
        },
        "structure": dataclasses.asdict(problem.structure),
        "requirements": [
            {
                "kind": r.kind,
                "channel": r.channel,
                "role": r.role,
                "bound": r.bound,
                "weight": r.weight,
                "name": r.name,
                "left": _weight_digest(r.left_weight),
                "right": _weight_digest(r.right_weight),
            }
            for r in problem.requirements
        ],
        "combine": problem.combine,
        "controller_stable": problem.controller_stable,
        **(
            {"pole_requirements": [r.to_dict() for r in problem.pole_requirements]}
            if problem.pole_requirements
            else {}
        ),
        "options": opts,
    }
    text = json.dumps(desc, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()


def ipopt_version() -> str | None:
    """The version of the IPOPT library that CasADi loads (``"3.14.19"``), or None when it
    cannot be read (``GetIpoptVersion`` of the ``libipopt`` next to CasADi's plugins)."""
    here = Path(casadi.__file__).resolve().parent
    for lib in sorted(here.glob("libipopt*.so*")) + sorted(here.glob("libipopt*.dylib")):
        try:
            fn = ctypes.CDLL(str(lib)).GetIpoptVersion
        except (OSError, AttributeError):
            continue
        v = [ctypes.c_int(), ctypes.c_int(), ctypes.c_int()]
        fn(*(ctypes.byref(x) for x in v))
        return ".".join(str(x.value) for x in v)
    return None


def batch_versions() -> dict[str, str]:
    """The software versions stored with a batch's records and checked on resume: mackopt,
    casadi, IPOPT, python-control, numpy, scipy (:func:`mackopt.records.software_versions`)."""
    return dict(_batch_versions())


@functools.cache
def _batch_versions() -> dict[str, str]:
    return software_versions(("casadi", "control", "numpy", "scipy"), {"ipopt": ipopt_version()})


# ---------------------------------------------------------------------------- results


@dataclass
class BatchResult:
    """Outcome of :func:`run_batch`.

    ``records``: one dict per start, sorted by start index (the JSON records; errors
    included). ``best_verified``: the verified record with the lowest objective, or None
    when no start verified; ``best_unverified``: the unverified successful record with the
    lowest objective (None if there is none). ``best`` is ``best_verified``.
    ``summary``: ``starts``, ``succeeded`` (ran without an exception), ``verified``,
    ``errors``, ``resumed``, ``wall_time_s``, ``crashed`` (starts whose worker process
    died twice), ``rerun_after_crash`` (starts run again after a worker died),
    ... (see :func:`run_batch`).
    """

    records: list[dict]
    best_verified: dict | None
    best_unverified: dict | None
    n_verified: int
    wall_time_s: float
    summary: dict
    out_dir: Path | None = None

    @property
    def best(self) -> dict | None:
        """The best verified start (None when no start verified)."""
        return self.best_verified

    def best_controller(self, verified_only: bool = True) -> control.StateSpace | None:
        """The best controller as a StateSpace (None if there is none)."""
        rec = self.best_verified if verified_only else self.best_verified or self.best_unverified
        if rec is None or not rec.get("controller"):
            return None
        return controller_from_record(rec)

    def to_dict(self) -> dict:
        """JSON-able form: the summary, best records and all records."""
        return {
            "summary": self.summary,
            "best_verified": self.best_verified,
            "best_unverified": self.best_unverified,
            "records": self.records,
        }


def controller_from_record(rec: dict) -> control.StateSpace:
    """The controller of a start record (``controller`` = {"A","B","C","D"} lists of rows;
    ``D`` is ``nu x ny``; NaN entries, written as null, stay NaN). Raises
    :class:`BatchError` when the entry is missing, not numeric, or its shapes do not fit
    together."""
    c = rec.get("controller") if isinstance(rec, dict) else None
    if not isinstance(c, dict) or not {"A", "B", "C", "D"} <= set(c):
        raise BatchError("the start record has no controller {A, B, C, D}")
    try:
        M = {k: np.array(c[k], dtype=float) for k in "ABCD"}
    except (TypeError, ValueError) as exc:
        raise BatchError(f"the start record's controller is not numeric matrices ({exc})") from None
    D = M["D"]
    if D.ndim != 2 or D.size == 0:
        raise BatchError(f"the start record's controller D has shape {D.shape}, not nu x ny")
    nu, ny = D.shape
    n = M["A"].shape[0] if M["A"].size else 0
    want = {"A": (n, n), "B": (n, ny), "C": (nu, n), "D": (nu, ny)}
    for k, shape in want.items():
        if M[k].size == 0 and 0 in shape:
            M[k] = M[k].reshape(shape)
        if M[k].shape != shape:
            raise BatchError(
                f"the start record's controller {k} has shape {M[k].shape}, not {shape} "
                f"(order {n}, {ny} inputs, {nu} outputs)"
            )
    return control.ss(M["A"], M["B"], M["C"], M["D"])


def _objective(rec: dict) -> float | None:
    v = rec.get("objective")
    if isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v):
        return float(v)
    return None


def _select(records: Sequence[dict], verified: bool) -> dict | None:
    cands = [
        r
        for r in records
        if r.get("status") == "ok"
        and bool(r.get("verified")) is verified
        and _objective(r) is not None
    ]
    if not cands:
        return None
    return min(cands, key=lambda r: (_objective(r), r["start"]))


# ---------------------------------------------------------------------------- storage


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def record_path(out_dir: str | Path, k: int) -> Path:
    """Where the record of start ``k`` is written."""
    return Path(out_dir) / "starts" / f"start_{k:04d}.json"


def load_records(out_dir: str | Path) -> list[dict]:
    """All readable start records of an output directory, sorted by start index."""
    recs = []
    for path in sorted((Path(out_dir) / "starts").glob("start_*.json")):
        try:
            rec = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            continue
        if isinstance(rec, dict) and isinstance(rec.get("start"), int):
            recs.append(rec)
    return sorted(recs, key=lambda r: r["start"])


class _Store:
    """The output directory of a batch (or nothing when ``out_dir`` is None)."""

    def __init__(self, out_dir: str | Path | None, meta: dict, log: Callable[..., None]):
        self.dir = Path(out_dir) if out_dir is not None else None
        self.meta = meta
        self.log = log

    def open(self, fresh: bool = False, resume_anyway: bool = False) -> None:
        """Create the directory's ``batch.json`` or check the one there: another batch is a
        :class:`BatchError`, other software versions a
        :class:`~mackopt.errors.StaleRecordsError` (unless ``resume_anyway``); ``fresh``
        removes the records there first."""
        if self.dir is None:
            return
        path = self.dir / "batch.json"
        if fresh:
            self.clear()
        old = None
        if path.exists():
            try:
                old = json.loads(path.read_text(encoding="utf-8"))
                if not isinstance(old, dict):
                    raise ValueError("not a JSON object")
            except (OSError, ValueError) as exc:
                if list((self.dir / "starts").glob("start_*.json")) and not resume_anyway:
                    raise StaleRecordsError(
                        f"{path} is unreadable ({exc}): the software versions of the records "
                        f"in {self.dir} are unknown: {FLAGS}"
                    ) from None
                set_aside(path, str(exc), self.log)
                old = None
        if old is not None:
            if old.get("fingerprint") != self.meta["fingerprint"]:
                raise BatchError(self._other_batch(old))
            accepted = check_versions(
                self.dir,
                old.get("versions"),
                self.meta["versions"],
                resume_anyway=resume_anyway,
                log=self.log,
            )
            meta = {**old, **self.meta, "created": old.get("created", _now())}
            if accepted:
                meta["earlier_versions"] = [*old.get("earlier_versions", []), old.get("versions")]
        else:
            meta = {**self.meta, "created": _now()}
        meta["updated"] = _now()
        write_json_atomic(path, meta)

    def _other_batch(self, old: dict) -> str:
        parts = [
            name
            for name in ("problem_fingerprint", "seed", "initial", "solver")
            if old.get(name) != self.meta.get(name)
        ]
        what = ", ".join(p.replace("_fingerprint", "") for p in parts) or "fingerprint"
        if "options" in old and "problem_fingerprint" in parts:
            changed = [
                f"{k} {old['options'].get(k)!r} there, {v!r} here"
                for k, v in self.meta["options"].items()
                if old["options"].get(k) != v and k != "print_level"
            ]
            if changed:
                what += " (solver options: " + "; ".join(changed) + ")"
        return (
            f"{self.dir} holds the results of a different batch (differs in: {what}; "
            f"problem there: {old.get('problem')!r}); use another output directory or start "
            "afresh with --fresh"
        )

    def clear(self) -> None:
        """Remove the batch's files (``--fresh``): its records, batch.json, summary.json."""
        if self.dir is None:
            return
        starts = self.dir / "starts"
        files = [*starts.glob("start_*.json"), self.dir / "batch.json", self.dir / "summary.json"]
        files = [p for p in files if p.exists()]
        for p in files:
            p.unlink()
        if files:
            self.log(f"starting afresh in {self.dir} (--fresh): {len(files)} earlier files removed")

    def finished(self, n_starts: int, retry_errors: bool) -> dict[int, dict]:
        if self.dir is None:
            return {}
        out: dict[int, dict] = {}
        for path in sorted((self.dir / "starts").glob("start_*.json")):
            try:
                rec = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
                set_aside(path, f"{type(exc).__name__}: {exc}", self.log)
                continue
            k = rec.get("start") if isinstance(rec, dict) else None
            if not isinstance(k, int) or rec.get("batch_fingerprint") != self.meta["fingerprint"]:
                self.log(f"warning: ignoring {path}: not a record of this batch", logging.WARNING)
                continue
            if not 0 <= k < n_starts:
                continue
            if rec.get("status") not in ("ok", "error") or path != record_path(self.dir, k):
                set_aside(path, f"not a finished record of start {k}", self.log)
                continue
            if rec["status"] == "error" and retry_errors:
                continue
            if rec["status"] == "ok" and "controller" in rec:
                try:
                    controller_from_record(rec)
                except BatchError as exc:
                    set_aside(path, str(exc), self.log)
                    continue
            out[k] = rec
        return out

    def write(self, rec: dict) -> None:
        if self.dir is not None:
            write_json_atomic(record_path(self.dir, rec["start"]), rec)

    def write_summary(self, summary: dict, best: dict | None, best_unverified: dict | None):
        if self.dir is not None:
            write_json_atomic(
                self.dir / "summary.json",
                {"summary": summary, "best_verified": best, "best_unverified": best_unverified},
            )


# ---------------------------------------------------------------------------- progress


def _format_line(rec: dict, done: int, total: int) -> str:
    width = len(str(total))
    head = f"[{done:>{width}}/{total}] start {rec['start']}: "
    secs = rec.get("time_s", rec.get("wall_s"))
    tail = f" ({secs:.1f} s)" if isinstance(secs, (int, float)) else ""
    if rec.get("status") != "ok":
        return head + f"error: {rec.get('error', '?')}" + tail
    obj = _objective(rec)
    text = f"objective {obj:.6g}" if obj is not None else f"objective {rec.get('objective')}"
    if rec.get("verified"):
        text += " verified"
        if rec.get("ipopt_status") == _worker.INITIAL_KEPT:
            text += " (the given initial controller: no verified solve improved on it)"
    else:
        text += " NOT verified"
        status = rec.get("ipopt_status")
        if status:
            text += f" ({status})"
    if ran_away(rec):
        text += " [ran away: a controller pole left the band; bound it with controller_poles]"
    return head + text + tail


def ran_away(rec: dict) -> bool:
    """A start's record is a run-away (``StartResult.ran_away``; in records written without
    that field, the run-away-pole note of ``SynthesisSolver._runaway``)."""
    if "ran_away" in rec:
        return bool(rec["ran_away"])
    return any("controller pole magnitude" in str(n) for n in rec.get("notes") or [])


class _Sink:
    """Receives finished records: stores, logs and collects them. A progress line per
    record, ending with the elapsed time and the estimate of the time left (``progress``:
    the starts that run in this call)."""

    def __init__(
        self,
        store: _Store,
        records: dict[int, dict],
        total: int,
        log: Callable[..., None],
        fingerprint: str,
        progress: Progress,
    ):
        self.store = store
        self.records = records
        self.total = total
        self.log = log
        self.fingerprint = fingerprint
        self.progress = progress
        self.ran_records: list[dict] = []
        self.successes = 0
        self.crashes = 0

    def __call__(self, rec: dict) -> None:
        if rec.get("status") == "fatal":
            exc = rec.get("exception")
            if isinstance(exc, Exception):
                raise exc
            raise BatchError(rec.get("error", "the solver could not be built"))
        rec.setdefault("objective", None)
        rec.setdefault("verified", False)
        rec["verified"] = bool(rec["verified"])
        rec["batch_fingerprint"] = self.fingerprint
        self.store.write(rec)
        self.records[rec["start"]] = rec
        self.ran_records.append(rec)
        if rec.get("status") == "ok":
            self.successes += 1
        suffix = self.progress.step()
        self.log(f"{_format_line(rec, len(self.records), self.total)}; {suffix}")


def _error_record(k: int, origin: str, seed: int, message: str) -> dict:
    return {
        "start": k,
        "status": "error",
        "origin": origin,
        "seed": seed,
        "objective": None,
        "verified": False,
        "error": message,
    }


# ---------------------------------------------------------------------------- backends

_Task = tuple[int, Any, str]  # (start index, theta0 or None, origin)


@contextlib.contextmanager
def _child_thread_env() -> Iterator[None]:
    """Set OMP/OpenBLAS/MKL thread counts to 1 while worker processes are spawned.

    Spawned children copy the environment when they start, so their NumPy/SciPy/CasADi
    load with one thread each; this process's libraries are already loaded and are not
    affected. The previous values are restored afterwards.
    """
    with environ(dict.fromkeys(_worker.THREAD_ENV, "1")):
        yield


def _run_inprocess(
    problem: SynthesisProblem, tasks: Sequence[_Task], seed: int, factory: Callable, sink: _Sink
) -> None:
    solver = factory(problem)
    for k, theta0, origin in tasks:
        sink(_worker.run_start(solver, k, theta0, seed, origin))


def _mp_context() -> multiprocessing.context.BaseContext:
    """ "forkserver" where available (workers fork from a server that has imported the
    synthesis modules once: fast starts), else "spawn".

    The server starts with this process's environment at its first use (in
    :func:`_run_pool`, with the one-thread settings of :func:`_child_thread_env`) and
    lives as long as this process; the preload list only applies if it is not yet running.
    """
    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["mackopt.synthesis._worker"])
        return ctx
    return multiprocessing.get_context("spawn")


def _new_pool(ctx, n: int, payload: bytes, factory: Callable) -> WorkerPool:
    return WorkerPool(n, mp_context=ctx, initializer=_worker.pool_init, initargs=(payload, factory))


def _crash_record(task: _Task, seed: int, exc: BaseException) -> dict:
    k, _, origin = task
    rec = _error_record(
        k, origin, seed, f"the worker process died while running this start ({exc})"
    )
    rec["crashed"] = True
    return rec


def _run_pool(
    payload: bytes,
    tasks: Sequence[_Task],
    seed: int,
    factory: Callable,
    jobs: int,
    sink: _Sink,
) -> None:
    """Run the tasks on a process pool; a dying worker costs only the start it ran.

    At most ``jobs`` tasks are in flight. When the pool breaks, the tasks that were in
    flight are re-run one at a time in a one-worker pool: the one that kills its worker
    again gets an error record, the others their normal results; then the batch goes on
    with a new pool.
    """
    queue: deque[_Task] = deque(tasks)
    with _child_thread_env():
        ctx = _mp_context()
        idle_rounds = 0
        while queue:
            before = len(sink.ran_records)
            suspects = _pool_round(ctx, payload, queue, seed, factory, min(jobs, len(queue)), sink)
            if suspects:
                _run_isolated(ctx, payload, suspects, seed, factory, sink)
            idle_rounds = 0 if len(sink.ran_records) > before else idle_rounds + 1
            if idle_rounds >= 3:
                raise BatchError("the worker process pool keeps breaking before any start runs")


def _pool_round(ctx, payload, queue, seed, factory, n, sink) -> list[_Task]:
    pool = _new_pool(ctx, n, payload, factory)
    inflight: dict[Any, _Task] = {}
    suspects: list[_Task] = []
    clean = False
    try:
        while queue or inflight:
            while queue and len(inflight) < n and not suspects:
                task = queue.popleft()
                try:
                    fut = pool.submit(_worker.pool_task, task[0], task[1], seed, task[2])
                except BrokenProcessPool:
                    queue.appendleft(task)
                    break
                inflight[fut] = task
            if not inflight:
                break
            done, _ = wait(inflight, return_when=FIRST_COMPLETED)
            for fut in done:
                task = inflight.pop(fut)
                try:
                    rec = fut.result()
                except BrokenProcessPool:
                    suspects.append(task)
                    continue
                except Exception as exc:  # e.g. a result that cannot be unpickled
                    rec = _error_record(task[0], task[2], seed, f"{type(exc).__name__}: {exc}")
                sink(rec)
            if suspects and not inflight:
                break
        clean = True
    finally:
        if clean:
            pool.shutdown(wait=True, cancel_futures=True)
        else:  # Ctrl-C or an error: the running starts are ended, not waited for
            pool.stop()
    return sorted(suspects)


def _run_isolated(ctx, payload, suspects: list[_Task], seed, factory, sink: _Sink) -> None:
    pool = None
    try:
        for task in suspects:
            if pool is None:
                pool = _new_pool(ctx, 1, payload, factory)
            fut = pool.submit(_worker.pool_task, task[0], task[1], seed, task[2])
            try:
                rec = fut.result()
                rec["rerun_after_crash"] = True
            except BrokenProcessPool as exc:
                rec = _crash_record(task, seed, exc)
                sink.crashes += 1
                pool.shutdown(wait=True)
                pool = None
            except Exception as exc:
                rec = _error_record(task[0], task[2], seed, f"{type(exc).__name__}: {exc}")
                rec["rerun_after_crash"] = True
            sink(rec)
            if sink.crashes >= _MAX_BLIND_CRASHES and sink.successes == 0:
                raise BatchError(
                    f"worker processes died in {sink.crashes} starts and no start has "
                    "succeeded: the solver probably crashes, or the solver factory cannot be "
                    "imported in worker processes (define it in a module); try jobs=1"
                )
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)


def _run_dask(
    payload: bytes,
    fingerprint: str,
    tasks: Sequence[_Task],
    seed: int,
    factory: Callable,
    scheduler: Any,
    sink: _Sink,
) -> None:
    with dask_client(scheduler, BatchError) as (distributed, client):
        _dask_starts(distributed, client, payload, fingerprint, tasks, seed, factory, sink)


def _dask_starts(distributed, client, payload, fingerprint, tasks, seed, factory, sink) -> None:
    futures: dict[Any, _Task] = {}
    try:
        data = client.scatter(payload, broadcast=True, hash=False)
        tag = task_tag()
        for task in tasks:
            k, theta0, origin = task
            fut = client.submit(
                _worker.dask_task,
                data,
                fingerprint,
                factory,
                k,
                theta0,
                seed,
                origin,
                key=f"mackopt-start-{k:04d}-{tag}",
                pure=False,
            )
            futures[fut] = task
        for fut in distributed.as_completed(list(futures)):
            task = futures[fut]
            try:
                rec = fut.result()
            except distributed.KilledWorker as exc:
                rec = _crash_record(task, seed, exc)
            except (OSError, TimeoutError) as exc:
                raise BatchError(f"lost the Dask cluster: {type(exc).__name__}: {exc}") from None
            except Exception as exc:
                if type(exc).__name__ == "CancelledError":
                    raise BatchError(f"Dask cancelled start {task[0]}: {exc}") from None
                rec = _error_record(task[0], task[2], seed, f"{type(exc).__name__}: {exc}")
            sink(rec)
    finally:
        pending = [f for f in futures if not f.done()]
        if pending:
            with contextlib.suppress(Exception):
                client.cancel(pending)


# ---------------------------------------------------------------------------- entry point


def _default_factory() -> Callable:

    return SynthesisSolver


def _initial_theta(problem: SynthesisProblem, K: Any, i: int) -> np.ndarray:
    s = problem.structure
    if isinstance(K, (control.StateSpace, control.TransferFunction)):
        return s.params_from_ss(control.ss(K))
    if isinstance(K, dict):
        return s.params_from_ss(control.ss(K["A"], K["B"], K["C"], K["D"]))
    theta = np.asarray(K, dtype=float).ravel()
    if theta.size != s.n_params:
        raise BatchError(
            f"initial point {i} has {theta.size} parameters; the structure has {s.n_params}"
        )
    return theta


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def run_batch(
    problem: SynthesisProblem,
    n_starts: int,
    seed: int = 0,
    jobs: int | None = None,
    scheduler: Any = None,
    out_dir: str | Path | None = None,
    initial: Sequence[Any] = (),
    progress: bool | Callable[[str], None] | None = True,
    solver_factory: Callable[[SynthesisProblem], Any] | None = None,
    retry_errors: bool = False,
    fresh: bool = False,
    resume_anyway: bool = False,
) -> BatchResult:
    """Run ``n_starts`` solves of ``problem`` and return the records and the best one.

    Parameters
    ----------
    n_starts:
        Total number of starts, the ``initial`` controllers included.
    seed:
        Seed of the random initial points: start ``k >= len(initial)`` begins at
        ``solver.initial_point(k, seed)``.
    jobs:
        Local worker processes (default: the usable cores; 1: in this process, no pool).
        Ignored with ``scheduler``.
    scheduler:
        Address of a Dask distributed scheduler (``"tcp://host:8786"``) or a
        ``distributed.Client``: run the starts on that cluster.
    out_dir:
        Directory for ``batch.json``, ``starts/start_NNNN.json`` and ``summary.json``;
        an existing directory of the same batch is resumed, one of another batch is a
        :class:`BatchError`. None: keep nothing on disk.
    initial:
        Initial controllers, run first: parameter vectors of the structure,
        python-control systems or dicts with A, B, C, D.
    progress:
        True (or None): one line per finished start, ``[3/8] start 2: objective 0.7336
        verified (15.6 s); elapsed 47 s, ~1 min left``, and the resume and warning lines to
        the logger ``mackopt.synthesis.multistart`` (INFO; warnings at WARNING); a callable
        receives the same lines instead; False: none.
    solver_factory:
        ``factory(problem)`` returns an object with ``initial_point(k, seed)`` and
        ``solve(theta0, keep_initial=False) -> StartResult`` (``keep_initial=True`` for the
        starts from ``initial``: a verified initial controller is itself a candidate);
        default :class:`mackopt.synthesis.nlp.SynthesisSolver`.
        It must be picklable (a module-level class or function) for jobs > 1 and Dask.
    retry_errors:
        On resume, re-run the starts whose record has ``status = "error"``.
    fresh:
        Remove the records in ``out_dir`` and start afresh (``--fresh``).
    resume_anyway:
        Resume records made with other software versions (:func:`batch_versions`) instead
        of refusing them with :class:`~mackopt.errors.StaleRecordsError`
        (``--resume-anyway``).
    """
    t_start = time.perf_counter()
    if isinstance(n_starts, bool) or not isinstance(n_starts, (int, np.integer)) or n_starts < 1:
        raise BatchError(f"n_starts must be a positive integer, got {n_starts!r}")
    n_starts = int(n_starts)
    if jobs is not None and (isinstance(jobs, bool) or int(jobs) < 1):
        raise BatchError(f"jobs must be a positive integer, got {jobs!r}")
    factory = solver_factory if solver_factory is not None else _default_factory()
    log = reporter(progress, logger)
    thetas = [_initial_theta(problem, K, i) for i, K in enumerate(initial)]
    if len(thetas) > n_starts:
        raise BatchError(
            f"{len(thetas)} initial controllers but only {n_starts} starts: "
            "the initial controllers count as starts"
        )

    pfp = problem_fingerprint(problem)
    init_digest = hashlib.sha256(json.dumps([t.tolist() for t in thetas]).encode()).hexdigest()[:32]
    solver_name = _worker.factory_name(factory)
    fp = hashlib.sha256(
        json.dumps([FORMAT, pfp, int(seed), init_digest, solver_name]).encode()
    ).hexdigest()
    meta = {
        "format": FORMAT,
        "fingerprint": fp,
        "problem_fingerprint": pfp,
        "problem": problem.name,
        "seed": int(seed),
        "initial": init_digest,
        "n_initial": len(thetas),
        "solver": solver_name,
        "options": json.loads(json.dumps(dataclasses.asdict(problem.options), default=repr)),
        "versions": batch_versions(),
        "n_starts": n_starts,
    }
    if fresh and resume_anyway:
        raise BatchError("fresh and resume_anyway exclude each other (--fresh, --resume-anyway)")
    store = _Store(out_dir, meta, log)
    store.open(fresh=fresh, resume_anyway=resume_anyway)
    records = store.finished(n_starts, retry_errors)
    n_resumed = len(records)
    if n_resumed:
        log(f"resuming {store.dir}: {n_resumed} of {n_starts} starts already finished")

    tasks: list[_Task] = []
    for k in range(n_starts):
        if k in records:
            continue
        if k < len(thetas):
            tasks.append((k, thetas[k], "initial"))
        else:
            tasks.append((k, None, "random"))

    sink = _Sink(store, records, n_starts, log, fp, Progress(len(tasks), start=t_start))
    if scheduler is not None:
        backend = "dask"
        n_workers = None
    else:
        n_workers = _cpu_count() if jobs is None else int(jobs)
        backend = "in-process" if n_workers == 1 else "process-pool"
    if tasks and backend != "dask" and solver_factory is None:
        check_batch_memory(problem, min(n_workers, len(tasks)))
    if tasks:
        if backend == "dask":
            _run_dask(encode_problem(problem), pfp, tasks, int(seed), factory, scheduler, sink)
        elif backend == "in-process":
            _run_inprocess(problem, tasks, int(seed), factory, sink)
        else:
            _run_pool(encode_problem(problem), tasks, int(seed), factory, n_workers, sink)

    recs = [records[k] for k in sorted(records)]
    best = _select(recs, verified=True)
    best_unv = _select(recs, verified=False)
    n_verified = sum(1 for r in recs if r.get("status") == "ok" and r.get("verified"))
    wall = time.perf_counter() - t_start
    summary = {
        "problem": problem.name,
        "starts": n_starts,
        "finished": len(recs),
        "succeeded": sum(1 for r in recs if r.get("status") == "ok"),
        "verified": n_verified,
        "errors": sum(1 for r in recs if r.get("status") == "error"),
        "ran_away": sum(1 for r in recs if ran_away(r)),
        "crashed": [r["start"] for r in recs if r.get("crashed")],
        "rerun_after_crash": [r["start"] for r in recs if r.get("rerun_after_crash")],
        "resumed": n_resumed,
        "ran": len(sink.ran_records),
        "wall_time_s": wall,
        "solve_time_s": float(
            sum(r.get("time_s") or r.get("wall_s") or 0.0 for r in sink.ran_records)
        ),
        "best_start": best["start"] if best else None,
        "best_objective": _objective(best) if best else None,
        "best_unverified_start": best_unv["start"] if best_unv else None,
        "best_unverified_objective": _objective(best_unv) if best_unv else None,
        "seed": int(seed),
        "backend": backend,
        "jobs": n_workers,
        "out_dir": str(store.dir) if store.dir is not None else None,
        "fingerprint": fp,
    }
    store.write_summary(summary, best, best_unv)
    return BatchResult(
        records=recs,
        best_verified=best,
        best_unverified=best_unv,
        n_verified=n_verified,
        wall_time_s=wall,
        summary=summary,
        out_dir=store.dir,
    )


def synthesize(
    problem: SynthesisProblem,
    starts: int = 10,
    *,
    seed: int = 0,
    jobs: int | None = 1,
    initial: Sequence[Any] = (),
    out_dir: str | Path | None = None,
    scheduler: Any = None,
    progress: bool | Callable[[str], None] | None = True,
) -> BatchResult:
    """Structured synthesis of ``problem`` from ``starts`` starts: the Python face of
    ``mackopt synth``.

    The starts are the ``initial`` controllers (``StateSpace`` or parameter vectors) first,
    then seeded random ones (``seed``); each is solved by IPOPT and its controller verified
    exactly (closed-loop poles, H-infinity by SLICOT, H2 by a Lyapunov solve). ``jobs``: local
    worker processes (1: in this process; None: all cores); ``scheduler``: a Dask cluster
    instead. With ``out_dir`` every start is kept as one JSON record and a rerun resumes.
    ``progress``: as for :func:`run_batch` (default: one line per start to the logger
    ``mackopt.synthesis.multistart``, shown with ``logging.basicConfig(level=logging.INFO)``).
    Returns the batch; ``result.best_controller()`` is the best verified controller.
    """
    return run_batch(
        problem,
        starts,
        seed=seed,
        jobs=jobs,
        scheduler=scheduler,
        out_dir=out_dir,
        initial=initial,
        progress=progress,
    )
