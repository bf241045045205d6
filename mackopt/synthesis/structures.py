"""Tunable controller structures.

A structure maps a real parameter vector ``theta`` to controller matrices
``(Ak, Bk, Ck, Dk)`` of ``xk' = Ak xk + Bk y``, ``u = Ck xk + Dk y``. The same code builds
CasADi expressions (``theta`` an ``SX``/``MX``) and numbers (``theta`` a NumPy array).

Structures: ``full`` (all of Ak), ``tridiagonal`` (the paper's choice), ``modal``
(real block-diagonal: 2x2 blocks ``[[s, w], [-w, s]]`` with poles ``s +- i w`` and, for odd
order, one real pole), ``static`` (Dk only) and ``pid`` (SISO, derivative filter).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import control
import numpy as np

from mackopt.errors import StructureError
from mackopt.lti import ss_matrices

__all__ = ["ControllerStructure", "make_structure", "MAX_ORDER", "STRUCTURES", "StructureError"]

STRUCTURES = ("full", "tridiagonal", "modal", "static", "pid")


def _sym_zero(theta, r, c):
    if isinstance(theta, (ca.SX, ca.MX)):
        return type(theta).zeros(r, c)
    return np.zeros((r, c))


#: largest controller order a structure accepts
MAX_ORDER = 50


@dataclass(frozen=True)
class ControllerStructure:
    """Parametrization of a tunable controller.

    ``order``: number of controller states n; ``ny``/``nu``: numbers of controller inputs
    (measurements) and outputs (actuators); ``strictly_proper``: Dk = 0.
    """

    kind: str = "tridiagonal"
    order: int = 5
    ny: int = 1
    nu: int = 1
    strictly_proper: bool = True
    fix_gauge: bool = False

    def __post_init__(self) -> None:
        if self.kind not in STRUCTURES:
            raise StructureError(f"unknown controller structure {self.kind!r}; use {STRUCTURES}")
        if self.ny < 1 or self.nu < 1:
            raise StructureError("a controller needs at least one input and one output")
        if self.kind == "static":
            if self.order != 0:
                object.__setattr__(self, "order", 0)
            if self.strictly_proper:
                raise StructureError("a static controller cannot be strictly proper (it is Dk)")
        elif self.kind == "pid":
            if self.ny != 1 or self.nu != 1:
                raise StructureError("the pid structure is SISO")
            object.__setattr__(self, "order", 2)
        elif self.order < 1:
            raise StructureError(f"structure {self.kind!r} needs order >= 1, got {self.order}")
        elif self.order > MAX_ORDER:
            raise StructureError(
                f"controller order {self.order} is above the supported {MAX_ORDER} (the NLP "
                "grows with order^2 per grid frequency)"
            )

    # ------------------------------------------------------------------ layout
    @property
    def n_a(self) -> int:
        n = self.order
        return {
            "full": n * n,
            "tridiagonal": 3 * n - 2,
            "modal": n,
            "static": 0,
            "pid": 0,
        }[self.kind]

    @property
    def n_params(self) -> int:
        if self.kind == "pid":
            return 4  # Kp, Ki, Kd, N = 1/Tf
        n, ny, nu = self.order, self.ny, self.nu
        nd = 0 if self.strictly_proper else nu * ny
        return self.n_a + n * ny - self.n_fixed_b + nu * n + nd

    @property
    def n_fixed_b(self) -> int:
        """Entries of Bk fixed to remove the similarity gauge (tridiagonal, modal; only with
        ``fix_gauge``: it removes flat directions but can make the remaining parameters
        badly scaled, and was measured slower on the paper-size problem)."""
        if not self.fix_gauge:
            return 0
        return self.order if self.kind in ("tridiagonal", "modal") else 0

    def _fixed_b(self, i: int) -> float:
        """Value of the fixed entry Bk[i, 0]: 1 (tridiagonal), (1, 0) per modal block."""
        if self.kind == "modal" and i % 2 == 1 and i < 2 * (self.order // 2):
            return 0.0
        return 1.0

    @property
    def has_fixed_stability(self) -> bool:
        """True when stability of Ak reduces to simple bounds (modal) or is structural."""
        return self.kind in ("modal", "static")

    def param_names(self) -> list[str]:
        if self.kind == "pid":
            return ["Kp", "Ki", "Kd", "N"]
        n, ny, nu = self.order, self.ny, self.nu
        names: list[str] = []
        if self.kind == "full":
            names += [f"A[{i},{j}]" for i in range(n) for j in range(n)]
        elif self.kind == "tridiagonal":
            names += [f"A[{i},{i}]" for i in range(n)]
            names += [f"A[{i + 1},{i}]" for i in range(n - 1)]
            names += [f"A[{i},{i + 1}]" for i in range(n - 1)]
        elif self.kind == "modal":
            for b in range(n // 2):
                names += [f"sigma{b}", f"omega{b}"]
            if n % 2:
                names += [f"sigma{n // 2}"]
        names += [
            f"B[{i},{j}]" for i in range(n) for j in range(ny) if not (j == 0 and self.n_fixed_b)
        ]
        names += [f"C[{i},{j}]" for i in range(nu) for j in range(n)]
        if not self.strictly_proper:
            names += [f"D[{i},{j}]" for i in range(nu) for j in range(ny)]
        return names

    # ------------------------------------------------------------------ matrices
    def matrices(self, theta):
        """(Ak, Bk, Ck, Dk) from the parameter vector (CasADi symbols or NumPy)."""
        n, ny, nu = self.order, self.ny, self.nu
        if self.kind == "pid":
            Kp, Ki, Kd, N = theta[0], theta[1], theta[2], theta[3]
            Ak = _sym_zero(theta, 2, 2)
            Ak[1, 1] = -N
            Bk = _sym_zero(theta, 2, 1)
            Bk[0, 0] = 1.0
            Bk[1, 0] = 1.0
            Ck = _sym_zero(theta, 1, 2)
            Ck[0, 0] = Ki
            Ck[0, 1] = -Kd * N * N
            Dk = _sym_zero(theta, 1, 1)
            Dk[0, 0] = Kp + Kd * N
            # Kd s N/(s + N) = Kd N - Kd N^2/(s + N): the filter state xd' = -N xd + y
            return Ak, Bk, Ck, Dk
        k = 0
        Ak = _sym_zero(theta, n, n)
        if self.kind == "full":
            for i in range(n):
                for j in range(n):
                    Ak[i, j] = theta[k]
                    k += 1
        elif self.kind == "tridiagonal":
            for i in range(n):
                Ak[i, i] = theta[k]
                k += 1
            for i in range(n - 1):
                Ak[i + 1, i] = theta[k]
                k += 1
            for i in range(n - 1):
                Ak[i, i + 1] = theta[k]
                k += 1
        elif self.kind == "modal":
            for b in range(n // 2):
                s, w = theta[k], theta[k + 1]
                i = 2 * b
                Ak[i, i] = s
                Ak[i + 1, i + 1] = s
                Ak[i, i + 1] = w
                Ak[i + 1, i] = -w
                k += 2
            if n % 2:
                Ak[n - 1, n - 1] = theta[k]
                k += 1
        Bk = _sym_zero(theta, n, ny)
        for i in range(n):
            for j in range(ny):
                if j == 0 and self.n_fixed_b:
                    Bk[i, j] = self._fixed_b(i)
                    continue
                Bk[i, j] = theta[k]
                k += 1
        Ck = _sym_zero(theta, nu, n)
        for i in range(nu):
            for j in range(n):
                Ck[i, j] = theta[k]
                k += 1
        Dk = _sym_zero(theta, nu, ny)
        if not self.strictly_proper:
            for i in range(nu):
                for j in range(ny):
                    Dk[i, j] = theta[k]
                    k += 1
        return Ak, Bk, Ck, Dk

    def to_ss(self, theta) -> control.StateSpace:
        """Numeric controller as a python-control StateSpace."""
        Ak, Bk, Ck, Dk = self.matrices(np.asarray(theta, dtype=float))
        return control.ss(Ak, Bk, Ck, Dk)

    # ------------------------------------------------------------------ bounds
    def bounds(
        self, stable: bool, margin: float, max_frequency: float | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Simple bounds on theta (modal stability, PID filter) and, with ``max_frequency``
        (rad/s), bounds on the entries of Ak that keep every controller pole inside
        ``|s| <= max_frequency`` (Gershgorin: each entry within max_frequency / row width),
        like systune's MaxFrequency."""
        lb = -np.inf * np.ones(self.n_params)
        ub = np.inf * np.ones(self.n_params)
        if max_frequency is not None and self.n_a:
            width = {"full": self.order, "tridiagonal": 3, "modal": 2}[self.kind]
            c = max_frequency / width
            lb[: self.n_a] = -c
            ub[: self.n_a] = c
        if self.kind == "modal" and stable:
            n = self.order
            k = 0
            for _ in range(n // 2):
                ub[k] = -margin
                k += 2
            if n % 2:
                ub[k] = -margin
        if self.kind == "pid":
            lb[3] = 1e-12  # N = 1/Tf > 0
        return lb, ub

    def needs_lyapunov_certificate(self, stable: bool) -> bool:
        """Whether controller stability must be enforced by a Lyapunov certificate."""
        if not stable:
            return False
        if self.kind == "pid":
            raise StructureError("a PID has an integrator: it cannot be required to be stable")
        return self.kind in ("full", "tridiagonal")

    # ------------------------------------------------------------------ initial points
    def random_params(
        self, rng: np.random.Generator, omega_range: tuple[float, float], gain: float
    ) -> np.ndarray:
        """A random stable controller with poles spread log-uniformly in ``omega_range``
        (rad/s), damping ratios in [0.05, 0.7], and peak gain of order ``gain``."""
        lo, hi = omega_range
        if self.kind == "pid":
            wc = np.exp(rng.uniform(np.log(lo), np.log(hi)))
            return np.array(
                [
                    gain * rng.normal(),
                    gain * wc * 0.1 * rng.normal(),
                    gain / wc * rng.normal(),
                    10 * wc,
                ]
            )
        if self.kind == "static":
            return gain * rng.normal(size=self.n_params) / np.sqrt(self.nu * self.ny)
        n = self.order
        Am = np.zeros((n, n))
        for b in range(n // 2):
            wn = np.exp(rng.uniform(np.log(lo), np.log(hi)))
            zeta = rng.uniform(0.05, 0.7)
            s, w = -zeta * wn, wn * np.sqrt(1 - zeta**2)
            i = 2 * b
            Am[i : i + 2, i : i + 2] = [[s, w], [-w, s]]
        if n % 2:
            Am[n - 1, n - 1] = -np.exp(rng.uniform(np.log(lo), np.log(hi)))
        Bm = rng.normal(size=(n, self.ny))
        Cm = rng.normal(size=(self.nu, n))
        Dm = rng.normal(size=(self.nu, self.ny)) if not self.strictly_proper else None
        K = control.ss(Am, Bm, Cm, Dm if Dm is not None else np.zeros((self.nu, self.ny)))
        if self.kind == "full":
            T = rng.normal(size=(n, n)) + 2 * np.eye(n)
            K = control.similarity_transform(K, T)
        pk = _peak_gain(K)
        scale = gain / pk if pk > 0 else 1.0
        A, B, C, D = ss_matrices(K)
        K = control.ss(A, B * np.sqrt(scale), C * np.sqrt(scale), D * scale)
        return self.params_from_ss(K)

    def params_from_ss(self, K) -> np.ndarray:
        """Parameters of this structure realizing the controller ``K`` (exactly).

        full: as given; tridiagonal and modal: real modal (block-diagonal) realization,
        which is tridiagonal; static: its gain. Raises if ``K`` does not fit.
        """
        A, B, C, D = ss_matrices(K)
        n = A.shape[0]
        if B.shape[1] != self.ny or C.shape[0] != self.nu:
            raise StructureError(
                f"initial controller is {C.shape[0]}x{B.shape[1]}, structure is {self.nu}x{self.ny}"
            )
        if self.kind == "pid":
            raise StructureError("give PID initial points as [Kp, Ki, Kd, N]")
        if n != self.order:
            raise StructureError(f"initial controller has order {n}, structure order {self.order}")
        if self.strictly_proper and np.any(D != 0):
            raise StructureError(
                "initial controller has a feedthrough; structure is strictly proper"
            )
        if self.kind == "static":
            return D.ravel().copy()
        if self.kind in ("tridiagonal", "modal"):
            A, B, C = _real_modal(A, B, C, modal=self.kind == "modal")
            if self.n_fixed_b and self.kind == "modal":
                A, B, C = _fix_gauge(A, B, C)
            elif self.n_fixed_b:  # a diagonal similarity keeps A tridiagonal, B[:, 0] ones
                if np.any(B[:, 0] == 0):
                    raise StructureError("initial controller has a mode not driven by y[0]")
                t = B[:, 0].copy()
                A, B, C = A * t[None, :] / t[:, None], B / t[:, None], C * t[None, :]
        parts = []
        if self.kind == "full":
            parts.append(A.ravel())
        elif self.kind == "tridiagonal":
            parts += [np.diag(A), np.diag(A, -1), np.diag(A, 1)]
        elif self.kind == "modal":
            vals = []
            for b in range(n // 2):
                i = 2 * b
                vals += [A[i, i], A[i, i + 1]]
            if n % 2:
                vals.append(A[n - 1, n - 1])
            parts.append(np.array(vals))
        if self.n_fixed_b:
            parts += [B[:, 1:].ravel(), C.ravel()]
        else:
            parts += [B.ravel(), C.ravel()]
        if not self.strictly_proper:
            parts.append(D.ravel())
        theta = np.concatenate(parts)
        # exactness check
        Ak, Bk, Ck, Dk = self.matrices(theta)
        Kt = control.ss(Ak, Bk, Ck, Dk)
        _check_same(K, Kt)
        return theta


def _fix_gauge(A, B, C):
    """Similarity that maps B[:, 0] to ones (1x1 blocks) or (1, 0) (2x2 modal blocks)
    while keeping the block-diagonal modal form of A."""
    n = A.shape[0]
    T = np.zeros((n, n))
    i = 0
    while i < n:
        if i + 1 < n and A[i + 1, i] != 0:
            b1, b2 = B[i, 0], B[i + 1, 0]
            if b1 == 0 and b2 == 0:
                raise StructureError("initial controller has a mode not driven by y[0]")
            # (a I + b J) commutes with [[s, w], [-w, s]]; (a I + b J) e1 = (a, -b)
            T[i : i + 2, i : i + 2] = [[b1, -b2], [b2, b1]]
            i += 2
        else:
            if B[i, 0] == 0:
                raise StructureError("initial controller has a mode not driven by y[0]")
            T[i, i] = B[i, 0]
            i += 1
    Tinv = np.linalg.inv(T)
    return Tinv @ A @ T, Tinv @ B, C @ T


def _peak_gain(K) -> float:
    A = np.asarray(K.A)
    w = np.abs(np.linalg.eigvals(A)) if A.size else np.array([1.0])
    grid = np.unique(np.concatenate([np.logspace(-3, 3, 61) * np.median(w), w]))
    resp = K(1j * grid)
    resp = np.asarray(resp).reshape(K.noutputs, K.ninputs, -1)
    return float(np.max(np.linalg.norm(resp.transpose(2, 0, 1), ord=2, axis=(1, 2))))


def _check_same(K1, K2) -> None:
    A = np.asarray(K1.A)
    w = np.abs(np.linalg.eigvals(A)) if A.size else np.array([1.0])
    grid = np.logspace(-2, 2, 9) * max(np.median(w), 1e-12)
    r1 = np.asarray(K1(1j * grid))
    r2 = np.asarray(K2(1j * grid))
    if not np.allclose(r1, r2, rtol=1e-6, atol=1e-9 * np.max(np.abs(r1)) + 1e-300):
        raise StructureError("could not realize the initial controller in the requested structure")


def _real_modal(A, B, C, modal: bool):
    """Real block-diagonal modal realization (2x2 blocks [[s, w], [-w, s]])."""
    n = A.shape[0]
    ev, V = np.linalg.eig(A)
    if np.linalg.cond(V) > 1e10:
        raise StructureError("initial controller is not diagonalizable: cannot use a modal form")
    order = np.argsort(-np.abs(ev.imag) - 1e-9 * ev.real)
    T = []
    lam_blocks = []
    used = np.zeros(n, bool)
    for i in order:
        if used[i]:
            continue
        lam = ev[i]
        if abs(lam.imag) > 1e-12 * max(1.0, abs(lam)):
            j = np.argmin(np.abs(ev - np.conj(lam)) + used * 1e300 + (np.arange(n) == i) * 1e300)
            used[i] = used[j] = True
            v = V[:, i] if lam.imag > 0 else V[:, j]
            T += [v.real, v.imag]
            lam_blocks.append(lam if lam.imag > 0 else np.conj(lam))
        else:
            used[i] = True
            T.append(V[:, i].real)
            lam_blocks.append(lam.real)
    T = np.array(T).T
    # real 2x2 blocks: A [vr vi] = [vr vi] [[s, w], [-w, s]]
    Tinv = np.linalg.inv(T)
    Am = Tinv @ A @ T
    Bm = Tinv @ B
    Cm = C @ T
    # clean the off-block round-off
    Am_clean = np.zeros_like(Am)
    k = 0
    for lam in lam_blocks:
        if isinstance(lam, complex) or np.iscomplexobj(lam):
            Am_clean[k : k + 2, k : k + 2] = [[lam.real, lam.imag], [-lam.imag, lam.real]]
            k += 2
        else:
            Am_clean[k, k] = lam
            k += 1
    if modal:
        # real poles must come last, and at most one of them (odd order)
        nreal = sum(1 for lam in lam_blocks if not np.iscomplexobj(lam))
        if nreal > n % 2:
            # pair real poles as blocks [[s, w], [-w, s]] cannot hold two distinct real poles
            raise StructureError(
                "the modal structure holds complex pairs (plus one real pole for odd order); "
                "the initial controller has more real poles"
            )
    return Am_clean, Bm, Cm


def make_structure(
    kind: str, order: int, ny: int = 1, nu: int = 1, strictly_proper: bool = True
) -> ControllerStructure:
    """Convenience constructor (validates)."""
    return ControllerStructure(
        kind=kind, order=order, ny=ny, nu=nu, strictly_proper=strictly_proper
    )
