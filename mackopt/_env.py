"""Temporary environment variables (for libraries that read their settings from the
environment: MKL PARDISO's out-of-core mode, thread counts of spawned workers), and the
memory available to a new allocation."""

from __future__ import annotations

import contextlib
import os
import signal
from collections.abc import Iterator, Mapping
from concurrent.futures import Executor

import threadpoolctl


@contextlib.contextmanager
def environ(values: Mapping[str, str]) -> Iterator[None]:
    """Set the variables ``values`` for the body of the ``with`` block; restore the previous
    values (or their absence) afterwards, also on an exception."""
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, old in saved.items():
            if old is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = old


THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
"""The thread-count variables of the BLAS/OpenMP libraries numpy, scipy and CasADi use."""


def limit_worker_threads() -> None:
    """One BLAS/OpenMP thread in this (worker) process: the thread-count variables for the
    libraries loaded later, and ``threadpoolctl`` for those already loaded (a variable set
    after numpy is loaded does nothing). The initializer of every worker pool (with
    :func:`pool_worker_init` for the local process pools)."""
    for var in THREAD_VARS:
        os.environ[var] = "1"
    threadpoolctl.threadpool_limits(1)


def pool_worker_init() -> None:
    """The initializer of a local process pool: :func:`limit_worker_threads`, and Ctrl-C
    (SIGINT) ignored in the worker: the parent process handles it and ends the pool
    (:func:`stop_pool`), so no worker prints a traceback."""
    limit_worker_threads()
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def stop_pool(pool: Executor) -> None:
    """End a process pool at once after Ctrl-C: the pending tasks cancelled, the running
    workers terminated (their work is lost; what was written before stays)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        proc.terminate()


def available_memory() -> float:
    """Bytes available to a new allocation: ``MemAvailable`` (/proc/meminfo), else the
    physical memory (``os.sysconf``), else infinity."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:  # pragma: no cover - not Linux
        pass
    try:  # pragma: no cover
        return float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover
        return float("inf")
