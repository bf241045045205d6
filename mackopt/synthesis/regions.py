"""Pole-region requirements (systune's ``Poles`` and ``ControllerPoles`` goals) and their
certificates in the NLP.

A :class:`PoleRequirement` keeps the poles of the closed loop (``kind="poles"``) or of the
controller (``kind="controller_poles"``) in the intersection of

* the half-plane ``Re(s) <= -min_decay`` (rad/s),
* the sector of damping ratio ``zeta = -Re(s)/|s| >= min_damping``,
* the disk ``|s| <= max_frequency`` (rad/s).

Each region of each requirement gets its own closed constraint set in the NLP, so that an
active bound is attained (the solve converges onto it) rather than approached with an
exploding certificate.

The decay and disk regions of a matrix of order <= ``POLYNOMIAL_MAX_ORDER`` (the
controller's ``Ak``, small closed loops) are imposed through the characteristic polynomial
``p(s) = det(s I - M)`` (:class:`PolynomialRegion`; Faddeev-LeVerrier coefficients, exact
polynomials of the entries): the region is mapped onto the left half-plane (the shift
``s = t - a`` for the decay, the bilinear map ``s = rho (1 + w)/(1 - w)`` for the disk) and
the mapped polynomial must be Hurwitz, by the Lienard-Chipart criterion (all coefficients
and every other Hurwitz determinant ``>= 0``; Gantmacher, The Theory of Matrices, vol. 2,
ch. XV). These are inequalities in ``theta`` alone, without unknowns; where the bound is
reached by one real pole (a coefficient vanishes) or one complex pair (``Delta_{m-1}``
vanishes), one of them is active with a nonzero gradient.

The other regions (the damping sector, larger matrices) are LMI regions (Chilali and
Gahinet, IEEE TAC 41(3), 1996): the eigenvalues of ``M`` lie in one if and only if some
``X > 0`` makes its characteristic matrix negative definite. Each gets a certificate, an
equality with a closed feasible set:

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
    "POLYNOMIAL_MAX_ORDER",
    "PoleRequirement",
    "PolynomialRegion",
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

    def describe(self) -> str:
        """The region as text: ``Re(s) <= -a, damping >= z, |s| <= w`` (rad/s)."""
        parts = []
        if self.min_decay > 0:
            parts.append(f"Re(s) <= -{self.min_decay:g}")
        if self.min_damping > 0:
            parts.append(f"damping >= {self.min_damping:g}")
        if self.max_frequency is not None:
            parts.append(f"|s| <= {self.max_frequency:g}")
        return ", ".join(parts)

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
    lower, upper = 0.0, 0.0  # the residual is an equality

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


# largest matrix whose decay and disk regions are imposed through its characteristic
# polynomial (Hurwitz determinants up to order 2 * POLYNOMIAL_MAX_ORDER - 1 are formed
# symbolically; beyond that, and for larger matrices, the certificates are used)
POLYNOMIAL_MAX_ORDER = 6


def _characteristic_coefficients(M: ca.SX) -> list:
    """Coefficients ``c_0 .. c_n`` (ascending powers, ``c_n = 1``) of ``det(s I - M)``, by
    the Faddeev-LeVerrier recursion (exact polynomials in the entries of ``M``)."""
    n = M.shape[0]
    c: list = [None] * (n + 1)
    c[n] = ca.SX(1.0)
    Mk = ca.SX(n, n)
    for k in range(1, n + 1):
        Mk = ca.mtimes(M, Mk) + c[n - k + 1] * ca.SX.eye(n)
        c[n - k] = -ca.trace(ca.mtimes(M, Mk)) / k
    return c


def _mapped_polynomial(region: str, v: float, c: list, scale: float) -> list:
    """Coefficients (ascending) of a polynomial whose roots are in the closed left
    half-plane exactly when the roots of ``sum c_i s^i`` are in the region: for the disk
    ``|s| <= v``, ``(1 - w)^n p(v (1 + w)/(1 - w)) / v^n``; for the half-plane
    ``Re(s) <= -v``, ``p(sigma t - v) / sigma^n`` with ``sigma = max(v, scale)``."""
    n = len(c) - 1
    P = np.polynomial.polynomial
    out = [ca.SX(0.0) for _ in range(n + 1)]
    for i in range(n + 1):
        if region == "disk":
            basis = P.polymul(P.polypow([1.0, 1.0], i), P.polypow([1.0, -1.0], n - i))
            f = v ** (i - n)
        else:
            sig = max(v, scale)
            basis = P.polypow([-v / sig, 1.0], i)  # ((s + v)/sig - v/sig)^i in t
            f = sig ** (i - n)
        for k, b in enumerate(np.atleast_1d(basis)):
            if b != 0:
                out[k] = out[k] + f * b * c[i]
    return out


def _hurwitz_minors(a: list) -> list:
    """The Lienard-Chipart determinants ``Delta_{m-1}, Delta_{m-3}, ...`` (down to order
    2) of the real polynomial with ascending coefficients ``a`` of degree ``m``: with all
    coefficients positive, the polynomial is Hurwitz exactly when these are positive."""
    m = len(a) - 1
    d = a[::-1]  # descending: d_0 s^m + d_1 s^(m-1) + ...

    def coef(k: int):
        return d[k] if 0 <= k <= m else 0.0

    out = []
    for order in range(m - 1, 1, -2):
        H = ca.SX(order, order)
        for i in range(order):
            for j in range(order):
                H[i, j] = coef(2 * (j + 1) - (i + 1))
        out.append(ca.det(H))
    return out


@dataclass
class PolynomialRegion:
    """A decay or disk region on a small matrix ``M(theta)``, imposed by inequalities
    ``g >= 0`` on its characteristic polynomial mapped to the left half-plane (bilinear
    map for the disk, shift for the decay): every coefficient and the Lienard-Chipart
    Hurwitz determinants, each divided by its value for the polynomial with all roots at
    the region's centre. No unknowns; at a bound reached by one real pole or one complex
    pair, a single constraint is active with a nonzero gradient, so IPOPT converges onto
    it as onto a simple bound."""

    region: str
    value: float
    n: int
    residual: ca.SX  # g(theta) >= 0

    unknowns = ca.SX(0, 1)
    params = ca.SX(0, 1)
    lower, upper = 0.0, np.inf

    def warm(self, M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """No unknowns or scalings."""
        return np.zeros(0), np.zeros(0)


def _polynomial_region(region: str, v: float, M: ca.SX, scale: float) -> PolynomialRegion:
    n = M.shape[0]
    a = _mapped_polynomial(region, v, _characteristic_coefficients(M), scale)
    ref = np.polynomial.polynomial.polypow([1.0, 1.0], n)  # all roots at -1
    rows = [a[k] / ref[k] for k in range(n + 1)]
    ref_minors = [float(ca.evalf(x)) for x in _hurwitz_minors([ca.SX(r) for r in ref])]
    rows += [x / r for x, r in zip(_hurwitz_minors(a), ref_minors, strict=True)]
    return PolynomialRegion(region, v, n, ca.vertcat(*rows))


def certificates(
    req: PoleRequirement, M: ca.SX, scale: float
) -> list[RegionCertificate | PolynomialRegion]:
    """One certificate per region of ``req`` on the symbolic square matrix ``M``; ``scale``
    (rad/s): a typical pole magnitude, by which the residuals are normalized. The decay and
    disk regions of a matrix of order <= ``POLYNOMIAL_MAX_ORDER`` are imposed through its
    characteristic polynomial (:class:`PolynomialRegion`), the others by an LMI-region
    certificate (:class:`RegionCertificate`)."""
    n = M.shape[0]
    out: list[RegionCertificate | PolynomialRegion] = []
    for region, v in req.regions():
        if region in ("decay", "disk") and 0 < n <= POLYNOMIAL_MAX_ORDER:
            out.append(_polynomial_region(region, v, M, scale))
            continue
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
