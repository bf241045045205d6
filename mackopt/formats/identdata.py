"""DATA.npz: sampled impulse responses, the input of identification
(:func:`mackopt.ident.identify`).

DATA.npz (``numpy.savez``, read with ``allow_pickle=False``; see docs/identification.md):

=============  ==========  ==============================================================
key            shape       content
=============  ==========  ==============================================================
``dt``         ``()``      sample time of every response (time units), > 0
``y_w``        ``(N,)``    estimation sensor ``y``, impulse of ``w``
``z_w``        ``(S, N)``  performance sensors ``z_s``, impulse of ``w``
``z_u``        ``(S, M)``  performance sensors, impulse of ``u``
``y_u``        ``(M,)``    ``y``, impulse of ``u`` (required in feedback)
``sensors``    ``(S,)``    sensor names (unicode; default ``z1..zS``)
``setup``      ``()``      ``"feedback"`` (default) or ``"feedforward"``
``time_unit``  ``()``      unit of ``dt`` (default ``"nondimensional"``)
``y_signal``   ``(K,)``    optional measured uncontrolled ``y`` (for ``W_y`` by Welch)
``t_w``        ``(N,)``    optional sample times of the ``w`` responses (checked)
``t_u``        ``(M,)``    optional sample times of the ``u`` responses (checked)
``sampling``   ``()``      ``"impulse"`` (default) or ``"bilinear"`` (see below)
``source``     ``()``      optional JSON text: where the data come from (copied into the
                           ROM set's ``provenance["data"]``)
=============  ==========  ==============================================================

Responses are to a **unit-area** impulse at ``t = 0``, sampled at ``t_k = k dt``
(python-control's ``impulse_response`` convention), ``sampling = "impulse"``. With
``sampling = "bilinear"`` the sequences are those of a discrete system whose transfer is the
continuous one at the Tustin point, ``dt sum_k y_k z^-k = T((2/dt)(z - 1)/(z + 1))``: what a
Crank-Nicolson simulation gives (:func:`mackopt.flow.ns.timestep.bilinear_samples`); they are
identified with ERA (standard form) and the exact Tustin inverse (``d2c = "tustin"``), the
apparent ratio without trapezoid weights, and ``W_y`` fitted at the warped frequencies
``(2/dt) tan(omega dt/2)``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mackopt._npz import NpzCheck, write_npz_atomic
from mackopt.errors import IdentError

__all__ = [
    "SAMPLINGS",
    "IdentData",
]


_KEYS = {
    "dt",
    "y_w",
    "z_w",
    "z_u",
    "y_u",
    "sensors",
    "setup",
    "time_unit",
    "y_signal",
    "t_w",
    "t_u",
    "sampling",
    "source",
}


SAMPLINGS = ("impulse", "bilinear")


def _check_times(t: Any, dt: float, n: int, key: str) -> None:
    t = np.asarray(t, dtype=float)
    if t.shape != (n,):
        raise IdentError(f"DATA: {key} has shape {t.shape}, the responses have {n} samples")
    if not np.all(np.isfinite(t)):
        raise IdentError(f"DATA: {key} has NaN or infinite entries")
    steps = np.diff(t)
    if abs(t[0]) > 1e-9 * dt or np.any(np.abs(steps - dt) > 1e-6 * dt):
        k = int(np.argmax(np.abs(steps - dt))) if steps.size else 0
        raise IdentError(
            f"DATA: inconsistent sample times in {key}: expected t_k = k*dt with dt = {dt:.9g}"
            f", got t[0] = {t[0]:.9g} and t[{k + 1}] - t[{k}] = {steps[k]:.9g}"
        )


def _finite(name: str, a: np.ndarray) -> np.ndarray:
    if not np.all(np.isfinite(a)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])
        raise IdentError(f"DATA: {name} has a NaN or infinite sample at index {bad}")
    return a


@dataclass
class IdentData:
    """Sampled unit-area impulse responses of a noise-amplifier set-up (see module doc)."""

    dt: float
    y_w: np.ndarray
    z_w: np.ndarray
    z_u: np.ndarray
    y_u: np.ndarray | None = None
    sensors: list[str] | None = None
    setup: str = "feedback"
    time_unit: str = "nondimensional"
    y_signal: np.ndarray | None = None
    sampling: str = "impulse"
    source: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        try:
            self.dt = float(self.dt)
        except (TypeError, ValueError):
            raise IdentError(f"DATA: dt must be a number, got {self.dt!r}") from None
        if not np.isfinite(self.dt) or self.dt <= 0:
            raise IdentError(f"DATA: dt must be finite and > 0, got {self.dt}")
        if self.setup not in ("feedback", "feedforward"):
            raise IdentError(f"DATA: setup must be 'feedback' or 'feedforward', got {self.setup!r}")
        if self.sampling not in SAMPLINGS:
            raise IdentError(f"DATA: sampling must be one of {SAMPLINGS}, got {self.sampling!r}")
        self.y_w = _finite("y_w", np.asarray(self.y_w, dtype=float))
        self.z_w = _finite("z_w", np.atleast_2d(np.asarray(self.z_w, dtype=float)))
        self.z_u = _finite("z_u", np.atleast_2d(np.asarray(self.z_u, dtype=float)))
        if self.y_w.ndim != 1:
            raise IdentError(f"DATA: y_w must be 1-D (N,), got shape {self.y_w.shape}")
        if self.z_w.ndim != 2 or self.z_w.shape[1] != self.y_w.size:
            raise IdentError(
                f"DATA: z_w must be (S, N) with N = len(y_w) = {self.y_w.size}, got "
                f"{self.z_w.shape}"
            )
        S = self.z_w.shape[0]
        if S < 1 or self.y_w.size < 2:
            raise IdentError(
                f"DATA: z_w must hold at least one sensor and two samples, got {self.z_w.shape}"
            )
        if self.z_u.ndim != 2 or self.z_u.shape[0] != S:
            raise IdentError(f"DATA: z_u must be ({S}, M) like z_w's sensors, got {self.z_u.shape}")
        M = self.z_u.shape[1]
        if M < 2:
            raise IdentError(f"DATA: z_u must hold at least two samples, got {self.z_u.shape}")
        if self.y_u is not None:
            self.y_u = _finite("y_u", np.asarray(self.y_u, dtype=float))
            if self.y_u.shape != (M,):
                raise IdentError(f"DATA: y_u must be ({M},) like z_u, got {self.y_u.shape}")
        elif self.setup == "feedback":
            raise IdentError("DATA: the feedback set-up needs y_u (response of y to u)")
        if self.y_signal is not None:
            self.y_signal = _finite("y_signal", np.asarray(self.y_signal, dtype=float))
            if self.y_signal.ndim != 1:
                raise IdentError(f"DATA: y_signal must be 1-D, got shape {self.y_signal.shape}")
        if self.sensors is None:
            self.sensors = [f"z{i + 1}" for i in range(S)]
        self.sensors = [str(s) for s in self.sensors]
        if len(self.sensors) != S:
            raise IdentError(f"DATA: {len(self.sensors)} sensor names for {S} sensors")

    @classmethod
    def load(cls, path: str | Path) -> IdentData:
        """Read and validate a DATA.npz file (see module doc).

        Parameters
        ----------
        path
            The file.

        Returns
        -------
        IdentData
            The data, every array checked.

        Raises
        ------
        IdentError
            One line naming the file and the key: an unreadable file, a missing or unknown
            key, a non-real dtype (complex, text), a wrong number of dimensions, a NaN or
            infinite sample, inconsistent sizes or sample times, a bad set-up name.
        """
        path = Path(path)
        check = NpzCheck.read(path, IdentError, "DATA file")
        check.keys(("dt", "y_w", "z_w", "z_u"), _KEYS)
        arrays = {
            key: check.real(key, ndim=ndim, finite=False)
            for key, ndim in (
                ("dt", (0, 1)),
                ("y_w", 1),
                ("z_w", (1, 2)),
                ("z_u", (1, 2)),
                ("y_u", 1),
                ("y_signal", 1),
                ("t_w", 1),
                ("t_u", 1),
            )
            if key in check
        }
        if arrays["dt"].size != 1:
            raise check.fail("dt", f"must be one number, got shape {arrays['dt'].shape}")
        try:
            data = cls(
                dt=arrays["dt"].ravel()[0],
                y_w=arrays["y_w"],
                z_w=arrays["z_w"],
                z_u=arrays["z_u"],
                y_u=arrays.get("y_u"),
                sensors=check.names("sensors") if "sensors" in check else None,
                setup=check.text("setup", "feedback"),
                time_unit=check.text("time_unit", "nondimensional"),
                y_signal=arrays.get("y_signal"),
                sampling=check.text("sampling", "impulse"),
                source=_source(check.text("source", "")),
            )
            if "t_w" in arrays:
                _check_times(arrays["t_w"], data.dt, data.y_w.size, "t_w")
            if "t_u" in arrays:
                _check_times(arrays["t_u"], data.dt, data.z_u.shape[1], "t_u")
        except IdentError as exc:
            msg = str(exc)
            if msg.startswith(check.where):
                raise
            raise IdentError(f"{check.where}: {msg.removeprefix('DATA: ')}") from None
        return data

    def save(self, path: str | Path) -> Path:
        """Write the DATA.npz file (with ``t_w``/``t_u``), atomically; returns ``path``."""
        arrays: dict[str, Any] = {
            "dt": np.float64(self.dt),
            "y_w": self.y_w,
            "z_w": self.z_w,
            "z_u": self.z_u,
            "sensors": np.array(self.sensors),
            "setup": np.array(self.setup),
            "time_unit": np.array(self.time_unit),
            "t_w": np.arange(self.y_w.size) * self.dt,
            "t_u": np.arange(self.z_u.shape[1]) * self.dt,
            "sampling": np.array(self.sampling),
        }
        if self.source is not None:
            arrays["source"] = np.array(json.dumps(self.source))
        if self.y_u is not None:
            arrays["y_u"] = self.y_u
        if self.y_signal is not None:
            arrays["y_signal"] = self.y_signal
        return write_npz_atomic(path, arrays)


def _source(text: str) -> dict[str, Any] | None:
    if not text:
        return None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise IdentError(f"DATA: 'source' is not JSON text ({exc})") from None
    if not isinstance(doc, dict):
        raise IdentError("DATA: 'source' must be a JSON object")
    return doc
