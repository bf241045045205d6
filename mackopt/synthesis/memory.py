"""The memory a synthesis problem needs, estimated before its NLP is built, and the check
that refuses a batch whose workers together would exceed the available memory.

The estimate follows what the NLP holds (measured on random stable plants of 20-640
states and on ROM sets of up to 472 states, 2-26 requirements; docs/reliability.md):

* an ``h2`` requirement: its closed-loop channel reduced to the states structurally
  reachable from ``w`` and observable from ``z`` (as the eliminated-Gramian formulation
  does), ``n`` states, costs about ``n^2 (1000 + 48 p)`` bytes for ``p`` controller
  parameters (the dense closed-loop matrices, their ``p`` derivative stacks and factors);
* an ``hinf`` requirement: its weighted closed loop of ``n`` states, about ``1000 n^2``
  bytes (its graph on the frequency grid and the exact norm's Hamiltonian);
* each requirement: 10 MB of graph and solver state besides.

The estimate was 0.8 to 1.7 times the measured growth of the resident memory (it errs on
the large side where several requirements share one channel).
"""

from __future__ import annotations

import control
import numpy as np

from mackopt._env import available_memory
from mackopt.errors import BatchError
from mackopt.lti import ss_matrices, structural_reduction
from mackopt.synthesis.requirements import SynthesisProblem
from mackopt.synthesis.weighting import weighted_channel_plant

__all__ = ["channel_states", "estimate_bytes", "check_batch_memory"]

_GIB = 2.0**30
_PER_REQUIREMENT = 10e6
_H2_PER_STATE2 = 1000.0
_H2_PER_STATE2_PARAM = 48.0
_HINF_PER_STATE2 = 1000.0


def channel_states(problem: SynthesisProblem, index: int) -> int:
    """States of requirement ``index``'s weighted closed loop (plant, weights, controller)
    that are structurally reachable from its inputs and observable from its outputs, for a
    controller whose matrices are full (an upper bound for sparse structures): the zero
    pattern of the numeric closed loop with a controller of random entries."""
    req = problem.requirements[index]
    wp = weighted_channel_plant(problem.plant, req)
    st = problem.structure
    rng = np.random.default_rng(0)
    nk, ny, nu = st.order, wp.C2.shape[0], wp.B2.shape[1]
    Dk = np.zeros((nu, ny)) if st.strictly_proper else rng.normal(size=(nu, ny))
    K = control.ss(rng.normal(size=(nk, nk)), rng.normal(size=(nk, ny)),
                   rng.normal(size=(nu, nk)), Dk)  # fmt: skip
    A, B, C, _ = ss_matrices(wp.closed_loop(K))
    return int(structural_reduction(A != 0, B != 0, C != 0).size)


def estimate_bytes(problem: SynthesisProblem) -> float:
    """Estimated peak memory (bytes) that one solver of ``problem`` adds to its process
    (the module docstring says what is counted)."""
    p = problem.structure.n_params
    total = 0.0
    for i, req in enumerate(problem.requirements):
        n = channel_states(problem, i)
        if req.kind == "h2":
            total += n * n * (_H2_PER_STATE2 + _H2_PER_STATE2_PARAM * p)
        else:
            total += n * n * _HINF_PER_STATE2
        total += _PER_REQUIREMENT
    return total


def check_batch_memory(problem: SynthesisProblem, processes: int) -> float:
    """Refuse (:class:`BatchError`) a batch of ``processes`` processes that each build a
    solver of ``problem`` when their estimated memory together exceeds the available
    memory (``MemAvailable``), naming the estimate and the ways on; returns the estimate
    per process (bytes)."""
    each = estimate_bytes(problem)
    avail = available_memory()
    if processes * each > avail:
        fits = int(avail // each)
        fewer = f"jobs = {fits} (--jobs {fits})" if fits >= 1 else "a smaller problem"
        raise BatchError(
            f"problem {problem.name!r}: {processes} solver process(es) need about "
            f"{processes * each / _GIB:.1f} GiB ({each / _GIB:.2f} GiB each), more than the "
            f"{avail / _GIB:.1f} GiB available; use {fewer}, lower ROM orders or fewer "
            "requirements, or a Dask cluster (--scheduler)"
        )
    return each
