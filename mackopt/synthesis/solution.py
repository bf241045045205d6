"""What a synthesis start returns: :class:`StartResult` (controller parameters, verification,
IPOPT status, iterations, timings; JSON-able) and the rule that picks the iterate a start
reports (:func:`reported_iterate`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control
import numpy as np

from mackopt.lti import ss_matrices
from mackopt.synthesis.verify import Verification, jsonable

__all__ = [
    "StartResult",
]


@dataclass
class StartResult:
    """Outcome of one start (JSON-able through :meth:`to_dict`)."""

    theta: np.ndarray
    controller: control.StateSpace
    objective: float
    constraints: dict[str, float]
    verified: bool
    verification: Verification
    ipopt_status: str
    iterations: int
    time_s: float
    grid_rounds: int = 0
    grid_size: int = 0
    nlp_objective: float = float("nan")
    history: list[dict] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    #: a solve of this start was diagnosed as running away (a controller pole leaving the
    #: plant's band while the objective keeps falling: no attained optimum; see
    #: ``SynthesisSolver._runaway``); the start reports its best verified controller
    ran_away: bool = False

    def to_dict(self) -> dict:
        A, B, C, D = ss_matrices(self.controller)
        return jsonable(
            {
                "theta": np.asarray(self.theta).tolist(),
                "controller": {
                    "A": A.tolist(),
                    "B": B.tolist(),
                    "C": C.tolist(),
                    "D": D.tolist(),
                },
                "objective": self.objective,
                "constraints": self.constraints,
                "verified": self.verified,
                "verification": self.verification.to_dict(),
                "ipopt_status": self.ipopt_status,
                "iterations": self.iterations,
                "time_s": self.time_s,
                "grid_rounds": self.grid_rounds,
                "grid_size": self.grid_size,
                "history": self.history,
                "notes": self.notes,
                "ran_away": self.ran_away,
            }
        )


def reported_iterate(
    theta: np.ndarray, ver: Verification, status: str, best: tuple | None
) -> tuple:
    """(theta, verification, status) a start reports: its last solve's, unless an earlier
    solve gave a verified controller and the last one is not verified or is worse (a start
    reports the best verified controller of all its solves)."""
    if best is not None and (not ver.verified or best[1].objective < ver.objective):
        return best
    return theta, ver, status
