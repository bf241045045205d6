"""The guard of the performance phase: the NLP's objective is undefined (NaN) outside the
set of stabilizing controllers, and where the frequency grid misses a peak.

The frequency-gridded H-infinity terms do not see closed-loop stability: the response of an
unstable loop on the imaginary axis is finite and can be small (on COMPleib AC4, an
unstable loop reaches a grid level of 1e-5 of the stable optimum's). Like HIFOO's and
systune's line searches, which treat the norm of an unstable loop as infinite, IPOPT is
kept inside the stabilizing set: its line search cuts a step back when the objective at
the trial point is not a finite number, so a start from a stabilizing controller (the
stabilization phase provides one) never leaves the set. The guard adds nothing to the
objective where the loop is stable, with a margin (its derivatives are zero).

Stable means: every closed-loop pole has ``Re(s) < -margin`` (rad/s), and, when asked
(``controller_margin``), every controller pole has ``Re(s) < -controller_margin``. The
synthesis NLP guards the loop only: a controller that must be stable has its own constraint
in the NLP (bounds or a Lyapunov certificate).

The grid has the same blind spot inside the stabilizing set: a closed-loop pole that
approaches the imaginary axis between two grid frequencies raises the exact norm without
bound and leaves the grid's values unchanged (on AC4, an iterate with a pole at
``-4e-6 +- 1.077j`` has an exact norm 4e4 times its grid level). The guard therefore also
rejects a trial point whose exact H-infinity norm of a gridded objective exceeds
``gap_factor`` times its epigraph level in the NLP, and records the frequency of that exact
peak: the solve is then continued
with that frequency on the grid (see :meth:`SynthesisSolver.solve`), so that the grid is
refined where the iterates go, not only after they have converged. A peak at one of the
grid's own frequencies (``grid``) is not a gap: the level is then below the exact norm
because the iterate is infeasible (the lifted responses of the NLP do not yet match
``theta``), which the solve repairs by itself, and such a point is not rejected.
"""

from __future__ import annotations

from collections.abc import Callable

import casadi as ca
import numpy as np

from mackopt.lti import stable_poles
from mackopt.synthesis.hinfgrid import on_grid

__all__ = ["StabilityGuard"]


class StabilityGuard(ca.Callback):
    """``(theta, levels) -> 0`` where the loop is stable (with margins) and no exact peak
    exceeds ``gap_factor`` times its level, NaN elsewhere.

    ``acl``: a CasADi function ``theta -> (closed-loop A, controller A)``; ``margin``: the
    closed-loop decay required (rad/s); ``controller_margin``: the controller's, or None
    when the controller need not be stable. ``norms``: per gridded H-infinity objective,
    ``theta -> (exact norm, peak frequency in rad/s)``; ``levels`` (the second part of the
    input) are their squared levels in the NLP. ``grid``: the frequencies (rad/s) of the
    solve under way, set by the solver (None: every peak above its level is a gap).
    (H-infinity constraints are left to the
    adaptive grid and the restarts of a grid-gap stall: on the paper-size problems an exact
    check of every trial point more than doubled the time per start.)
    """

    def __init__(
        self,
        name: str,
        acl: ca.Function,
        margin: float,
        controller_margin: float | None,
        norms: list[Callable[[np.ndarray], tuple[float, float]]] = (),
        gap_factor: float = 2.0,
        opts: dict | None = None,
    ):
        ca.Callback.__init__(self)
        self._acl = acl
        self.n_theta = acl.size1_in(0)
        self.norms = list(norms)
        self.grid: np.ndarray | None = None
        self.n = self.n_theta + len(self.norms)
        self.margin = float(margin)
        self.controller_margin = controller_margin
        self.gap_factor = float(gap_factor)
        self.reset()
        self.construct(name, opts or {})

    def reset(self) -> None:
        """Forget the rejections of the previous solve."""
        self.rejected = 0  # trial points outside the stabilizing set
        self.gaps: dict[int, list[float]] = {}  # requirement index -> missed peak frequencies

    def gap(self, theta: np.ndarray, levels: np.ndarray) -> bool:
        """Some exact norm exceeds ``gap_factor`` times its level (recorded in ``gaps``)."""
        out = False
        for i, (norm, lev) in enumerate(zip(self.norms, levels, strict=True)):
            if not lev > 0:
                continue
            v, w = norm(theta)
            if v > self.gap_factor * np.sqrt(lev) and not (
                self.grid is not None and on_grid(w, self.grid)
            ):
                if np.isfinite(w) and w >= 0:
                    self.gaps.setdefault(i, []).append(float(w))
                out = True
        return out

    def poles(self, theta: np.ndarray) -> np.ndarray | None:
        """The closed-loop poles of ``theta`` when the loop is stable with the margins, else
        None."""
        A, Ak = (np.array(m) for m in self._acl(theta))
        if not np.all(np.isfinite(A)):
            return None
        eigs = np.linalg.eigvals(A) if A.size else np.zeros(0, complex)
        if A.size and not stable_poles(eigs, self.margin)[0]:
            return None
        if self.controller_margin is not None and Ak.size:
            if not stable_poles(np.linalg.eigvals(Ak), self.controller_margin)[0]:
                return None
        return eigs

    def stable(self, theta: np.ndarray) -> bool:
        """The loop of ``theta`` is stable with the margins."""
        return self.poles(theta) is not None

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.n, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, 1)

    def eval(self, arg):
        x = np.array(arg[0]).ravel()
        theta = x[: self.n_theta]
        if self.stable(theta) and not self.gap(theta, x[self.n_theta :]):
            return [ca.DM(0.0)]
        self.rejected += 1
        return [ca.DM(np.nan)]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        x = ca.MX.sym(inames[0], self.n)
        out = ca.MX.sym(inames[1], 1)
        return ca.Function(name, [x, out], [ca.MX(1, self.n)], inames, onames, opts)
