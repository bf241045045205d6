"""Linear time-invariant helpers shared by every stage: state-space matrices, stability of a
set of poles, structural minimality, exact H2 and H-infinity norms.

Conventions: continuous time; a ``StateSpace`` of python-control, a transfer function or a
static gain (array, scalar) is accepted where a system is expected. H2 norms are infinite
with a feedthrough; H-infinity norms come from SLICOT ``ab13dd`` (through
:func:`control.linfnorm`) with the peak frequency in rad per time unit.
"""

from __future__ import annotations

from collections import deque

import control
import numpy as np
import scipy.linalg as sla

__all__ = [
    "ss_matrices",
    "structural_reduction",
    "STABILITY_RTOL",
    "stable_poles",
    "structural_minimal",
    "controllability_gramian",
    "h2_norm",
    "h2_norms_per_output",
    "hinf_norm",
    "PBH_RTOL",
    "pbh_sigmas",
    "unstabilizable_modes",
]

#: relative PBH tolerance: a mode ``lambda`` is uncontrollable when
#: ``sigma_min([A - lambda I, B]) < PBH_RTOL * max(1, ||[A, B]||)`` on the balanced realization
PBH_RTOL = 1e-8


def ss_matrices(sys) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C, D) of a StateSpace, a static gain (array) or a scalar."""
    if isinstance(sys, control.StateSpace):
        return (
            np.asarray(sys.A, float),
            np.asarray(sys.B, float),
            np.asarray(sys.C, float),
            np.asarray(sys.D, float),
        )
    if isinstance(sys, control.TransferFunction):
        return ss_matrices(control.ss(sys))
    D = np.atleast_2d(np.asarray(sys, float))
    return np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0)), D


def _reach(pattern: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """States reachable from ``seeds`` along edges j -> i where pattern[i, j]."""
    n = pattern.shape[0]
    seen = np.zeros(n, bool)
    seen[seeds] = True
    queue = deque(np.flatnonzero(seen))
    adj = [np.flatnonzero(pattern[:, j]) for j in range(n)]
    while queue:
        j = queue.popleft()
        for i in adj[j]:
            if not seen[i]:
                seen[i] = True
                queue.append(i)
    return seen


def structural_reduction(Apat: np.ndarray, Bpat: np.ndarray, Cpat: np.ndarray) -> np.ndarray:
    """Indices of the states both structurally reachable from B and observable from C."""
    r = _reach(Apat, np.flatnonzero(Bpat.any(axis=1)))
    o = _reach(Apat.T, np.flatnonzero(Cpat.any(axis=0)))
    return np.flatnonzero(r & o)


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


def pbh_sigmas(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, eigs
) -> tuple[list[float], float, list[float], float]:
    """PBH tests at the eigenvalues ``eigs`` of ``A``, on the balanced realization (diagonal
    similarity, then unit-norm columns of ``B`` and rows of ``C``: ranks unchanged, badly
    scaled plants not judged by their largest entries): (the n-th singular values of
    ``[A - lam I, B]``, its tolerance, those of ``[A - lam I; C]``, its tolerance), with
    tolerances :data:`PBH_RTOL` ``* max(1, ||[A, B]||)`` (resp. ``[A; C]``). A value below
    its tolerance: that mode is uncontrollable (unobservable)."""
    A = np.atleast_2d(np.asarray(A, float))
    n = A.shape[0]
    Ab, (scale, _) = sla.matrix_balance(A, permute=False, separate=True)
    Bb = np.asarray(B, float) / scale[:, None]
    Cb = np.asarray(C, float) * scale[None, :]
    Bb = Bb / np.where(np.linalg.norm(Bb, axis=0) > 0, np.linalg.norm(Bb, axis=0), 1.0)
    Cb = Cb / np.where(np.linalg.norm(Cb, axis=1) > 0, np.linalg.norm(Cb, axis=1), 1.0)[:, None]
    ctrb, obsv = np.hstack([Ab, Bb]), np.vstack([Ab, Cb])

    def sigma(M: np.ndarray, lam: complex) -> float:
        shifted = M.astype(complex)
        shifted[:n, :n] -= lam * np.eye(n)
        return float(np.linalg.svd(shifted, compute_uv=False)[n - 1])

    tol_c = PBH_RTOL * max(1.0, np.linalg.norm(ctrb, 2))
    tol_o = PBH_RTOL * max(1.0, np.linalg.norm(obsv, 2))
    return [sigma(ctrb, x) for x in eigs], tol_c, [sigma(obsv, x) for x in eigs], tol_o


def unstabilizable_modes(
    A: np.ndarray, B: np.ndarray, C: np.ndarray
) -> tuple[list[complex], list[complex]]:
    """(eigenvalues of ``A`` with ``Re >= 0`` not controllable from ``B``, those not
    observable from ``C``) by :func:`pbh_sigmas`: both empty when ``(A, B, C)`` is
    stabilizable and detectable."""
    A = np.atleast_2d(np.asarray(A, float))
    if A.shape[0] == 0:
        return [], []
    lam = [complex(x) for x in np.linalg.eigvals(A) if x.real >= 0]
    sig_c, tol_c, sig_o, tol_o = pbh_sigmas(A, B, C, lam)
    return (
        [x for x, v in zip(lam, sig_c, strict=True) if v < tol_c],
        [x for x, v in zip(lam, sig_o, strict=True) if v < tol_o],
    )
