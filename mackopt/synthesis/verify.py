"""Exact verification of a controller against a synthesis problem (never skipped).

* closed-loop poles: eigenvalues of the closed-loop A, stable with
  ``Re < -max(margin, 1e-9 rho(A))`` (:func:`stable_poles`: a pole within rounding distance
  of the axis, e.g. a near-cancellation at s = 1e-14, is not taken as stable);
* controller poles when the problem requires a stable controller;
* H-infinity norms: SLICOT ab13dd through :func:`control.linfnorm` on ``W_L G W_R``
  (exact, not the synthesis grid), with the peak frequency;
* H2 norms: ``sqrt(trace(C P C'))`` from a Lyapunov solve of the balanced realization
  (``scipy.linalg.matrix_balance``, a diagonal similarity; infinite with a feedthrough).

A constraint ``norm < bound`` is satisfied when ``norm <= bound * (1 + rtol)``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import control
import numpy as np
import scipy.linalg as sla

from .plant import ss_matrices
from .requirements import Requirement, SynthesisProblem
from .weighting import weighted_channel_plant

__all__ = [
    "Verification",
    "controllability_gramian",
    "verify",
    "h2_norm",
    "h2_norms_per_output",
    "hinf_norm",
    "stable_poles",
]

#: poles with Re(s) >= -STABILITY_RTOL * (spectral radius) count as on the axis
STABILITY_RTOL = 1e-9


def stable_poles(eigs: np.ndarray, margin: float = 0.0) -> tuple[bool, float]:
    """(stable, max Re) of the eigenvalues ``eigs`` (rad/s): stable when every real part is
    below ``-max(margin, STABILITY_RTOL * max|eigs|)``, so that eigenvalues indistinguishable
    from the imaginary axis in floating point do not count as stable."""
    eigs = np.asarray(eigs)
    if eigs.size == 0:
        return True, -np.inf
    mr = float(np.max(eigs.real))
    tol = max(margin, STABILITY_RTOL * float(np.max(np.abs(eigs))))
    return bool(mr < -tol), mr


def structural_minimal(sys: control.StateSpace) -> control.StateSpace:
    """The same transfer with the states that are structurally unreachable or unobservable
    (from the zero pattern of A, B, C) removed; exact, no tolerance involved."""
    from .gramian import structural_reduction

    A, B, C, D = ss_matrices(sys)
    if A.size == 0:
        return sys
    keep = structural_reduction(A != 0, B != 0, C != 0)
    return control.ss(A[np.ix_(keep, keep)], B[keep, :], C[:, keep], D)


def _h2_squares(sys: control.StateSpace) -> np.ndarray:
    """Squared H2 norm of each output row, ``diag(C P C')`` with ``A P + P A' + B B' = 0``
    (inf if unstable or with a non-zero feedthrough)."""
    A, B, C, D = ss_matrices(sys)
    if np.any(D != 0):
        return np.full(C.shape[0], np.inf)
    if A.size == 0:
        return np.zeros(C.shape[0])
    if not stable_poles(np.linalg.eigvals(A))[0]:
        return np.full(C.shape[0], np.inf)
    P = controllability_gramian(A, B)
    return np.einsum("ij,jk,ik->i", C, P, C)


def controllability_gramian(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``P`` with ``A P + P A' + B B' = 0`` (A stable), solved on the balanced realization
    ``D^-1 A D`` (``scipy.linalg.matrix_balance``, D diagonal: exact) and mapped back,
    ``P = D P_b D``. Closed loops with poles decades apart (a regularized singular plant's
    controller has poles ~1/eps) are badly scaled: unbalanced, the Bartels-Stewart solve lost
    0.17 % of a 2.2e-6 H2 norm (scipy 1.17), balanced 8e-5."""
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    Ab, (d, _) = sla.matrix_balance(A, permute=False, separate=True)
    Bb = B / d[:, None]
    Pb = sla.solve_continuous_lyapunov(Ab, -Bb @ Bb.T)
    return d[:, None] * Pb * d[None, :]


def h2_norm(sys: control.StateSpace) -> float:
    """H2 norm of a stable continuous-time system by a Lyapunov solve (inf if unstable or
    with a non-zero feedthrough)."""
    return float(np.sqrt(max(np.sum(_h2_squares(sys)), 0.0)))


def h2_norms_per_output(sys: control.StateSpace) -> np.ndarray:
    """H2 norm of each output of ``sys`` (one Lyapunov solve for all of them)."""
    return np.sqrt(np.maximum(_h2_squares(sys), 0.0))


def hinf_norm(sys: control.StateSpace) -> tuple[float, float]:
    """(H-infinity norm, peak frequency in rad/s) by SLICOT ab13dd (inf if unstable)."""
    A, B, C, D = ss_matrices(sys)
    if A.size and not stable_poles(np.linalg.eigvals(A))[0]:
        return float("inf"), float("nan")
    if A.size == 0:
        return float(np.linalg.norm(D, 2)), 0.0
    g, f = control.linfnorm(control.ss(A, B, C, D))
    return float(g), float(f)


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
        return _jsonable(asdict(self))


def _jsonable(obj):
    """JSON-able copy: arrays to lists, complex to [re, im], inf to "inf", NaN to None."""
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, complex):
        return [_jsonable(obj.real), _jsonable(obj.imag)]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if np.isfinite(v) else (str(v) if not np.isnan(v) else None)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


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
