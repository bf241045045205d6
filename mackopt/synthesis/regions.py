"""Pole-region requirements (systune's ``Poles`` and ``ControllerPoles`` goals) and their
certificates in the NLP.

A :class:`PoleRequirement` keeps the poles of the closed loop (``kind="poles"``) or of the
controller (``kind="controller_poles"``) in the intersection of

* the half-plane ``Re(s) <= -min_decay`` (rad/s),
* the sector of damping ratio ``zeta = -Re(s)/|s| >= min_damping``,
* the disk ``|s| <= max_frequency`` (rad/s).

Each region is an LMI region (Chilali and Gahinet, IEEE TAC 41(3), 1996): the eigenvalues of
``M`` lie in it if and only if some ``X > 0`` makes its characteristic matrix negative
definite. In the NLP each region of each requirement gets its own certificate, an equality
with a closed feasible set, so that an active bound is attained (the solve converges onto
it) rather than approached with an exploding certificate:

* decay: ``(M + a I) X + X (M + a I)' + N N' = 0``;
* damping (``theta = arccos(zeta)``):
  ``[[sin(theta) (M X + X M'), cos(theta) (M X - X M')], [cos(theta) (X M' - M X),
  sin(theta) (M X + X M')]] + N N' = 0``;
* disk: ``rho^2 X - M X M' - N N' = 0``,

with ``X = I + L L'`` (``X >= I`` fixes the scale of the homogeneous conditions) and ``L``,
``N`` lower-triangular unknowns. Feasible points exist exactly when every eigenvalue is in
the closed region (for eigenvalues on its boundary, when they are semisimple).

The conditions are imposed on ``D^-1 M D`` (the same eigenvalues) with a diagonal scaling
``D`` (NLP parameters) set at the start of each solve from a certificate of the start point,
so that the unknowns are of order one where the poles span decades (COMPleib AC4: -150 to
-0.05 rad/s).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg as sla

from mackopt.errors import RequirementError

__all__ = [
    "POLE_KINDS",
    "PoleRequirement",
    "RegionCertificate",
    "certificates",
    "region_violation",
]

POLE_KINDS = ("poles", "controller_poles")


@dataclass
class PoleRequirement:
    """Poles of the closed loop (``kind="poles"``) or of the controller
    (``kind="controller_poles"``) in a region: ``Re(s) <= -min_decay``, damping ratio
    ``>= min_damping``, ``|s| <= max_frequency`` (rad/s; None: no bound). Always a hard
    constraint, met when the exact eigenvalues are in the region within ``rtol``
    (:func:`region_violation`)."""

    kind: str
    min_decay: float = 0.0
    min_damping: float = 0.0
    max_frequency: float | None = None
    name: str = ""

    def __post_init__(self) -> None:
        if self.kind not in POLE_KINDS:
            raise RequirementError(f"pole requirement kind must be one of {POLE_KINDS}")
        for key in ("min_decay", "min_damping"):
            v = getattr(self, key)
            if not np.isfinite(v) or v < 0:
                raise RequirementError(f"{key} must be a finite number >= 0, got {v}")
        if self.min_damping >= 1:
            raise RequirementError(f"min_damping must be < 1, got {self.min_damping}")
        if self.max_frequency is not None:
            v = self.max_frequency
            if not np.isfinite(v) or v <= 0:
                raise RequirementError(f"max_frequency must be positive and finite, got {v}")
            if v <= self.min_decay:
                raise RequirementError(
                    f"max_frequency ({v}) must exceed min_decay ({self.min_decay}): the region "
                    "is empty otherwise"
                )
        if self.min_decay == 0 and self.min_damping == 0 and self.max_frequency is None:
            raise RequirementError(
                f"a {self.kind} requirement needs min_decay, min_damping or max_frequency"
            )
        if not self.name:
            self.name = self.kind

    @property
    def role(self) -> str:
        return "constraint"

    def regions(self) -> list[tuple[str, float]]:
        """The regions asked for: ("decay", a), ("damping", zeta), ("disk", rho)."""
        out = []
        if self.min_decay > 0:
            out.append(("decay", float(self.min_decay)))
        if self.min_damping > 0:
            out.append(("damping", float(self.min_damping)))
        if self.max_frequency is not None:
            out.append(("disk", float(self.max_frequency)))
        return out

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "kind": self.kind,
            "min_decay": self.min_decay,
            "min_damping": self.min_damping,
            "max_frequency": self.max_frequency,
        }


def region_violation(req: PoleRequirement, eigs: np.ndarray) -> tuple[float, str]:
    """(largest relative violation, description) of the eigenvalues ``eigs`` against the
    regions of ``req``; <= 0 when every eigenvalue is inside. Relative to the bound (decay,
    frequency) or to 1 (damping)."""
    eigs = np.asarray(eigs, complex).ravel()
    if eigs.size == 0:
        return -np.inf, ""
    worst, what = -np.inf, ""
    for region, v in req.regions():
        if region == "decay":
            x = float(np.max(eigs.real))
            viol = (x + v) / v
            text = f"max Re(pole) = {x:.6g} > -{v:g}"
        elif region == "damping":
            mag = np.abs(eigs)
            zeta = np.where(mag > 0, -eigs.real / np.where(mag > 0, mag, 1.0), 1.0)
            i = int(np.argmin(zeta))
            viol = v - float(zeta[i])
            text = f"damping {zeta[i]:.6g} < {v:g} at s = {eigs[i]:.6g}"
        else:
            r = float(np.max(np.abs(eigs)))
            viol = (r - v) / v
            text = f"|pole| = {r:.6g} > {v:g} rad/s"
        if viol > worst:
            worst, what = viol, text
    return worst, what


def _ltri(n: int) -> list[tuple[int, int]]:
    return [(i, j) for i in range(n) for j in range(i + 1)]


def _lower(v: ca.SX, n: int) -> ca.SX:
    M = ca.SX(n, n)
    for k, (i, j) in enumerate(_ltri(n)):
        M[i, j] = v[k]
    return M


def _characteristic(region: str, v: float, M, X):
    """The region's characteristic matrix at (M, X) (SX or numpy), sign-normalized so that
    a certificate makes it negative semidefinite, and its scale."""
    T = ca.transpose if isinstance(M, ca.SX) else np.transpose
    mm = ca.mtimes if isinstance(M, ca.SX) else np.matmul
    MX = mm(M, X)
    if region == "decay":
        return MX + T(MX) + 2 * v * X
    if region == "damping":
        th = np.arccos(v)
        sy, sk = np.sin(th) * (MX + T(MX)), np.cos(th) * (MX - T(MX))
        if isinstance(M, ca.SX):
            return ca.blockcat([[sy, sk], [-sk, sy]])
        return np.block([[sy, sk], [-sk, sy]])
    return mm(mm(M, X), T(M)) - v**2 * X


@dataclass
class RegionCertificate:
    """The certificate of one region on ``M(theta)``: unknowns ``[vec L; vec N]`` and the
    equality residual (lower triangle of ``C(M, X) + N N'``, divided by ``scale``)."""

    region: str
    value: float
    n: int
    unknowns: ca.SX
    residual: ca.SX
    scale: float
    params: ca.SX  # the diagonal scaling D

    @property
    def size(self) -> int:
        return 2 * self.n if self.region == "damping" else self.n

    def warm(self, M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unknowns at the numeric ``M``: an exact certificate when the eigenvalues are
        strictly inside the region (``X = Re(V V^H)`` from the eigenvectors, which
        decouples the condition into one per eigenvalue; a Lyapunov solution for decay when
        ``V`` is ill-conditioned), else the closest one of the same form (the residual then
        starts non-zero and the solve restores feasibility). Returns (unknowns, D)."""
        M = np.asarray(M, float)
        X = self._certificate(M)
        d = np.sqrt(np.clip(np.diag(X), 1e-300, None))
        d = d / np.max(d)
        Ms = M * d[None, :] / d[:, None]
        Xs = X / np.outer(d, d)
        return self._unknowns(Ms, Xs), d

    def _unknowns(self, M: np.ndarray, X: np.ndarray) -> np.ndarray:
        """``[vec L; vec N]`` for the certificate ``X`` (any positive definite matrix,
        scaled here to ``X >= I``) of the numeric ``M``."""
        n = self.n
        X = (X + X.T) / 2
        lo = float(np.linalg.eigvalsh(X)[0]) if n else 1.0
        X = X / lo if lo > 0 else np.eye(n)
        L = np.linalg.cholesky(X - np.eye(n) + 1e-9 * np.eye(n))
        C = -_characteristic(self.region, self.value, M, X)
        C = (C + C.T) / 2
        ev, V = np.linalg.eigh(C)
        Nf = np.linalg.qr((V * np.sqrt(np.maximum(ev, 0.0))).T)[1].T  # N N' = PSD part of C
        lv = [L[i, j] for i, j in _ltri(n)]
        nv = [Nf[i, j] for i, j in _ltri(self.size)]
        return np.array(lv + nv, float)

    def _certificate(self, M: np.ndarray) -> np.ndarray:
        """A positive definite certificate candidate for the numeric ``M``."""
        n = self.n
        X = None
        if self.region == "decay":
            As = M + self.value * np.eye(n)
            a = float(np.max(np.linalg.eigvals(As).real)) if n else -1.0
            shift = max(0.0, a + 0.05 * max(1.0, float(np.max(np.abs(np.linalg.eigvals(As))))))
            try:
                X = sla.solve_continuous_lyapunov(As - shift * np.eye(n), -np.eye(n))
            except (np.linalg.LinAlgError, ValueError):
                X = None
        if X is None or not np.all(np.isfinite(X)):
            ev, V = np.linalg.eig(M)
            if np.linalg.cond(V) < 1e8:
                X = (V @ V.conj().T).real
            else:
                X = np.eye(n)
        X = (X + X.T) / 2
        if float(np.linalg.eigvalsh(X)[0]) <= 0:
            X = np.eye(n)
        return X


def certificates(req: PoleRequirement, M: ca.SX, scale: float) -> list[RegionCertificate]:
    """One certificate per region of ``req`` on the symbolic square matrix ``M``; ``scale``
    (rad/s): a typical pole magnitude, by which the residuals are normalized."""
    n = M.shape[0]
    out = []
    for region, v in req.regions():
        k = 2 * n if region == "damping" else n
        lv = ca.SX.sym(f"L_{req.name}_{region}", n * (n + 1) // 2)
        nv = ca.SX.sym(f"N_{req.name}_{region}", k * (k + 1) // 2)
        d = ca.SX.sym(f"D_{req.name}_{region}", n)
        Ms = ca.SX(n, n)
        for i in range(n):
            for j in range(n):
                if not M[i, j].is_zero():
                    Ms[i, j] = M[i, j] * d[j] / d[i]
        X = ca.SX.eye(n) + ca.mtimes(_lower(lv, n), _lower(lv, n).T)
        Nm = _lower(nv, k)
        R = _characteristic(region, v, Ms, X) + ca.mtimes(Nm, Nm.T)
        s = max(v, scale) ** 2 if region == "disk" else max(scale, v, 1e-12)
        res = ca.vertcat(*[R[i, j] for i, j in _ltri(k)]) / s
        out.append(RegionCertificate(region, v, n, ca.vertcat(lv, nv), res, s, d))
    return out
