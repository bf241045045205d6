"""ROM sets: the file that identification writes and synthesis reads.

A *ROM set* holds the SISO, stable, continuous-time reduced-order models of the
noise-amplifier set-up of the paper (section 3.2, 4.1):

* ``Wy``: colouring filter of the estimation sensor, ``y~ = Wy w`` (``|Wy| = sqrt(PSD_y)``);
* ``Tyu``: actuator to estimation sensor (feedback set-up only);
* ``Tzu/<s>`` and ``Tzy/<s>`` for each performance sensor ``s``: actuator to ``z_s`` and the
  apparent transfer ``y~`` to ``z_s``, both with their unnecessary dead time removed.

Conventions: continuous time, time in ``meta["time_unit"]`` (frequencies in rad per time
unit), positive feedback ``u = K y``, measurement ``y = y~ + Tyu u + n``; see
``docs/romset-format.md`` for the file layout. The generalized plant is built by
:func:`mackopt.synthesis.plant.noise_amplifier_plant` (built by
:func:`mackopt.synthesis.plant.romset_plant`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import control
import numpy as np

from mackopt._npz import read_npz, write_npz_atomic
from mackopt.errors import RomSetError

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "RESERVED_SENSOR_NAMES",
    "RomSet",
    "RomSetError",
    "SETUPS",
]

FORMAT_NAME = "mackopt.romset"
FORMAT_VERSION = 1
SETUPS = ("feedback", "feedforward")
#: sensor names that would clash with the plant's signal or channel names
RESERVED_SENSOR_NAMES = frozenset({"P", "Zall", "S", "KS", "w", "n", "y", "u"})
#: keys of the ``meta`` JSON document owned by the format (not part of :attr:`RomSet.meta`)
_FORMAT_KEYS = ("format", "format_version", "setup", "sensors", "models", "delays")
_MATS = ("A", "B", "C", "D")


def _model_names(setup: str, sensors: Sequence[str]) -> list[str]:
    """The model names a set-up needs, in the canonical order."""
    names = ["Wy"] + (["Tyu"] if setup == "feedback" else [])
    names += [f"Tzu/{s}" for s in sensors] + [f"Tzy/{s}" for s in sensors]
    return names


def _check_matrices(
    name: str, A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Check the shapes, finiteness, SISO-ness and stability of one model."""
    mats = {}
    for key, M in zip(_MATS, (A, B, C, D), strict=True):
        M = np.asarray(M)
        if not (np.issubdtype(M.dtype, np.floating) or np.issubdtype(M.dtype, np.integer)):
            raise RomSetError(f"model {name!r}: {key} has non-real dtype {M.dtype}")
        M = M.astype(float)
        if M.ndim != 2:
            raise RomSetError(f"model {name!r}: {key} must be a 2-D array, got shape {M.shape}")
        if not np.all(np.isfinite(M)):
            raise RomSetError(f"model {name!r}: {key} contains NaN or infinite entries")
        mats[key] = M
    A, B, C, D = (mats[k] for k in _MATS)
    n = A.shape[0]
    if A.shape != (n, n):
        raise RomSetError(f"model {name!r}: A must be square, got shape {A.shape}")
    if B.shape[1] != 1 or C.shape[0] != 1 or D.shape != (1, 1):
        raise RomSetError(
            f"model {name!r} must be SISO: got {C.shape[0]} output(s) and {B.shape[1]} "
            f"input(s) (B {B.shape}, C {C.shape}, D {D.shape})"
        )
    if B.shape != (n, 1) or C.shape != (1, n):
        raise RomSetError(
            f"model {name!r}: A is {n}x{n} so B must be ({n}, 1) and C (1, {n}); "
            f"got B {B.shape}, C {C.shape}"
        )
    if n:
        ev = np.linalg.eigvals(A)
        rmax = float(np.max(ev.real))
        if rmax >= 0.0:
            raise RomSetError(
                f"model {name!r} is unstable: max Re(eig(A)) = {rmax:.6g} >= 0 "
                "(ROMs of the noise-amplifier set-up must be stable)"
            )
    return A, B, C, D


def _as_statespace(name: str, sys: Any) -> control.StateSpace:
    """A validated, fresh continuous-time StateSpace copy of ``sys``."""
    if isinstance(sys, control.TransferFunction):
        if not control.isctime(sys):
            raise RomSetError(f"model {name!r} is discrete time (dt={sys.dt}); need continuous")
        sys = control.ss(sys)
    if not isinstance(sys, control.StateSpace):
        raise RomSetError(
            f"model {name!r} must be a control.StateSpace or TransferFunction, "
            f"got {type(sys).__name__}"
        )
    if not control.isctime(sys):
        raise RomSetError(f"model {name!r} is discrete time (dt={sys.dt}); need continuous")
    A, B, C, D = _check_matrices(name, sys.A, sys.B, sys.C, sys.D)
    return control.ss(A, B, C, D)


def _check_json(value: Any, where: str) -> None:
    try:
        json.dumps(value, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise RomSetError(f"{where} must be JSON-serializable (finite numbers): {exc}") from None


@dataclass(eq=False)
class RomSet:
    """Named SISO ROMs of one noise-amplifier case, with metadata.

    Attributes
    ----------
    models:
        ``{"Wy", "Tyu" (feedback only), "Tzu/<s>", "Tzy/<s>" for s in sensors}`` ->
        continuous-time SISO ``control.StateSpace`` (TransferFunctions are converted).
        ``Tyu`` may also be stored in a feedforward set (for analysis); the feedforward plant
        ignores it.
    setup:
        ``"feedback"`` (``y = y~ + Tyu u + n``) or ``"feedforward"`` (``y = y~ + n``).
    sensors:
        performance-sensor names, upstream to downstream; ``None`` takes them from the
        ``Tzy/<s>`` keys of ``models`` in insertion order.
    delays:
        dead time removed from each model before identification, in ``meta["time_unit"]``
        (keys are model names; absent means 0). Metadata only: the ROMs are delay free.
    meta:
        free JSON-serializable metadata. Known keys: ``time_unit`` (default
        ``"nondimensional"``), ``provenance`` (dict: ``tool``, ``version``, ``command``,
        ``date``, ``fit_errors``), ``description``.
    """

    models: dict[str, control.StateSpace]
    setup: str = "feedback"
    sensors: list[str] | None = None
    delays: dict[str, float] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.setup not in SETUPS:
            raise RomSetError(f"setup must be 'feedback' or 'feedforward', got {self.setup!r}")
        if not isinstance(self.models, Mapping):
            raise RomSetError(f"models must be a dict of name -> StateSpace, got {self.models!r}")
        if self.sensors is None:
            self.sensors = [k[4:] for k in self.models if k.startswith("Tzy/")]
        if isinstance(self.sensors, str):
            raise RomSetError("sensors must be a list of names, not one string")
        sensors = list(self.sensors)
        if not sensors:
            raise RomSetError("a ROM set needs at least one performance sensor")
        for s in sensors:
            if not isinstance(s, str) or not s or s != s.strip() or "/" in s:
                raise RomSetError(
                    f"bad sensor name {s!r}: use a non-empty string without '/' or "
                    "surrounding blanks"
                )
            if s in RESERVED_SENSOR_NAMES:
                raise RomSetError(
                    f"sensor name {s!r} is reserved (it names a plant signal or channel: "
                    f"{sorted(RESERVED_SENSOR_NAMES)})"
                )
        dup = sorted({s for s in sensors if sensors.count(s) > 1})
        if dup:
            raise RomSetError(f"duplicate sensor names {dup}")
        self.sensors = sensors

        needed = _model_names(self.setup, sensors)
        missing = [k for k in needed if k not in self.models]
        if missing:
            raise RomSetError(
                f"{self.setup} ROM set with sensors {sensors} lacks model(s) {missing}"
            )
        allowed = set(needed) | {"Tyu"}
        extra = [k for k in self.models if k not in allowed]
        if extra:
            raise RomSetError(
                f"unknown model name(s) {extra}; expected {needed}"
                + (" (plus optional 'Tyu')" if self.setup == "feedforward" else "")
            )
        canonical = _model_names("feedback", sensors)  # Wy, Tyu, Tzu/..., Tzy/...
        order = [k for k in canonical if k in self.models]
        self.models = {k: _as_statespace(k, self.models[k]) for k in order}

        delays = {}
        for k, v in dict(self.delays).items():
            if k not in self.models:
                raise RomSetError(f"delay given for unknown model {k!r}; models: {order}")
            try:
                tau = float(v)
            except (TypeError, ValueError):
                raise RomSetError(f"delay of {k!r} must be a number, got {v!r}") from None
            if not math.isfinite(tau) or tau < 0:
                raise RomSetError(f"delay of {k!r} must be finite and >= 0, got {tau}")
            delays[k] = tau
        self.delays = delays

        if not isinstance(self.meta, Mapping):
            raise RomSetError(f"meta must be a dict, got {type(self.meta).__name__}")
        meta = dict(self.meta)
        clash = [k for k in meta if k in _FORMAT_KEYS]
        if clash:
            raise RomSetError(f"meta keys {clash} are reserved by the file format")
        meta.setdefault("time_unit", "nondimensional")
        if not isinstance(meta["time_unit"], str):
            raise RomSetError(f"meta['time_unit'] must be a string, got {meta['time_unit']!r}")
        if "provenance" in meta and not isinstance(meta["provenance"], Mapping):
            raise RomSetError("meta['provenance'] must be a dict")
        _check_json(meta, "meta")
        self.meta = meta

    def __eq__(self, other: object) -> bool:
        """Exact equality: same setup, sensors, delays, meta and bit-identical matrices."""
        if not isinstance(other, RomSet):
            return NotImplemented
        if (self.setup, self.sensors, self.delays, self.meta) != (
            other.setup,
            other.sensors,
            other.delays,
            other.meta,
        ) or list(self.models) != list(other.models):
            return False
        return all(
            np.array_equal(np.asarray(getattr(m, k)), np.asarray(getattr(other.models[n], k)))
            and np.shape(getattr(m, k)) == np.shape(getattr(other.models[n], k))
            for n, m in self.models.items()
            for k in _MATS
        )

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_models(
        cls,
        Wy: Any,
        Tzy: Mapping[str, Any],
        Tzu: Mapping[str, Any],
        Tyu: Any = None,
        setup: str = "feedback",
        delays: Mapping[str, float] | None = None,
        meta: Mapping[str, Any] | None = None,
    ) -> RomSet:
        """Build a set from ``Wy``, ``{sensor: Tzy}``, ``{sensor: Tzu}`` and ``Tyu``.

        The sensor order is the key order of ``Tzy``; ``Tzu`` must have the same keys.
        """
        if set(Tzy) != set(Tzu):
            raise RomSetError(
                f"Tzy and Tzu must have the same sensors, got {list(Tzy)} and {list(Tzu)}"
            )
        models: dict[str, Any] = {"Wy": Wy}
        if Tyu is not None:
            models["Tyu"] = Tyu
        models.update({f"Tzu/{s}": Tzu[s] for s in Tzy})
        models.update({f"Tzy/{s}": Tzy[s] for s in Tzy})
        return cls(models, setup, list(Tzy), dict(delays or {}), dict(meta or {}))

    # ------------------------------------------------------------------ accessors
    @property
    def Wy(self) -> control.StateSpace:
        """Colouring filter ``y~ = Wy w``."""
        return self.models["Wy"]

    @property
    def Tyu(self) -> control.StateSpace | None:
        """Actuator to estimation sensor (None when not stored)."""
        return self.models.get("Tyu")

    def Tzu(self, sensor: str) -> control.StateSpace:
        """Actuator to performance sensor ``sensor`` (dead time removed)."""
        self._check_sensors([sensor])
        return self.models[f"Tzu/{sensor}"]

    def Tzy(self, sensor: str) -> control.StateSpace:
        """Apparent transfer ``y~`` to performance sensor ``sensor`` (dead time removed)."""
        self._check_sensors([sensor])
        return self.models[f"Tzy/{sensor}"]

    @property
    def time_unit(self) -> str:
        """Unit of time of the models and of :attr:`delays`."""
        return self.meta["time_unit"]

    @property
    def provenance(self) -> dict[str, Any]:
        """``meta["provenance"]`` (empty dict when absent)."""
        return dict(self.meta.get("provenance", {}))

    @property
    def orders(self) -> dict[str, int]:
        """Number of states of each stored model."""
        return {k: int(m.nstates) for k, m in self.models.items()}

    @property
    def total_order(self) -> int:
        """Sum of the orders of the ROMs the set-up uses (= states of :meth:`plant`).

        A ``Tyu`` stored in a feedforward set is not counted (the plant does not use it).
        """
        used = _model_names(self.setup, self.sensors)
        return sum(int(self.models[k].nstates) for k in used)

    def channel_order(self, sensor: str) -> int:
        """States of the open-loop channel ``w -> z_sensor`` (Wy, Tyu, Tzy, Tzu)."""
        self._check_sensors([sensor])
        used = ["Wy", f"Tzy/{sensor}", f"Tzu/{sensor}"]
        used += ["Tyu"] if self.setup == "feedback" else []
        return sum(int(self.models[k].nstates) for k in used)

    def _check_sensors(self, sensors: Sequence[str]) -> None:
        unknown = [s for s in sensors if s not in self.sensors]
        if unknown:
            raise RomSetError(f"unknown sensor name(s) {unknown}; known: {self.sensors}")

    def select_sensors(self, sensors: Sequence[str] | str | None) -> list[str]:
        if sensors is None:
            return list(self.sensors)
        if isinstance(sensors, str):
            sensors = [sensors]
        sensors = list(sensors)
        if not sensors:
            raise RomSetError("select at least one performance sensor")
        self._check_sensors(sensors)
        return [s for s in self.sensors if s in sensors]  # the file's order

    # ------------------------------------------------------------------ derived objects
    def subset(self, sensors: Sequence[str] | str) -> RomSet:
        """The same set restricted to ``sensors`` (kept in the file's order)."""
        chosen = self.select_sensors(sensors)
        keep = {"Wy", "Tyu"} | {f"Tz{c}/{s}" for s in chosen for c in "uy"}
        models = {k: m for k, m in self.models.items() if k in keep}
        delays = {k: v for k, v in self.delays.items() if k in keep}
        return RomSet(models, self.setup, chosen, delays, dict(self.meta))

    # ------------------------------------------------------------------ files
    def to_arrays(self) -> dict[str, np.ndarray]:
        """The arrays written by :meth:`save` (``<model>/A`` ... and ``meta``)."""
        arrays: dict[str, np.ndarray] = {}
        for name, m in self.models.items():
            for key in _MATS:
                arrays[f"{name}/{key}"] = np.asarray(getattr(m, key), dtype=np.float64)
        doc = {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "setup": self.setup,
            "sensors": list(self.sensors),
            "models": list(self.models),
            "delays": dict(self.delays),
            **self.meta,
        }
        arrays["meta"] = np.array(json.dumps(doc, allow_nan=False, sort_keys=False))
        return arrays

    def save(self, path: str | Path) -> Path:
        """Write the set to ``path`` (a ``.npz`` file, written exactly at that path,
        atomically); returns ``path``."""
        return write_npz_atomic(path, self.to_arrays())

    @classmethod
    def load(cls, path: str | Path) -> RomSet:
        """Read a set written by :meth:`save` (``allow_pickle=False``); validates it."""
        path = Path(path)
        arrays = read_npz(path, RomSetError, "ROM-set file")
        try:
            return cls.from_arrays(arrays)
        except RomSetError as exc:
            raise RomSetError(f"ROM-set file {path}: {exc}") from None

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray]) -> RomSet:
        """Inverse of :meth:`to_arrays`."""
        if "meta" not in arrays:
            raise RomSetError("no 'meta' array (the JSON metadata document)")
        raw = np.asarray(arrays["meta"])
        if raw.shape != () or raw.dtype.kind != "U":
            raise RomSetError(
                f"'meta' must be a 0-d unicode array holding JSON, got dtype {raw.dtype} "
                f"and shape {raw.shape}"
            )
        try:
            doc = json.loads(str(raw[()]))
        except json.JSONDecodeError as exc:
            raise RomSetError(f"'meta' is not valid JSON: {exc}") from None
        if not isinstance(doc, dict):
            raise RomSetError("'meta' must hold a JSON object")
        if doc.get("format") != FORMAT_NAME:
            raise RomSetError(f"meta 'format' is {doc.get('format')!r}, expected {FORMAT_NAME!r}")
        version = doc.get("format_version")
        if version != FORMAT_VERSION:
            raise RomSetError(
                f"unsupported format_version {version!r} (this reader knows {FORMAT_VERSION})"
            )
        for key, typ in (("setup", str), ("sensors", list), ("models", list), ("delays", dict)):
            if not isinstance(doc.get(key), typ):
                raise RomSetError(f"meta {key!r} must be a {typ.__name__}, got {doc.get(key)!r}")
        names = doc["models"]
        if not all(isinstance(n, str) for n in names):
            raise RomSetError(f"meta 'models' must list model names, got {names!r}")
        models = {}
        for name in names:
            absent = [f"{name}/{k}" for k in _MATS if f"{name}/{k}" not in arrays]
            if absent:
                raise RomSetError(f"model {name!r} lacks array(s) {absent}")
            mats = _check_matrices(name, *(arrays[f"{name}/{k}"] for k in _MATS))
            models[name] = control.ss(*mats)
        known = {f"{n}/{k}" for n in names for k in _MATS} | {"meta"}
        stray = sorted(k for k in arrays if k not in known)
        if stray:
            raise RomSetError(f"arrays {stray} belong to no model listed in meta 'models'")
        meta = {k: v for k, v in doc.items() if k not in _FORMAT_KEYS}
        return cls(models, doc["setup"], doc["sensors"], doc["delays"], meta)

    # ------------------------------------------------------------------ reports
    def summary(self) -> str:
        """A short human-readable description (orders, delays, units)."""
        lines = [
            f"ROM set ({self.setup}, time unit {self.time_unit}), sensors {self.sensors}, "
            f"total order {self.total_order}"
        ]
        for k, m in self.models.items():
            tau = self.delays.get(k)
            lines.append(
                f"  {k:<12s} order {m.nstates:3d}"
                + (f", removed delay {tau:.6g}" if tau is not None else "")
            )
        return "\n".join(lines)
