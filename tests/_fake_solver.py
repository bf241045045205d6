"""A fast, deterministic stand-in for ``SynthesisSolver`` (multistart and CLI tests).

``FakeFactory(...)`` is picklable, so it works as ``solver_factory`` in worker processes
and on Dask workers (this folder is on ``sys.path`` under pytest and spawned children
inherit it). The solver knows the start index from the preceding ``initial_point`` call.
"""

from __future__ import annotations

import multiprocessing
import os
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class FakeResult:
    """What ``SynthesisSolver.solve`` returns, reduced to ``to_dict``."""

    data: dict

    def to_dict(self) -> dict:
        return self.data


@dataclass
class FakeFactory:
    """Builds :class:`FakeSolver`; the options select failures by start index.

    ``raise_on``: starts whose solve raises; ``crash_on``: starts whose solve kills the
    worker process (only outside the main process); ``verify_below``: objectives below it
    are "verified"; ``build_error``: the constructor raises; ``hold_on``: pairs
    ``(start, attempts)``: the first ``attempts`` solves of that start (in a worker process)
    write ``hold_dir/start_<k>.<attempt>.pid`` holding the worker's pid and wait 60 s, to be
    killed from outside; ``calls``: start indices solved (in-process runs only).
    """

    raise_on: tuple[int, ...] = ()
    crash_on: tuple[int, ...] = ()
    delay: float = 0.0
    verify_below: float = 2.0
    build_error: str | None = None
    hold_on: tuple[tuple[int, int], ...] = ()
    hold_dir: str | None = None
    calls: list = field(default_factory=list)

    def __call__(self, problem) -> FakeSolver:
        return FakeSolver(problem, self)


class FakeSolver:
    """Objective ``1 + |theta0|^2 / n``; result theta ``theta0 / 2``."""

    def __init__(self, problem, factory: FakeFactory) -> None:
        if factory.build_error:
            raise RuntimeError(factory.build_error)
        self.problem = problem
        self.f = factory
        self.n = problem.structure.n_params
        self.build_id = f"{os.getpid()}-{uuid.uuid4().hex[:8]}"
        self._k: int | None = None

    def _hold(self, k: int | None) -> None:
        holds = dict(self.f.hold_on)
        if k not in holds or multiprocessing.parent_process() is None:
            return
        d = Path(self.f.hold_dir)
        attempt = len(list(d.glob(f"start_{k}.*.pid"))) + 1
        if attempt > holds[k]:
            return
        tmp = d / f"start_{k}.{attempt}.tmp"
        tmp.write_text(str(os.getpid()))
        os.replace(tmp, d / f"start_{k}.{attempt}.pid")
        time.sleep(60.0)  # killed before this ends

    def initial_point(self, k: int, seed: int) -> np.ndarray:
        self._k = k
        return np.random.default_rng([seed, k]).normal(size=self.n)

    def solve(self, theta0: np.ndarray, keep_initial: bool = False) -> FakeResult:
        k, self._k = self._k, None
        self.f.calls.append(k)
        if self.f.delay:
            time.sleep(self.f.delay)
        self._hold(k)
        if k in self.f.crash_on:
            if multiprocessing.parent_process() is None:
                raise RuntimeError("FakeSolver refuses to kill the main process")
            os._exit(3)
        if k in self.f.raise_on:
            raise ValueError(f"fake failure in start {k}")
        theta = np.asarray(theta0, float) / 2
        obj = float(1 + np.sum(np.asarray(theta0) ** 2) / self.n)
        A, B, C, D = (np.asarray(m, float) for m in self.problem.structure.matrices(theta))
        cons = {r.name: 0.5 * obj for r in self.problem.requirements if r.role == "constraint"}
        return FakeResult(
            {
                "theta": theta.tolist(),
                "controller": {"A": A.tolist(), "B": B.tolist(), "C": C.tolist(), "D": D.tolist()},
                "objective": obj,
                "constraints": cons,
                "verified": obj < self.f.verify_below,
                "verification": {"build_id": self.build_id, "pid": os.getpid()},
                "ipopt_status": "Solve_Succeeded",
                "iterations": 7,
                "time_s": 0.01,
            }
        )
