"""Frequency-response data of a full model, ``responses.npz``: ``T(i omega)`` of every input to
every output on a grid (written by the flow sweep, :func:`mackopt.flow.ns.sweep.assemble`, or
by :func:`save_responses` for data from elsewhere; read by :func:`load_responses`).

Keys: ``omegas`` ``(n_omega,)`` (>= 0, strictly increasing, rad per time unit; ``U_inf/delta0*``
for the flow), ``T`` ``(n_omega, n_out, n_in)`` complex (perturbations ``~ exp(i omega t)``),
``outputs`` and ``inputs`` (names), ``probe_x`` (positions of the ``probe<k>`` rows),
``sensor_names``/``sensor_x`` (positions of the named sensors), ``case``, ``profile`` and
``fingerprint`` (sha256 of the grid, the data and the names).

:func:`to_frd` and :func:`from_frd` convert to and from python-control's
:class:`control.FrequencyResponseData` (its array layout is ``(n_out, n_in, n_omega)``).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import control
import numpy as np

from mackopt._npz import NpzCheck, write_npz_atomic
from mackopt.errors import FlowError

__all__ = [
    "save_responses",
    "load_responses",
    "check_responses",
]


def save_responses(
    path: str | Path,
    omegas,
    T,
    outputs: list[str],
    inputs: list[str],
    probe_x=None,
    sensor_x: dict[str, float] | None = None,
    case: str = "",
    profile: str = "",
) -> Path:
    """Write frequency-response data in the format of the sweep's ``responses.npz``
    (:func:`mackopt.flow.ns.sweep.assemble`, read by :func:`load_responses`),
    for data that does not come from a sweep (another solver, an experiment, a benchmark
    model such as the Ginzburg-Landau one dressed as a flow).

    ``omegas``: ``>= 0``, strictly increasing [rad per time unit; ``U_inf/delta0*`` for the
    flow]; ``T``: ``(n_omega, n_out, n_in)``, ``T(i omega)`` of the real model (perturbations
    ``~ exp(i omega t)``); ``outputs``: the row names (``y_ff``, ``y_fb``, performance
    sensors, ``probe<k>``, the probes last and numbered from 0), ``inputs``: ``w`` and ``u``;
    ``probe_x``: the probes' positions; ``sensor_x``: the named sensors' positions. The
    ``fingerprint`` is the sha256 of the grid, the data and the names. Returns ``path``.
    """
    om = np.asarray(omegas, dtype=float).ravel()
    T = np.asarray(T, dtype=complex)
    outs, ins = [str(s) for s in outputs], [str(s) for s in inputs]
    if T.shape != (om.size, len(outs), len(ins)):
        raise FlowError(
            f"T has shape {T.shape}, expected (n_omega, n_out, n_in) = "
            f"({om.size}, {len(outs)}, {len(ins)})"
        )
    if not np.all(np.isfinite(T)):
        raise FlowError("T has NaN or infinite entries: no responses file is written")
    if om.size < 2 or not np.all(np.isfinite(om)) or om[0] < 0 or np.any(np.diff(om) <= 0):
        raise FlowError("omegas must be >= 2 finite frequencies, >= 0 and strictly increasing")
    px = np.asarray([] if probe_x is None else probe_x, dtype=float).ravel()
    sx = dict(sensor_x or {})
    h = hashlib.sha256()
    for a in (om, T, np.array(outs), np.array(ins), px):
        h.update(np.ascontiguousarray(a).tobytes())
    return write_npz_atomic(
        path,
        {
            "omegas": om,
            "T": T,
            "outputs": np.array(outs),
            "inputs": np.array(ins),
            "probe_x": px,
            "case": str(case),
            "profile": str(profile),
            "fingerprint": h.hexdigest(),
            "sensor_names": np.array(list(sx), dtype=str),
            "sensor_x": np.array([float(v) for v in sx.values()], dtype=float),
        },
    )


#: keys of a responses file: required, then optional
REQUIRED_KEYS = ("omegas", "T", "outputs", "inputs")
OPTIONAL_KEYS = ("probe_x", "case", "profile", "fingerprint", "sensor_names", "sensor_x")


def check_responses(check: NpzCheck) -> dict[str, Any]:
    """The checked content of a responses file (see :func:`load_responses`).

    Parameters
    ----------
    check
        The file's arrays with their checks (error type and the file's name).

    Returns
    -------
    dict
        The dict of :func:`load_responses`.
    """
    check.keys(REQUIRED_KEYS, REQUIRED_KEYS + OPTIONAL_KEYS)
    om = check.real("omegas", ndim=1)
    if om.size < 2:
        raise check.fail("omegas", f"holds {om.size} frequency: at least 2 are needed")
    if om[0] < 0:
        raise check.fail("omegas", f"must be >= 0, got {om[0]:.6g}")
    steps = np.diff(om)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0))
        raise check.fail(
            "omegas",
            f"must be strictly increasing, got omegas[{k}] = {om[k]:.9g} and "
            f"omegas[{k + 1}] = {om[k + 1]:.9g}",
        )
    outs = check.names("outputs")
    ins = check.names("inputs")
    T = check.complex("T", shape=(om.size, len(outs), len(ins)))
    r: dict[str, Any] = {"omegas": om, "T": T, "outputs": outs, "inputs": ins}
    px = check.real("probe_x", ndim=1) if "probe_x" in check else np.zeros(0)
    n_probes = sum(1 for s in outs if s.startswith("probe") and s[5:].isdigit())
    if px.size < n_probes:
        raise check.fail("probe_x", f"has {px.size} positions for the {n_probes} probe outputs")
    r["probe_x"] = px
    for k in ("case", "profile", "fingerprint"):
        r[k] = check.text(k, "")
    if ("sensor_names" in check) != ("sensor_x" in check):
        raise check.fail(None, "sensor_names and sensor_x go together (one is missing)")
    if "sensor_names" in check:
        names = check.names("sensor_names")  # positions of sensors, rows or not
        r["sensor_names"] = names
        r["sensor_x"] = check.real("sensor_x", shape=(len(names),))
    return r


def load_responses(path: str | Path) -> dict[str, Any]:
    """A responses file (``responses.npz``) as a dict, every array checked.

    Parameters
    ----------
    path
        The file.

    Returns
    -------
    dict
        ``omegas`` (float, >= 0, strictly increasing, at least 2), ``T`` (complex, finite,
        ``(n_omega, n_out, n_in)``), ``outputs``/``inputs`` (lists of distinct names),
        ``probe_x`` (float; empty when absent), ``case``/``profile``/``fingerprint`` (str;
        empty when absent), and ``sensor_names``/``sensor_x`` when the file has them.

    Raises
    ------
    FlowError
        One line naming the file, the key and what is wrong: an unreadable file, a missing
        or unknown key, a wrong dtype (text, objects), shape, a NaN or infinite value, a
        frequency grid that is not strictly increasing, names given twice.
    """
    return check_responses(NpzCheck.read(path, FlowError, "responses file"))


def _select(names: list[str], wanted: Sequence[str] | str | None, kind: str) -> list[int]:
    if wanted is None:
        return list(range(len(names)))
    wanted = [wanted] if isinstance(wanted, str) else list(wanted)
    missing = [w for w in wanted if w not in names]
    if missing:
        raise FlowError(f"no {kind} named {missing[0]!r} in the responses (has {names})")
    return [names.index(w) for w in wanted]


def to_frd(
    responses: Mapping[str, Any] | str | Path,
    outputs: Sequence[str] | str | None = None,
    inputs: Sequence[str] | str | None = None,
) -> control.FrequencyResponseData:
    """The responses (a ``responses.npz`` path or the dict of :func:`load_responses`) as a
    python-control ``FrequencyResponseData`` with named signals; ``outputs``/``inputs``
    select and order the rows/columns (default: all). Frequencies in rad per time unit.
    A grid point at ``omega = 0`` is kept."""
    r = load_responses(responses) if isinstance(responses, (str, Path)) else responses
    outs, ins = list(r["outputs"]), list(r["inputs"])
    io, ii = _select(outs, outputs, "output"), _select(ins, inputs, "input")
    T = np.asarray(r["T"], dtype=complex)[:, io][:, :, ii]
    return control.FrequencyResponseData(
        np.transpose(T, (1, 2, 0)),
        np.asarray(r["omegas"], dtype=float),
        outputs=[outs[i] for i in io],
        inputs=[ins[i] for i in ii],
    )


def from_frd(
    frd: control.FrequencyResponseData,
    path: str | Path | None = None,
    **save_options: Any,
) -> dict[str, Any]:
    """A python-control ``FrequencyResponseData`` as responses: the dict of
    :func:`load_responses` (``omegas``, ``T`` of layout ``(n_omega, n_out, n_in)``, signal
    names from the system's labels), written to ``path`` by :func:`save_responses` when given
    (``save_options``: ``probe_x``, ``sensor_x``, ``case``, ``profile``)."""
    om = np.asarray(frd.omega, dtype=float)
    data = frd.frdata if hasattr(frd, "frdata") else frd.fresp
    T = np.transpose(np.asarray(data, dtype=complex), (2, 0, 1))
    outs, ins = list(frd.output_labels), list(frd.input_labels)
    if path is not None:
        return load_responses(save_responses(path, om, T, outs, ins, **save_options))
    return {"omegas": om, "T": T, "outputs": outs, "inputs": ins}
