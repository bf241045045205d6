"""Linear parabolized stability equations (PSE) of a developing 2-D compressible layer.

The local theory (:mod:`mackopt.flow.stability.lst`) assumes a parallel layer: ``V = 0`` and no
streamwise change of ``U, T``. A forced wave in the growing layer of the Navier-Stokes
model feels both. The PSE (Herbert 1997, Annu. Rev. Fluid Mech. 29; Bertolotti, Herbert &
Spalart 1992) keep them: a perturbation

    w'(x, y, t) = w(x, y) exp(i theta(x) - i omega t),   d theta/dx = alpha(x),

with ``w = (u, v, T, p)`` slowly varying in x, obeys (dropping ``d2 w/dx2``)

    L(alpha) w + M(alpha) dw/dx + i (d alpha/dx) Mxx w = 0,
    L(alpha) = L0 + alpha L1 + alpha^2 L2,   M = -i dL/dalpha,

marched downstream by implicit Euler steps; ``alpha`` is updated at each step until the
normalization ``integral (u* u_x + v* v_x + T* T_x) dy = 0`` holds (the wave's fast phase and
growth in ``alpha``, the slow change of shape in ``w``). The growth rate of a physical
quantity, e.g. the wall pressure, is ``d/dx ln|p'_w| = -alpha_i + d/dx ln|p_w|``.

The operators are not written out by hand: they are the exact (complex-step) linearization
of the pointwise compressible Navier-Stokes residual in primitive variables,
:func:`residual`, about the base state and its derivatives at each collocation point
(:func:`linear_coefficients`). On a parallel base (``V = 0``, no x-derivatives) the same
operator is the LLST's (tested against :class:`~mackopt.flow.stability.lst.LSTSolver` to round-off
and
against Malik's case); about a developing base it holds the non-parallel terms, tested
against the Jacobian of the discrete Navier-Stokes model (:mod:`mackopt.flow.ns.operator`, an
independent conservative-form code).

Conventions: any consistent nondimensional units (free-stream units and delta0* lengths on
the Navier-Stokes model's base flow, :func:`ns_base_stations`; edge units and L* on a
similarity profile); ``p`` scaled by ``rho U^2`` so that ``p = rho T/(gamma M^2)``;
``alpha`` in 1/length, ``alpha_i < 0`` grows; time ``exp(-i omega t)`` (the LLST's; mackopt's
Navier-Stokes responses are ``exp(+i omega t)``: their conjugates are these waves, with the
same ``|p'|``). Stress ``mu (grad u + grad u^T) + lambda (div u) I``, ``lambda = lambda_mu
mu``, Sutherland's ``mu = T^1.5 (1 + s)/(T + s)``, constant Prandtl number. Boundary
conditions as the LLST's: ``u = v = T = 0`` at ``y_max``, ``u = v = 0`` and ``T = 0`` or
``dT/dy = 0`` at the wall, continuity collocated everywhere.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
from scipy.interpolate import make_interp_spline

from mackopt._plot import panels, save
from mackopt.errors import FlowError
from mackopt.flow.baseflow import SimilarityBaseFlow
from mackopt.flow.stability.growth import llst_growth_rate
from mackopt.flow.stability.lst import (
    LSTOperators,
    algebraic_map,
    chebyshev_diff,
    companion_pencil,
    pencil_eigenvalues,
)

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "VARIABLES",
    "KINDS",
    "Fluid",
    "PSEConfig",
    "PSEResult",
    "LocalOperator",
    "residual",
    "linear_coefficients",
    "parallel_station",
    "ns_base_stations",
    "march",
    "ns_pse",
    "similarity_stations",
    "similarity_pse",
    "plot_growth_rates",
]

VARIABLES = ("u", "v", "T", "p")
"""Primitive variables, in this order (also the order of the equations: x-momentum,
y-momentum, energy, continuity)."""
KINDS = ("t", "0", "x", "y", "xx", "xy", "yy")
"""Derivatives the residual depends on: d/dt, the value, d/dx, d/dy, d2/dx2, d2/dxdy,
d2/dy2."""


@dataclass(frozen=True)
class Fluid:
    """Nondimensional groups of the equations: Mach number and Reynolds number of the
    reference state (the units' velocity, density, temperature and length), Prandtl number,
    ratio of specific heats, Sutherland's ``s = S/T_ref`` and ``lambda/mu``."""

    mach: float
    Re: float
    Pr: float = 0.725
    gamma: float = 1.4
    s: float = 110.4 / 65.149
    lambda_mu: float = -2.0 / 3.0

    def __post_init__(self) -> None:
        for name in ("mach", "Re", "Pr", "gamma", "s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise FlowError(f"Fluid.{name} must be finite and > 0, got {v!r}")


def residual(fluid: Fluid, w: dict[str, np.ndarray]) -> np.ndarray:
    """Pointwise residual ``E(w)`` of the compressible Navier-Stokes equations (rows:
    x-momentum, y-momentum, energy, continuity; zero for an exact solution).

    ``w[kind]``: arrays (4, ...) of u, v, T, p and their derivatives, ``kind`` in
    :data:`KINDS`. Non-conservative form, ``rho = gamma M^2 p/T``:
    ``rho Du/Dt + grad p - div tau``, ``rho DT/Dt + gamma(gamma-1)M^2 (p div u - Phi/Re)
    - gamma/(Re Pr) div(mu grad T)``, ``D rho/Dt + rho div u``. Analytic in its inputs (for
    complex steps)."""
    g, m2, Re, Pr, s, lm = fluid.gamma, fluid.mach**2, fluid.Re, fluid.Pr, fluid.s, fluid.lambda_mu
    G = g * m2
    gm = g * (g - 1.0) * m2
    u, v, T, p = w["0"]
    ut, vt, Tt, pt = w["t"]
    ux, vx, Tx, px = w["x"]
    uy, vy, Ty, py = w["y"]
    uxx, vxx, Txx, _ = w["xx"]
    uxy, vxy, _, _ = w["xy"]
    uyy, vyy, Tyy, _ = w["yy"]
    rho = G * p / T
    rho_t = G * (pt / T - p * Tt / T**2)
    rho_x = G * (px / T - p * Tx / T**2)
    rho_y = G * (py / T - p * Ty / T**2)
    mu = T * np.sqrt(T) * (1.0 + s) / (T + s)
    mu_T = mu * (1.5 / T - 1.0 / (T + s))
    mux, muy = mu_T * Tx, mu_T * Ty
    div = ux + vy
    sxy = uy + vx
    # the viscous forces are written out here as in ns2d.rhs_full on purpose, not shared:
    # the residual is tested against that code (tests/test_flow_pse.py) and must stay
    # independent of it
    fvx = (
        mux * (2.0 * ux + lm * div)
        + mu * ((2.0 + lm) * uxx + lm * vxy)
        + muy * sxy
        + mu * (uyy + vxy)
    ) / Re
    fvy = (
        mux * sxy
        + mu * (uxy + vxx)
        + muy * (2.0 * vy + lm * div)
        + mu * ((2.0 + lm) * vyy + lm * uxy)
    ) / Re
    phi = mu * (2.0 * ux**2 + 2.0 * vy**2 + sxy**2 + lm * div**2) / Re
    heat = (mu * (Txx + Tyy) + mux * Tx + muy * Ty) * g / (Re * Pr)
    return np.stack(
        [
            rho * (ut + u * ux + v * uy) + px - fvx,
            rho * (vt + u * vx + v * vy) + py - fvy,
            rho * (Tt + u * Tx + v * Ty) + gm * (p * div - phi) - heat,
            rho_t + u * rho_x + v * rho_y + rho * div,
        ]
    )


def linear_coefficients(
    fluid: Fluid, base: dict[str, np.ndarray], h: float = 1e-30
) -> dict[str, np.ndarray]:
    """Coefficients of the linearized residual, ``E'(w') = sum_k C[k] w'_k``: arrays
    (n, 4, 4) (point, equation, variable) for each ``k`` in :data:`KINDS`, the exact
    derivatives of :func:`residual` by complex steps about ``base`` (kind -> (4, n); a
    missing ``"t"`` means a steady base)."""
    b = {k: np.asarray(base.get(k, np.zeros_like(base["0"])), dtype=float) for k in KINDS}
    n = b["0"].shape[1]
    for k, a in b.items():
        if a.shape != (4, n) or not np.all(np.isfinite(a)):
            raise FlowError(f"base[{k!r}] must be a finite (4, {n}) array, got {a.shape}")
    if np.any(b["0"][2] <= 0) or np.any(b["0"][3] <= 0):
        raise FlowError("base temperature and pressure must be > 0")
    C = {}
    for k in KINDS:
        Ck = np.empty((n, 4, 4))
        for j in range(4):
            wc = {kk: a.astype(complex) for kk, a in b.items()}
            wc[k][j] += 1j * h
            Ck[:, :, j] = (np.imag(residual(fluid, wc)) / h).T
        C[k] = Ck
    return C


@dataclass(frozen=True)
class PSEConfig:
    """Discretization of the PSE: ``N`` Chebyshev intervals on ``[0, y_max]`` mapped with
    half the points below ``y_half`` (lengths in the base's units), wall condition of the
    temperature disturbance, the normalization iteration (``tol`` on ``|d alpha|`` times the
    step, ``max_iter``), the variables of the normalization integral and the x scheme:
    ``"bdf2"`` (second-order backward differences from the third station on; the default)
    or ``"euler"`` (implicit Euler, first order, the classical PSE march). The default grid
    suits the paper's layer in delta0* (delta99 = 6-13 delta0* over x = 400-1900)."""

    N: int = 100
    y_max: float = 80.0
    y_half: float = 7.0
    wall_disturbance: Literal["isothermal", "adiabatic"] = "adiabatic"
    tol: float = 1e-9
    max_iter: int = 30
    norm_variables: tuple[str, ...] = ("u", "v", "T")
    scheme: Literal["euler", "bdf2"] = "bdf2"

    def __post_init__(self) -> None:
        if int(self.N) != self.N or self.N < 20:
            raise FlowError(f"PSEConfig.N must be an integer >= 20, got {self.N!r}")
        if self.wall_disturbance not in ("isothermal", "adiabatic"):
            raise FlowError(
                f"wall_disturbance must be 'isothermal' or 'adiabatic', got "
                f"{self.wall_disturbance!r}"
            )
        if self.scheme not in ("euler", "bdf2"):
            raise FlowError(f"scheme must be 'euler' or 'bdf2', got {self.scheme!r}")
        if not set(self.norm_variables) <= set(VARIABLES) or not self.norm_variables:
            raise FlowError(f"norm_variables must be among {VARIABLES}, got {self.norm_variables}")
        algebraic_map(np.zeros(1), self.y_max, self.y_half)  # validates the mapping

    def grid(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``y`` (index 0 = y_max, index N = wall), ``D``, ``D2`` and trapezoid weights."""
        xi, Dxi = chebyshev_diff(int(self.N))
        y, dy = algebraic_map(xi, self.y_max, self.y_half)
        D = Dxi / dy[:, None]
        wq = np.zeros_like(y)
        d = np.abs(np.diff(y))
        wq[:-1] += 0.5 * d
        wq[1:] += 0.5 * d
        return y, D, D @ D, wq


class LocalOperator:
    """Matrices of the linearized equations at one station on the Chebyshev grid
    (variable-major blocks, boundary rows included):

    ``L(alpha, omega) = L0 - i omega Mt + alpha L1 + alpha^2 L2`` (the local, LLST-like
    operator with every base-flow term, ``V`` and x-derivatives included), ``M(alpha) =
    -i dL/dalpha`` (coefficient of ``dw/dx``) and ``Mxx`` (of ``d2 w'/dx2``)."""

    def __init__(
        self,
        fluid: Fluid,
        base: dict[str, np.ndarray],
        config: PSEConfig,
        D: np.ndarray,
        D2: np.ndarray,
    ) -> None:
        C = linear_coefficients(fluid, base)
        n = D.shape[0]
        eye = np.eye(n)

        def block(Ck: np.ndarray, Dop: np.ndarray) -> np.ndarray:
            M = np.zeros((4 * n, 4 * n), dtype=complex)
            for i in range(4):
                for j in range(4):
                    M[i * n : (i + 1) * n, j * n : (j + 1) * n] = Ck[:, i, j][:, None] * Dop
            return M

        self.n = n
        self.Mt = block(C["t"], eye)
        self.L0 = block(C["0"], eye) + block(C["y"], D) + block(C["yy"], D2)
        self.L1 = 1j * (block(C["x"], eye) + block(C["xy"], D))
        self.Mxx = block(C["xx"], eye)
        self.L2 = -self.Mxx
        # boundary rows (index 0 = y_max, n - 1 = wall): u, v, T equations replaced
        bc = np.zeros((4 * n, 4 * n), dtype=complex)
        rows = []
        for var in ("u", "v", "T"):
            k = VARIABLES.index(var)
            for node in (0, n - 1):
                r = k * n + node
                rows.append(r)
                if var == "T" and node == n - 1 and config.wall_disturbance == "adiabatic":
                    bc[r, k * n : (k + 1) * n] = D[n - 1]
                else:
                    bc[r, r] = 1.0
        self.bc_rows = np.array(rows)
        for M in (self.Mt, self.L0, self.L1, self.Mxx, self.L2):
            M[self.bc_rows] = 0.0
        self.L0[self.bc_rows] = bc[self.bc_rows]

    def L(self, alpha: complex, omega: float) -> np.ndarray:
        """``L(alpha, omega)`` [1/length units of the base], boundary rows included."""
        return self.L0 - 1j * omega * self.Mt + alpha * self.L1 + alpha * alpha * self.L2

    def M(self, alpha: complex) -> np.ndarray:
        """``-i dL/dalpha``: the coefficient of ``dw/dx``."""
        return -1j * (self.L1 + 2.0 * alpha * self.L2)

    def ops(self) -> LSTOperators:
        """As the LLST's ``LSTOperators`` (``L = M00 + alpha M10 + alpha^2 M20 + omega M01``)."""
        return LSTOperators(self.L0, self.L1, self.L2, -1j * self.Mt, 4, float("nan"), 0.0)

    def modes(self, omega: float, shift: complex) -> tuple[np.ndarray, np.ndarray]:
        """All finite spatial eigenvalues ``alpha`` of ``L(alpha, omega) w = 0`` and their
        eigenvectors (4 n, k), by the companion pencil shifted at ``shift``."""
        A, B, _ = companion_pencil(self.ops(), float(omega))
        alphas, V = pencil_eigenvalues(A, B, complex(shift), rtol=1e-12)
        return alphas, V[: 4 * self.n]


def _spline_columns(f: np.ndarray, y_src: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Quintic-spline interpolation in y of columns ``f`` (..., ny_src) onto ``y``."""
    return make_interp_spline(y_src, np.moveaxis(f, -1, 0), k=5)(y).T.reshape(*f.shape[:-1], -1)


def parallel_station(profiles, p_e: float) -> dict[str, np.ndarray]:
    """Base of a parallel layer from :class:`~mackopt.flow.baseflow.Profiles` (``V = 0``,
    no x-derivatives; uniform pressure ``p_e``): the LLST's base flow, as a PSE station."""
    n = profiles.y.size
    z = np.zeros(n)
    one = np.ones(n)
    return {
        "0": np.stack([profiles.u, z, profiles.T, p_e * one]),
        "x": np.zeros((4, n)),
        "xx": np.zeros((4, n)),
        "xy": np.zeros((4, n)),
        "y": np.stack([profiles.u_y, z, profiles.T_y, z]),
        "yy": np.stack([profiles.u_yy, z, profiles.T_yy, z]),
    }


def ns_base_stations(op, Q: np.ndarray, columns: Sequence[int], y: np.ndarray) -> list[dict]:
    """PSE stations from a base flow ``Q`` (full state (nx, ny, 4)) of the Navier-Stokes
    model ``op`` (:class:`~mackopt.flow.ns.operator.NSOperator`): u, v, T, p (free-stream units)
    and their x, y, xx, xy, yy derivatives by the model's own 4th-order differences, at the
    grid ``columns``, interpolated in y (quintic splines) onto ``y`` [delta0*]."""
    cols = np.asarray(columns, dtype=int)
    if cols.ndim != 1 or cols.size == 0 or cols.min() < 0 or cols.max() >= op.nx:
        raise FlowError(f"columns must be indices in [0, {op.nx}), got {columns!r}")
    if np.max(y) > op.mesh.y[-1] or np.min(y) < 0:
        raise FlowError(f"y must lie in [0, {op.mesh.y[-1]:g}] (the model's height)")
    pr = op.primitives(np.asarray(Q, dtype=float))
    W = np.stack([pr["u"], pr["v"], pr["T"], pr["p"]])  # (4, nx, ny)
    Wx, Wy = op.ddx(W), op.ddy(W)
    fields = {
        "0": W,
        "x": Wx,
        "y": Wy,
        "xx": op.ddx(Wx),
        "xy": op.ddy(Wx),
        "yy": op.ddy(Wy),
    }
    ysrc = op.mesh.y
    out = []
    for c in cols:
        out.append({k: _spline_columns(f[:, c, :], ysrc, y) for k, f in fields.items()})
    return out


@dataclass
class PSEResult:
    """A marched wave: stations ``x``, ``alpha(x)``, the shape function ``w`` at each
    station ((nx, 4, N + 1), wall last), normalization iterations per step. Growth rates
    [1/length]: :meth:`growth_rate` of the wall pressure or of any variable at a height."""

    omega: float
    x: np.ndarray
    alpha: np.ndarray
    w: np.ndarray
    y: np.ndarray
    iterations: np.ndarray

    def log_amplitude(self, var: str = "p", y0: float = 0.0) -> np.ndarray:
        """``ln|w'(x, y0)|`` of ``var`` relative to the first station: ``-int alpha_i dx +
        ln|w(x, y0)|`` (``y0`` interpolated on the Chebyshev grid; 0 = the wall)."""
        k = VARIABLES.index(var)
        if y0 == 0.0:
            a = self.w[:, k, -1]
        else:
            a = np.array([np.interp(y0, self.y[::-1], np.abs(wk[k][::-1])) for wk in self.w])
        phase = np.concatenate(
            [[0.0], np.cumsum(0.5 * (self.alpha[1:] + self.alpha[:-1]) * np.diff(self.x))]
        )
        return -np.imag(phase) + np.log(np.abs(a))

    def growth_rate(self, var: str = "p", y0: float = 0.0) -> np.ndarray:
        """``d/dx ln|w'(x, y0)|`` (central differences of :meth:`log_amplitude`)."""
        return np.gradient(self.log_amplitude(var, y0), self.x)

    def to_dict(self) -> dict:
        return {
            "omega": self.omega,
            "x": self.x.tolist(),
            "alpha_r": np.real(self.alpha).tolist(),
            "alpha_i": np.imag(self.alpha).tolist(),
            "growth_rate_p_wall": self.growth_rate().tolist(),
            "iterations": self.iterations.tolist(),
        }


def _normalized(w: np.ndarray, n: int) -> np.ndarray:
    k = VARIABLES.index("p")
    return w / w[k * n + n - 1]


def march(
    fluid: Fluid,
    x: Sequence[float],
    stations: Sequence[dict] | Callable[[int], dict],
    omega: float,
    alpha_guess: complex,
    config: PSEConfig | None = None,
    progress: Callable[[int, float, complex, int], None] | None = None,
) -> PSEResult:
    """March the PSE from ``x[0]`` to ``x[-1]`` at real ``omega``.

    ``stations[k]`` (or ``stations(k)``): the base at ``x[k]`` on the grid of ``config``
    (kind -> (4, N + 1), as :func:`ns_base_stations` or :func:`parallel_station` give). The
    start is the local eigenmode (:class:`LocalOperator`, every base term) nearest
    ``alpha_guess``. Implicit Euler or BDF2 in x (``config.scheme``); the steps must exceed
    ``1/alpha_r`` (the residual ellipticity of the PSE: smaller steps are unstable). Raises
    :class:`FlowError` when the normalization iteration does not converge."""
    cfg = config or PSEConfig()
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size < 2 or np.any(np.diff(x) <= 0):
        raise FlowError("x must be an increasing sequence of at least two stations")
    get = stations if callable(stations) else (lambda k: stations[k])
    if not callable(stations) and len(stations) != x.size:
        raise FlowError(f"{len(stations)} stations for {x.size} positions")
    y, D, D2, wq = cfg.grid()
    n = y.size
    op = LocalOperator(fluid, get(0), cfg, D, D2)
    alphas, V = op.modes(omega, complex(alpha_guess))
    i = int(np.argmin(np.abs(alphas - alpha_guess)))
    alpha = complex(alphas[i])
    if abs(alpha - alpha_guess) > 0.25 * abs(alpha_guess) + 1e-3:
        raise FlowError(
            f"no local mode near alpha = {alpha_guess:.5g} at x = {x[0]:g} (nearest {alpha:.5g})"
        )
    w = _normalized(V[:, i], n)
    sel = np.concatenate(
        [
            np.arange(VARIABLES.index(v) * n, (VARIABLES.index(v) + 1) * n)
            for v in cfg.norm_variables
        ]
    )
    wsel = np.tile(wq, len(cfg.norm_variables))
    out_a, out_w, out_it = [alpha], [w.reshape(4, n)], [0]
    for k in range(1, x.size):
        dx = x[k] - x[k - 1]
        if abs(np.real(alpha)) * dx < 1.0:
            raise FlowError(
                f"step {dx:g} at x = {x[k]:g} is below 1/alpha_r = "
                f"{1 / abs(np.real(alpha)):.3g}: the PSE march is unstable"
            )
        op = LocalOperator(fluid, get(k), cfg, D, D2)
        # dw/dx at x[k] = c0 w[k] + sum_j c_j w[k - j]: backward Euler or BDF2 (any steps)
        if cfg.scheme == "bdf2" and k >= 2:
            hp = x[k - 1] - x[k - 2]
            c0 = (2.0 * dx + hp) / (dx * (dx + hp))
            past = (
                -(dx + hp) / (dx * hp) * out_w[-1].ravel()
                + dx / (hp * (dx + hp)) * out_w[-2].ravel()
            )
        else:
            c0, past = 1.0 / dx, -w / dx
        a_prev, a, it = alpha, alpha, 0
        while True:
            it += 1
            Mk = op.M(a)  # zero on the boundary rows
            lhs = op.L(a, omega) + c0 * Mk + (1j * (a - a_prev) / dx) * op.Mxx
            w_new = np.linalg.solve(lhs, -(Mk @ past))
            dw = (c0 * w_new + past)[sel]
            num = np.sum(wsel * np.conj(w_new[sel]) * dw)
            corr = -1j * num / np.sum(wsel * np.abs(w_new[sel]) ** 2)
            a = a + corr
            if abs(corr) * dx < cfg.tol:
                break
            if it >= cfg.max_iter:
                raise FlowError(
                    f"PSE normalization did not converge at x = {x[k]:g} "
                    f"(|d alpha| = {abs(corr):.2e} after {cfg.max_iter} iterations)"
                )
        alpha, w = a, w_new
        out_a.append(alpha)
        out_w.append(w.reshape(4, n))
        out_it.append(it)
        if progress is not None:
            progress(k, float(x[k]), alpha, it)
    return PSEResult(float(omega), x, np.array(out_a), np.array(out_w), y, np.array(out_it))


def _second_mode_guess(case, omega: float, x: np.ndarray, re0: float) -> complex:
    """The similarity LLST's second mode at ``x[0]`` [1/delta0*] (``alpha Re_delta0*/R``)."""

    g = llst_growth_rate(float(omega), x[:3], case=case, x_seed=float(x[0]))
    return complex(g.alpha[0] * re0 / g.R[0])


def _default_config(wall_temperature) -> PSEConfig:
    """The disturbance wall condition of the base's wall: T' = 0 on an isothermal wall."""
    return PSEConfig(wall_disturbance="adiabatic" if wall_temperature is None else "isothermal")


def ns_pse(
    op,
    Q: np.ndarray,
    omega: float,
    x_range: tuple[float, float],
    every: int = 3,
    config: PSEConfig | None = None,
    alpha_guess: complex | None = None,
    progress: Callable[[int, float, complex, int], None] | None = None,
) -> PSEResult:
    """The PSE of a wave of frequency ``omega`` (the paper's F) in the Navier-Stokes base
    flow ``Q`` of ``op``, marched over the grid columns in ``x_range`` [delta0*] (every
    ``every``-th column; free-stream units, lengths in delta0*, ``Re = Re_delta0*``).

    The start is the local mode nearest ``alpha_guess`` [1/delta0*]; by default the
    similarity LLST's second mode at the first station (:func:`~mackopt.flow.stability.growth.
    llst_growth_rate`, ``alpha Re_delta0*/R``). The default ``config`` has the disturbance
    wall condition of the model's wall (adiabatic: dT'/dy = 0; isothermal: T' = 0)."""
    x = op.mesh.x
    lo, hi = (float(v) for v in x_range)
    cols = np.flatnonzero((x >= lo) & (x <= hi))[:: int(every)]
    if cols.size < 2:
        raise FlowError(f"fewer than two grid columns in x_range = {x_range}")
    cfg = config or _default_config(op.Tw)
    if alpha_guess is None:
        alpha_guess = _second_mode_guess(op.case, omega, x[cols], op.Re)
    y = cfg.grid()[0]
    stations = ns_base_stations(op, Q, cols, y)
    fluid = Fluid(op.mach, op.Re, op.Pr, op.gamma, op.s, op.lambda_mu)
    return march(fluid, x[cols], stations, omega, alpha_guess, cfg, progress)


def similarity_stations(case, x: Sequence[float], config: PSEConfig, h: float = 0.5) -> list[dict]:
    """PSE stations of the similarity layer of ``case`` (:class:`~mackopt.flow.stability.nfactor.
    FlowCase`) at ``x`` [delta0* from the inlet] on the Chebyshev grid of ``config`` (y in
    delta0*): free-stream units, the layer's own ``V``, uniform pressure; x-derivatives by
    5-point differences of step ``h`` [delta0*], y-derivatives by the grid's Chebyshev
    differentiation. No Navier-Stokes model needed."""

    base = SimilarityBaseFlow(case.base_config())
    sc = case.scales(base)
    y, D, D2, _ = config.grid()
    p_e = 1.0 / (case.freestream.gas.gamma * case.freestream.mach**2)

    def fields(xx: float) -> np.ndarray:
        if xx + sc.x0 <= 0:
            raise FlowError(f"x = {xx:g} is at or before the leading edge (x0 = {sc.x0:g})")
        lstar, R = float(sc.lstar(xx)), float(sc.R(xx))
        pr = base.profiles(y / lstar, R=1.0)
        return np.stack([pr.u, pr.v / R, pr.T, np.full_like(y, p_e)])

    out = []
    for xk in np.asarray(x, dtype=float):
        f = [fields(xk + j * h) for j in (-2, -1, 0, 1, 2)]
        wx = (f[0] - 8.0 * f[1] + 8.0 * f[3] - f[4]) / (12.0 * h)
        wxx = (-f[0] + 16.0 * f[1] - 30.0 * f[2] + 16.0 * f[3] - f[4]) / (12.0 * h * h)
        w0 = f[2]
        out.append({"0": w0, "x": wx, "xx": wxx, "y": w0 @ D.T, "yy": w0 @ D2.T, "xy": wx @ D.T})
    return out


def similarity_pse(
    case,
    omega: float,
    x: Sequence[float],
    config: PSEConfig | None = None,
    alpha_guess: complex | None = None,
    progress: Callable[[int, float, complex, int], None] | None = None,
) -> PSEResult:
    """The PSE of a wave of frequency ``omega`` (``2 pi f delta0*/U_inf``) in the similarity
    layer of ``case`` (any free stream and wall of :class:`~mackopt.flow.case.FlowCase`),
    at the stations ``x`` [delta0* from the inlet]; free-stream units, ``Re =
    Re_delta0*``. Start and default config as :func:`ns_pse`."""

    x = np.asarray(x, dtype=float)
    base = SimilarityBaseFlow(case.base_config())
    sc = case.scales(base)
    fs = case.freestream
    cfg = config or _default_config(case.Tw)
    if alpha_guess is None:
        alpha_guess = _second_mode_guess(case, omega, x, sc.re_delta0)
    stations = similarity_stations(case, x, cfg)
    fluid = Fluid(fs.mach, sc.re_delta0, fs.gas.Pr, fs.gas.gamma, fs.gas.S / fs.T, case.lambda_mu)
    return march(fluid, x, stations, omega, alpha_guess, cfg, progress)


def plot_growth_rates(
    series: Sequence[tuple[np.ndarray, np.ndarray, str, dict]],
    path: str | Path | None = None,
    title: str = "",
    *,
    ax: Axes | None = None,
) -> Figure:
    """Wall-pressure growth rates d/dx ln|p_w| [1/delta0*] along x [delta0*]: ``series`` of
    ``(x, rate, label, matplotlib line style dict)``. ``ax``: one Axes to draw into
    (default: a new figure, constrained layout); ``path``: the PNG to write (None: none).
    Returns the figure (:mod:`mackopt._plot`)."""
    fig, (ax,), _ = panels(ax, what="plot_growth_rates", figsize=(8, 4.5), constrained_layout=True)
    for x, rate, label, style in series:
        ax.plot(x, rate, label=label, **style)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("x [delta0*]")
    ax.set_ylabel("d/dx ln|p_w| [1/delta0*]")
    ax.set_title(title)
    if series:
        ax.legend(fontsize=8)
    save(fig, path, dpi=110)
    return fig
