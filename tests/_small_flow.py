"""Small stand-ins of the flow model for the kill-and-resume tests, and their driver.

``python tests/_small_flow.py KIND OUT PAUSE`` runs the frequency sweep (``sweep``), the
resolvent sweep (``resolvent``) or the impulse run (``impulse``) of :func:`model` into
``OUT``, sleeping ``PAUSE`` seconds after each result is written (so that a test can kill
the process between two results).
"""

from __future__ import annotations

import sys
import time

import numpy as np
import scipy.sparse as sp

from mackopt.flow.ns.impulse import run_impulse
from mackopt.flow.ns.resolvent import ChuNorm
from mackopt.flow.ns.resolvent_sweep import run_resolvent_sweep
from mackopt.flow.ns.sweep import SweepModel, run_sweep

OMEGAS = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
DT, SAMPLES, EVERY = 0.5, 240, 20


def model(n: int = 40, seed: int = 0) -> SweepModel:
    """A stable sparse model: a banded ``A`` with eigenvalues in ``Re s <= -0.2``."""
    rng = np.random.default_rng(seed)
    off = 0.4 * rng.standard_normal((2, n - 1))
    A = sp.diags([off[0], -0.6 - rng.random(n), off[1]], [-1, 0, 1]).toarray()
    A -= (np.max(np.linalg.eigvals(A).real) + 0.2) * np.eye(n)
    C = np.zeros((3, n))
    C[0, 5], C[1, n // 2], C[2, n - 5] = 1.0, 1.0, 1.0
    return SweepModel(
        sp.csc_matrix(A),
        rng.standard_normal((n, 2)),
        sp.csr_matrix(C),
        ["w", "u"],
        ["y", "z1", "z2"],
        profile="small",
        case="small",
    )


def norm(n: int = 40, m: int = 8) -> ChuNorm:
    """Energy norm ``I``, forcing of ``m`` unknowns spread over the first ``2 m`` states."""
    rows = np.arange(0, 2 * m, 2)
    P = sp.csr_matrix((np.ones(m), (rows, np.arange(m))), shape=(n, m))
    return ChuNorm(sp.identity(n, format="csr"), P, np.ones(m), np.arange(m // 2), None)


def run(kind: str, out: str, pause: float = 0.0) -> None:
    """Run ``kind`` into ``out``, ``pause`` seconds after each written result."""

    def log(line: str) -> None:
        if pause and ("omega =" in line or "F =" in line or "checkpoint at" in line):
            time.sleep(pause)

    m = model()
    if kind == "sweep":
        run_sweep(m, OMEGAS, out, log=log)
    elif kind == "resolvent":
        run_resolvent_sweep(m.A, norm(), OMEGAS, out, log=log)
    elif kind == "impulse":
        run_impulse(m, DT, SAMPLES, out, checkpoint_every=EVERY, log=log)
    else:
        raise SystemExit(f"unknown kind {kind!r}")


if __name__ == "__main__":
    run(sys.argv[1], sys.argv[2], float(sys.argv[3]))
