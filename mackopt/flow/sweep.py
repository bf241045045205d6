"""Resumable, parallel frequency sweep of ``T(i omega) = C (i omega I - A)^{-1} B`` of the
linear flow model: every input (B_w, B_u) to every sensor (y_ff, y_fb, z1..z6 and an optional
row of wall-pressure probes), one small ``.npz`` per frequency written as it finishes, and the
compact data set ``responses.npz`` assembled at the end (issue 5 item 4: any controller can
later be judged on the full model by algebra alone).

Directory layout of ``out``::

    meta.json          fingerprint (sha256 of A, B, C, names, case, profile) and the names
    model.npz          A, B, C read once by each worker process (deleted when complete)
    freq/w_<omega>.npz one frequency: omega, T (n_out, n_in), fingerprint, time_s
    responses.npz      omegas, T (n_omega, n_out, n_in), outputs, inputs, probe_x, case,
                       profile, fingerprint

A rerun with the same model skips the frequencies already present; a different fingerprint
in the same directory raises :class:`FlowError`. Frequencies ``omega`` in ``U_inf/delta0*``
(= the paper's F), layout of T as in :func:`mackopt.flow.responses.frequency_response`.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from .forcing import (
    PAPER_BU,
    PAPER_BW,
    PAPER_SENSORS,
    GaussianForcing,
    forcing_vector,
    wall_pressure_sensors,
)
from .gas import FlowError
from .responses import frequency_response

__all__ = [
    "SweepModel",
    "build_model",
    "probe_positions",
    "run_sweep",
    "assemble",
    "load_responses",
    "RESPONSES",
]

RESPONSES = "responses.npz"
META = "meta.json"
MODEL = "model.npz"
FREQ_DIR = "freq"


@dataclass
class SweepModel:
    """The linear model of one case/profile: ``A`` (n x n sparse), ``B`` (n x n_in),
    ``C`` (n_out x n sparse), names, probe positions [delta0*] (the last ``len(probe_x)``
    outputs), case and profile names, ``sensor_x``: positions [delta0*] of the named sensors."""

    A: sp.spmatrix
    B: np.ndarray
    C: sp.spmatrix
    inputs: list[str]
    outputs: list[str]
    probe_x: np.ndarray = field(default_factory=lambda: np.zeros(0))
    case: str = "paper"
    profile: str = ""
    sensor_x: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.A = sp.csc_matrix(self.A)
        n = self.A.shape[0]
        self.B = np.asarray(self.B).reshape(n, -1)
        self.C = sp.csr_matrix(self.C)
        self.probe_x = np.asarray(self.probe_x, dtype=float).ravel()
        if self.C.shape[1] != n:
            raise FlowError(f"C has {self.C.shape[1]} columns, A has {n} rows")
        if len(self.inputs) != self.B.shape[1] or len(self.outputs) != self.C.shape[0]:
            raise FlowError("input/output names do not match the columns of B / rows of C")

    def fingerprint(self) -> str:
        """sha256 of the matrices (CSC/CSR arrays), the names, case and profile."""
        h = hashlib.sha256()
        for M in (self.A, self.C):
            M = M.copy()
            M.sort_indices()
            for a in (M.indptr, M.indices, M.data):
                h.update(np.ascontiguousarray(a).tobytes())
        h.update(np.ascontiguousarray(self.B).tobytes())
        h.update(json.dumps([self.inputs, self.outputs, self.probe_x.tolist(), self.case,
                             self.profile, self.sensor_x]).encode())  # fmt: skip
        return h.hexdigest()

    def save(self, path: Path) -> None:
        A, C = self.A, self.C
        tmp = Path(str(path) + ".tmp.npz")
        np.savez(
            tmp, A_data=A.data, A_indices=A.indices, A_indptr=A.indptr, A_shape=A.shape,
            B=self.B, C_data=C.data, C_indices=C.indices, C_indptr=C.indptr, C_shape=C.shape,
        )  # fmt: skip
        os.replace(tmp, path)


def _load_matrices(path: str | Path):
    with np.load(path) as d:
        A = sp.csc_matrix((d["A_data"], d["A_indices"], d["A_indptr"]), shape=tuple(d["A_shape"]))
        C = sp.csr_matrix((d["C_data"], d["C_indices"], d["C_indptr"]), shape=tuple(d["C_shape"]))
        B = d["B"]
    return A, B, C


def probe_positions(x: np.ndarray, n: int, x_end: float | None = None) -> np.ndarray:
    """``n`` equispaced wall probes in the useful domain, from the second grid point to
    ``x_end`` (default: the last grid point); empty for n = 0."""
    if n < 0:
        raise FlowError(f"number of probes must be >= 0, got {n}")
    if n == 0:
        return np.zeros(0)
    hi = float(x[-1] if x_end is None else x_end)
    return np.linspace(float(x[1]), hi, n)


def build_model(
    op, z: np.ndarray, probes: int | Sequence[float] = 0, *,
    inputs: dict[str, GaussianForcing] | None = None,
    sensors: dict[str, float] | None = None, profile: str | None = None,
    time_scale: float = 1.0,
) -> SweepModel:  # fmt: skip
    """The model at the base state ``z`` of the operator ``op``: A = exact Jacobian, B from
    :func:`~mackopt.flow.forcing.forcing_vector` of ``inputs`` (default w = B_w, u = B_u),
    C from :func:`~mackopt.flow.forcing.wall_pressure_sensors` at ``sensors`` (default the
    paper's y_ff, y_fb, z1..z6) followed by ``probes`` wall probes (a number: equispaced up to
    the end of the useful domain; or the positions). ``time_scale``: A and B multiplied by
    it (an off-design operator expressed in the nominal time unit,
    :func:`~mackopt.flow.nfactor.time_scale`)."""
    if not (np.isfinite(time_scale) and time_scale > 0):
        raise FlowError(f"time_scale must be positive, got {time_scale!r}")
    inputs = {"w": PAPER_BW, "u": PAPER_BU} if inputs is None else inputs
    sensors = dict(PAPER_SENSORS) if sensors is None else sensors
    if np.ndim(probes) == 0:
        px = probe_positions(op.mesh.x, int(probes), op.mesh.config.x_useful)
    else:
        px = np.asarray(probes, dtype=float)
    A = op.jacobian(z)
    B = np.stack([forcing_vector(op, f) for f in inputs.values()], axis=1)
    if time_scale != 1.0:
        A, B = (A * time_scale).tocsc(), B * time_scale
    names, C = wall_pressure_sensors(op, z, sensors)
    if px.size:
        pnames, Cp = wall_pressure_sensors(op, z, px)
        names, C = names + [f"probe{k}" for k in range(px.size)], sp.vstack([C, Cp])
    prof = op.mesh.config.name if profile is None else profile
    sx = {k: float(v) for k, v in sensors.items()}
    return SweepModel(A, B, C, list(inputs), names, px, op.case.name, prof, sx)


# ---------------------------------------------------------------------------- workers

_CACHE: dict[str, tuple] = {}


def _worker(model_path: str, omega: float, ordering: str, solver: str | None):
    """One frequency in a worker process: the matrices are read once per process."""
    if model_path not in _CACHE:
        _CACHE.clear()
        _CACHE[model_path] = _load_matrices(model_path)
    A, B, C = _CACHE[model_path]
    t0 = time.perf_counter()
    T = frequency_response(A, B, C, [omega], ordering=ordering, solver=solver)[0]
    return omega, T, time.perf_counter() - t0


def _freq_name(omega: float) -> str:
    return f"w_{omega:.12e}.npz"


def _check_omegas(omegas) -> np.ndarray:
    om = np.atleast_1d(np.asarray(omegas, dtype=float)).ravel()
    if om.size == 0:
        raise FlowError("no frequencies given")
    if not np.all(np.isfinite(om)) or np.any(om <= 0):
        raise FlowError(f"frequencies omega must be positive, got {om.tolist()}")
    return np.unique(om)


def _meta(model: SweepModel, fp: str) -> dict:
    return {
        "fingerprint": fp, "case": model.case, "profile": model.profile,
        "inputs": model.inputs, "outputs": model.outputs, "probe_x": model.probe_x.tolist(),
        "sensor_x": model.sensor_x, "n": int(model.A.shape[0]),
    }  # fmt: skip


def _prepare(model: SweepModel, out: Path) -> str:
    """Create ``out`` or check its fingerprint; returns the fingerprint."""
    fp = model.fingerprint()
    out.mkdir(parents=True, exist_ok=True)
    (out / FREQ_DIR).mkdir(exist_ok=True)
    meta_path = out / META
    if meta_path.exists():
        old = json.loads(meta_path.read_text())
        if old.get("fingerprint") != fp:
            raise FlowError(
                f"{out} holds a sweep of another model (case {old.get('case')!r}, profile "
                f"{old.get('profile')!r}, fingerprint {str(old.get('fingerprint'))[:12]}); "
                f"this one is case {model.case!r}, profile {model.profile!r}, fingerprint "
                f"{fp[:12]}: use another --out directory or delete it"
            )
    else:
        meta_path.write_text(json.dumps(_meta(model, fp), indent=1))
    return fp


def _done(out: Path, fp: str) -> dict[float, Path]:
    done = {}
    for f in sorted((out / FREQ_DIR).glob("w_*.npz")):
        with np.load(f) as d:
            if str(d["fingerprint"]) != fp:
                raise FlowError(f"{f} belongs to another model (fingerprint mismatch)")
            done[float(d["omega"])] = f
    return done


def run_sweep(
    model: SweepModel, omegas, out: str | Path, jobs: int = 1, *,
    log: Callable[[str], None] | None = print, ordering: str = "NATURAL",
    solver: str | None = None,
) -> dict:  # fmt: skip
    """Sweep ``omegas`` into ``out`` (see the module doc), ``jobs`` worker processes (1: in
    this process), one log line per finished frequency; frequencies already in ``out`` are
    skipped. Returns ``{"computed": [...], "skipped": [...], "time_s", "path"}`` with the
    path of the assembled ``responses.npz``."""
    if int(jobs) < 1:
        raise FlowError(f"jobs must be >= 1, got {jobs}")
    out = Path(out)
    om = _check_omegas(omegas)
    fp = _prepare(model, out)
    done = _done(out, fp)
    todo = [w for w in om if not any(abs(w - d) <= 1e-12 * w for d in done)]
    skipped = [float(w) for w in om if w not in todo]
    say = log if log is not None else (lambda s: None)
    t0 = time.perf_counter()
    say(f"sweep: {len(todo)} of {om.size} frequencies to compute ({len(skipped)} already in "
        f"{out}), n = {model.A.shape[0]}, {len(model.outputs)} outputs x {len(model.inputs)} "
        f"inputs, jobs = {jobs}")  # fmt: skip
    computed: list[float] = []

    def finish(w: float, T: np.ndarray, dt: float) -> None:
        path = out / FREQ_DIR / _freq_name(w)
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, omega=w, T=T, fingerprint=fp, time_s=dt)
        os.replace(tmp, path)
        computed.append(float(w))
        say(f"  [{len(computed) + len(skipped)}/{om.size}] omega = {w:.6g}: {dt:.1f} s "
            f"(elapsed {time.perf_counter() - t0:.1f} s)")  # fmt: skip

    if todo:
        mpath = out / MODEL
        if int(jobs) == 1:
            for w in todo:
                t1 = time.perf_counter()
                T = frequency_response(model.A, model.B, model.C, [w], ordering, solver)[0]
                finish(w, T, time.perf_counter() - t1)
        else:
            model.save(mpath)
            with ProcessPoolExecutor(max_workers=min(int(jobs), len(todo))) as pool:
                futs = [pool.submit(_worker, str(mpath), float(w), ordering, solver)
                        for w in todo]  # fmt: skip
                for f in as_completed(futs):
                    finish(*f.result())
        mpath.unlink(missing_ok=True)
    path = assemble(out)
    dt = time.perf_counter() - t0
    say(f"sweep done in {dt:.1f} s: {path}")
    return {"computed": computed, "skipped": skipped, "time_s": dt, "path": str(path)}


def assemble(out: str | Path) -> Path:
    """Collect every per-frequency file of ``out`` into ``out/responses.npz`` (sorted by
    omega); returns its path."""
    out = Path(out)
    meta = json.loads((out / META).read_text())
    done = _done(out, meta["fingerprint"])
    if not done:
        raise FlowError(f"no frequency responses in {out / FREQ_DIR}")
    om = np.array(sorted(done))
    sx = dict(meta.get("sensor_x", {}))
    T = []
    for w in om:
        with np.load(done[w]) as d:
            T.append(d["T"])
    path = out / RESPONSES
    np.savez(
        path, omegas=om, T=np.array(T), outputs=np.array(meta["outputs"]),
        inputs=np.array(meta["inputs"]), probe_x=np.array(meta["probe_x"], dtype=float),
        case=meta["case"], profile=meta["profile"], fingerprint=meta["fingerprint"],
        sensor_names=np.array(list(sx), dtype=str), sensor_x=np.array(list(sx.values()), float),
    )  # fmt: skip
    return path


def load_responses(path: str | Path) -> dict:
    """``responses.npz`` as a dict (names as lists of str, case/profile as str)."""
    with np.load(path) as d:
        r = {k: d[k] for k in d.files}
    for k in ("outputs", "inputs", "sensor_names"):
        if k in r:
            r[k] = [str(s) for s in r[k]]
    for k in ("case", "profile", "fingerprint"):
        r[k] = str(r[k])
    return r
