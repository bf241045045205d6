"""Eigensystem realization algorithm (ERA, Juang & Pappa 1985) on sampled impulse responses.

Convention (the one of python-control's ``impulse_response`` and
``eigensys_realization``): the data ``Y[out, in, k]`` are the responses, sampled at
``t_k = k dt`` (``k = 0 .. N-1``), to a **unit-area** impulse applied at ``t = 0``. The
discrete model ``x[k+1] = A x[k] + B u[k]``, ``y[k] = C x[k] + D u[k]`` returned has
sample time ``dt`` and Markov parameters ``h[k] = dt * Y[..., k]`` (``D = h[0]``,
``C A^(k-1) B = h[k]``), so that ``control.impulse_response(sys, t)`` (which applies
``u[0] = 1/dt``) reproduces ``Y``. python-control's ``eigensys_realization(Y, r, dt=dt)``
scales ``B`` by ``dt`` in the same way but sets ``D = Y[..., 0]`` unscaled; both agree
whenever ``Y[..., 0] = 0`` (pinned in ``tests/test_ident_era.py``).

Hankel matrices: ``H0[i, j] = h[1 + i + j]`` and ``H1[i, j] = h[2 + i + j]`` (blocks
``q x p``), ``i < m`` block rows, ``j < n`` block columns, ``m + n <= N - 1``. The model
``A = S^-1/2 U' H1 V S^-1/2``, ``B = S^1/2 V'[:, :p]``, ``C = U[:q] S^1/2`` (``H0 = U S V'``
truncated to the order) is balanced with respect to the data's finite-horizon
observability and controllability Gramians, both equal to ``S``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import control
import numpy as np
import scipy.linalg as sla

from mackopt._env import available_memory
from mackopt.errors import IdentError

__all__ = [
    "EraConfig",
    "EraResult",
    "as_response_array",
    "era",
    "hankel_memory",
    "hankel_sizes",
    "markov_parameters",
    "order_for_error",
    "relative_error",
    "remove_negative_real",
    "stabilize",
]

UnstableAction = Literal["keep", "error", "remove", "reflect"]


@dataclass(frozen=True)
class EraConfig:
    """Options of :func:`era`.

    ``order``: ``"auto"`` (keep the Hankel singular values ``> hsv_tol * sigma_1``) or an
    integer. ``rows``/``cols``: Hankel block rows ``m`` and columns ``n`` (default: from the
    data length, see :func:`hankel_sizes`). ``max_dim``: cap on ``q m`` and on ``p n`` for the
    default sizes. ``max_order``: cap on the automatic order. ``unstable``: what to do with
    modes ``|z| >= 1`` (``keep``: report only; ``error``: raise :class:`IdentError`;
    ``remove``: keep the stable part (exact block decoupling); ``reflect``: ``z -> 1/conj(z)``).
    ``form``: ``"markov"`` (the standard ERA: the Hankel matrix starts at ``h[1]``, ``D = h[0]``)
    or ``"sampled"``, for samples ``g(k dt)`` of a strictly proper continuous response: the
    Hankel matrix starts at ``h[0]`` (so the fit includes ``t = 0``), the factors give
    ``h[k] ~ C A^k Bt`` for ``k >= 0`` and the model returned is the impulse-invariant one,
    ``(A, A Bt, C, C Bt)``, that ``d2c(., "impulse")`` inverts exactly.
    """

    order: int | Literal["auto"] = "auto"
    hsv_tol: float = 1e-4
    max_order: int | None = None
    rows: int | None = None
    cols: int | None = None
    max_dim: int = 2000
    unstable: UnstableAction = "keep"
    form: Literal["markov", "sampled"] = "markov"


@dataclass
class EraResult:
    """A discrete ERA model and what it was made from.

    ``sys``: discrete StateSpace (sample time ``dt``); ``hsv``: all singular values of
    ``H0``; ``rows``/``cols``: Hankel block sizes; ``unstable``: eigenvalues with
    ``|z| >= 1`` found in the raw realization; ``action``: what was done with them;
    ``error_before``/``error_after``: relative l2 error of the Markov parameters over the
    record before and after that action (equal when nothing was done).
    """

    sys: control.StateSpace
    hsv: np.ndarray
    order: int
    rows: int
    cols: int
    dt: float
    unstable: list[complex] = field(default_factory=list)
    action: str = "none"
    error_before: float = 0.0
    error_after: float = 0.0
    negative_real: list[complex] = field(default_factory=list)


def as_response_array(Y: Any, name: str = "data") -> np.ndarray:
    """``Y`` as a float array ``(q, p, N)``; 1-D input is SISO. Raises on NaN/Inf or bad shape."""
    arr = np.asarray(Y, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, None, :]
    elif arr.ndim == 2:
        raise IdentError(
            f"{name}: a 2-D response array is ambiguous; pass 1-D (SISO) or 3-D [out, in, time]"
        )
    if arr.ndim != 3:
        raise IdentError(f"{name}: expected shape (N,) or (outputs, inputs, N), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise IdentError(f"{name}: NaN or infinite sample at index {tuple(int(i) for i in bad)}")
    return arr


def hankel_sizes(n_samples: int, q: int, p: int, max_dim: int = 2000) -> tuple[int, int]:
    """Default block rows ``m`` and columns ``n``: all the data (``m + n = N - 1``), balanced
    (``q m ~ p n``), each dimension capped at ``max_dim`` (SVD cost ~ ``max_dim^3``)."""
    L = n_samples - 1
    if L < 2:
        raise IdentError(f"ERA needs at least 3 samples, got {n_samples}")
    m = max(1, min(L * p // (p + q), max_dim // q))
    n = max(1, min(L - m, max_dim // p))
    return m, n


def markov_parameters(sys: control.StateSpace, n_samples: int) -> np.ndarray:
    """Markov parameters ``h[k]`` (``D, CB, CAB, ...``) of a discrete system, ``(q, p, N)``."""
    A, B, C, D = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
    h = np.empty((C.shape[0], B.shape[1], n_samples))
    h[:, :, 0] = D
    x = B
    for k in range(1, n_samples):
        h[:, :, k] = C @ x
        x = A @ x
    return h


def relative_error(h: np.ndarray, ref: np.ndarray) -> float:
    """Relative l2 (Frobenius) error ``||h - ref|| / ||ref||`` (``inf`` if ``ref`` is zero)."""
    den = float(np.linalg.norm(ref))
    return float(np.linalg.norm(h - ref)) / den if den > 0 else float("inf")


def _hankel(h: np.ndarray, m: int, n: int, first: int) -> np.ndarray:
    """Block Hankel matrix ``[h[first + i + j]]`` of ``m x n`` blocks, shape ``(q m, p n)``."""
    q, p, _ = h.shape
    idx = first + np.arange(m)[:, None] + np.arange(n)[None, :]
    return h[:, :, idx].transpose(2, 0, 3, 1).reshape(m * q, n * p)


def _svd(H: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Thin SVD of ``H`` (not modified); gesdd on a Fortran-ordered copy, gesvd as fallback."""
    kw = {"full_matrices": False, "check_finite": False, "overwrite_a": True}
    try:
        return sla.svd(np.array(H, order="F"), lapack_driver="gesdd", **kw)
    except np.linalg.LinAlgError:  # pragma: no cover - gesdd rarely fails to converge
        return sla.svd(np.array(H, order="F"), lapack_driver="gesvd", **kw)


def _auto_order(s: np.ndarray, tol: float, cap: int | None) -> int:
    if s.size == 0 or s[0] <= 0:
        raise IdentError("the Hankel matrix is zero: the response is identically zero")
    r = int(np.count_nonzero(s > tol * s[0]))
    return max(1, min(r, cap) if cap else r)


@dataclass
class _Prepared:
    h: np.ndarray
    dt: float
    m: int
    n: int
    U: np.ndarray
    s: np.ndarray
    Vt: np.ndarray
    H1: np.ndarray
    sampled: bool = False

    def realize(self, r: int) -> control.StateSpace:
        q, p, _ = self.h.shape
        s = self.s
        if s[r - 1] <= 1e-13 * s[0]:
            rank = int(np.count_nonzero(s > 1e-13 * s[0]))
            raise IdentError(
                f"order {r} exceeds the numerical rank {rank} of the data's Hankel matrix "
                f"(sigma_{r}/sigma_1 = {s[r - 1] / s[0]:.2e}); use order <= {rank}"
            )
        si = 1.0 / np.sqrt(s[:r])
        A = (si[:, None] * (self.U[:, :r].T @ self.H1 @ self.Vt[:r].T)) * si[None, :]
        B = np.sqrt(s[:r])[:, None] * self.Vt[:r, :p]
        C = self.U[:q, :r] * np.sqrt(s[:r])[None, :]
        if self.sampled:  # h[k] ~ C A^k B for k >= 0: the impulse-invariant model
            return control.ss(A, A @ B, C, C @ B, self.dt)
        return control.ss(A, B, C, self.h[:, :, 0], self.dt)

    def error(self, sysd: control.StateSpace) -> float:
        return relative_error(markov_parameters(sysd, self.h.shape[2]), self.h)


def hankel_memory(rows: int, cols: int) -> float:
    """Peak bytes of ERA on a ``rows x cols`` Hankel matrix (float64): the matrix with its
    last block column, the Fortran copy for LAPACK, the factors ``U`` and ``Vt`` and the
    divide-and-conquer SVD's workspace (about ``4 k^2 + 7 k`` doubles, ``k = min``)."""
    k = min(rows, cols)
    return 8.0 * (2 * rows * cols + rows * k + k * cols + 4 * k * k + 7 * k)


def _check_memory(rows: int, cols: int) -> None:
    need = hankel_memory(rows, cols)
    avail = available_memory()
    if need > avail:
        gib = 2.0**30
        raise IdentError(
            f"ERA: the Hankel matrix ({rows} x {cols}) and its SVD need about "
            f"{need / gib:.1f} GiB, more than the {avail / gib:.1f} GiB available; lower "
            "max_dim (or rows/cols), or decimate the data"
        )


def _config(config: EraConfig | None, overrides: dict[str, Any]) -> EraConfig:
    cfg = config or EraConfig()
    return EraConfig(**{**cfg.__dict__, **overrides}) if overrides else cfg


def _prepare(Y: Any, dt: float, cfg: EraConfig) -> _Prepared:
    dt = float(dt)
    if not np.isfinite(dt) or dt <= 0:
        raise IdentError(f"sample time dt must be finite and > 0, got {dt}")
    Yarr = as_response_array(Y)
    q, p, N = Yarr.shape
    h = Yarr * dt  # Markov parameters of the unit-area-impulse convention
    if isinstance(cfg.order, str) and cfg.order != "auto":
        raise IdentError(f"order must be 'auto' or a positive integer, got {cfg.order!r}")
    order = None if cfg.order == "auto" else int(cfg.order)
    if order is not None and order < 1:
        raise IdentError(f"order must be >= 1, got {order}")
    dm, dn = hankel_sizes(N, q, p, cfg.max_dim)
    if cfg.rows is None and cfg.cols is None:
        m, n = dm, dn
    else:
        m = int(cfg.rows) if cfg.rows is not None else dm
        n = int(cfg.cols) if cfg.cols is not None else min(dn, N - 1 - m)
        if m < 1 or n < 1:
            raise IdentError(f"Hankel rows and cols must be >= 1, got {m} and {n}")
        if m + n > N - 1:
            raise IdentError(
                f"Hankel size {m} x {n} blocks needs {m + n + 1} samples, the data has {N}"
            )
    if order is not None and order > min(q * m, p * n):
        need = 2 * int(np.ceil(order / min(q, p))) + 1
        raise IdentError(
            f"too few samples for order {order}: the Hankel matrix ({q * m} x {p * n}) has "
            f"rank at most {min(q * m, p * n)}; need at least {need} samples, got {N}"
        )
    if cfg.form not in ("markov", "sampled"):
        raise IdentError(f"ERA form must be 'markov' or 'sampled', got {cfg.form!r}")
    first = 0 if cfg.form == "sampled" else 1
    _check_memory(q * m, p * n)
    H = _hankel(h, m, n + 1, first)  # [H0 | last block column]; H1 = H[:, p:] is a view
    U, s, Vt = _svd(H[:, : n * p])
    if s[0] <= 0:
        raise IdentError("the Hankel matrix is zero: the response is identically zero")
    k = max(1, int(np.count_nonzero(s > 1e-13 * s[0])))  # no realization uses more
    return _Prepared(h, dt, m, n, U[:, :k].copy(), s, Vt[:k].copy(), H[:, p:], first == 0)


def era(Y: Any, dt: float, config: EraConfig | None = None, **overrides: Any) -> EraResult:
    """ERA model of unit-area impulse responses ``Y`` (``(N,)`` or ``(q, p, N)``), step ``dt``.

    Options from ``config`` (:class:`EraConfig`), replaced by keyword ``overrides``
    (``era(y, dt, order=8)``). Raises :class:`IdentError` on bad data, too few samples for
    the order or Hankel size, an order above the data's numerical rank, or (with
    ``unstable="error"``) unstable modes.
    """
    cfg = _config(config, overrides)
    prep = _prepare(Y, dt, cfg)
    r = cfg.order if cfg.order != "auto" else _auto_order(prep.s, cfg.hsv_tol, cfg.max_order)
    sysd = prep.realize(int(r))
    err = prep.error(sysd)
    res = EraResult(
        sysd, prep.s, int(r), prep.m, prep.n, prep.dt, error_before=err, error_after=err
    )
    return stabilize(res, prep.h, cfg.unstable)


def order_for_error(
    Y: Any, dt: float, target: float, config: EraConfig | None = None, **overrides: Any
) -> EraResult:
    """ERA model of the smallest order whose Markov parameters reproduce ``Y`` within the
    relative l2 error ``target`` (one SVD; the orders are tried upwards, up to the numerical
    rank or ``max_order``: the error need not fall monotonically, and the highest orders of
    a nearly rank-deficient Hankel matrix can be ill-conditioned). With ``unstable =
    "remove"`` or ``"reflect"`` the target applies to the model after that step (the model
    returned), so a removed unstable mode cannot take it back above the target. Raises
    :class:`IdentError` if no order up to there reaches it."""
    cfg = _config(config, overrides)
    prep = _prepare(Y, dt, cfg)
    rank = int(np.count_nonzero(prep.s > 1e-13 * prep.s[0]))
    hi = min(rank, cfg.max_order or rank)
    best = (np.inf, 0)
    fixes = cfg.unstable in ("remove", "reflect")  # the model changes before the check
    for r in range(1, hi + 1):
        sysd = prep.realize(r)
        err = prep.error(sysd)
        res = EraResult(sysd, prep.s, r, prep.m, prep.n, prep.dt, error_before=err, error_after=err)
        if fixes:
            try:
                res = stabilize(res, prep.h, cfg.unstable)
            except IdentError:  # every mode unstable at this order
                continue
        best = min(best, (res.error_after, r))
        if res.error_after <= target:
            return res if fixes else stabilize(res, prep.h, cfg.unstable)
    raise IdentError(
        f"no ERA order up to {hi} reaches the relative error {target:g} (best: order "
        f"{best[1]}, {best[0]:.3g})"
    )


def _unstable_eigs(A: np.ndarray) -> list[complex]:
    ev = np.linalg.eigvals(A) if A.size else np.zeros(0)
    return [complex(z) for z in ev if abs(z) >= 1.0]


def _negative_real(z: complex) -> bool:
    return abs(z.imag) <= 1e-12 * max(1.0, abs(z)) and z.real <= 0


def _decouple(sys: control.StateSpace, first: Any):
    """Block-diagonal split of ``sys``: modes with ``first(z)`` (block 1) and the others.

    Ordered real Schur form, then ``x = [[I, X], [0, I]] xi`` with ``A11 X - X A22 = -A12``.
    """
    A, B, C = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C))
    T, Z, k = sla.schur(A, output="real", sort=lambda x, y: bool(first(complex(x, y))))
    Bz, Cz = Z.T @ B, C @ Z
    A11, A12, A22 = T[:k, :k], T[:k, k:], T[k:, k:]
    X = sla.solve_sylvester(A11, -A22, -A12)
    B1, B2 = Bz[:k] - X @ Bz[k:], Bz[k:]
    C1, C2 = Cz[:, :k], Cz[:, :k] @ X + Cz[:, k:]
    return (A11, B1, C1), (A22, B2, C2)


def stabilize(res: EraResult, h: np.ndarray, action: UnstableAction = "keep") -> EraResult:
    """Check the stability of ``res.sys`` and apply ``action`` to the modes ``|z| >= 1``.

    ``h``: the Markov parameters the model was fitted to (for the stated errors
    ``error_before``/``error_after``). ``remove`` keeps the stable part of the block
    decoupled (ordered real Schur form + Sylvester equation) realization; ``reflect``
    replaces the eigenvalues ``z`` of the unstable block by ``1/conj(z)`` (same
    eigenvectors).
    """
    if action not in ("keep", "error", "remove", "reflect"):
        raise IdentError(f"unstable must be keep, error, remove or reflect, got {action!r}")
    bad = _unstable_eigs(np.asarray(res.sys.A, dtype=float))
    if not bad:  # (``res.unstable`` keeps the modes an earlier call acted on)
        return res
    res.unstable = bad
    if action == "keep":
        res.action = "kept"
        return res
    shown = ", ".join(f"{z:.6g} (|z|={abs(z):.6g})" for z in bad[:4])
    if action == "error":
        raise IdentError(
            f"the order-{res.order} ERA model has {len(bad)} unstable mode(s): {shown}; "
            "lower the order, or ask for their removal or reflection"
        )
    D = np.asarray(res.sys.D, dtype=float)
    (A11, B1, C1), (A22, B2, C2) = _decouple(res.sys, lambda z: abs(z) < 1.0)
    if action == "remove":
        if A11.shape[0] == 0:
            raise IdentError(f"all {res.order} modes of the ERA model are unstable: {shown}")
        sysn = control.ss(A11, B1, C1, D, res.dt)
    else:
        lam, V = np.linalg.eig(A22)
        A22r = np.real(V @ np.diag(1.0 / np.conj(lam)) @ np.linalg.inv(V))
        Ab = sla.block_diag(A11, A22r)
        sysn = control.ss(Ab, np.vstack([B1, B2]), np.hstack([C1, C2]), D, res.dt)
    _replace(res, sysn, h, "removed" if action == "remove" else "reflected")
    return res


def _replace(res: EraResult, sysn: control.StateSpace, h: np.ndarray, what: str) -> None:
    res.sys = sysn
    res.action = what if res.action in ("none", "kept") else f"{res.action}+{what}"
    res.order = int(sysn.nstates)
    res.error_after = relative_error(markov_parameters(sysn, h.shape[2]), h)


def remove_negative_real(res: EraResult, h: np.ndarray, zmin: float = 1e-3) -> EraResult:
    """Remove the modes without a usable continuous-time equivalent: on the non-positive real
    axis (no real logarithm, see :mod:`.d2c`; typically sample-alternating artefacts of a tiny
    Hankel singular value) or with ``|z| < zmin`` (a few samples of leftover dead time, whose
    logarithm is ill-conditioned). ``res.error_after`` states the Markov error after; raises
    if no mode would remain."""
    ev = np.linalg.eigvals(np.asarray(res.sys.A, dtype=float)) if res.order else []

    def bad_mode(z: complex) -> bool:
        return _negative_real(z) or abs(z) < zmin

    bad = [complex(z) for z in ev if bad_mode(complex(z))]
    if not bad:
        return res
    if len(bad) == res.order:
        raise IdentError(f"all {res.order} ERA modes lie on the negative real axis or near z = 0")
    (A11, B1, C1), _ = _decouple(res.sys, lambda z: not bad_mode(z))
    res.negative_real = bad
    _replace(res, control.ss(A11, B1, C1, res.sys.D, res.dt), h, "unconvertible modes removed")
    return res
