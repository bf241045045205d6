"""Temporary environment variables (for libraries that read their settings from the
environment: MKL PARDISO's out-of-core mode, thread counts of spawned workers), and the
memory available to a new allocation, and the local worker pool that ends at once on
Ctrl-C."""

from __future__ import annotations

import contextlib
import multiprocessing
import multiprocessing.context
import os
import signal
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import ProcessPoolExecutor
from typing import Any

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
    """The default initializer of a :class:`WorkerPool`: :func:`limit_worker_threads`, and
    Ctrl-C (SIGINT) ignored in the worker: the parent process handles it and ends the pool
    (:meth:`WorkerPool.stop`), so no worker prints a traceback."""
    limit_worker_threads()
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _recording_context(base: multiprocessing.context.BaseContext) -> Any:
    """A copy of the multiprocessing context ``base`` that keeps every process it creates
    (in the attribute ``created``)."""

    class Recording(type(base)):  # type: ignore[misc, valid-type]
        def Process(self, *args: Any, **kwargs: Any) -> Any:  # noqa: N802 (context API)
            proc = super().Process(*args, **kwargs)
            self.created.append(proc)
            return proc

    ctx = Recording()
    ctx.created = []
    return ctx


class WorkerPool(ProcessPoolExecutor):
    """A local process pool that can be ended at once (:meth:`stop`, after Ctrl-C).

    Parameters
    ----------
    max_workers
        Number of worker processes.
    mp_context
        The multiprocessing context (start method) of the workers; the default one if None.
    initializer, initargs
        Run in each worker before its first task; the default :func:`pool_worker_init`
        limits the worker to one BLAS thread and leaves Ctrl-C to the parent.
    """

    def __init__(
        self,
        max_workers: int,
        mp_context: multiprocessing.context.BaseContext | None = None,
        initializer: Callable[..., object] | None = pool_worker_init,
        initargs: tuple = (),
    ) -> None:
        base = mp_context or multiprocessing.get_context(multiprocessing.get_start_method())
        self._recording = _recording_context(base)
        super().__init__(
            max_workers, mp_context=self._recording, initializer=initializer, initargs=initargs
        )

    def stop(self) -> None:
        """End the pool at once: the pending tasks cancelled, the running workers killed
        (SIGKILL: their work is lost, what they wrote before stays; a worker that ignores
        SIGTERM, as every child of a process that ignores it does, ends too)."""
        self.shutdown(wait=False, cancel_futures=True)
        for proc in self._recording.created:
            if proc.is_alive():
                proc.kill()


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
