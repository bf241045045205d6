"""Resumable, parallel frequency sweep of ``T(i omega) = C (i omega I - A)^{-1} B`` of the
linear flow model: every input (B_w, B_u) to every sensor (y_ff, y_fb, z1..z6 and an optional
row of wall-pressure probes), one small ``.npz`` per frequency written as it finishes, and the
compact data set ``responses.npz`` assembled at the end (so that any controller can
later be judged on the full model by algebra alone).

Directory layout of ``out``::

    meta.json          fingerprint (sha256 of A, B, C, names, case, profile) and the names
    model.npz          A, B, C read once by each worker process (deleted when complete)
    freq/w_<omega>.npz one frequency: omega, T (n_out, n_in), fingerprint, time_s
    freq/q_<omega>.npz with ``fields=True`` only: the primitive perturbation fields of the
                       responses to every input, q (n_x, n_y, n_vars, n_in) complex,
                       fingerprint (of the field map), model_fingerprint, time_s
    responses.npz      omegas, T (n_omega, n_out, n_in), outputs, inputs, probe_x, case,
                       profile, fingerprint
    fields.npz         with fields only: the index of the field files (omegas, files, x, y,
                       variables, inputs, stride, fingerprints); the fields themselves stay in
                       freq/ and are read one frequency at a time (:mod:`mackopt.analysis.fields`)

A rerun with the same model skips the frequencies already present; a different fingerprint
in the same directory raises :class:`FlowError`. With ``fields=True`` a frequency counts as
present only when its field file is there too (one LU gives both; a sweep first run without
fields is completed by rerunning with fields, T files of the same model are rewritten with
identical values). The field map (:class:`FieldMap`: which points, which variables, the
stride) has its own fingerprint, sha256 of the model fingerprint and the map, kept in
``meta.json`` and in every field file; another map in the same directory is an error.
Frequencies ``omega`` in ``U_inf/delta0*`` (= the paper's F), layout of T as in
:func:`mackopt.flow.ns.responses.frequency_response`.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Callable, Sequence
from concurrent.futures import as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from mackopt._dask import dask_map
from mackopt._env import WorkerPool
from mackopt._npz import NpzCheck, write_npz_atomic
from mackopt._progress import Progress, reporter
from mackopt.errors import FlowError, StaleRecordsError
from mackopt.flow.ns.forcing import (
    PAPER_BU,
    PAPER_BW,
    PAPER_SENSORS,
    GaussianForcing,
    forcing_vector,
    wall_pressure_sensors,
)
from mackopt.flow.ns.linsolve import check_workers_memory
from mackopt.flow.ns.resolvent import conservative_to_primitive
from mackopt.flow.ns.responses import frequency_response
from mackopt.jsonio import write_json_atomic
from mackopt.records import FLAGS, check_versions, set_aside, software_versions

logger = logging.getLogger(__name__)

__all__ = [
    "FieldMap",
    "field_map",
    "SweepModel",
    "build_model",
    "probe_positions",
    "run_sweep",
    "assemble",
    "RESPONSES",
]

RESPONSES = "responses.npz"
META = "meta.json"
MODEL = "model.npz"
FREQ_DIR = "freq"
FIELDS = "fields.npz"
PRIMITIVES = ("rho", "u", "v", "T")


@dataclass
class FieldMap:
    """A linear map ``F`` from the model's unknowns to perturbation fields on a tensor
    sub-grid: row ``(ix * n_y + iy) * n_vars + v`` of ``F`` (n_x n_y n_vars x n) gives
    variable ``variables[v]`` at the point ``(x[ix], y[iy])`` [delta0*]. For the flow model
    (:func:`field_map`) the variables are the primitive perturbations ``rho', u', v', T'``
    in free-stream units (``rho_inf``, ``U_inf``, ``T_inf``); ``i``, ``j``: the mesh indices of
    the sub-grid, ``stride``: every ``stride[0]``-th mesh column and ``stride[1]``-th row.
    Any linear map of the state may be used (a benchmark model dressed as a field sweep)."""

    F: sp.spmatrix
    x: np.ndarray
    y: np.ndarray
    variables: list[str]
    i: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    j: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    stride: tuple[int, int] = (1, 1)

    def __post_init__(self) -> None:
        self.F = sp.csr_matrix(self.F)
        self.x = np.asarray(self.x, dtype=float).ravel()
        self.y = np.asarray(self.y, dtype=float).ravel()
        self.variables = [str(v) for v in self.variables]
        self.i = np.asarray(self.i, dtype=np.int64).ravel()
        self.j = np.asarray(self.j, dtype=np.int64).ravel()
        self.stride = (int(self.stride[0]), int(self.stride[1]))
        if self.F.shape[0] != self.x.size * self.y.size * len(self.variables):
            raise FlowError(
                f"the field map has {self.F.shape[0]} rows, expected n_x n_y n_vars = "
                f"{self.x.size} x {self.y.size} x {len(self.variables)}"
            )

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(n_x, n_y, n_vars)`` of one field response to one input."""
        return self.x.size, self.y.size, len(self.variables)

    def fingerprint(self, model_fingerprint: str) -> str:
        """sha256 of the model fingerprint, the CSR arrays of ``F``, the grid and names."""
        h = hashlib.sha256(model_fingerprint.encode())
        hash_sparse(h, self.F)
        for a in (self.x, self.y, self.i, self.j):
            h.update(np.ascontiguousarray(a).tobytes())
        h.update(json.dumps([self.variables, list(self.stride), list(self.F.shape)]).encode())
        return h.hexdigest()


def hash_sparse(h, M: sp.spmatrix) -> None:
    """Feed the arrays of ``M`` (indices sorted, its own format) into the hash ``h``."""
    M = M.copy()
    M.sort_indices()
    for a in (M.indptr, M.indices, M.data):
        h.update(np.ascontiguousarray(a).tobytes())


def sparse_arrays(name: str, M: sp.spmatrix) -> dict[str, np.ndarray]:
    """The arrays of the CSR/CSC matrix ``M`` as ``.npz`` entries ``<name>_data`` etc."""
    return {
        f"{name}_data": M.data,
        f"{name}_indices": M.indices,
        f"{name}_indptr": M.indptr,
        f"{name}_shape": np.asarray(M.shape),
    }


def sparse_from(d, name: str, fmt=sp.csr_matrix) -> sp.spmatrix:
    """The matrix written by :func:`sparse_arrays` (``fmt``: its format's class)."""
    return fmt(
        (d[f"{name}_data"], d[f"{name}_indices"], d[f"{name}_indptr"]),
        shape=tuple(d[f"{name}_shape"]),
    )


def _stride(stride: int | Sequence[int]) -> tuple[int, int]:
    st = (int(stride), int(stride)) if np.ndim(stride) == 0 else tuple(int(s) for s in stride)
    if len(st) != 2 or min(st) < 1:
        raise FlowError(f"the field stride must be one or two integers >= 1, got {stride!r}")
    return st[0], st[1]


def field_map(op, z: np.ndarray, stride: int | Sequence[int] = 1) -> FieldMap:
    """:class:`FieldMap` of the primitive perturbations ``(rho', u', v', T')`` of the flow
    operator ``op`` at the base state ``z`` (unknown vector): the rows of
    :func:`mackopt.flow.ns.resolvent.conservative_to_primitive` at the points with all four
    unknowns (mesh columns ``i >= 1``, rows ``1 <= j <= ny - 2``: the prescribed inlet and
    top carry no perturbation, and the wall row is left out, where ``u' = v' = 0`` and
    ``T'``/``rho'`` are eliminated or a single unknown), every ``stride``-th point in x and
    in y (an int for both, or ``(kx, ky)``), starting at ``i = 1``, ``j = 1``."""

    kx, ky = _stride(stride)
    J = conservative_to_primitive(op, op.full_state(np.real(z)))
    slot = -np.ones(op.nx * op.ny * 4, dtype=np.int64)
    slot[op.idx] = np.arange(op.n)
    i = np.arange(1, op.nx, kx)
    j = np.arange(1, op.ny - 1, ky)
    flat = (i[:, None, None] * op.ny + j[None, :, None]) * 4 + np.arange(4)[None, None, :]
    rows = slot[flat.ravel()]
    if np.any(rows < 0):  # pragma: no cover - interior points hold all four unknowns
        raise FlowError("a field point without its four unknowns")
    return FieldMap(J[rows], op.mesh.x[i], op.mesh.y[j], list(PRIMITIVES), i, j, (kx, ky))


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
    fields: FieldMap | None = None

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
        if self.fields is not None and self.fields.F.shape[1] != n:
            raise FlowError(f"the field map has {self.fields.F.shape[1]} columns, A has {n} rows")

    def fingerprint(self) -> str:
        """sha256 of the matrices (CSC/CSR arrays), the names, case and profile."""
        h = hashlib.sha256()
        for M in (self.A, self.C):
            hash_sparse(h, M)
        h.update(np.ascontiguousarray(self.B).tobytes())
        h.update(
            json.dumps(
                [
                    self.inputs,
                    self.outputs,
                    self.probe_x.tolist(),
                    self.case,
                    self.profile,
                    self.sensor_x,
                ]
            ).encode()
        )
        return h.hexdigest()

    def save(self, path: Path, fields: bool = False) -> None:
        """A, B, C (and the field map's F with ``fields``) for the worker processes."""
        extra = sparse_arrays("F", self.fields.F) if fields and self.fields is not None else {}
        write_npz_atomic(
            path, {"B": self.B, **sparse_arrays("A", self.A), **sparse_arrays("C", self.C), **extra}
        )


def _load_matrices(path: str | Path):
    with np.load(path) as d:
        A, C = sparse_from(d, "A", sp.csc_matrix), sparse_from(d, "C")
        F = sparse_from(d, "F") if "F_data" in d.files else None
        return A, d["B"], C, F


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
    op,
    z: np.ndarray,
    probes: int | Sequence[float] = 0,
    *,
    inputs: dict[str, GaussianForcing] | None = None,
    sensors: dict[str, float] | None = None,
    profile: str | None = None,
    time_scale: float = 1.0,
    fields: bool = False,
    field_stride: int | Sequence[int] = 1,
) -> SweepModel:
    """The model at the base state ``z`` of the operator ``op``: A = exact Jacobian, B from
    :func:`~mackopt.flow.ns.forcing.forcing_vector` of ``inputs`` (default w = B_w, u = B_u),
    C from :func:`~mackopt.flow.ns.forcing.wall_pressure_sensors` at ``sensors`` (default the
    paper's y_ff, y_fb, z1..z6) followed by ``probes`` wall probes (a number: equispaced up to
    the end of the useful domain; or the positions). ``time_scale``: A and B multiplied by
    it (an off-design operator expressed in the nominal time unit,
    :func:`~mackopt.flow.case.time_scale`). ``fields``: attach the :class:`FieldMap`
    of :func:`field_map` (every ``field_stride``-th point) for ``run_sweep(..., fields=True)``."""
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
    fm = field_map(op, z, field_stride) if fields else None
    return SweepModel(A, B, C, list(inputs), names, px, op.case.name, prof, sx, fm)


# ---------------------------------------------------------------------------- workers

_CACHE: dict[str, tuple] = {}


def _solve(A, B, C, F, omega: float, ordering: str, solver: str | None):
    """``T = C X`` and (with a field map ``F``) ``F X`` of ``X = (i omega I - A)^-1 B``: one
    LU, the field rows stacked under C."""
    if F is None:
        return frequency_response(A, B, C, [omega], ordering=ordering, solver=solver)[0], None
    n_out = C.shape[0]
    TQ = frequency_response(A, B, sp.vstack([C, F]).tocsr(), [omega], ordering, solver)[0]
    return TQ[:n_out], TQ[n_out:]


def _worker(model_path: str, omega: float, ordering: str, solver: str | None):
    """One frequency in a worker process: the matrices are read once per process."""
    if model_path not in _CACHE:
        _CACHE.clear()
        _CACHE[model_path] = _load_matrices(model_path)
    A, B, C, F = _CACHE[model_path]
    t0 = time.perf_counter()
    T, Q = _solve(A, B, C, F, omega, ordering, solver)
    return omega, T, Q, time.perf_counter() - t0


def _dask_solve(data, omega: float, ordering: str, solver: str | None):
    """One frequency as a Dask task (``data``: the scattered ``(A, B, C, F)``)."""
    A, B, C, F = data
    t0 = time.perf_counter()
    T, Q = _solve(A, B, C, F, omega, ordering, solver)
    return omega, T, Q, time.perf_counter() - t0


def _dask_frequencies(model, F, todo, ordering, solver, scheduler, finish) -> None:
    """The frequencies ``todo`` on a Dask cluster, ``finish(omega, T, Q, dt)`` per result."""
    items = [(float(w), ordering, solver) for w in todo]
    data = (model.A, model.B, model.C, F)
    for res in dask_map(scheduler, FlowError, _dask_solve, data, items, "freq"):
        finish(*res)


def freq_name(omega: float, prefix: str = "w") -> str:
    return f"{prefix}_{omega:.12e}.npz"


def check_omegas(omegas) -> np.ndarray:
    om = np.atleast_1d(np.asarray(omegas, dtype=float)).ravel()
    if om.size == 0:
        raise FlowError("no frequencies given")
    if not np.all(np.isfinite(om)) or np.any(om <= 0):
        raise FlowError(f"frequencies omega must be positive, got {om.tolist()}")
    return np.unique(om)


def _meta(model: SweepModel, fp: str) -> dict:
    return {
        "fingerprint": fp,
        "case": model.case,
        "profile": model.profile,
        "inputs": model.inputs,
        "outputs": model.outputs,
        "probe_x": model.probe_x.tolist(),
        "sensor_x": model.sensor_x,
        "n": int(model.A.shape[0]),
    }


def _fields_meta(fm: FieldMap, ffp: str) -> dict:
    return {
        "fingerprint": ffp,
        "variables": fm.variables,
        "shape": list(fm.shape),
        "stride": list(fm.stride),
        "x_range": [float(fm.x.min()), float(fm.x.max())],
        "y_range": [float(fm.y.min()), float(fm.y.max())],
        "x": fm.x.tolist(),
        "y": fm.y.tolist(),
        "i": fm.i.tolist(),
        "j": fm.j.tolist(),
    }


def _prepare_fields(model: SweepModel, out: Path, fp: str) -> str:
    """Record the field map in ``meta.json`` or check it; returns its fingerprint."""
    fm = model.fields
    ffp = fm.fingerprint(fp)
    meta_path = out / META
    meta = json.loads(meta_path.read_text())
    old = meta.get("fields")
    if old is not None and old.get("fingerprint") != ffp:
        raise FlowError(
            f"{out} holds fields of another field map (stride {old.get('stride')}, shape "
            f"{old.get('shape')}); this one has stride {list(fm.stride)}, shape "
            f"{list(fm.shape)}: use another --out directory or the same stride"
        )
    if old is None:
        meta["fields"] = _fields_meta(fm, ffp)
        write_json_atomic(meta_path, meta)
    return ffp


def prepare_dir(
    out: Path,
    meta: dict,
    *,
    fresh: bool = False,
    resume_anyway: bool = False,
    log: Callable[..., None] | None = None,
) -> None:
    """Create the sweep directory ``out`` (``meta.json`` from ``meta``, which holds the
    ``fingerprint`` of the model, plus the software versions) or check that it holds the
    same model (FlowError naming both otherwise) made with the same versions
    (:class:`~mackopt.errors.StaleRecordsError` unless ``resume_anyway``). ``fresh``: remove
    the earlier records first. An unreadable ``meta.json`` is set aside with a warning.
    Shared by the response and the resolvent sweeps."""
    if fresh and resume_anyway:
        raise FlowError("--fresh and --resume-anyway exclude each other")
    fp = meta["fingerprint"]
    meta = {**meta, "versions": software_versions()}
    out.mkdir(parents=True, exist_ok=True)
    (out / FREQ_DIR).mkdir(exist_ok=True)
    if fresh:
        clear_dir(out, log)
    meta_path = out / META
    old = None
    if meta_path.exists():
        try:
            old = json.loads(meta_path.read_text())
            if not isinstance(old, dict):
                raise ValueError("not a JSON object")
        except (OSError, ValueError) as exc:
            has_records = any(not _is_tmp(f) for f in (out / FREQ_DIR).glob("*.npz"))
            if has_records and not resume_anyway:
                raise StaleRecordsError(
                    f"{meta_path} is unreadable ({exc}): the software versions of the records "
                    f"in {out} are unknown: {FLAGS}"
                ) from None
            set_aside(meta_path, str(exc), log)
            old = None
    if old is not None:
        if old.get("fingerprint") != fp:
            raise FlowError(
                f"{out} holds a sweep of another model (case {old.get('case')!r}, profile "
                f"{old.get('profile')!r}, fingerprint {str(old.get('fingerprint'))[:12]}); "
                f"this one is case {meta.get('case')!r}, profile {meta.get('profile')!r}, "
                f"fingerprint {fp[:12]}: use another --out directory or start afresh with "
                "--fresh"
            )
        accepted = check_versions(
            out, old.get("versions"), meta["versions"], resume_anyway=resume_anyway, log=log
        )
        if accepted:
            earlier = [*old.get("earlier_versions", []), old.get("versions")]
            write_json_atomic(
                meta_path, {**old, "versions": meta["versions"], "earlier_versions": earlier}
            )
    else:
        write_json_atomic(meta_path, meta)


def clear_dir(out: Path, log: Callable[..., None] | None = None) -> None:
    """Remove the records of the sweep directory ``out`` (``--fresh``): its frequency files,
    ``meta.json``, ``model.npz``, ``responses.npz`` and ``fields.npz``."""
    files = [*(out / FREQ_DIR).glob("*.npz"), *(out / f for f in (META, MODEL, RESPONSES, FIELDS))]
    files = [f for f in files if f.exists()]
    for f in files:
        f.unlink()
    if not files:
        return
    msg = f"starting afresh in {out} (--fresh): {len(files)} earlier files removed"
    if log is None:
        logger.info(msg)
    else:
        log(msg)


def _is_tmp(f: Path) -> bool:
    return f.name.endswith(".tmp.npz")


def _prepare(model: SweepModel, out: Path, **kw: Any) -> str:
    """Create ``out`` or check its fingerprint (``kw``: of :func:`prepare_dir`); returns the
    fingerprint."""
    fp = model.fingerprint()
    prepare_dir(out, _meta(model, fp), **kw)
    return fp


def _read_freq(f: Path, log: Callable[..., None] | None) -> tuple[float, str] | None:
    """``(omega, fingerprint)`` of a frequency file; an unreadable one (half-written,
    truncated) is set aside with a warning and None returned."""
    try:
        check = frequency_file(f)  # every array read in full and checked
        return check.scalar("omega"), check.text("fingerprint")
    except FlowError as exc:
        set_aside(f, str(exc), log)
        return None


def done_files(
    out: Path, fp: str, prefix: str = "w", log: Callable[..., None] | None = None
) -> dict[float, Path]:
    """``{omega: file}`` of the frequency files ``out/freq/<prefix>_*.npz`` (FlowError when
    one belongs to another model). Temporary files of an interrupted write are removed,
    unreadable files set aside (``*.corrupt``, with a warning): their frequencies are
    computed again."""
    return _done(out, f"{prefix}_*.npz", fp, log, "belongs to another model")


def _done(
    out: Path, pattern: str, fp: str, log: Callable[..., None] | None, other: str
) -> dict[float, Path]:
    done = {}
    for f in sorted((out / FREQ_DIR).glob(pattern)):
        if _is_tmp(f):
            f.unlink(missing_ok=True)
            continue
        got = _read_freq(f, log)
        if got is None:
            continue
        if got[1] != fp:
            raise FlowError(f"{f} {other} (fingerprint mismatch)")
        done[got[0]] = f
    return done


def frequency_file(path: Path) -> NpzCheck:
    """The checked arrays of one frequency file of a sweep directory (``omega``, the
    ``fingerprint`` and every number finite); a damaged file is a FlowError naming it and
    its key."""
    check = NpzCheck.read(path, FlowError, "frequency file")
    check.keys(("omega", "fingerprint"))
    check.scalar("omega")
    for key, a in check.arrays.items():
        if a.dtype.kind in "c":
            check.complex(key)
        elif a.dtype.kind in "biuf":
            check.real(key)
    return check


def _done_fields(out: Path, ffp: str, log: Callable[..., None] | None = None) -> dict[float, Path]:
    return _done(out, "q_*.npz", ffp, log, "holds fields of another model or field map")


def has_frequency(done, w: float) -> bool:
    return any(abs(w - d) <= 1e-12 * w for d in done)


def run_sweep(
    model: SweepModel,
    omegas,
    out: str | Path,
    jobs: int = 1,
    *,
    log: Callable[[str], None] | None = None,
    ordering: str = "NATURAL",
    solver: str | None = None,
    fields: bool = False,
    scheduler: Any = None,
    fresh: bool = False,
    resume_anyway: bool = False,
) -> dict:
    """Sweep ``omegas`` into ``out`` (see the module doc), ``jobs`` worker processes (1: in
    this process), one log line per finished frequency with the elapsed time and an estimate
    of the time left (to ``log`` if given, else the logger ``mackopt.flow.ns.sweep`` at INFO;
    ``log=False``: none); frequencies already in ``out`` are skipped. ``scheduler``: a Dask
    scheduler address (``"tcp://host:8786"``) or a ``distributed.Client``: the frequencies
    run as tasks on that cluster instead (the matrices scattered once to every worker; the
    files are written here as the results arrive, so an interrupted sweep resumes the same
    way). ``fields``: also store the field
    responses ``F (i omega I - A)^-1 B`` of the model's :class:`FieldMap`
    (``model.fields``), one ``freq/q_<omega>.npz`` per frequency (complex128, ``n_x n_y
    n_vars n_in 16`` bytes: 2 MB per frequency on the coarse profile with stride 1).
    The directory's records are checked against the software versions
    (:func:`mackopt.records.check_versions`): ``fresh`` removes them first,
    ``resume_anyway`` keeps records of other versions. Returns ``{"computed": [...],
    "skipped": [...], "time_s", "path"}`` with
    the path of the assembled ``responses.npz`` (and ``"fields"``: the path of
    ``fields.npz`` with ``fields``)."""
    if int(jobs) < 1:
        raise FlowError(f"jobs must be >= 1, got {jobs}")
    out = Path(out)
    om = check_omegas(omegas)
    if fields and model.fields is None:
        raise FlowError(
            "fields=True needs a model with a field map (build_model(..., fields=True) or "
            "SweepModel(..., fields=FieldMap(...)))"
        )
    say = reporter(log, logger)
    fp = _prepare(model, out, fresh=fresh, resume_anyway=resume_anyway, log=say)
    ffp = _prepare_fields(model, out, fp) if fields else None
    done = done_files(out, fp, log=say)
    done_q = _done_fields(out, ffp, log=say) if fields else {}
    todo = [
        w for w in om if not has_frequency(done, w) or (fields and not has_frequency(done_q, w))
    ]
    skipped = [float(w) for w in om if w not in todo]
    t0 = time.perf_counter()
    prog = Progress(len(todo), start=t0)
    fshape = model.fields.shape if fields else None
    say(
        f"sweep: {len(todo)} of {om.size} frequencies to compute ({len(skipped)} already in "
        f"{out}), n = {model.A.shape[0]}, {len(model.outputs)} outputs x {len(model.inputs)} "
        f"inputs, jobs = {jobs}"
        + (f", fields {fshape[0]} x {fshape[1]} points x {fshape[2]} variables" if fields else "")
    )
    computed: list[float] = []

    def finish(w: float, T: np.ndarray, Q: np.ndarray | None, dt: float) -> None:
        if Q is not None:  # the field file first: a T file alone means "fields missing"
            qpath = out / FREQ_DIR / freq_name(w, "q")
            q = np.asarray(Q).reshape(*fshape, len(model.inputs))
            write_npz_atomic(
                qpath,
                {"omega": w, "q": q, "fingerprint": ffp, "model_fingerprint": fp, "time_s": dt},
            )
        path = out / FREQ_DIR / freq_name(w)
        write_npz_atomic(path, {"omega": w, "T": T, "fingerprint": fp, "time_s": dt})
        computed.append(float(w))
        say(
            f"  [{len(computed) + len(skipped)}/{om.size}] omega = {w:.6g}: {dt:.1f} s "
            f"({prog.step()})"
        )

    if todo:
        mpath = out / MODEL
        F = model.fields.F if fields else None
        if scheduler is not None:
            _dask_frequencies(model, F, todo, ordering, solver, scheduler, finish)
        elif int(jobs) == 1:
            for w in todo:
                t1 = time.perf_counter()
                T, Q = _solve(model.A, model.B, model.C, F, float(w), ordering, solver)
                finish(w, T, Q, time.perf_counter() - t1)
        else:
            n_workers = min(int(jobs), len(todo))
            check_workers_memory(model.A, todo[0], n_workers, "sweep", solver)
            model.save(mpath, fields=fields)
            with WorkerPool(n_workers) as pool:
                try:
                    futs = [
                        pool.submit(_worker, str(mpath), float(w), ordering, solver) for w in todo
                    ]
                    for f in as_completed(futs):
                        finish(*f.result())
                except KeyboardInterrupt:
                    pool.stop()
                    raise
        mpath.unlink(missing_ok=True)
    path = assemble(out)
    dt = time.perf_counter() - t0
    say(f"sweep done in {dt:.1f} s: {path}")
    info = {"computed": computed, "skipped": skipped, "time_s": dt, "path": str(path)}
    if fields:
        info["fields"] = str(out / FIELDS)
    return info


def assemble(out: str | Path) -> Path:
    """Collect every per-frequency file of ``out`` into ``out/responses.npz`` (sorted by
    omega), and, when the directory holds fields, their index ``out/fields.npz`` (the field
    files stay where they are); returns the path of ``responses.npz``."""
    out = Path(out)
    meta = json.loads((out / META).read_text())
    done = done_files(out, meta["fingerprint"])
    if not done:
        raise FlowError(f"no frequency responses in {out / FREQ_DIR}")
    om = np.array(sorted(done))
    sx = dict(meta.get("sensor_x", {}))
    shape = (len(meta["outputs"]), len(meta["inputs"]))
    T = [frequency_file(done[w]).complex("T", shape=shape) for w in om]
    path = out / RESPONSES
    write_npz_atomic(
        path,
        {
            "omegas": om,
            "T": np.array(T),
            "outputs": np.array(meta["outputs"]),
            "inputs": np.array(meta["inputs"]),
            "probe_x": np.array(meta["probe_x"], dtype=float),
            "case": meta["case"],
            "profile": meta["profile"],
            "fingerprint": meta["fingerprint"],
            "sensor_names": np.array(list(sx), dtype=str),
            "sensor_x": np.array(list(sx.values()), float),
        },
    )
    fm = meta.get("fields")
    if fm is not None:
        _assemble_fields(out, meta, fm)
    return path


def _assemble_fields(out: Path, meta: dict, fm: dict) -> Path | None:
    """``out/fields.npz``: the index of the field files (no field data)."""
    done = _done_fields(out, fm["fingerprint"])
    if not done:
        return None
    om = np.array(sorted(done))
    first = NpzCheck.read(done[om[0]], FlowError, "field file")
    first.keys(("q",))
    q_shape = first.arrays["q"].shape
    path = out / FIELDS
    return write_npz_atomic(
        path,
        {
            "omegas": om,
            "files": np.array([done[w].name for w in om]),
            "q_shape": np.array(q_shape),
            "variables": np.array(fm["variables"]),
            "inputs": np.array(meta["inputs"]),
            "stride": np.array(fm["stride"]),
            "fingerprint": fm["fingerprint"],
            "model_fingerprint": meta["fingerprint"],
            "x": np.array(fm["x"], dtype=float),
            "y": np.array(fm["y"], dtype=float),
            "i": np.array(fm["i"], dtype=np.int64),
            "j": np.array(fm["j"], dtype=np.int64),
        },
    )
