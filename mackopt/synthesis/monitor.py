"""IPOPT monitoring: :class:`DivergenceWatch`, the iteration callback that stops a solve whose
multipliers explode or whose infeasibility does not fall for ``patience`` iterations, and
that tests the iterates for a verified controller every few feasible iterations.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np


class DivergenceWatch(ca.Callback):
    """IPOPT iteration callback that stops a diverging solve: the primal infeasibility
    (largest bound violation of g) has stayed above ``limit`` for ``patience`` iterations,
    or the largest constraint multiplier has stayed above ``lam_limit`` for
    ``lam_patience`` iterations. The iterate has then left the region where the lifted
    responses and the Lyapunov certificate mean anything, and IPOPT spends its time in
    heavily regularized factorizations (measured on the paper-size problem: 0.9 s per
    iteration against 0.05 s; in the second case multipliers 1e7 -> 1e11 within ten
    iterations, 1-3.6 s each, until the 120 s wall-time limit, while they stay below 1e4
    on solves that converge, the problem being scaled). The start is better restarted.
    Deterministic (no timing) unless a ``deadline`` is set. ``reason`` names the test that
    fired."""

    def __init__(
        self,
        name: str,
        nx: int,
        ng: int,
        np_: int,
        limit=10.0,
        patience=10,
        lam_limit=1e7,
        lam_patience=5,
        runaway=None,
        runaway_patience=15,
        runaway_feas=1e-3,
    ):
        ca.Callback.__init__(self)
        self._dims = [nx, 1, ng, nx, ng, np_]
        self.limit, self.patience = float(limit), int(patience)
        self.lam_limit, self.lam_patience = float(lam_limit), int(lam_patience)
        self.runaway, self.runaway_patience = runaway, int(runaway_patience)
        self.runaway_feas = float(runaway_feas)
        #: optional test ``x -> bool`` checked every ``verified_every`` iterations with
        #: violation < ``verified_feas``; True stops the solve (``Stopped_Verified``). Set
        #: per call (see ``SynthesisSolver._call``), for the polish of a run-away stall.
        self.verified = None
        self.verified_every, self.verified_feas = 5, 1e-2
        #: optional ``time.monotonic()`` value past which the solve stops
        #: (``Stopped_Wall_Limit``): the start's ``max_wall_s``, set per call
        self.deadline: float | None = None
        self.reason: str | None = None
        self.reset(np.full(ng, -np.inf), np.full(ng, np.inf))
        self.construct(name, {})

    def reset(self, lbg: np.ndarray, ubg: np.ndarray) -> None:
        self.lbg, self.ubg = np.asarray(lbg, float), np.asarray(ubg, float)
        self.count = self.lam_count = self.run_count = self.iter = 0
        self.stopped, self.reason = False, None

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self._dims[i], 1)

    def eval(self, arg):
        g = np.array(arg[2]).ravel()
        viol = float(np.max(np.maximum(self.lbg - g, g - self.ubg), initial=0.0))
        self.count = self.count + 1 if viol > self.limit else 0
        lam = float(np.max(np.abs(np.array(arg[4]).ravel()), initial=0.0))
        self.lam_count = self.lam_count + 1 if lam > self.lam_limit else 0
        if self.runaway is not None:
            away = self.runaway(np.array(arg[0]).ravel())
            self.run_count = self.run_count + 1 if away else 0
        fired = None
        if self.count >= self.patience:
            fired = "Diverged_Infeasibility"
        elif self.lam_count >= self.lam_patience:
            fired = "Diverged_Multipliers"
        elif self.run_count >= self.runaway_patience and viol < self.runaway_feas:
            fired = "Stopped_Runaway_Pole"
        elif self.deadline is not None and time.monotonic() > self.deadline:
            fired = "Stopped_Wall_Limit"
        elif (
            self.verified is not None
            and self.iter % self.verified_every == 0
            and viol < self.verified_feas
            and self.verified(np.array(arg[0]).ravel())
        ):
            fired = "Stopped_Verified"
        self.iter += 1
        self.stopped = fired is not None
        self.reason = fired or self.reason
        return [1 if self.stopped else 0]
