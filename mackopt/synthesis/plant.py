"""Generalized plants (lower LFT form) and the noise-amplifier template of the paper.

Conventions
-----------
The generalized plant is

    x' = A x + B1 w + B2 u
    z  = C1 x + D11 w + D12 u
    y  = C2 x + D21 w + D22 u

and the controller closes the loop with **positive feedback** ``u = K y`` (the convention of
the paper, of MATLAB's ``lft`` and of python-control's ``h2syn``/``hinfsyn``). The closed loop
from ``w`` to ``z`` is the lower LFT ``P11 + P12 K (I - P22 K)^-1 P21``.

A *channel* names a sub-block of the closed loop: a list of ``w`` indices and a list of ``z``
indices. Channel ``"P"`` (all of ``w`` to all of ``z``) always exists.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import control
import numpy as np

from mackopt._npz import NpzCheck, write_npz_atomic
from mackopt.errors import PlantError
from mackopt.formats.romset import RomSet
from mackopt.lti import ss_matrices, unstabilizable_modes

__all__ = [
    "Channel",
    "LFTPlant",
    "noise_amplifier_plant",
    "romset_plant",
    "resonant_band",
    "PlantError",
]


@dataclass(frozen=True)
class Channel:
    """A closed-loop transfer: inputs ``w[w_idx]`` to outputs ``z[z_idx]``."""

    name: str
    w_idx: tuple[int, ...]
    z_idx: tuple[int, ...]


_NAMES = ("A", "B1", "B2", "C1", "C2", "D11", "D12", "D21", "D22")
#: optional name arrays of a plant file
PLANT_NAME_KEYS = ("w_names", "z_names")


def _as_matrix(name: str, value, shape: tuple[int, int] | None = None) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    if arr.ndim == 1:
        raise PlantError(f"{name} must be a 2-D array, got a 1-D array of length {arr.size}")
    if arr.ndim != 2:
        raise PlantError(f"{name} must be a 2-D array, got {arr.ndim} dimensions")
    if shape is not None and arr.shape != shape:
        raise PlantError(f"{name} has shape {arr.shape}, expected {shape}")
    if not np.all(np.isfinite(arr)):
        raise PlantError(f"{name} contains NaN or infinite entries")
    return arr


@dataclass
class LFTPlant:
    """Numeric generalized plant with named channels.

    Parameters are the nine state-space matrices (see the module docstring). ``channels``
    maps a name to a :class:`Channel`; ``"P"`` (all w to all z) is added automatically.
    ``state_groups`` optionally names ranges of states (used in reports only).
    """

    A: np.ndarray
    B1: np.ndarray
    B2: np.ndarray
    C1: np.ndarray
    C2: np.ndarray
    D11: np.ndarray
    D12: np.ndarray
    D21: np.ndarray
    D22: np.ndarray
    channels: dict[str, Channel] = field(default_factory=dict)
    w_names: list[str] = field(default_factory=list)
    z_names: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        A = _as_matrix("A", self.A)
        if A.shape[0] != A.shape[1]:
            raise PlantError(f"A must be square, got shape {A.shape}")
        n = A.shape[0]
        B1 = _as_matrix("B1", self.B1)
        B2 = _as_matrix("B2", self.B2)
        C1 = _as_matrix("C1", self.C1)
        C2 = _as_matrix("C2", self.C2)
        nw, nu, nz, ny = B1.shape[1], B2.shape[1], C1.shape[0], C2.shape[0]
        for name, M, rows in (("B1", B1, n), ("B2", B2, n)):
            if M.shape[0] != rows:
                raise PlantError(f"{name} has {M.shape[0]} rows, A has {n} states")
        for name, M in (("C1", C1), ("C2", C2)):
            if M.shape[1] != n:
                raise PlantError(f"{name} has {M.shape[1]} columns, A has {n} states")
        self.A, self.B1, self.B2, self.C1, self.C2 = A, B1, B2, C1, C2
        self.D11 = _as_matrix("D11", self.D11, (nz, nw))
        self.D12 = _as_matrix("D12", self.D12, (nz, nu))
        self.D21 = _as_matrix("D21", self.D21, (ny, nw))
        self.D22 = _as_matrix("D22", self.D22, (ny, nu))
        if nu == 0 or ny == 0:
            raise PlantError("the plant needs at least one control input u and one measurement y")
        if not self.w_names:
            self.w_names = [f"w{i}" for i in range(nw)]
        if not self.z_names:
            self.z_names = [f"z{i}" for i in range(nz)]
        if len(self.w_names) != nw or len(self.z_names) != nz:
            raise PlantError("w_names/z_names do not match the numbers of inputs w and outputs z")
        chans = dict(self.channels)
        chans.setdefault("P", Channel("P", tuple(range(nw)), tuple(range(nz))))
        for name, ch in chans.items():
            if not ch.w_idx or not ch.z_idx:
                raise PlantError(f"channel {name!r} is empty")
            bad_w = [i for i in ch.w_idx if not 0 <= i < nw]
            bad_z = [i for i in ch.z_idx if not 0 <= i < nz]
            if bad_w or bad_z:
                raise PlantError(
                    f"channel {name!r} indexes w{bad_w} / z{bad_z} outside nw={nw}, nz={nz}"
                )
        self.channels = chans

    # ------------------------------------------------------------------ sizes
    @property
    def nx(self) -> int:
        return self.A.shape[0]

    @property
    def nw(self) -> int:
        return self.B1.shape[1]

    @property
    def nu(self) -> int:
        return self.B2.shape[1]

    @property
    def nz(self) -> int:
        return self.C1.shape[0]

    @property
    def ny(self) -> int:
        return self.C2.shape[0]

    def channel(self, name: str) -> Channel:
        """The channel called ``name``; a clear error lists the known ones otherwise."""
        try:
            return self.channels[name]
        except KeyError:
            raise PlantError(
                f"unknown channel {name!r}; known channels: {sorted(self.channels)}"
            ) from None

    def add_channel(self, name: str, w: Sequence[int | str], z: Sequence[int | str]) -> Channel:
        """Register a channel from indices or names of w and z signals."""

        def idx(items, names, kind):
            out = []
            for it in items:
                if isinstance(it, str):
                    if it not in names:
                        raise PlantError(f"unknown {kind} signal {it!r}; known: {names}")
                    out.append(names.index(it))
                else:
                    out.append(int(it))
            return tuple(out)

        ch = Channel(name, idx(w, self.w_names, "w"), idx(z, self.z_names, "z"))
        self.channels[name] = ch
        self.__post_init__()
        return ch

    # ------------------------------------------------------------------ numeric views
    def matrices(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in _NAMES}

    def transformed(self, T: np.ndarray, Tinv: np.ndarray) -> LFTPlant:
        """The same plant in state coordinates x = T xt (A -> Tinv A T, ...)."""
        return LFTPlant(
            A=Tinv @ self.A @ T,
            B1=Tinv @ self.B1,
            B2=Tinv @ self.B2,
            C1=self.C1 @ T,
            C2=self.C2 @ T,
            D11=self.D11,
            D12=self.D12,
            D21=self.D21,
            D22=self.D22,
            channels=dict(self.channels),
            w_names=list(self.w_names),
            z_names=list(self.z_names),
        )

    def open_loop(self) -> control.StateSpace:
        """The plant as one StateSpace with inputs [w; u] and outputs [z; y]."""
        B = np.hstack([self.B1, self.B2])
        C = np.vstack([self.C1, self.C2])
        D = np.block([[self.D11, self.D12], [self.D21, self.D22]])
        return control.ss(self.A, B, C, D)

    def closed_loop(self, K: control.StateSpace) -> control.StateSpace:
        """Numeric closed loop w -> z with ``u = K y`` (positive feedback)."""
        Ak, Bk, Ck, Dk = ss_matrices(K)
        if Bk.shape[1] != self.ny or Ck.shape[0] != self.nu:
            raise PlantError(
                f"controller has {Bk.shape[1]} inputs and {Ck.shape[0]} outputs; "
                f"the plant has ny={self.ny}, nu={self.nu}"
            )
        M = np.eye(self.nu) - Dk @ self.D22
        try:
            R = np.linalg.inv(M)
        except np.linalg.LinAlgError:
            raise PlantError("the loop is ill-posed: I - Dk D22 is singular") from None
        # u = R (Ck xk + Dk C2 x + Dk D21 w);  y = C2 x + D21 w + D22 u
        Ux, Uk, Uw = R @ Dk @ self.C2, R @ Ck, R @ Dk @ self.D21
        Yx, Yk, Yw = self.C2 + self.D22 @ Ux, self.D22 @ Uk, self.D21 + self.D22 @ Uw
        A = np.block([[self.A + self.B2 @ Ux, self.B2 @ Uk], [Bk @ Yx, Ak + Bk @ Yk]])
        B = np.vstack([self.B1 + self.B2 @ Uw, Bk @ Yw])
        C = np.hstack([self.C1 + self.D12 @ Ux, self.D12 @ Uk])
        D = self.D11 + self.D12 @ Uw
        return control.ss(A, B, C, D)

    def closed_loop_channel(self, K: control.StateSpace, name: str) -> control.StateSpace:
        """Closed-loop transfer of one channel, ``u = K y``."""
        ch = self.channel(name)
        cl = self.closed_loop(K)
        A, B, C, D = ss_matrices(cl)
        w, z = list(ch.w_idx), list(ch.z_idx)
        return control.ss(A, B[:, w], C[z, :], D[np.ix_(z, w)])

    def frequency_blocks(self, omega: np.ndarray) -> dict[str, np.ndarray]:
        """Complex frequency responses P11, P12, P21, P22 on ``omega`` (rad/s).

        Returns arrays of shape (len(omega), rows, cols).
        """
        omega = np.asarray(omega, dtype=float)
        n = self.nx
        Bs = np.hstack([self.B1, self.B2])
        Cs = np.vstack([self.C1, self.C2])
        D = np.block([[self.D11, self.D12], [self.D21, self.D22]])
        out = np.empty((omega.size, Cs.shape[0], Bs.shape[1]), dtype=complex)
        if n:
            # Hessenberg form makes each solve O(n^2)
            import scipy.linalg as sla

            H, Q = sla.hessenberg(self.A, calc_q=True)
            Bq, Cq = Q.T @ Bs, Cs @ Q
            eye = np.eye(n)
            for k, w in enumerate(omega):
                out[k] = Cq @ sla.solve(1j * w * eye - H, Bq) + D
        else:
            out[:] = D
        nz, nw = self.nz, self.nw
        return {
            "P11": out[:, :nz, :nw],
            "P12": out[:, :nz, nw:],
            "P21": out[:, nz:, :nw],
            "P22": out[:, nz:, nw:],
        }

    def stabilizability_defects(self) -> list[str]:
        """Why no controller ``u = K y`` can stabilize this plant: its unstable modes (or modes
        on the imaginary axis) that u cannot reach or y cannot see (PBH tests,
        :func:`mackopt.lti.unstabilizable_modes`); empty when stabilizable and detectable."""
        ctrb, obsv = unstabilizable_modes(self.A, self.B2, self.C2)
        out = [
            f"the mode s = {lam:.6g} is not controllable from u (not stabilizable)" for lam in ctrb
        ]
        out += [f"the mode s = {lam:.6g} is not observable from y (not detectable)" for lam in obsv]
        return out

    # ------------------------------------------------------------------ files
    @classmethod
    def from_npz(cls, path: str | Path, channels: Mapping[str, Channel] | None = None) -> LFTPlant:
        """Load an LFT plant file.

        Parameters
        ----------
        path
            An ``.npz`` with real arrays ``A B1 B2 C1 C2 D11 D12 D21 D22`` (finite, 2-D or
            0-d for a 1x1 block) and optional name arrays ``w_names``, ``z_names``.
        channels
            Named channels to add (``"P"`` always exists).

        Returns
        -------
        LFTPlant
            The plant (the names of the file, when it has them).

        Raises
        ------
        PlantError
            One line naming the file and the array: unreadable file, missing or unknown
            array, complex or text dtype, NaN or infinite entry, inconsistent sizes.
        """
        check = NpzCheck.read(path, PlantError, "plant file")
        check.keys(_NAMES, _NAMES + PLANT_NAME_KEYS)
        mats = {k: check.real(k, ndim=(0, 2)) for k in _NAMES}
        names = {k: check.names(k) for k in PLANT_NAME_KEYS if k in check}
        try:
            return cls(**mats, channels=dict(channels or {}), **names)
        except PlantError as exc:
            raise PlantError(f"plant file {Path(path)}: {exc}") from None

    def to_npz(self, path: str | Path) -> Path:
        """Write the nine matrices (and the names ``w_names``, ``z_names``) to ``path``
        (an ``.npz`` file, written atomically); returns ``path``."""
        arrays: dict[str, np.ndarray] = dict(self.matrices())
        arrays["w_names"] = np.array(self.w_names, dtype=str)
        arrays["z_names"] = np.array(self.z_names, dtype=str)
        return write_npz_atomic(path, arrays)


def resonant_band(A: np.ndarray) -> tuple[float, float]:
    """Frequency band (rad/s) of a plant's resonant poles: the 10th and 90th percentiles of
    the magnitudes of the poles of ``A`` with damping ratio < 0.7 (of all non-zero poles if
    none; (1, 1) without any). Random initial controllers draw their poles from it, and a
    controller pole far above it is a run-away."""
    A = np.asarray(A, float)
    ev = np.linalg.eigvals(A) if A.size else np.array([-1.0])
    mag = np.abs(ev)
    ok = mag > 0
    res = ok & (-ev.real < 0.7 * mag)
    sel = mag[res] if np.any(res) else (mag[ok] if np.any(ok) else np.array([1.0]))
    return float(np.percentile(sel, 10)), float(np.percentile(sel, 90))


def _check_rom(name: str, sys) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    A, B, C, D = ss_matrices(sys)
    if B.shape[1] != 1 or C.shape[0] != 1:
        raise PlantError(f"ROM {name!r} must be SISO, got {C.shape[0]}x{B.shape[1]}")
    if A.size:
        ev = np.linalg.eigvals(A)
        if np.max(ev.real) >= 0:
            raise PlantError(
                f"ROM {name!r} is unstable: max Re(eig) = {np.max(ev.real):.3e} >= 0 "
                "(the noise-amplifier template needs stable ROMs)"
            )
    return A, B, C, D


def noise_amplifier_plant(
    Wy,
    Tzy: Sequence,
    Tzu: Sequence,
    Tyu=None,
    setup: str = "feedback",
    sensor_names: Sequence[str] | None = None,
) -> LFTPlant:
    """The noise-amplifier set-up of the paper (section 3.2) as an LFT plant.

    Inputs ``w = [w, n]``: white noise ``w`` coloured by ``Wy`` (so that ``y~ = Wy w``) and
    the sensor noise ``n``. Outputs ``z = [z_1..z_m, y, u]``. Measurement
    ``y = y~ + Tyu u + n`` (feedback) or ``y = y~ + n`` (feedforward, ``Tyu = 0``).
    Channels: ``z_i`` (w -> z_i) equals ``Wy (Tzy_i + Tzu_i K S)`` for feedback and
    ``Wy (Tzy_i + Tzu_i K)`` for feedforward; ``S = (1 - Tyu K)^-1`` (n -> y) and ``KS``
    (n -> u). ``Zall`` is w to all z_i. All ROMs are SISO, stable, continuous time.
    """
    if setup not in ("feedback", "feedforward"):
        raise PlantError(f"setup must be 'feedback' or 'feedforward', got {setup!r}")
    if len(Tzy) != len(Tzu) or not Tzy:
        raise PlantError(
            f"need one Tzy and one Tzu per performance sensor, got {len(Tzy)} and {len(Tzu)}"
        )
    m = len(Tzy)
    names = list(sensor_names) if sensor_names else [f"z{i + 1}" for i in range(m)]
    if len(names) != m:
        raise PlantError("sensor_names must have one name per performance sensor")
    Aw, Bw, Cw, Dw = _check_rom("Wy", Wy)
    if setup == "feedback":
        if Tyu is None:
            raise PlantError("the feedback set-up needs Tyu")
        Ay, By, Cy, Dy = _check_rom("Tyu", Tyu)
    else:
        Ay, By, Cy, Dy = np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.zeros((1, 1))
    zy = [_check_rom(f"Tzy_{names[i]}", s) for i, s in enumerate(Tzy)]
    zu = [_check_rom(f"Tzu_{names[i]}", s) for i, s in enumerate(Tzu)]

    blocks = [Aw, Ay] + [b[0] for b in zy] + [b[0] for b in zu]
    sizes = [b.shape[0] for b in blocks]
    offs = np.concatenate([[0], np.cumsum(sizes)])
    n = int(offs[-1])
    iW, iY = slice(offs[0], offs[1]), slice(offs[1], offs[2])
    izy = [slice(offs[2 + i], offs[3 + i]) for i in range(m)]
    izu = [slice(offs[2 + m + i], offs[3 + m + i]) for i in range(m)]

    A = np.zeros((n, n))
    B1 = np.zeros((n, 2))  # [w, n]
    B2 = np.zeros((n, 1))
    nz = m + 2
    C1 = np.zeros((nz, n))
    D11 = np.zeros((nz, 2))
    D12 = np.zeros((nz, 1))
    C2 = np.zeros((1, n))
    D21 = np.zeros((1, 2))
    D22 = np.zeros((1, 1))

    # colouring filter: y~ = Cw xW + Dw w
    A[iW, iW] = Aw
    B1[iW, 0:1] = Bw
    # actuator-to-estimation-sensor ROM
    A[iY, iY] = Ay
    B2[iY, :] = By
    # measurement y = y~ + Cy xY + Dy u + n
    C2[:, iW] = Cw
    C2[:, iY] = Cy
    D21[0, 0] = Dw[0, 0]
    D21[0, 1] = 1.0
    D22[:, :] = Dy
    for i in range(m):
        Az, Bz, Cz, Dz = zy[i]
        A[izy[i], izy[i]] = Az
        A[izy[i], iW] = Bz @ Cw
        B1[izy[i], 0:1] = Bz @ Dw
        C1[i, izy[i]] = Cz[0]
        D11[i, 0] = (Dz @ Dw)[0, 0]
        C1[i, iW] += (Dz @ Cw)[0]
        Au, Bu, Cu, Du = zu[i]
        A[izu[i], izu[i]] = Au
        B2[izu[i], :] = Bu
        C1[i, izu[i]] = Cu[0]
        D12[i, 0] = Du[0, 0]
    # S channel output: the measurement itself
    C1[m, :] = C2[0]
    D11[m, :] = D21[0]
    D12[m, :] = D22[0]
    # KS channel output: u
    D12[m + 1, 0] = 1.0

    w_names = ["w", "n"]
    z_names = names + ["y", "u"]
    channels = {names[i]: Channel(names[i], (0,), (i,)) for i in range(m)}
    channels["Zall"] = Channel("Zall", (0,), tuple(range(m)))
    channels["S"] = Channel("S", (1,), (m,))
    channels["KS"] = Channel("KS", (1,), (m + 1,))
    return LFTPlant(
        A,
        B1,
        B2,
        C1,
        C2,
        D11,
        D12,
        D21,
        D22,
        channels=channels,
        w_names=w_names,
        z_names=z_names,
    )


def romset_plant(romset: RomSet, sensors: Sequence[str] | str | None = None) -> LFTPlant:
    """The noise-amplifier LFT plant (paper section 3.2) of a ROM set for ``sensors``.

    ``sensors`` (default: all) is a subset of ``romset.sensors``; it is used in the file's
    order whatever order it is given in. Inputs ``[w, n]``, outputs ``[z_s..., y, u]``,
    channels ``<s>``, ``Zall``, ``S``, ``KS`` and ``P``; see :func:`noise_amplifier_plant`.
    """
    chosen = romset.select_sensors(sensors)
    return noise_amplifier_plant(
        romset.models["Wy"],
        [romset.models[f"Tzy/{s}"] for s in chosen],
        [romset.models[f"Tzu/{s}"] for s in chosen],
        romset.models["Tyu"] if romset.setup == "feedback" else None,
        setup=romset.setup,
        sensor_names=chosen,
    )
