"""H-infinity requirements in the synthesis NLP: the frequency grid, the lifted grid
constraints ``sigma_max(G(j omega)) <= gamma`` on its points (:class:`HinfBlock`,
:class:`GridCall`: slot functions with their exact Jacobians and Hessians scattered into the
NLP's), the tracked exact peaks (:class:`PeakTrack`: a local reduction of
``max_omega |G|^2 <= level`` around each peak), symbolic responses of the LFT and the
controller, and the grid peak of a numeric controller.

Frequencies in rad per time unit of the plant; ``G = P11 + P12 K (I - P22 K)^-1 P21`` of the
weighted channel, positive feedback ``u = K y``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp

from mackopt.synthesis.cplx import CMat
from mackopt.synthesis.plant import LFTPlant
from mackopt.synthesis.requirements import Requirement, SynthesisProblem
from mackopt.synthesis.weighting import weighted_channel_plant

__all__ = [
    "frequency_grid",
    "on_grid",
]


def frequency_grid(problem: SynthesisProblem, n: int | None = None) -> np.ndarray:
    """Default H-infinity grid (rad/s), ``n`` points: w = 0 (static gains), a log grid over
    the plant's and weights' dynamics (a third of the points), a denser log grid over the
    band of their lightly damped poles (half of the points) and the natural frequencies of
    those poles. Closed-loop resonances, which the grid must not miss, arise in that band."""
    opts = problem.options
    n = opts.grid_points if n is None else n
    poles = [np.linalg.eigvals(problem.plant.A)] if problem.plant.nx else []
    for r in problem.requirements:
        for W in (r.left_weight, r.right_weight):
            if W is not None and np.asarray(W.A).size:
                poles.append(np.linalg.eigvals(np.asarray(W.A)))
    ev = np.concatenate(poles) if poles else np.array([-1.0])
    mag = np.abs(ev)
    mag = mag[mag > 0] if np.any(mag > 0) else np.array([1.0])
    if opts.grid_range is not None:
        lo, hi = opts.grid_range
    else:
        lo, hi = mag.min() / 10.0, mag.max() * 10.0
    resonant = [lam for lam in ev if lam.imag > 0 and -lam.real < 0.5 * abs(lam)]
    wn = np.array([abs(lam) for lam in resonant])
    wn = wn[(wn >= lo) & (wn <= hi)]
    parts = [np.geomspace(lo, hi, max(n // 3, 2))]
    if wn.size:
        b_lo, b_hi = max(wn.min() / 2, lo), min(wn.max() * 2, hi)
        parts.append(np.geomspace(b_lo, b_hi, max(n // 2, 2)))
        n_res = n - 1 - sum(q.size for q in parts)
        if n_res > 0:
            # natural frequencies, evenly thinned when there are more than the budget
            wn = np.unique(wn)
            keep = np.unique(np.round(np.linspace(0, wn.size - 1, min(n_res, wn.size))))
            parts.append(wn[keep.astype(int)])
    else:
        parts = [np.geomspace(lo, hi, n - 1)]
    grid = np.concatenate([[0.0], np.unique(np.concatenate(parts))])
    return off_axis_poles(problem, grid)


def on_grid(w: float, grid: np.ndarray) -> bool:
    """The frequency ``w`` (rad/s) is one of ``grid``'s, to 1e-9 relative (False for an
    empty grid or a non-finite ``w``)."""
    grid = np.asarray(grid, float)
    if grid.size == 0 or not np.isfinite(w):
        return False
    return bool(np.min(np.abs(grid - w)) <= 1e-9 * max(abs(w), 1e-300))


def off_axis_poles(problem: SynthesisProblem, omega: np.ndarray) -> np.ndarray:
    """``omega`` (rad/s) with the frequencies of the plant's poles on the imaginary axis
    moved off them by 1e-6 (relative; absolute 1e-6 x the plant's spectral radius at 0):
    the plant's response is infinite there (COMPleib AC1: an integrator), the loop's is not."""
    omega = np.array(omega, float)
    A = problem.plant.A
    if not A.size or not omega.size:
        return omega
    ev = np.linalg.eigvals(A)
    scale = max(1.0, float(np.max(np.abs(ev))))
    axis = np.abs(ev[np.abs(ev.real) <= 1e-9 * scale].imag)
    for w0 in axis:
        tol = 1e-6 * max(w0, 1e-6 * scale)
        hit = np.abs(omega - w0) <= tol
        omega[hit] = w0 + 2 * tol
    return omega


class HinfBlock:
    """Grid constraints of one H-infinity requirement."""

    def __init__(self, req: Requirement, wplant: LFTPlant, nslots: int):
        self.req = req
        self.wp = wplant
        self.mz, self.mw = wplant.nz, wplant.nw
        self.nu, self.ny = wplant.nu, wplant.ny
        self.nslots = nslots
        self.m = min(self.mz, self.mw)
        # per slot: P11 (mz x mw), P12 (mz x nu), P21 (ny x mw), P22 (ny x nu), re and im
        self.sizes = [
            (self.mz, self.mw),
            (self.mz, self.nu),
            (self.ny, self.mw),
            (self.ny, self.nu),
        ]
        self.per_slot = 2 * sum(r * c for r, c in self.sizes)
        self.par = ca.SX.sym(f"grid_{req.name}", self.per_slot * nslots)

    def slot_data(self, omega: np.ndarray) -> np.ndarray:
        """Plant response data of every slot (cached per frequency)."""
        omega = np.asarray(omega, float)
        cache = self.__dict__.setdefault("_cache", {})
        missing = np.array(sorted({float(w) for w in omega} - set(cache)), float)
        if missing.size:
            fresh = self._slot_data(missing)
            for k, w in enumerate(missing):
                cache[float(w)] = fresh[k * self.per_slot : (k + 1) * self.per_slot]
        return np.concatenate([cache[float(w)] for w in omega])

    def _slot_data(self, omega: np.ndarray) -> np.ndarray:
        blocks = self.wp.frequency_blocks(omega)
        out = []
        for k in range(omega.size):
            for key in ("P11", "P12", "P21", "P22"):
                M = blocks[key][k]
                out += [M.real.ravel(order="F"), M.imag.ravel(order="F")]
        return np.concatenate(out) if out else np.zeros(0)

    def slot_mats(self, d: ca.SX) -> list[CMat]:
        off = 0
        mats = []
        for r, c in self.sizes:
            n = r * c
            re = ca.reshape(d[off : off + n], r, c)
            off += n
            im = ca.reshape(d[off : off + n], r, c)
            off += n
            mats.append(CMat(re, im))
        return mats

    def hermitian_from(self, d: ca.SX, Kjw: CMat) -> CMat:
        G = lft_response_sx(*self.slot_mats(d), Kjw)
        return G.hermitian_product(G.H()) if self.mz <= self.mw else G.H().hermitian_product(G)


def _level(x: ca.MX, p: ca.MX, lev_x, lev_p, bound, rtol: float) -> tuple[ca.MX, ca.MX]:
    """(level, normalization) of a squared H-infinity bound: the objective's epigraph
    variable ``x[lev_x]`` times its scale ``p[lev_p]``, or a constraint's bound tightened by
    ``rtol`` so that the exact norm between grid points stays within bound (1 + rtol)."""
    if lev_x is not None:
        return x[lev_x] * p[lev_p], p[lev_p]
    lev_c = ca.MX((bound * (1 - rtol)) ** 2)
    return lev_c, lev_c


def local_derivatives(name: str, ins: list, z: list, outs: list) -> dict:
    """Derivatives of a slot function (SX) in its local unknowns z, as mapped-ready functions
    of the nonzeros: ``"hess"``: (f(ins, multipliers) -> upper triangle of the Hessian of
    sum(multipliers' outs), its rows, its columns); ``"jac"``: (f(ins) -> Jacobian of
    vertcat(outs), its rows, its columns)."""
    lams = [ca.SX.sym(f"lam{i}", o.numel()) for i, o in enumerate(outs)]
    zz = ca.vertcat(*z)
    L = sum(
        (ca.dot(lm, ca.vec(o)) for lm, o in zip(lams, outs, strict=True) if o.numel()), ca.SX(0)
    )
    H = ca.triu(ca.hessian(L, zz)[0])
    J = ca.jacobian(ca.vertcat(*[ca.vec(o) for o in outs]), zz)
    out = {}
    for key, M, args in (("hess", H, ins + lams), ("jac", J, ins)):
        rows, cols = (np.asarray(v, np.int64) for v in M.sparsity().get_triplet())
        nz = ca.reshape(M.nz[:], M.nnz(), 1)  # a column also for a one-row Jacobian
        out[key] = (ca.Function(f"{name}_{key}", args, [nz]), rows, cols)
    return out


def _scatter(
    vals: ca.MX, rows: np.ndarray, cols: np.ndarray, src: np.ndarray, shape: tuple[int, int]
) -> ca.MX:
    """Sparse MX matrix of ``shape`` with ``vals[src[e]]`` added at (rows[e], cols[e])
    (duplicates summed by a constant sparse matrix)."""
    if src.size == 0:
        return ca.MX(*shape)
    keys, inv = np.unique(cols.astype(np.int64) * shape[0] + rows, return_inverse=True)
    S = sp.csc_matrix((np.ones(src.size), (inv, src)), shape=(keys.size, vals.numel()))
    sparsity = ca.Sparsity.triplet(
        shape[0], shape[1], (keys % shape[0]).tolist(), (keys // shape[0]).tolist()
    )
    return ca.MX(sparsity, ca.mtimes(ca.DM(S), vals))


def _scaled(v: ca.MX, fac: list, N: int) -> ca.MX:
    """``v`` (nonzeros of N slots, slot after slot) times per-nonzero factors ``fac``."""
    if all(isinstance(f, (int, float)) and f == 1 for f in fac):
        return v
    col = ca.vertcat(*[ca.MX(float(f)) if isinstance(f, (int, float)) else f for f in fac])
    return v * ca.repmat(col, N, 1)


def _slot_hessian(
    hz: ca.MX,
    hz_rows: np.ndarray,
    hz_cols: np.ndarray,
    xindex: np.ndarray,
    factors: list,
    pos: np.ndarray,
    nxs: int,
) -> ca.MX:
    """Upper triangle of the Hessian (in the NLP's unknowns) of a mapped slot function.

    ``hz`` (nnz x N): the nonzeros of the upper triangle of each slot's Lagrangian Hessian in
    its local coordinates z (pattern ``hz_rows``, ``hz_cols``); ``xindex`` (nz x N): the
    index of z_a of slot k in the full NLP's x (-1: not an unknown); ``factors[a]``:
    dz_a/dx (a float or a parameter expression: z depends linearly on x); ``pos``: full x
    index -> index in the variant's unknowns (-1: left out). Slots sharing an unknown
    (the controller parameters) are summed by a constant sparse matrix.
    """
    nnz, N = hz.shape
    if nnz == 0 or N == 0:
        return ca.MX(nxs, nxs)
    ia, ib = xindex[hz_rows], xindex[hz_cols]
    xa, xb = pos[np.maximum(ia, 0)], pos[np.maximum(ib, 0)]
    ok = (ia >= 0) & (ib >= 0) & (xa >= 0) & (xb >= 0)
    src = (np.arange(nnz)[:, None] + nnz * np.arange(N)[None, :])[ok]
    v = _scaled(
        ca.vec(hz), [factors[a] * factors[b] for a, b in zip(hz_rows, hz_cols, strict=True)], N
    )
    i, j = np.minimum(xa, xb)[ok], np.maximum(xa, xb)[ok]
    return _scatter(v, i, j, src, (nxs, nxs))


def _slot_jacobian(
    jz: ca.MX,
    jz_rows: np.ndarray,
    jz_cols: np.ndarray,
    out_row: np.ndarray,
    xindex: np.ndarray,
    factors: list,
    pos: np.ndarray,
    nxs: int,
) -> ca.MX:
    """Jacobian (in the NLP's unknowns) of a mapped slot function: ``jz`` (nnz x N) the
    nonzeros of each slot's Jacobian in z (pattern ``jz_rows``, ``jz_cols``), ``out_row``
    (m x N): the row of the call's output that slot k's output r lands on; the rest as in
    :func:`_slot_hessian`."""
    nnz, N = jz.shape
    nrow = int(out_row.size)
    if nnz == 0 or N == 0:
        return ca.MX(nrow, nxs)
    ic = xindex[jz_cols]
    xc = pos[np.maximum(ic, 0)]
    ok = (ic >= 0) & (xc >= 0)
    src = (np.arange(nnz)[:, None] + nnz * np.arange(N)[None, :])[ok]
    v = _scaled(ca.vec(jz), [factors[c] for c in jz_cols], N)
    return _scatter(v, out_row[jz_rows][ok], xc[ok], src, (nrow, nxs))


@dataclass
class GridCall:
    """Calls the mapped slot function on slices of the NLP's x and p (MX).

    Outputs, slot after slot: the residuals of the lifted controller response, then the
    constraint values of every H-infinity requirement. ``n_active`` (set by the caller)
    limits the call to the first slots: the NLP variant without the reserved (refinement)
    slots evaluates only the base grid.
    """

    fmaps: dict  # number of slots -> mapped slot function
    dmaps: dict  # number of slots -> mapped slot derivatives (see local_derivatives)
    nslots: int
    n_theta: int
    omega_off: int
    lift_off: int
    nlift: int
    specs: list  # (block, data_off, g_off, gsc_off, bound)
    rtol: float = 0.0
    rs_off: int = 0
    n_active: int | None = None
    g_off: int = 0  # first output row in the full NLP's g

    def _inputs(self, x: ca.MX, p: ca.MX) -> tuple[int, list]:
        N = self.nslots if self.n_active is None else self.n_active
        theta = ca.repmat(x[: self.n_theta], 1, N)
        omega = p[self.omega_off : self.omega_off + N].T
        if self.nlift:
            lift = ca.reshape(x[self.lift_off : self.lift_off + self.nlift * N], self.nlift, N)
        else:
            lift = ca.MX(0, N)
        datas, levs, nbs = [], [], []
        for blk, data_off, g_off, gsc_off, bound in self.specs:
            ps = blk.per_slot
            datas.append(ca.reshape(p[data_off : data_off + ps * self.nslots][: ps * N], ps, N))
            lev, nb = _level(x, p, g_off, gsc_off, bound, self.rtol)
            levs.append(lev)
            nbs.append(nb)
        data = ca.vertcat(*datas)
        lev = ca.repmat(ca.vertcat(*levs), 1, N)
        nb = ca.repmat(ca.vertcat(*nbs), 1, N)
        rs = p[self.rs_off : self.rs_off + N].T
        return N, [theta, lift, omega, data, lev, nb, rs]

    def __call__(self, x: ca.MX, p: ca.MX) -> ca.MX:
        N, args = self._inputs(x, p)
        res, cons = self.fmaps[N](*args)
        return ca.vertcat(ca.vec(res), ca.vec(cons))

    @property
    def n_con(self) -> int:
        """Grid constraint rows per slot (all H-infinity requirements)."""
        return sum(spec[0].m for spec in self.specs)

    def _local(self, p: ca.MX, N: int) -> tuple[np.ndarray, list]:
        """(x index of each local unknown z = [theta, X_k, levels] per slot, dz/dx)."""
        nz = self.n_theta + self.nlift + len(self.specs)
        xindex = np.full((nz, N), -1, np.int64)
        xindex[: self.n_theta] = np.arange(self.n_theta)[:, None]
        xindex[self.n_theta : self.n_theta + self.nlift] = (
            self.lift_off + np.arange(self.nlift)[:, None] + self.nlift * np.arange(N)[None, :]
        )
        factors: list = [1.0] * (self.n_theta + self.nlift)
        for i, (_blk, _data_off, g_off, gsc_off, _bound) in enumerate(self.specs):
            if g_off is not None:  # an objective's level: epigraph unknown times its scale
                xindex[self.n_theta + self.nlift + i] = g_off
                factors.append(p[gsc_off])
            else:
                factors.append(1.0)  # not an unknown: its entries are dropped
        return xindex, factors

    def hessian(self, x: ca.MX, p: ca.MX, lam: ca.MX, pos: np.ndarray, nxs: int) -> ca.MX:
        """Upper triangle of the Hessian of ``lam' call(x, p)`` in the variant's unknowns,
        slot by slot (local coordinates z = [theta, X_k, levels])."""
        N, args = self._inputs(x, p)
        n_con = self.n_con
        lres = ca.reshape(lam[: self.nlift * N], self.nlift, N)
        lcon = ca.reshape(lam[self.nlift * N :], n_con, N)
        fh, rows, cols = self.dmaps[N]["hess"]
        xindex, factors = self._local(p, N)
        return _slot_hessian(fh(*args, lres, lcon), rows, cols, xindex, factors, pos, nxs)

    def jacobian(self, x: ca.MX, p: ca.MX, pos: np.ndarray, nxs: int) -> ca.MX:
        """Jacobian of ``call(x, p)`` in the variant's unknowns, slot by slot."""
        N, args = self._inputs(x, p)
        n_con = self.n_con
        fj, rows, cols = self.dmaps[N]["jac"]
        k = np.arange(N)[None, :]
        out_row = np.vstack(
            [
                np.arange(self.nlift)[:, None] + self.nlift * k,
                self.nlift * N + np.arange(n_con)[:, None] + n_con * k,
            ]
        )
        xindex, factors = self._local(p, N)
        return _slot_jacobian(fj(*args), rows, cols, out_row, xindex, factors, pos, nxs)

    def rows(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(x indices of the lifted unknowns, output rows) of the first ``n`` slots, in the
        layout of the call over all slots."""
        n_con = self.n_con
        xi = self.lift_off + np.arange(self.nlift * n)
        gi = np.concatenate(
            [np.arange(self.nlift * n), self.nlift * self.nslots + np.arange(n_con * n)]
        )
        return xi, gi


@dataclass
class PeakTrack:
    """Tracked peaks of one H-infinity requirement (``n`` slots of a mapped function).

    NLP layout: ``x[x_off : x_off + n]`` the relative frequencies r, ``p[p_off : p_off + n]``
    the reference frequencies, ``g[g_off : g_off + 3 n]`` the conditions, slot after slot.
    """

    req: Requirement
    fmap: ca.Function
    dmap: dict  # mapped slot derivatives (see local_derivatives)
    n: int
    x_off: int
    p_off: int
    g_off: int
    lev_x: int | None  # x index of the objective's epigraph variable (None: constraint)
    lev_p: int | None
    bound: float | None
    rtol: float = 0.0
    n_theta: int = 0

    def __call__(self, x: ca.MX, p: ca.MX) -> ca.MX:
        return ca.vec(self.fmap(*self._inputs(x, p)))

    def _inputs(self, x: ca.MX, p: ca.MX) -> list:
        N = self.n
        theta = ca.repmat(x[: self.n_theta], 1, N)
        r = x[self.x_off : self.x_off + N].T
        wref = p[self.p_off : self.p_off + N].T
        lev, nb = _level(x, p, self.lev_x, self.lev_p, self.bound, self.rtol)
        return [theta, r, wref, ca.repmat(lev, 1, N), ca.repmat(nb, 1, N)]

    def _local(self, p: ca.MX) -> tuple[np.ndarray, list]:
        """(x index of each local unknown z = [theta, r, level] per slot, dz/dx)."""
        N = self.n
        xindex = np.full((self.n_theta + 2, N), -1, np.int64)
        xindex[: self.n_theta] = np.arange(self.n_theta)[:, None]
        xindex[self.n_theta] = self.x_off + np.arange(N)
        factors: list = [1.0] * (self.n_theta + 1)
        if self.lev_x is not None:
            xindex[self.n_theta + 1] = self.lev_x
            factors.append(p[self.lev_p])
        else:
            factors.append(1.0)  # not an unknown: its entries are dropped
        return xindex, factors

    def hessian(self, x: ca.MX, p: ca.MX, lam: ca.MX, pos: np.ndarray, nxs: int) -> ca.MX:
        """Upper triangle of the Hessian of ``lam' call(x, p)`` in the variant's unknowns
        (local coordinates z = [theta, r, level])."""
        fh, rows, cols = self.dmap["hess"]
        hz = fh(*self._inputs(x, p), ca.reshape(lam, 3, self.n))
        xindex, factors = self._local(p)
        return _slot_hessian(hz, rows, cols, xindex, factors, pos, nxs)

    def jacobian(self, x: ca.MX, p: ca.MX, pos: np.ndarray, nxs: int) -> ca.MX:
        """Jacobian of ``call(x, p)`` in the variant's unknowns, slot by slot."""
        fj, rows, cols = self.dmap["jac"]
        out_row = np.arange(3)[:, None] + 3 * np.arange(self.n)[None, :]
        xindex, factors = self._local(p)
        return _slot_jacobian(
            fj(*self._inputs(x, p)), rows, cols, out_row, xindex, factors, pos, nxs
        )

    def bounds(self, freqs: list[float]) -> tuple[np.ndarray, ...]:
        """(lbx, ubx, lbg, ubg) of the slots for the tracked frequencies ``freqs``."""
        k = len(freqs)
        lbx, ubx = np.ones(self.n), np.ones(self.n)
        lbx[:k], ubx[:k] = 0.5, 2.0
        lbg, ubg = np.full((self.n, 3), -np.inf), np.full((self.n, 3), np.inf)
        lbg[:k] = [0.0, 0.0, -np.inf]
        ubg[:k] = [np.inf, 0.0, 0.0]
        return lbx, ubx, lbg.ravel(), ubg.ravel()

    def wref(self, freqs: list[float]) -> np.ndarray:
        w = np.ones(self.n)
        w[: len(freqs)] = freqs
        return w


def lft_response_sx(P11: CMat, P12: CMat, P21: CMat, P22: CMat, Kjw: CMat) -> CMat:
    """Closed-loop response P11 + P12 K (I - P22 K)^-1 P21 (positive feedback u = K y),
    through the smaller of the two loop inverses (K (I - P22 K)^-1 = (I - K P22)^-1 K)."""
    ny, nu = P22.shape
    if nu < ny:
        return P11 + (P12 @ (CMat.eye(nu) - Kjw @ P22).solve(Kjw)) @ P21
    return P11 + P12 @ (Kjw @ (CMat.eye(ny) - P22 @ Kjw).solve(P21))


def controller_response_sx(Ak, Bk, Ck, Dk, w) -> CMat:
    """K(jw) = Ck (jw I - Ak)^-1 Bk + Dk of SX matrices by elimination (O(n) for a
    tridiagonal Ak)."""
    n = Ak.shape[0]
    if n == 0:
        return CMat(Dk)
    return CMat(Ck) @ CMat(-Ak, ca.SX.eye(n) * w).solve(CMat(Bk)) + CMat(Dk)


def hermitian_entries(M: CMat, m: int) -> list:
    """Elementary symmetric functions e_1..e_m of the eigenvalues of Hermitian M."""
    if m == 1:
        return [M.re[0, 0]]
    # power sums p_i = tr(M^i): the powers up to h = ceil(m / 2), then for i > h
    # tr(M^h M^(i-h)), an O(m^2) sum each (h - 1 matrix products instead of m - 1)
    h = (m + 1) // 2
    powers = [M]
    for _ in range(h - 1):
        powers.append(powers[-1].hermitian_product(M))
    p = [P.trace_re() for P in powers]
    for i in range(h + 1, m + 1):  # Re tr(A B) = sum(A.re B.re + A.im B.im), B Hermitian
        A, B = powers[h - 1], powers[i - h - 1]
        p.append(ca.sum1(ca.sum2(A.re * B.re + A.im * B.im)))
    e = [ca.SX(1.0)]
    for k in range(1, m + 1):
        s = ca.SX(0)
        for i in range(1, k + 1):
            s += (-1) ** (i - 1) * e[k - i] * p[i - 1]
        e.append(s / k)
    return e[1:]


def peak_cluster(f: float) -> list[float]:
    """Grid points added around an exact peak frequency (rad/s)."""
    if f == 0:
        return [0.0]
    return [f * (1 + d) for d in (-4e-3, -1e-3, 0.0, 1e-3, 4e-3)]


def grid_peak(problem: SynthesisProblem, req: Requirement, K, omega: np.ndarray) -> float:
    """Largest singular value of the weighted closed-loop channel over ``omega``."""
    cl = weighted_channel_plant(problem.plant, req).closed_loop(K)
    resp = np.asarray(cl(1j * np.asarray(omega))).reshape(cl.noutputs, cl.ninputs, -1)
    return float(np.max(np.linalg.norm(resp.transpose(2, 0, 1), ord=2, axis=(1, 2))))
