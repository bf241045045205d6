"""Optimal resolvent gains of the linearized NS model (paper section 3.1): Chu's energy of
the response over the momentum-forcing energy, both over a sub-domain.

Conventions: ``omega`` in ``U_inf/delta0*`` (equal to the paper's F), perturbations
~ exp(i omega t), ``q = (i omega I - A)^{-1} P f`` with ``A = dN/dq`` at the base flow and P
the prolongation of a momentum forcing ``f = (f_x, f_y)`` into the momentum equations.

Norms (free-stream units of :mod:`mackopt.flow.ns.operator`, ``p = rho T/(gamma M^2)``):

    ||q||_E^2 = 1/2 int_V [ rho (|u'|^2 + |v'|^2) + T/(gamma M^2 rho) |rho'|^2
                            + rho/(gamma (gamma-1) M^2 T) |T'|^2 ] dV      (Chu)
    ||f||_F^2 = int_V (|f_x|^2 + |f_y|^2) dV

with bars dropped on the base-flow rho, T, and the primitive perturbations obtained from the
conservative ones by the Jacobian of ``(rho, rho u, rho v, rho E) -> (rho, u, v, T)`` at the
base flow (:func:`conservative_to_primitive`). ``dV`` is the trapezoid weight of the grid
points inside the sub-domain (per unit span). Both quadratic forms are written as
``||L q||^2`` with an explicit sparse factor ``L`` (diagonal weights times a 4 x 4
block-diagonal Jacobian), so the gain ``sigma_1 = ||L R P W_F^{-1/2}||_2`` needs no Cholesky
factorization; it is computed by ARPACK (``eigsh`` on the Hermitian ``M^H M``) with one
complex LU of ``i omega I - A`` and its adjoint solves.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spl

from mackopt._plot import finish, panels
from mackopt.errors import FlowError
from mackopt.flow.ns.operator import NSOperator
from mackopt.flow.ns.steady import lu_factor

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "SubDomain",
    "PAPER_SUBDOMAIN",
    "trapezoid_weights",
    "conservative_to_primitive",
    "ChuNorm",
    "chu_norm",
    "ResolventResult",
    "resolvent_gain",
    "resolvent_gains",
    "plot_gain_curve",
]


@dataclass(frozen=True)
class SubDomain:
    """Rectangle ``[x_min, x_max] x [y_min, y_max]`` [delta0*] over which both norms are
    integrated (and where the forcing may act)."""

    x_min: float = 0.0
    x_max: float = 1910.2
    y_min: float = 0.0
    y_max: float = 92.0

    def __post_init__(self) -> None:
        if not (self.x_max > self.x_min and self.y_max > self.y_min):
            raise FlowError(f"empty sub-domain {self}")


PAPER_SUBDOMAIN = SubDomain()
"""The paper's x in [0, 1910.2], y in [0, 92] delta0* (section 3.1)."""


def _trapezoid_1d(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Trapezoid weights of the nodes ``x`` that lie in ``[lo, hi]`` (0 elsewhere)."""
    w = np.zeros(x.size)
    sel = np.flatnonzero((x >= lo - 1e-12) & (x <= hi + 1e-12))
    if sel.size >= 2:
        xs = x[sel]
        d = np.diff(xs)
        w[sel[:-1]] += 0.5 * d
        w[sel[1:]] += 0.5 * d
    return w


def trapezoid_weights(op: NSOperator, sub: SubDomain = PAPER_SUBDOMAIN) -> np.ndarray:
    """Quadrature weights ``dV`` [delta0*^2] of the grid points, shape (nx, ny): tensor
    trapezoid rule over the grid points inside ``sub``. The prescribed inlet and top points
    carry no perturbation; the wall row (eliminated state, weight dy_0/2) is left out."""
    wx = _trapezoid_1d(op.mesh.x, sub.x_min, sub.x_max)
    wy = _trapezoid_1d(op.mesh.y, sub.y_min, sub.y_max)
    wy[0] = 0.0
    W = wx[:, None] * wy[None, :]
    if not np.any(W > 0):
        raise FlowError(f"sub-domain {sub} contains fewer than 2 x 2 grid points")
    return W


def conservative_to_primitive(op: NSOperator, Q: np.ndarray) -> sp.csr_matrix:
    """Jacobian ``d(rho, u, v, T)/d(rho, rho u, rho v, rho E)`` at the full base state Q
    (nx, ny, 4), restricted to the unknowns (n x n, 4 x 4 blocks per point, CSR): rows are
    the primitive perturbations in the unknowns' order and layout.

    ``u' = (m' - u rho')/rho``, ``T' = gamma (gamma-1) M^2 (e' - u m' - v n'
    + (u^2 + v^2 - E) rho')/rho`` with ``m = rho u``, ``n = rho v``, ``e = rho E``."""
    Q = np.real(np.asarray(Q, dtype=complex))
    pr = op.primitives(Q)
    rho, u, v = pr["rho"], pr["u"], pr["v"]
    E = Q[..., 3] / rho
    c = op.gamma * (op.gamma - 1.0) * op.mach**2 / rho
    npt = op.nx * op.ny
    blk = np.zeros((op.nx, op.ny, 4, 4))
    blk[..., 0, 0] = 1.0
    blk[..., 1, 0], blk[..., 1, 1] = -u / rho, 1.0 / rho
    blk[..., 2, 0], blk[..., 2, 2] = -v / rho, 1.0 / rho
    blk[..., 3, 0] = c * (u * u + v * v - E)
    blk[..., 3, 1], blk[..., 3, 2], blk[..., 3, 3] = -c * u, -c * v, c
    base = 4 * np.arange(npt)[:, None, None]
    a = np.arange(4)
    rows = np.broadcast_to(base + a[None, :, None], (npt, 4, 4)).ravel()
    cols = np.broadcast_to(base + a[None, None, :], (npt, 4, 4)).ravel()
    J = sp.csr_matrix((blk.reshape(-1), (rows, cols)), shape=(4 * npt, 4 * npt))
    J.eliminate_zeros()
    return J[op.idx][:, op.idx].tocsr()


@dataclass
class ChuNorm:
    """Factors of the two norms on a sub-domain: ``||q||_E^2 = ||L q||^2`` (L: n x n sparse)
    and ``||f||_F^2 = sum w_f |f|^2`` over the forcing unknowns; ``P`` (n x m, sparse)
    puts the m forcing unknowns ``(f_x, f_y)`` of the sub-domain points into the momentum
    equations. ``points``: flat grid-point index (i ny + j) of each forcing pair."""

    L: sp.csr_matrix
    P: sp.csr_matrix
    w_f: np.ndarray
    points: np.ndarray
    op: NSOperator

    def energy(self, q: np.ndarray) -> float:
        """Chu energy ``||q||_E^2`` of an unknown-vector perturbation (real or complex)."""
        return float(np.linalg.norm(self.L @ q) ** 2)

    def forcing_energy(self, f: np.ndarray) -> float:
        """``||f||_F^2`` of a forcing vector (length m)."""
        return float(np.sum(self.w_f * np.abs(f) ** 2))

    def forcing_field(self, f: np.ndarray) -> np.ndarray:
        """Forcing vector (length m) as a field (nx, ny, 2), zero outside the sub-domain."""
        out = np.zeros((self.op.nx * self.op.ny, 2), dtype=np.result_type(f, float))
        out[self.points] = np.asarray(f).reshape(-1, 2)
        return out.reshape(self.op.nx, self.op.ny, 2)


def chu_norm(op: NSOperator, Q: np.ndarray, sub: SubDomain = PAPER_SUBDOMAIN) -> ChuNorm:
    """:class:`ChuNorm` at the full base state Q (nx, ny, 4) over ``sub`` (see module doc)."""
    W = trapezoid_weights(op, sub)
    g, m2 = op.gamma, op.mach**2
    pr = op.primitives(np.real(Q))
    rho, T = pr["rho"], pr["T"]
    wp = 0.5 * np.stack([T / (g * m2 * rho), rho, rho, rho / (g * (g - 1.0) * m2 * T)], axis=-1)
    wp = (wp * W[..., None]).reshape(-1)[op.idx]
    L = (sp.diags(np.sqrt(wp)) @ conservative_to_primitive(op, Q)).tocsr()
    # forcing unknowns: (f_x, f_y) at the unknown points with positive weight
    pts_all = np.unique(op.idx // 4)
    pts = pts_all[W.reshape(-1)[pts_all] > 0]
    slot = -np.ones(op.nx * op.ny * 4, dtype=np.int64)
    slot[op.idx] = np.arange(op.n)
    rows = np.stack([slot[4 * pts + 1], slot[4 * pts + 2]], axis=1).ravel()
    if np.any(rows < 0):  # pragma: no cover - momentum is unknown wherever a point is
        raise FlowError("forcing point without momentum unknowns")
    m = rows.size
    P = sp.csr_matrix((np.ones(m), (rows, np.arange(m))), shape=(op.n, m))
    w_f = np.repeat(W.reshape(-1)[pts], 2)
    return ChuNorm(L, P, w_f, pts, op)


@dataclass
class ResolventResult:
    """Optimal gains at one frequency: ``gains[k] = sigma_k`` (so ``sigma_1^2`` is the
    energy gain), optimal forcings ``forcings[:, k]`` (length m, unit ``||f||_F``),
    responses ``responses[:, k] = (i omega - A)^{-1} P f_k`` (unknown vectors, ``||q||_E =
    sigma_k``), timings [s] of the LU and of ARPACK, the number of operator applications."""

    omega: float
    gains: np.ndarray
    forcings: np.ndarray
    responses: np.ndarray
    t_lu: float
    t_arpack: float
    n_apply: int


def resolvent_gain(
    A: sp.spmatrix,
    norm: ChuNorm,
    omega: float,
    k: int = 1,
    tol: float = 1e-12,
    ordering: str = "NATURAL",
    lu=None,
) -> ResolventResult:
    """The ``k`` largest resolvent gains at ``omega`` [U_inf/delta0*] by ARPACK: ``eigsh`` on
    ``M^H M`` with ``M = L (i omega I - A)^{-1} P W_F^{-1/2}``, one complex sparse LU (or the
    given ``lu`` of ``i omega I - A``) and its adjoint solves (``trans="H"``)."""
    n = A.shape[0]
    m = norm.P.shape[1]
    if not 0 < k < m - 1:
        raise FlowError(f"k must lie in (0, {m - 1}), got {k}")
    t0 = time.perf_counter()
    if lu is None:
        eye = sp.identity(n, format="csc", dtype=complex)
        lu = lu_factor((1j * omega * eye - A).tocsc(), ordering)
    t1 = time.perf_counter()
    L, LH, P, PT = norm.L, norm.L.T.tocsr(), norm.P, norm.P.T.tocsr()
    s = 1.0 / np.sqrt(norm.w_f)
    count = [0]

    def apply(x: np.ndarray) -> np.ndarray:
        count[0] += 1
        q = lu.solve(np.asarray(P @ (s * np.ravel(x)), dtype=complex))
        y = LH @ (L @ q)
        return s * (PT @ lu.solve(np.asarray(y, dtype=complex), trans="H"))

    Mop = spl.LinearOperator((m, m), matvec=apply, dtype=complex)
    # a fixed start vector: the gains do not depend on earlier ARPACK calls in the process,
    # so a resumed sweep reproduces an uninterrupted one bit for bit
    v0 = np.random.default_rng(m).standard_normal(m).astype(complex)
    vals, vecs = spl.eigsh(Mop, k=k, which="LM", tol=tol, v0=v0)
    order = np.argsort(-vals)
    vals, vecs = vals[order], vecs[:, order]
    t2 = time.perf_counter()
    f = s[:, None] * vecs
    q = lu.solve(np.asarray(P @ f, dtype=complex))
    gains = np.sqrt(np.maximum(vals, 0.0))
    return ResolventResult(float(omega), gains, f, q, t1 - t0, t2 - t1, count[0])


def resolvent_gains(
    A: sp.spmatrix,
    norm: ChuNorm,
    omegas,
    k: int = 1,
    tol: float = 1e-12,
    ordering: str = "NATURAL",
    progress=None,
) -> list[ResolventResult]:
    """:func:`resolvent_gain` at each of ``omegas``; ``progress(result)`` after each."""
    out = []
    for w in np.atleast_1d(np.asarray(omegas, dtype=float)):
        r = resolvent_gain(A, norm, float(w), k=k, tol=tol, ordering=ordering)
        out.append(r)
        if progress is not None:
            progress(r)
    return out


def plot_gain_curve(
    omegas,
    gains,
    path: str | Path | None = None,
    title: str = "optimal resolvent gain",
    *,
    ax: Axes | None = None,
) -> Figure:
    """The energy gain ``sigma_1^2`` (log scale) against F = omega [U_inf/delta0*];
    ``gains``: the sigma_1 values (or an array (len(omegas), k) of several branches).
    ``ax``: one Axes to draw into (default: a new figure); ``path``: the PNG to write (None:
    none). Returns the figure (:mod:`mackopt._plot`)."""
    g = np.asarray(gains, dtype=float)
    g = g.reshape(len(np.atleast_1d(omegas)), -1)
    fig, (ax,), own = panels(ax, what="plot_gain_curve", figsize=(6, 4))
    for j in range(g.shape[1]):
        ax.semilogy(omegas, g[:, j] ** 2, "o-", ms=3, label=f"sigma_{j + 1}^2")
    ax.set_xlabel("F = omega delta0*/U_inf")
    ax.set_ylabel("energy gain ||q||_E^2 / ||f||_F^2")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return finish(fig, own, path, dpi=120)
