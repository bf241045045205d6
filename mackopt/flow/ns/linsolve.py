"""Sparse LU back ends for the flow Jacobian and its shifted complex forms, with a memory
check before the factorization.

* ``"pardiso"``: Intel MKL PARDISO (optional, ``pip install mackopt[pardiso]``: the
  ``mkl`` wheel, whose ``mkl_rt`` runtime is called here directly through ctypes, so
  that complex matrices are factored natively, ``mtype = 13``; real ones ``mtype = 11``).
  METIS nested-dissection ordering, static pivoting with scaling, two steps of iterative
  refinement (MKL's defaults for unsymmetric matrices), then our own refinement with
  double-precision residuals to 1e-12 (:meth:`PardisoLU.solve`). Unlike MKL's default, no
  weighted matching (``iparm(13) = 0``): on the flow Jacobians it costs 3-7x the factor
  time and 10-20 % more fill, and on one mesh it gave a useless factor; a probe solve after
  the factorization refactors with matching when the factor without it fails
  (``docs/flow-ns.md``, "Sparse LU back ends"). The
  symbolic phase reports the memory of the numerical factorization, which is checked before
  it runs.
* ``"splu"``: ``scipy.sparse.linalg.splu`` (SuperLU, always available) with the column
  ordering ``ordering``; its memory is estimated from the band of the matrix (the fill of
  the NATURAL ordering is the band, ``docs/flow-ns.md``).

``lu_factor(A, ordering, solver=...)`` with ``solver = "auto"`` (default, or the
environment variable ``MACKOPT_LU``) takes PARDISO when it can be loaded, else SuperLU. The
allowed memory is ``max_gib`` (or ``MACKOPT_LU_MAX_GIB``), default the available memory
(``MemAvailable`` of /proc/meminfo, else the physical memory); an estimate above it raises
:class:`FlowError` before factorizing.

Out of core (PARDISO only): with ``out_of_core=DIR`` (or ``MACKOPT_LU_OOC_DIR``) a factor
whose in-core estimate does not fit the allowed memory is written to files in a private
folder under DIR (MKL's OOC mode, ``iparm(60) = 2``, with the core budget
``MKL_PARDISO_OOC_MAX_CORE_SIZE`` = 0.8 of the allowed memory); the memory check is then
against PARDISO's minimum OOC memory (``iparm(63)``) and the free disk space against the
in-core estimate. The files are removed with the factor. Slower: the solves stream the
files (docs/flow-ns.md, "Out of core").
"""

from __future__ import annotations

import ctypes
import importlib.metadata
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spl

from mackopt._env import available_memory, environ
from mackopt.errors import FlowError

__all__ = [
    "ORDERINGS",
    "PRECISIONS",
    "SOLVERS",
    "PardisoLU",
    "lu_factor",
    "available_memory",
    "factor_nnz",
    "pardiso_available",
    "splu_estimate",
    "lu_peak_bytes",
    "check_workers_memory",
]

ORDERINGS = ("NATURAL", "COLAMD", "MMD_AT_PLUS_A", "MMD_ATA")
SOLVERS = ("auto", "pardiso", "splu")

# SuperLU peak RSS per factor entry, measured (docs/flow-ns.md): real 27 B, complex 43 B
_SPLU_BYTES = {False: 28.0, True: 44.0}
_GIB = 2.0**30


def _allowed(max_gib: float | None) -> tuple[float, str]:
    if max_gib is None and os.environ.get("MACKOPT_LU_MAX_GIB"):
        max_gib = float(os.environ["MACKOPT_LU_MAX_GIB"])
        return max_gib * _GIB, f"MACKOPT_LU_MAX_GIB = {max_gib:g} GiB"
    if max_gib is not None:
        return float(max_gib) * _GIB, f"max_gib = {max_gib:g} GiB"
    avail = available_memory()
    return avail, f"{avail / _GIB:.1f} GiB available (MemAvailable)"


class _TooBig(FlowError):
    """The memory estimate exceeds the allowed memory."""


def _check(estimate: float, what: str, max_gib: float | None, remedy: str) -> None:
    allowed, source = _allowed(max_gib)
    if estimate > allowed:
        raise _TooBig(
            f"{what}: estimated {estimate / _GIB:.2f} GiB, more than {source}; {remedy} "
            "(or raise the limit with max_gib / MACKOPT_LU_MAX_GIB if the estimate is too high)"
        )


def splu_estimate(A) -> tuple[float, float]:
    """(factor entries, peak bytes) predicted for SuperLU of A from its band: with lower and
    upper half-bandwidths ``kl, ku`` the NATURAL-ordering factors were measured at
    0.52 ``n (kl + ku + 1)`` entries (s120 and coarse Jacobians, real and complex: the band
    is not full), so the estimate is 0.55 ``n (kl + ku + 1)`` entries at 28 (real) or 44
    (complex) bytes each, the measured peak RSS per entry. Other orderings get the same
    estimate (COLAMD filled 25 % more than NATURAL on coarse)."""
    C = A.tocoo()
    n = A.shape[0]
    d = C.row.astype(np.int64) - C.col.astype(np.int64)
    kl = int(max(d.max(initial=0), 0))
    ku = int(max(-d.min(initial=0), 0))
    entries = 0.55 * float(n) * (kl + ku + 1)
    return entries, entries * _SPLU_BYTES[np.iscomplexobj(A.data)]


def factor_nnz(lu) -> int:
    """Entries of the LU factors of either back end."""
    if isinstance(lu, PardisoLU):
        return lu.nnz
    return int(lu.L.nnz + lu.U.nnz)


# -- PARDISO ----------------------------------------------------------------------------------

_MKL = None


def mkl_runtime_path() -> str | None:
    """Path of the MKL runtime library ``mkl_rt`` of the installed ``mkl`` wheel (the
    ``pardiso`` extra), or None when the wheel is not installed."""
    try:
        files = importlib.metadata.files("mkl") or []
    except importlib.metadata.PackageNotFoundError:
        return None
    for f in files:
        name = Path(str(f)).name
        shared = name.endswith((".dll", ".dylib", ".so")) or ".so." in name
        if name.startswith(("libmkl_rt.", "mkl_rt.")) and shared:
            path = Path(str(f.locate())).resolve()
            if path.exists():
                return str(path)
    return None


def _mkl():
    """The ``pardiso`` function of the ``mkl`` wheel's runtime, or None (cached)."""
    global _MKL
    if _MKL is None:
        path = mkl_runtime_path()
        try:
            lib = ctypes.CDLL(path) if path else None
            f = lib.pardiso if lib is not None else None
        except (OSError, AttributeError):  # not loadable on this machine
            f = None
        if f is None:
            _MKL = False
        else:
            p = ctypes.POINTER
            f.argtypes = [
                p(ctypes.c_int64),
                *[p(ctypes.c_int32)] * 5,
                ctypes.c_void_p,
                *[p(ctypes.c_int32)] * 4,
                p(ctypes.c_int32),
                p(ctypes.c_int32),
                ctypes.c_void_p,
                ctypes.c_void_p,
                p(ctypes.c_int32),
            ]
            f.restype = None
            _MKL = f
    return _MKL or None


def pardiso_available() -> bool:
    return _mkl() is not None


_PARDISO_ERRORS = {
    -1: "input inconsistent",
    -2: "not enough memory",
    -3: "reordering problem",
    -4: "zero pivot, numerical factorization or iterative refinement problem",
    -5: "unclassified (internal) error",
    -6: "reordering failed",
    -7: "diagonal matrix is singular",
    -8: "32-bit integer overflow problem",
    -9: "not enough memory for OOC",
    -10: "error opening OOC files",
    -11: "read/write error with OOC files",
    -12: "pardiso_64 called from 32-bit library",
}


class _Count:
    """``.nnz`` only: lets code that counts ``lu.L.nnz + lu.U.nnz`` (SuperLU) work."""

    def __init__(self, nnz: int) -> None:
        self.nnz = nnz


class PardisoLU:
    """MKL PARDISO factorization of a square sparse matrix (real: mtype 11, complex: 13).

    ``solve(b, trans)`` like SuperLU's (``"N"``, ``"T"``, ``"H"``; b of shape (n,) or (n, k)).
    ``nnz``: entries of the factors; ``peak_bytes``: PARDISO's own memory report (KB
    fields iparm(15)-(17)) of the symbolic phase. The factor memory is released when the
    object is garbage-collected (or by :meth:`free`).

    ``matching``: PARDISO's weighted matching (``iparm(13)``); None (default): without it,
    then one probe solve of a random right-hand side, and a second factorization with it
    when the probe's refined residual stays above 1e-8 (``fallback`` says so)."""

    _PIVOT_EXP = {False: 13, True: 13}  # MKL's default for unsymmetric matrices

    def __init__(
        self,
        A,
        max_gib: float | None = None,
        single: bool = False,
        rtol: float = 1e-12,
        max_refine: int = 30,
        out_of_core: str | os.PathLike | None = None,
        matching: bool | None = None,
    ) -> None:
        self._setup(A, single)
        self.rtol, self.max_refine = float(rtol), int(max_refine)
        self.last_steps, self.last_residual = 0, 0.0
        self.fallback: str | None = None
        try:
            if out_of_core is not None:
                self._ooc_start(out_of_core, max_gib)
            self._factor(max_gib, bool(matching))
            if matching is None and not self._probe():
                self.fallback = "weighted matching (the factor without it failed the probe)"
                self._release()
                self._factor(max_gib, True)
        except BaseException:
            self.free()
            raise
        self.nnz = int(self.iparm[17])
        self.n_perturbed = int(self.iparm[13])
        self.L = _Count(self.nnz)
        self.U = _Count(0)

    def _setup(self, A, single: bool) -> None:
        """The matrix in PARDISO's one-based CSR form, the precision, no factor yet."""
        f = _mkl()
        if f is None:
            raise FlowError(
                "PARDISO is not available (pip install 'mackopt[pardiso]', the mkl wheel)"
            )
        A = sp.csr_matrix(A)
        if A.shape[0] != A.shape[1]:
            raise FlowError(f"LU needs a square matrix, got {A.shape}")
        A.sum_duplicates()
        A.sort_indices()
        self.complex = np.iscomplexobj(A.data)
        self.single = bool(single)
        self.dtype = (np.complex64, np.float32) if self.single else (np.complex128, np.float64)
        self.dtype = self.dtype[0] if self.complex else self.dtype[1]
        self._A = A  # double-precision residuals of the refinement
        self.shape = A.shape
        n = A.shape[0]
        if A.nnz >= 2**31 - 1:
            raise FlowError("matrix too large for 32-bit PARDISO indices")
        if np.any(np.diff(A.indptr) == 0):
            raise RuntimeError("Factor is exactly singular (empty row)")
        self._data = np.ascontiguousarray(A.data, dtype=self.dtype)
        self._ia = (A.indptr + 1).astype(np.int32)
        self._ja = (A.indices + 1).astype(np.int32)
        self._n = n
        self._f = f
        self.mtype = 13 if self.complex else 11
        self._alive = False
        self._ooc_dir: str | None = None
        self._ooc_env: dict[str, str] = {}

    @classmethod
    def analyse(cls, A) -> float:
        """Peak bytes of the in-core double-precision factorization of A, from PARDISO's
        symbolic phase alone (no numerical factorization; its memory is released)."""
        lu = cls.__new__(cls)
        lu._setup(A, single=False)
        try:
            lu._symbolic(matching=False)
        finally:
            lu.free()
        return lu.peak_bytes

    def _factor(self, max_gib: float | None, matching: bool) -> None:
        """Symbolic phase, memory check (in core, else out of core when a folder is set),
        numerical factorization."""
        self._symbolic(matching)
        z = np.zeros(0, self.dtype)
        what = f"PARDISO LU of n = {self._n} ({'complex' if self.complex else 'real'})"
        try:
            _check(self.peak_bytes, what, max_gib, _remedy(self.single))
            self.iparm[59] = 0  # fits: in core
        except _TooBig:
            if self._ooc_dir is None:
                raise
            self._ooc_check(what, max_gib)
            self.iparm[59] = 2  # out of core
        self._call(22, z, z, 1)
        self.out_of_core = bool(self.iparm[59] == 2)

    def _symbolic(self, matching: bool) -> None:
        """PARDISO's settings and symbolic phase; ``peak_bytes`` from its memory report."""
        self.pt = np.zeros(64, dtype=np.int64)
        self.iparm = np.zeros(64, dtype=np.int32)
        self.iparm[0] = 1  # own settings; MKL's unsymmetric defaults except iparm(13):
        self.iparm[1] = 2  # METIS nested dissection
        self.iparm[7] = 2  # at most 2 iterative-refinement steps
        self.iparm[9] = self._PIVOT_EXP[self.single]  # pivot perturbation 10^-iparm(10)
        self.iparm[10] = 1  # scaling
        self.iparm[12] = int(matching)  # weighted matching: off by default (docs/flow-ns.md)
        self.iparm[17] = -1  # report factor nnz
        self.iparm[34] = 0  # one-based ia, ja
        self.iparm[27] = 1 if self.single else 0  # single-precision factor
        if self._ooc_env:
            self.iparm[59] = 1  # the symbolic phase then reports the minimum OOC memory
        self.matching = bool(matching)
        z = np.zeros(0, self.dtype)
        self._call(11, z, z, 1)
        self._alive = True
        kb = self.iparm[14:17].astype(np.int64)
        self.peak_bytes = float(max(kb[0], kb[1] + kb[2])) * 1024.0

    def _probe(self) -> bool:
        """One solve of a random right-hand side with refinement: True when it reaches
        1e-8 (a factor whose pivots went wrong leaves residuals of 1e7-1e10: measured on
        the 1200 x 120 mesh's Jacobian with weighted matching)."""
        b = np.random.default_rng(0).standard_normal(self._n)
        try:
            self.solve(b.astype(complex) if self.complex else b)
        except FlowError:
            return False
        return True

    def _release(self) -> None:
        if self._alive:
            self._alive = False
            z = np.zeros(0, self.dtype)
            self._call(-1, z, z, 1)

    def _ooc_start(self, root: str | os.PathLike, max_gib: float | None) -> None:
        """A private folder for the OOC files and MKL's settings (core budget 0.8 of the
        allowed memory, files deleted by phase -1)."""
        os.makedirs(root, exist_ok=True)
        self._ooc_dir = tempfile.mkdtemp(prefix="mackopt-pardiso-", dir=root)
        allowed, _ = _allowed(max_gib)
        self._ooc_core = max(2**20, 0.8 * min(allowed, 2.0**50))
        self._ooc_env = {
            "MKL_PARDISO_OOC_PATH": self._ooc_dir + os.sep,
            "MKL_PARDISO_OOC_MAX_CORE_SIZE": str(int(self._ooc_core / 2**20)),
            "MKL_PARDISO_OOC_MAX_SWAP_SIZE": "0",
            "MKL_PARDISO_OOC_KEEP_FILE": "1",
        }

    def _ooc_check(self, what: str, max_gib: float | None) -> None:
        """The in-core estimate does not fit: check PARDISO's minimum OOC memory
        (``iparm(63)``, KB, when reported: it is 0 for some matrices, and then a budget that
        is too small surfaces as MKL's error -9 in the factorization) against the core
        budget, and the disk against the in-core estimate."""
        need = float(self.iparm[62]) * 1024.0
        if need > self._ooc_core:
            raise _TooBig(
                f"{what} out of core: PARDISO's minimum OOC memory {need / _GIB:.2f} GiB is "
                f"more than the core budget {self._ooc_core / _GIB:.2f} GiB (0.8 of the "
                "allowed memory); use a coarser mesh or a machine with more memory (or raise "
                "max_gib / MACKOPT_LU_MAX_GIB)"
            )
        free = shutil.disk_usage(self._ooc_dir).free
        if self.peak_bytes > free:
            raise FlowError(
                f"{what} out of core: the factor files need up to "
                f"{self.peak_bytes / _GIB:.1f} GiB, {free / _GIB:.1f} GiB free on the disk of "
                f"{self._ooc_dir}; choose another out_of_core folder (MACKOPT_LU_OOC_DIR)"
            )

    def _call(self, phase: int, b: np.ndarray, x: np.ndarray, nrhs: int) -> None:
        if self._ooc_env:  # MKL reads its OOC settings from the environment at each call
            with environ(self._ooc_env):
                self._pardiso(phase, b, x, nrhs)
        else:
            self._pardiso(phase, b, x, nrhs)

    def _pardiso(self, phase: int, b: np.ndarray, x: np.ndarray, nrhs: int) -> None:
        err = ctypes.c_int32(0)
        i32 = ctypes.c_int32
        p = ctypes.POINTER(i32)
        self._f(
            self.pt.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)),
            ctypes.byref(i32(1)),
            ctypes.byref(i32(1)),
            ctypes.byref(i32(self.mtype)),
            ctypes.byref(i32(phase)),
            ctypes.byref(i32(self._n)),
            self._data.ctypes.data,
            self._ia.ctypes.data_as(p),
            self._ja.ctypes.data_as(p),
            None,
            ctypes.byref(i32(nrhs)),
            self.iparm.ctypes.data_as(p),
            ctypes.byref(i32(0)),
            b.ctypes.data,
            x.ctypes.data,
            ctypes.byref(err),
        )
        if err.value != 0:
            if err.value == -4:
                raise RuntimeError(f"PARDISO: {_PARDISO_ERRORS[-4]}")
            why = _PARDISO_ERRORS.get(err.value, "unknown")
            if err.value == -9 and self._ooc_env:
                why += (
                    f"; core budget MKL_PARDISO_OOC_MAX_CORE_SIZE = "
                    f"{self._ooc_env['MKL_PARDISO_OOC_MAX_CORE_SIZE']} MB: raise max_gib "
                    "/ MACKOPT_LU_MAX_GIB"
                )
            raise FlowError(f"PARDISO phase {phase} failed: error {err.value} ({why})")

    def solve(self, b, trans: str = "N") -> np.ndarray:
        b = np.asarray(b)
        if b.shape[0] != self._n:
            raise FlowError(f"right-hand side has {b.shape[0]} rows, the matrix {self._n}")
        if not self.complex and np.iscomplexobj(b):
            return self.solve(b.real, trans) + 1j * self.solve(b.imag, trans)  # real factor
        flag = {"N": 0, "T": 2, "H": 1 if self.complex else 2}.get(trans)
        if flag is None:
            raise FlowError(f"trans must be 'N', 'T' or 'H', got {trans!r}")
        return self._refine(b, trans, flag)

    def _refine(self, b: np.ndarray, trans: str, flag: int) -> np.ndarray:
        """PARDISO's solve, then iterative refinement with double-precision residuals until
        the relative residual is below ``rtol``, or falls by less than 10 % a step (at most
        ``max_refine`` steps; the pivots are perturbed, not exchanged, so a solve alone can
        stay at ~1e-6 on the real Jacobian: measured, docs/flow-ns.md). FlowError when
        the residual stays above 1e-8."""
        M = {"N": self._A, "T": self._A.T, "H": self._A.conj().T}[trans]
        dt = np.complex128 if (self.complex or np.iscomplexobj(b)) else np.float64
        b2 = b.reshape(self._n, -1).astype(dt)
        nb = np.linalg.norm(b2, axis=0)
        nb[nb == 0] = 1.0
        x = self._solve(b2, flag).astype(dt)
        r = b2 - M @ x
        rel = float(np.max(np.linalg.norm(r, axis=0) / nb))
        steps = 0
        while rel > self.rtol and steps < self.max_refine:
            x_new = x + self._solve(r, flag).astype(dt)
            r_new = b2 - M @ x_new
            new = float(np.max(np.linalg.norm(r_new, axis=0) / nb))
            steps += 1
            if new < rel:
                x, r, rel, old = x_new, r_new, new, rel
                if new <= 0.9 * old:
                    continue
            break
        if rel > self.rtol and self.single:
            x, rel, k = self._gmres(M, b2, x, flag, dt, nb)
            steps += k
        self.last_steps, self.last_residual = steps, rel
        if not rel <= 1e-8:
            raise FlowError(
                f"PARDISO solve: relative residual {rel:.1e} after {steps} refinement steps; "
                "use solver='splu' or the double-precision factor"
            )
        return x.reshape(b.shape)

    def _gmres(self, M, b2, x0, flag, dt, nb):
        """GMRES (restart 30, at most 10 cycles) preconditioned by the single-precision
        factor, for the columns where refinement stalled."""
        n = self._n
        prec = spl.LinearOperator((n, n), matvec=lambda v: self._solve(v, flag), dtype=dt)
        X, worst, its = x0.copy(), 0.0, 0
        for j in range(b2.shape[1]):
            count = []
            xj, _ = spl.gmres(
                M,
                b2[:, j],
                x0=x0[:, j],
                M=prec,
                rtol=self.rtol,
                restart=30,
                maxiter=10,
                callback=count.append,
                callback_type="pr_norm",
            )
            X[:, j] = xj
            its += len(count)
            worst = max(worst, float(np.linalg.norm(b2[:, j] - M @ xj) / nb[j]))
        return X, worst, its

    def _solve(self, b: np.ndarray, flag: int) -> np.ndarray:
        shape = b.shape
        B = np.asfortranarray(b.reshape(self._n, -1), dtype=self.dtype)
        X = np.zeros_like(B, order="F")
        self.iparm[11] = flag
        self._call(33, B, X, B.shape[1])
        self.iparm[11] = 0
        return X.reshape(shape)

    def free(self) -> None:
        """Release the factor (and delete its out-of-core files)."""
        self._release()
        if self._ooc_dir is not None:
            shutil.rmtree(self._ooc_dir, ignore_errors=True)
            self._ooc_dir = None

    def __del__(self) -> None:
        try:
            self.free()
        except Exception:  # pragma: no cover - interpreter shutdown
            pass


# -- dispatch ---------------------------------------------------------------------------------


PRECISIONS = ("auto", "double", "single")


def _remedy(single: bool) -> str:
    more = "a coarser mesh, a machine with more memory or an out-of-core factor (out_of_core="
    more += "DIR or MACKOPT_LU_OOC_DIR, PARDISO)"
    return f"use {more}" if single else f"use precision='single' (half the memory), {more}"


def lu_peak_bytes(A, solver: str | None = None) -> float:
    """Predicted peak memory (bytes) of :func:`lu_factor` of A in double precision, in
    core, with ``solver`` (None: ``MACKOPT_LU`` or ``"auto"``): PARDISO's own report of its
    symbolic phase (run on A; no numerical factorization), SuperLU's band estimate
    (:func:`splu_estimate`)."""
    solver = solver or os.environ.get("MACKOPT_LU") or "auto"
    if solver == "auto":
        solver = "pardiso" if pardiso_available() else "splu"
    if solver == "pardiso":
        return PardisoLU.analyse(A)
    return splu_estimate(A)[1]


def check_workers_memory(
    A, omega: float, jobs: int, what: str, solver: str | None = None, max_gib: float | None = None
) -> None:
    """Refuse up front a run of ``jobs`` processes that each hold one LU of
    ``i omega I - A`` (every frequency's matrix has its pattern and type) when their memory
    together exceeds ``max_gib`` / ``MACKOPT_LU_MAX_GIB`` / the available memory: a
    :class:`FlowError` naming ``what``, the estimate and the options (fewer jobs: the
    number that fits; a Dask cluster; the out-of-core factor). Nothing is checked when
    ``MACKOPT_LU_OOC_DIR`` is set (the factors that do not fit go to disk)."""
    if os.environ.get("MACKOPT_LU_OOC_DIR"):
        return
    eye = sp.identity(A.shape[0], format="csr", dtype=complex)
    each = lu_peak_bytes(1j * omega * eye - A, solver)
    allowed, source = _allowed(max_gib)
    if jobs * each > allowed:
        fits = int(allowed // each)
        fewer = f"--jobs {fits} (jobs = {fits} in Python)" if fits >= 1 else "a coarser mesh"
        raise FlowError(
            f"{what}: {jobs} worker(s) holding one LU of n = {A.shape[0]} each need about "
            f"{jobs * each / _GIB:.2f} GiB ({each / _GIB:.2f} GiB each), more than {source}; "
            f"use {fewer}, a Dask cluster (--scheduler), or the out-of-core PARDISO factor "
            "(MACKOPT_LU_OOC_DIR)"
        )


def lu_factor(
    A,
    ordering: str = "NATURAL",
    solver: str | None = None,
    max_gib: float | None = None,
    precision: str = "double",
    out_of_core: str | os.PathLike | None = None,
    matching: bool | None = None,
):
    """Sparse LU of the square matrix A (real or complex) with ``solver`` (see the module
    docstring; None: ``MACKOPT_LU`` or ``"auto"``). The result has ``solve(b, trans)``.
    ``ordering`` is SuperLU's column ordering and is ignored by PARDISO (METIS).

    ``precision`` (PARDISO only): ``"double"`` (default); ``"single"``: single-precision
    factor (0.55 of the memory) with iterative refinement in double precision (then GMRES
    preconditioned by the factor) to a relative residual of 1e-12 in each solve, FlowError
    when that fails (measured: fine up to 155k unknowns, fails on 323k, complex, so it is
    opt-in); ``"auto"``: double when its estimate fits, else single.
    ``out_of_core`` (PARDISO only; None: ``MACKOPT_LU_OOC_DIR`` if set): a folder where a
    factor that does not fit the allowed memory is kept on disk (module docstring); with it,
    ``"auto"`` precision stays double. ``matching`` (PARDISO only): see :class:`PardisoLU`.
    Raises :class:`FlowError` when the estimated memory exceeds ``max_gib`` / the available
    memory (before factorizing), RuntimeError for a singular matrix."""
    if out_of_core is None:
        out_of_core = os.environ.get("MACKOPT_LU_OOC_DIR") or None
    if ordering not in ORDERINGS:
        raise FlowError(f"unknown ordering {ordering!r}; choose from {ORDERINGS}")
    if precision not in PRECISIONS:
        raise FlowError(f"unknown precision {precision!r}; choose from {PRECISIONS}")
    solver = solver or os.environ.get("MACKOPT_LU") or "auto"
    if solver not in SOLVERS:
        raise FlowError(f"unknown LU solver {solver!r}; choose from {SOLVERS}")
    if solver == "auto":
        solver = "pardiso" if pardiso_available() else "splu"
    if solver == "pardiso":
        if precision == "auto" and out_of_core is None:
            try:
                return PardisoLU(A, max_gib=max_gib, matching=matching)
            except _TooBig:
                return PardisoLU(A, max_gib=max_gib, single=True, matching=matching)
        single = precision == "single"
        return PardisoLU(
            A, max_gib=max_gib, single=single, out_of_core=out_of_core, matching=matching
        )
    if out_of_core is not None:
        raise FlowError(
            f"out_of_core = {os.fspath(out_of_core)!r} needs the PARDISO back end "
            "(pip install 'mackopt[pardiso]'; unset MACKOPT_LU_OOC_DIR for SuperLU)"
        )
    entries, peak = splu_estimate(A)
    _check(
        peak,
        f"SuperLU ({ordering}) of n = {A.shape[0]}, ~{entries:.2e} factor entries (band)",
        max_gib,
        "install the PARDISO back end (pip install 'mackopt[pardiso]') or use a coarser mesh",
    )
    return spl.splu(sp.csc_matrix(A), permc_spec=ordering)
