"""Exact verification of a controller against a synthesis problem (never skipped).

* closed-loop poles: eigenvalues of the closed-loop A, stable with
  ``Re < -max(margin, 1e-9 rho(A))`` (:func:`stable_poles`: a pole within rounding distance
  of the axis, e.g. a near-cancellation at s = 1e-14, is not taken as stable);
* controller poles when the problem requires a stable controller;
* H-infinity norms: SLICOT ab13dd through :func:`control.linfnorm` on ``W_L G W_R``
  (exact, not the synthesis grid), with the peak frequency;
* H2 norms: ``sqrt(trace(C P C'))`` from a Lyapunov solve of the balanced realization
  (``scipy.linalg.matrix_balance``, a diagonal similarity; infinite with a feedthrough).

A constraint ``norm < bound`` is satisfied when ``norm <= bound * (1 + rtol)``; a pole-region
requirement when every pole is in its region within ``rtol`` (relative; ``norms`` then holds
the largest relative violation, <= 0 inside, see :func:`~.regions.region_violation`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from mackopt.jsonio import jsonable
from mackopt.lti import h2_norm, hinf_norm, ss_matrices, stable_poles, structural_minimal
from mackopt.synthesis.regions import region_violation
from mackopt.synthesis.requirements import Requirement, SynthesisProblem
from mackopt.synthesis.weighting import weighted_channel_plant

__all__ = [
    "Verification",
    "verify",
]


@dataclass
class Verification:
    """Outcome of :func:`verify`; ``verified`` is True when every check passed."""

    verified: bool
    closed_loop_stable: bool
    max_real_closed_loop: float
    controller_stable: bool | None
    max_real_controller: float | None
    norms: dict[str, float] = field(default_factory=dict)
    peak_frequency: dict[str, float] = field(default_factory=dict)
    satisfied: dict[str, bool] = field(default_factory=dict)
    objective: float = float("inf")
    messages: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return jsonable(asdict(self))


def requirement_norm(problem: SynthesisProblem, req: Requirement, K) -> tuple[float, float]:
    """Exact norm of the weighted channel of ``req`` with controller ``K`` (and peak freq)."""
    wp = weighted_channel_plant(problem.plant, req)
    cl = structural_minimal(wp.closed_loop(K))
    if req.kind == "h2":
        return h2_norm(cl), float("nan")
    return hinf_norm(cl)


def combine_objective(problem: SynthesisProblem, norms: dict[str, float]) -> float:
    """The problem's objective from exact norms: max of weight*norm, or sum of
    weight*norm**2 (``combine="sum"``)."""
    vals = [(r.weight, norms[r.name]) for r in problem.requirements if r.role == "objective"]
    if problem.combine == "max":
        return float(max(w * v for w, v in vals))
    return float(sum(w * v**2 for w, v in vals))


def verify(problem: SynthesisProblem, K, rtol: float | None = None) -> Verification:
    """Verify controller ``K`` (u = K y) on ``problem`` exactly; see the module docstring."""
    opts = problem.options
    rtol = opts.hinf_rtol if rtol is None else rtol
    msgs: list[str] = []
    cl = problem.plant.closed_loop(K)
    A = np.asarray(cl.A)
    stable, mr = stable_poles(np.linalg.eigvals(A) if A.size else [], opts.stability_margin)
    if not stable:
        msgs.append(
            f"closed loop unstable: max Re(pole) = {mr:.4e} (margin {opts.stability_margin:g})"
        )
    kst, kmr = None, None
    if problem.controller_stable:
        Ak = np.asarray(ss_matrices(K)[0])
        kmr = float(np.max(np.linalg.eigvals(Ak).real)) if Ak.size else -np.inf
        kst = kmr < -opts.controller_margin
        if not kst:
            msgs.append(f"controller unstable: max Re(pole) = {kmr:.4e}")
    norms, peaks, sat = {}, {}, {}
    for r in problem.requirements:
        if stable:
            v, f = requirement_norm(problem, r, K)
        else:
            v, f = float("inf"), float("nan")
        norms[r.name] = v
        peaks[r.name] = f
        if r.role == "constraint":
            ok = bool(v <= r.bound * (1 + rtol))
            sat[r.name] = ok
            if not ok:
                msgs.append(
                    f"constraint {r.name} violated: exact norm {v:.6g} > bound {r.bound:g}"
                    + (f" (peak at {f:.6g} rad/s)" if np.isfinite(f) else "")
                )
    for r in problem.pole_requirements:
        M = np.asarray(ss_matrices(K)[0]) if r.kind == "controller_poles" else A
        viol, what = region_violation(r, np.linalg.eigvals(M) if M.size else [])
        norms[r.name] = float(viol)
        peaks[r.name] = float("nan")
        ok = bool(viol <= rtol)
        sat[r.name] = ok
        if not ok:
            msgs.append(f"pole requirement {r.name} violated: {what}")
    obj = combine_objective(problem, norms)
    ok = stable and (kst is None or kst) and all(sat.values()) and np.isfinite(obj)
    return Verification(
        verified=bool(ok),
        closed_loop_stable=bool(stable),
        max_real_closed_loop=mr,
        controller_stable=kst,
        max_real_controller=kmr,
        norms=norms,
        peak_frequency=peaks,
        satisfied=sat,
        objective=obj,
        messages=msgs,
    )
