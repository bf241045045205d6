"""Linearized complex Ginzburg-Landau (GL) equation: the noise-amplifier benchmark of the
flow-control literature (Bagheri et al. 2009, Appl. Mech. Rev. 62; Ilak et al. 2010),
see ``docs/ginzburg-landau.md``.

    q_t = -nu q_x + gamma q_xx + mu(x) q + B_w(x) w + B_u(x) u,
    mu(x) = mu0 - c_u^2 + mu2 x^2 / 2,   nu = U + 2 i c_u,   gamma = 1 + i c_d,

on the whole real line (q -> 0 as |x| -> oo), discretized by Hermite-function collocation
(the Gauss-Hermite nodes of numpy's ``hermgauss`` scaled by ``1/b``, interpolants
``exp(-b^2 x^2/2) p(x)`` with ``p`` a polynomial of degree ``N - 1``).

Inputs and outputs are Gaussians ``exp(-((x - x_j)/sigma)^2)``: ``w`` (disturbance), ``u``
(actuator) act on ``q``; ``y`` (estimation sensor) and ``z_s`` (performance sensors) are
``Re int C_j(x) q(x) dx`` (Gauss-Hermite quadrature). The real state-space form has the state
``[Re q; Im q]`` (2N); ``w`` and ``u`` are real. Time is in the equation's units (advection
speed ``U``), frequencies in rad per time unit, perturbations ``~ exp(s t)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import control
import numpy as np
import scipy.linalg as sla
from numpy.polynomial import hermite as npherm

from mackopt.errors import FlowError
from mackopt.formats.identdata import IdentData

__all__ = ["GLConfig", "GinzburgLandau", "hermite_collocation"]


def hermite_collocation(n: int, b: float = 1.0) -> tuple[np.ndarray, ...]:
    """Nodes ``x``, quadrature weights ``wq`` (``int f dx ~ wq @ f(x)`` for
    ``f = exp(-b^2 x^2) poly``), and first and second differentiation matrices ``D1``, ``D2``
    of the weighted interpolant ``exp(-b^2 x^2/2) p(x)`` (``p`` of degree ``n - 1``) at the
    ``n`` roots of ``H_n`` scaled by ``1/b``.

    With ``psi`` the Hermite function ``exp(-r^2/2) H_{n-1}(r)`` at the roots ``r`` of ``H_n``
    (from the Gauss-Hermite weights: ``psi_j^2 ~ exp(-r_j^2)/w_j``, signs alternating),
    ``D1_ij = psi_i / (psi_j (r_i - r_j))`` (``i != j``), ``D1_ii = 0``, and
    ``D2 = D1^2 + D1 R - R D1 - I`` (``R = diag(r)``): the exact derivatives of the weighted
    interpolant (as in Weideman and Reddy's ``herdif``)."""
    if n < 2:
        raise FlowError(f"Hermite collocation needs n >= 2 points, got {n}")
    if not (np.isfinite(b) and b > 0):
        raise FlowError(f"the Hermite scaling b must be finite and > 0, got {b}")
    r, w = npherm.hermgauss(n)
    log_psi = 0.5 * (-(r**2) - np.log(w))
    sign = (-1.0) ** (n - 1 - np.arange(n))  # H_{n-1} > 0 beyond the largest root
    diff = r[:, None] - r[None, :]
    np.fill_diagonal(diff, 1.0)
    D1 = sign[:, None] * sign[None, :] * np.exp(log_psi[:, None] - log_psi[None, :]) / diff
    np.fill_diagonal(D1, 0.0)
    R = np.diag(r)
    D2 = D1 @ D1 + D1 @ R - R @ D1 - np.eye(n)
    wq = w * np.exp(r**2) / b
    return r / b, wq, D1 * b, D2 * b**2


@dataclass(frozen=True)
class GLConfig:
    """Parameters, discretization and input/output positions (defaults: the subcritical,
    globally stable case of Bagheri et al. 2009 / Ilak et al. 2010).

    ``b``: Hermite scaling; ``None`` gives ``sqrt(Re chi^2)`` with
    ``chi^2 = sqrt(-mu2/(2 gamma))``, the Gaussian decay of the global modes, so the weight of
    the interpolant matches it (the nodes then span about +-87). ``x_z``: performance sensors,
    upstream to downstream (``None``: one at branch II, ``x_II = sqrt(-2(mu0 - c_u^2)/mu2)``).
    ``sensors``: their names (default ``z1..zS``). ``setup`` only labels the DATA set; a
    feedforward set-up needs the estimation sensor upstream of the actuator."""

    U: float = 2.0
    c_u: float = 0.2
    c_d: float = -1.0
    mu0: float = 0.38
    mu2: float = -0.01
    n: int = 220
    b: float | None = None
    sigma: float = 0.4
    x_w: float = -11.0
    x_u: float = -3.0
    x_y: float = 0.0
    x_z: tuple[float, ...] | None = None
    sensors: tuple[str, ...] | None = None
    setup: Literal["feedback", "feedforward"] = "feedback"

    def __post_init__(self) -> None:
        for name in ("U", "c_u", "c_d", "mu0", "mu2", "sigma", "x_w", "x_u", "x_y"):
            if not np.isfinite(getattr(self, name)):
                raise FlowError(f"GLConfig.{name} must be finite, got {getattr(self, name)}")
        if self.mu2 >= 0:
            raise FlowError(f"GLConfig.mu2 must be < 0 (confining mu(x)), got {self.mu2}")
        if self.sigma <= 0:
            raise FlowError(f"GLConfig.sigma must be > 0, got {self.sigma}")
        if int(self.n) != self.n or self.n < 8:
            raise FlowError(f"GLConfig.n must be an integer >= 8, got {self.n}")
        object.__setattr__(self, "n", int(self.n))
        if self.setup not in ("feedback", "feedforward"):
            raise FlowError(f"GLConfig.setup must be feedback or feedforward, got {self.setup!r}")
        if self.setup == "feedback" and self.x_y <= self.x_u:
            raise FlowError(
                f"feedback set-up: the estimation sensor (x_y = {self.x_y}) must lie downstream"
                f" of the actuator (x_u = {self.x_u})"
            )
        if self.setup == "feedforward" and self.x_y >= self.x_u:
            raise FlowError(
                f"feedforward set-up: the estimation sensor (x_y = {self.x_y}) must lie upstream"
                f" of the actuator (x_u = {self.x_u})"
            )
        if self.x_z is not None:
            xz = tuple(float(v) for v in self.x_z)
            if not xz or not all(np.isfinite(xz)) or list(xz) != sorted(xz):
                raise FlowError(f"GLConfig.x_z must be finite and increasing, got {self.x_z}")
            object.__setattr__(self, "x_z", xz)
        if self.sensors is not None and len(self.sensors) != len(self.z_positions):
            raise FlowError(
                f"{len(self.sensors)} sensor names for {len(self.z_positions)} performance sensors"
            )

    @classmethod
    def feedforward(cls, **kw) -> GLConfig:
        """The feedforward variant: ``y`` at ``x = -7`` (between the disturbance and the
        actuator, near branch I); other fields as given."""
        kw.setdefault("x_y", -7.0)
        return cls(setup="feedforward", **kw)

    @property
    def nu(self) -> complex:
        return complex(self.U, 2.0 * self.c_u)

    @property
    def gamma(self) -> complex:
        return complex(1.0, self.c_d)

    @property
    def h(self) -> complex:
        """``sqrt(-2 mu2 gamma)``, principal branch (``Re h > 0``: decaying eigenfunctions)."""
        return complex(np.sqrt(-2.0 * self.mu2 * self.gamma))

    @property
    def x_branch(self) -> float:
        """``x_II = -x_I = sqrt(-2 (mu0 - c_u^2)/mu2)`` (branch points of Bagheri et al.)."""
        return float(np.sqrt(max(0.0, -2.0 * (self.mu0 - self.c_u**2) / self.mu2)))

    @property
    def z_positions(self) -> tuple[float, ...]:
        return self.x_z if self.x_z is not None else (self.x_branch,)

    @property
    def sensor_names(self) -> list[str]:
        if self.sensors is not None:
            return [str(s) for s in self.sensors]
        return [f"z{i + 1}" for i in range(len(self.z_positions))]

    @property
    def scaling(self) -> float:
        if self.b is not None:
            return float(self.b)
        chi2 = np.sqrt(-self.mu2 / (2.0 * self.gamma))
        return float(np.sqrt(chi2.real))

    def exact_eigenvalues(self, k: int = 10) -> np.ndarray:
        """``lambda_n = mu0 - c_u^2 - nu^2/(4 gamma) - (n + 1/2) h``, ``n = 0..k-1``."""
        n = np.arange(k)
        return self.mu0 - self.c_u**2 - self.nu**2 / (4.0 * self.gamma) - (n + 0.5) * self.h


@dataclass
class GinzburgLandau:
    """The discretized GL model: complex ``A`` (N x N), ``B`` (N x 2: ``w``, ``u``),
    ``C`` (1 + S rows: ``y``, ``z_1..z_S``; outputs are the real parts), and the real 2N form.
    """

    config: GLConfig = field(default_factory=GLConfig)

    def __post_init__(self) -> None:
        c = self.config
        self.x, self.wq, self.D1, self.D2 = hermite_collocation(c.n, c.scaling)
        self.mu = c.mu0 - c.c_u**2 + 0.5 * c.mu2 * self.x**2
        self.A = -c.nu * self.D1 + c.gamma * self.D2 + np.diag(self.mu).astype(complex)
        self.B = np.stack([self.gaussian(c.x_w), self.gaussian(c.x_u)], axis=1).astype(complex)
        rows = [self.gaussian(c.x_y)] + [self.gaussian(xz) for xz in c.z_positions]
        self.C = (np.array(rows) * self.wq[None, :]).astype(complex)

    # -- naming -------------------------------------------------------------------------
    @property
    def inputs(self) -> list[str]:
        return ["w", "u"]

    @property
    def outputs(self) -> list[str]:
        return ["y", *self.config.sensor_names]

    @property
    def sensors(self) -> list[str]:
        return self.config.sensor_names

    def gaussian(self, x0: float) -> np.ndarray:
        """``exp(-((x - x0)/sigma)^2)`` at the nodes."""
        return np.exp(-(((self.x - x0) / self.config.sigma) ** 2))

    # -- spectrum -----------------------------------------------------------------------
    def eigenvalues(self) -> np.ndarray:
        """All eigenvalues of ``A`` (dense), by decreasing real part."""
        lam = np.linalg.eigvals(self.A)
        return lam[np.argsort(-lam.real)]

    def exact_eigenvalues(self, k: int = 10) -> np.ndarray:
        return self.config.exact_eigenvalues(k)

    # -- state space --------------------------------------------------------------------
    def real_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(A, B, C)`` of the real form: state ``[Re q; Im q]``, real inputs, outputs
        ``Re(C q)``."""
        Ar, Ai = self.A.real, self.A.imag
        A = np.block([[Ar, -Ai], [Ai, Ar]])
        B = np.vstack([self.B.real, self.B.imag])
        C = np.hstack([self.C.real, -self.C.imag])
        return A, B, C

    def state_space(self) -> control.StateSpace:
        """python-control ``StateSpace`` of the real form, inputs ``w, u``, outputs
        ``y, z_1..z_S``, ``D = 0``."""
        A, B, C = self.real_matrices()
        D = np.zeros((C.shape[0], B.shape[1]))
        return control.ss(A, B, C, D, inputs=self.inputs, outputs=self.outputs, name="GL")

    # -- frequency responses ------------------------------------------------------------
    def frequency_response_complex(
        self, omegas, method: Literal["solve", "schur", "modal"] = "solve"
    ) -> np.ndarray:
        """``G(i omega) = C (i omega I - A)^{-1} B`` of the complex model.

        Parameters
        ----------
        omegas:
            Frequencies (rad per time unit).
        method:
            ``"solve"``: one dense LU per frequency (O(n^3) each); ``"schur"``: one complex
            Schur form ``A = Z T Z^H``, then a triangular solve per frequency (O(n^2) each).
            Both are backward stable: their error is set by the condition number of
            ``i omega I - A`` (below 1e4 here), not by the eigenvector basis, whose condition
            number is about 1e16 for this strongly non-normal operator. ``"modal"`` is
            another name of ``"schur"``.

        Returns
        -------
        numpy.ndarray
            Shape ``(len(omegas), 1 + S, 2)``.
        """
        om = np.atleast_1d(np.asarray(omegas, dtype=float))
        n = self.A.shape[0]
        if method == "solve":
            eye = np.eye(n)
            return np.array([self.C @ np.linalg.solve(1j * w * eye - self.A, self.B) for w in om])
        if method in ("schur", "modal"):
            T, Z = sla.schur(self.A.astype(complex), output="complex")
            ZB = Z.conj().T @ self.B
            CZ = self.C @ Z
            out = np.empty((om.size, self.C.shape[0], self.B.shape[1]), dtype=complex)
            diag = np.diag_indices(n)
            for k, w in enumerate(om):
                M = -T
                M[diag] += 1j * w
                out[k] = CZ @ sla.solve_triangular(M, ZB)
            return out
        raise FlowError(f"frequency response method must be solve or schur, got {method!r}")

    def frequency_response(
        self, omegas, method: Literal["solve", "schur", "modal"] = "solve"
    ) -> np.ndarray:
        """``T(i omega)`` of the real form (inputs ``w, u``; outputs ``y, z_1..z_S``), shape
        ``(len(omegas), 1 + S, 2)``: ``(G(i omega) + conj(G(-i omega)))/2`` with ``G`` the
        complex model (outputs are real parts)."""
        om = np.atleast_1d(np.asarray(omegas, dtype=float))
        both = self.frequency_response_complex(np.concatenate([om, -om]), method)
        return 0.5 * (both[: om.size] + np.conj(both[om.size :]))

    # -- impulse responses and DATA -----------------------------------------------------
    def impulse_responses(self, dt: float, n_samples: int) -> np.ndarray:
        """Samples ``g(k dt) = Re C e^{A k dt} B`` (``k = 0..n_samples-1``) of the responses
        to unit-area impulses of ``w`` and ``u`` at ``t = 0``, shape ``(1 + S, 2, n_samples)``
        (python-control's ``impulse_response`` layout); exact up to rounding (``expm``)."""
        if not (np.isfinite(dt) and dt > 0):
            raise FlowError(f"dt must be finite and > 0, got {dt}")
        if int(n_samples) != n_samples or n_samples < 2:
            raise FlowError(f"n_samples must be an integer >= 2, got {n_samples}")
        Phi = sla.expm(self.A * dt)
        Q = self.B.copy()
        out = np.empty((self.C.shape[0], 2, int(n_samples)))
        for k in range(int(n_samples)):
            out[:, :, k] = (self.C @ Q).real
            Q = Phi @ Q
        return out

    def ident_data(self, dt: float = 0.5, n_samples: int = 1400) -> IdentData:
        """The responses as :class:`mackopt.ident.IdentData` (``y_w``, ``z_w``, ``z_u``,
        ``y_u``; unit-area impulses; set-up and sensor names from the config). The defaults
        (t up to 700) let the slowest global mode decay to below 1e-6 of the peaks."""
        g = self.impulse_responses(dt, n_samples)
        return IdentData(
            dt=dt,
            y_w=g[0, 0],
            z_w=g[1:, 0],
            z_u=g[1:, 1],
            y_u=g[0, 1],
            sensors=self.sensors,
            setup=self.config.setup,
        )

    def write_data(self, path: str | Path, dt: float = 0.5, n_samples: int = 1400) -> Path:
        """Write DATA.npz (the format ``mackopt ident`` reads, see docs/identification.md)."""
        return self.ident_data(dt, n_samples).save(path)

    def romset_meta(self, dt: float = 0.5, n_samples: int = 1400) -> dict[str, Any]:
        """What a ROM set identified from :meth:`ident_data` (``dt``, ``n_samples``) records
        of this model: the GL set-up (parameters, positions, N) as ``"ginzburg_landau"`` and a
        ``"description"``; pass it as ``meta`` to :func:`mackopt.ident.identify`."""
        c = self.config
        return {
            "ginzburg_landau": {
                "U": c.U,
                "c_u": c.c_u,
                "c_d": c.c_d,
                "mu0": c.mu0,
                "mu2": c.mu2,
                "n": c.n,
                "sigma": c.sigma,
                "x_w": c.x_w,
                "x_u": c.x_u,
                "x_y": c.x_y,
                "x_z": list(c.z_positions),
                "setup": c.setup,
                "dt": dt,
                "n_samples": int(n_samples),
            },
            "description": (
                f"Ginzburg-Landau benchmark ({c.setup}), identified from exact impulse responses"
            ),
        }

    @classmethod
    def for_setup(cls, setup: str = "feedback", **kw) -> GinzburgLandau:
        """The default model of a set-up: ``GLConfig(**kw)`` (feedback) or
        ``GLConfig.feedforward(**kw)``."""
        if setup == "feedback":
            return cls(GLConfig(**kw))
        if setup == "feedforward":
            return cls(GLConfig.feedforward(**kw))
        raise FlowError(f"setup must be feedback or feedforward, got {setup!r}")
