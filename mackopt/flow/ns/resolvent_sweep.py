"""Resumable, parallel sweep of optimal resolvent gains over frequency (``mackopt flow
resolvent``): :func:`~mackopt.flow.ns.resolvent.resolvent_gain` at each frequency (one complex
LU and ARPACK each), in worker processes or as tasks on a Dask cluster, one small file per
frequency written as it finishes, so an interrupted sweep resumes where it stopped.

Directory layout of ``out`` (the layout of :mod:`mackopt.flow.ns.sweep`)::

    meta.json          fingerprint (sha256 of A, the norm's L, P, w_f, k and tol) and the
                       caller's description (case, profile, sub-domain)
    model.npz          A, L, P, w_f read once by each worker process (deleted when complete)
    freq/g_<omega>.npz one frequency: omega, gains (k), t_lu, t_arpack, n_apply, time_s,
                       fingerprint

Frequencies ``omega`` in ``U_inf/delta0*`` (= the paper's F); gains ``sigma_k =
||q||_E/||f||_F`` (Chu energy over momentum-forcing energy).
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Callable
from concurrent.futures import as_completed
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from mackopt._dask import dask_map
from mackopt._env import WorkerPool
from mackopt._npz import write_npz_atomic
from mackopt._progress import Progress, reporter
from mackopt.errors import FlowError
from mackopt.flow.ns.linsolve import check_workers_memory
from mackopt.flow.ns.resolvent import ChuNorm, resolvent_gain
from mackopt.flow.ns.sweep import (
    FREQ_DIR,
    META,
    check_omegas,
    done_files,
    freq_name,
    frequency_file,
    has_frequency,
    hash_sparse,
    prepare_dir,
    sparse_arrays,
    sparse_from,
)

__all__ = ["run_resolvent_sweep", "load_gains"]

logger = logging.getLogger(__name__)

MODEL = "model.npz"
_CACHE: dict[str, tuple] = {}


def _fingerprint(A: sp.spmatrix, norm: ChuNorm, k: int, tol: float) -> str:
    h = hashlib.sha256()
    for M in (sp.csc_matrix(A), sp.csr_matrix(norm.L), sp.csr_matrix(norm.P)):
        hash_sparse(h, M)
    h.update(np.ascontiguousarray(norm.w_f, dtype=float).tobytes())
    h.update(repr((int(k), float(tol))).encode())
    return h.hexdigest()


def _light(norm: ChuNorm) -> ChuNorm:
    """The norm without its operator (what :func:`resolvent_gain` uses, cheap to send)."""
    return ChuNorm(norm.L, norm.P, norm.w_f, norm.points, None)  # type: ignore[arg-type]


def _save(path: Path, A: sp.spmatrix, norm: ChuNorm) -> None:
    write_npz_atomic(
        path,
        {
            "w_f": norm.w_f,
            "points": norm.points,
            **sparse_arrays("A", sp.csc_matrix(A)),
            **sparse_arrays("L", sp.csr_matrix(norm.L)),
            **sparse_arrays("P", sp.csr_matrix(norm.P)),
        },
    )


def _load(path: str) -> tuple[sp.spmatrix, ChuNorm]:
    with np.load(path) as d:
        A = sparse_from(d, "A", sp.csc_matrix)
        norm = ChuNorm(sparse_from(d, "L"), sparse_from(d, "P"), d["w_f"], d["points"], None)
        return A, norm  # type: ignore[return-value]


def _gain(A, norm, omega: float, k: int, tol: float, ordering: str) -> tuple:
    t0 = time.perf_counter()
    r = resolvent_gain(A, norm, omega, k=k, tol=tol, ordering=ordering)
    return omega, r.gains, r.t_lu, r.t_arpack, r.n_apply, time.perf_counter() - t0


def _worker(path: str, omega: float, k: int, tol: float, ordering: str) -> tuple:
    """One frequency in a worker process: the matrices are read once per process."""
    if path not in _CACHE:
        _CACHE.clear()
        _CACHE[path] = _load(path)
    return _gain(*_CACHE[path], omega, k, tol, ordering)


def _dask_gain(data, omega: float, k: int, tol: float, ordering: str) -> tuple:
    return _gain(*data, omega, k, tol, ordering)


def run_resolvent_sweep(
    A: sp.spmatrix,
    norm: ChuNorm,
    omegas,
    out: str | Path,
    *,
    k: int = 1,
    jobs: int = 1,
    scheduler: Any = None,
    log: Callable[[str], None] | None = None,
    meta: dict | None = None,
    tol: float = 1e-12,
    ordering: str = "NATURAL",
    fresh: bool = False,
    resume_anyway: bool = False,
) -> dict:
    """The ``k`` leading resolvent gains at each of ``omegas`` [U_inf/delta0*] into ``out``
    (see the module doc): ``jobs`` worker processes (1: in this process; each holds one
    complex LU, ~9-10 GiB on the default profile) or, with ``scheduler`` (a Dask address or
    ``distributed.Client``), tasks on that cluster (A and the norm scattered once); one log
    line per finished frequency with the elapsed time and an estimate of the time left (to
    ``log`` if given, else the logger ``mackopt.flow.ns.resolvent_sweep`` at INFO;
    ``log=False``: none); frequencies already in ``out`` are skipped and a directory
    of another model is an error, one of other software versions too unless
    ``resume_anyway`` (``fresh``: remove its records first; :func:`mackopt.records.check_versions`).
    ``meta``: JSON-able description kept in ``meta.json``.
    Returns every frequency of ``out`` (sorted): ``omegas``, ``gains`` (n, k), ``t_lu``,
    ``t_arpack``, ``n_apply``, and ``computed``, ``skipped``, ``time_s``."""
    if int(jobs) < 1:
        raise FlowError(f"jobs must be >= 1, got {jobs}")
    m = norm.P.shape[1]
    if not 0 < int(k) < m - 1:
        raise FlowError(f"k must lie in (0, {m - 1}): the sub-domain has {m} forcing unknowns")
    out = Path(out)
    om = check_omegas(omegas)
    fp = _fingerprint(A, norm, k, tol)
    say = reporter(log, logger)
    prepare_dir(
        out,
        {
            "fingerprint": fp,
            "n": int(A.shape[0]),
            "forcing_unknowns": int(m),
            "k": int(k),
            "tol": tol,
            **(meta or {}),
        },
        fresh=fresh,
        resume_anyway=resume_anyway,
        log=say,
    )
    done = done_files(out, fp, "g", log=say)
    todo = [float(w) for w in om if not has_frequency(done, w)]
    skipped = [float(w) for w in om if has_frequency(done, w)]
    t0 = time.perf_counter()
    prog = Progress(len(todo), start=t0)
    say(
        f"resolvent sweep: {len(todo)} of {om.size} frequencies to compute ({len(skipped)} "
        f"already in {out}), n = {A.shape[0]}, {m} forcing unknowns, k = {k}, jobs = {jobs}"
        + (", Dask" if scheduler is not None else "")
    )
    computed: list[float] = []

    def finish(w, gains, t_lu, t_arpack, n_apply, dt) -> None:
        path = out / FREQ_DIR / freq_name(w, "g")
        write_npz_atomic(
            path,
            {
                "omega": w,
                "gains": gains,
                "t_lu": t_lu,
                "t_arpack": t_arpack,
                "n_apply": n_apply,
                "time_s": dt,
                "fingerprint": fp,
            },
        )
        computed.append(float(w))
        say(
            f"  [{len(computed) + len(skipped)}/{om.size}] F = {w:.6g}: sigma_1 = {gains[0]:.6g} "
            f"(LU {t_lu:.1f} s, ARPACK {t_arpack:.1f} s, {n_apply} applications; "
            f"{prog.step()})"
        )

    if todo and scheduler is not None:
        items = [(w, int(k), tol, ordering) for w in todo]
        for res in dask_map(scheduler, FlowError, _dask_gain, (A, _light(norm)), items, "gain"):
            finish(*res)
    elif todo and int(jobs) == 1:
        for w in todo:
            finish(*_gain(A, norm, w, int(k), tol, ordering))
    elif todo:
        n_workers = min(int(jobs), len(todo))
        check_workers_memory(A, todo[0], n_workers, "resolvent sweep")
        mpath = out / MODEL
        _save(mpath, A, norm)
        try:
            with WorkerPool(n_workers) as pool:
                try:
                    futs = [
                        pool.submit(_worker, str(mpath), w, int(k), tol, ordering) for w in todo
                    ]
                    for f in as_completed(futs):
                        finish(*f.result())
                except KeyboardInterrupt:
                    pool.stop()
                    raise
        finally:
            mpath.unlink(missing_ok=True)
    res = load_gains(out)
    res.update(computed=computed, skipped=skipped, time_s=time.perf_counter() - t0)
    say(
        f"resolvent sweep done in {res['time_s']:.1f} s ({len(res['omegas'])} frequencies in {out})"
    )
    return res


def load_gains(out: str | Path) -> dict:
    """Every frequency of the resolvent sweep directory ``out``, sorted by omega:
    ``omegas``, ``gains`` (n, k), ``t_lu``, ``t_arpack``, ``n_apply``, ``time_s``."""
    out = Path(out)
    meta_path = out / META
    if not meta_path.exists():
        raise FlowError(f"{out} is not a resolvent sweep directory (no meta.json)")
    fp = json.loads(meta_path.read_text())["fingerprint"]
    done = done_files(out, fp, "g")
    om = sorted(done)
    rows = []
    for w in om:
        check = frequency_file(done[w])
        keys = ("gains", "t_lu", "t_arpack", "n_apply", "time_s")
        check.keys(keys)
        rows.append({n: check.arrays[n] for n in keys})
    return {
        "omegas": [float(w) for w in om],
        "gains": [np.asarray(r["gains"]).tolist() for r in rows],
        **{n: [float(r[n]) for r in rows] for n in ("t_lu", "t_arpack", "time_s")},
        "n_apply": [int(r["n_apply"]) for r in rows],
    }
