"""Stability maps, neutral curves and N-factors (paper section 4, figure 2a,b).

Coordinates of a map: the paper's frequency ``F = 2 pi f delta0*/U_e`` (fixed physical
frequency along x) and ``x`` in delta0* measured from the inlet (``x_LE = x + x0``). At a
station, ``R = sqrt(Re_x)``, the local LLST frequency is ``omega = F R/Re_delta0*`` and the
growth rate in 1/delta0* is ``sigma = -alpha_i Re_delta0*/R`` (alpha in 1/L*), positive when
the wave is amplified. ``N(F, x) = int_{x_I(F)}^{x} sigma dx`` from the first branch I
crossing of that frequency (0 upstream of it, and everywhere for a frequency that is never
amplified).

The local problem depends on (R, omega) only (self-similar base flow; with a computed base
flow, :class:`~mackopt.flow.stability.stations.StationBaseFlow`, on the profile at R as well), so a
map is computed station by station: a seed mode is found from full spectra at a reference
station, continued along x at the seed frequency, then each station (one task per station,
in worker processes) continues it along F with step-size control (secant predictor, Newton
corrector, a step is halved when the corrector lands off the predicted branch).
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mackopt._env import THREAD_VARS, WorkerPool, environ, pool_worker_init
from mackopt._plot import finish, panels
from mackopt._progress import Progress, reporter
from mackopt.errors import FlowError
from mackopt.flow.baseflow import SimilarityBaseFlow
from mackopt.flow.case import FlowCase
from mackopt.flow.gas import Scales
from mackopt.flow.stability.lst import LSTConfig, LSTSolver, Mode, viscosity_convention
from mackopt.flow.stability.modes import classify, discrete_modes
from mackopt.flow.stability.stations import StationBaseFlow, StationLSTSolver
from mackopt.jsonio import write_json_atomic

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "MapConfig",
    "GrowthMap",
    "continuation",
    "branch_jumps",
    "growth_map",
    "n_factors",
    "neutral_points",
    "peak_frequency",
    "unstable_band",
    "plot_stability_diagram",
    "plot_n_factors",
]

logger = logging.getLogger(__name__)

MACK_LABELS = ("first", "second")
JUMP_TOL = 0.02
"""A step along x is suspected of a branch jump when both neighbouring linear
extrapolations (in R) miss by more than this (relative)."""
JUMP_ROUNDS = 3
"""Detect / re-track rounds of the continuity guard of :func:`growth_map`."""


@dataclass(frozen=True)
class MapConfig:
    """Map resolution: ``n_F`` frequencies in [F_min, F_max], ``n_x`` stations in
    ``x_range`` (default: the case's), LLST resolution ``N``, ``workers`` processes
    (1: in-process)."""

    F_min: float = 0.05
    F_max: float = 0.5
    n_F: int = 46
    n_x: int = 200
    x_range: tuple[float, float] | None = None
    N: int = 80
    workers: int = 2
    x_ref: float | None = None
    n_seed_F: int = 6

    def __post_init__(self) -> None:
        if not (0 < self.F_min < self.F_max):
            raise FlowError(f"need 0 < F_min < F_max, got {self.F_min}, {self.F_max}")
        if self.n_F < 2 or self.n_x < 2:
            raise FlowError("a map needs n_F >= 2 and n_x >= 2")
        if self.workers < 1:
            raise FlowError(f"workers must be >= 1, got {self.workers}")


@dataclass
class GrowthMap:
    """``sigma[i, k]``: growth rate [1/delta0*] of the tracked mode at ``F[i]``, ``x[k]``
    (NaN where it was lost); ``alpha`` in 1/L*; ``c`` phase speed; ``label`` from
    :func:`mackopt.flow.stability.modes.classify`."""

    F: np.ndarray
    x: np.ndarray
    R: np.ndarray
    alpha: np.ndarray
    c: np.ndarray
    label: np.ndarray
    re_delta0: float
    x0: float
    meta: dict = field(default_factory=dict)

    @property
    def sigma(self) -> np.ndarray:
        return -np.imag(self.alpha) * self.re_delta0 / self.R[None, :]

    def n_factor(self) -> np.ndarray:
        return n_factors(self.x, self.sigma)

    def envelope(self) -> np.ndarray:
        """``max_F N(F, x)``."""
        return np.nanmax(self.n_factor(), axis=0)

    def to_json(self, path: str | Path) -> None:
        N = self.n_factor()
        doc = {
            "F": self.F.tolist(),
            "x_delta0": self.x.tolist(),
            "R": self.R.tolist(),
            "re_delta0": self.re_delta0,
            "x0_delta0": self.x0,
            "sigma_per_delta0": _nan_list(self.sigma),
            "alpha_r_per_Lstar": _nan_list(np.real(self.alpha)),
            "alpha_i_per_Lstar": _nan_list(np.imag(self.alpha)),
            "c": _nan_list(self.c),
            "label": self.label.tolist(),
            "N": _nan_list(N),
            "envelope": _nan_list(np.nanmax(N, axis=0)),
            "neutral_points": neutral_points(self),
            "meta": self.meta,
        }
        write_json_atomic(Path(path), doc, indent=None)


def _nan_list(a: np.ndarray) -> list:
    a = np.asarray(a, dtype=float)
    return np.where(np.isfinite(a), a, None).tolist()


# ---------------------------------------------------------------------------- continuation


def continuation(
    solver: LSTSolver,
    R: Sequence[float],
    omega: Sequence[float],
    start: Mode,
    max_halvings: int = 7,
    prior: complex | None = None,
) -> list[Mode | None]:
    """Continue ``start`` (a mode at ``(R[0], omega[0])``) along the path of points
    ``(R[j], omega[j])``; returns one mode per point (``None`` after the branch is lost).

    Step control: secant prediction in the path parameter, Newton correction from the last
    eigenvector; a step is accepted when the correction is small against the step
    (``|alpha - pred| <= 0.3 |pred - alpha_last|``), else halved. ``prior``: the eigenvalue
    of the same branch one path step before the start (parameter -1), which gives the
    first step a secant predictor instead of a small probe step.
    """
    R = np.asarray(R, dtype=float)
    omega = np.asarray(omega, dtype=float)
    if R.size < 2:
        return [start]
    out: list[Mode | None] = [start]
    hist_t = [0.0]
    hist_a = [complex(start.alpha)]
    if prior is not None and np.isfinite(prior):
        hist_t.insert(0, -1.0)
        hist_a.insert(0, complex(prior))
    last = start
    for j in range(1, R.size):
        s, h = 0.0, (1.0 if len(hist_t) >= 2 else 1e-3)  # first: a probe step for a slope
        halvings = 0
        while s < 1.0 - 1e-12:
            h = min(h, 1.0 - s)
            t = (j - 1) + s + h
            Rt = R[j - 1] + (s + h) * (R[j] - R[j - 1])
            wt = omega[j - 1] + (s + h) * (omega[j] - omega[j - 1])
            if len(hist_t) >= 2:
                slope = (hist_a[-1] - hist_a[-2]) / (hist_t[-1] - hist_t[-2])
                pred = hist_a[-1] + slope * (t - hist_t[-1])
            else:
                pred = hist_a[-1]
            step = abs(pred - hist_a[-1])
            if len(hist_t) < 2:  # probe step: no slope yet
                radius = 0.01 * abs(pred) + 1e-7
            else:
                radius = 3.0 * step + 2e-3 * abs(pred)
            ok = False
            try:
                m = solver.refine(Rt, wt, pred, last.q, last.beta, radius=radius)
                err = abs(m.alpha - pred)
                if len(hist_t) >= 2:
                    ok = err <= 0.3 * step + 1e-7 * abs(pred)
                else:
                    ok = err <= 0.01 * abs(pred) + 1e-7
            except FlowError:
                ok = False
            if ok:
                s += h
                hist_t.append(t)
                hist_a.append(complex(m.alpha))
                last = m
                h = min(1.0, 2.0 * h)
            else:
                h *= 0.5
                halvings += 1
                if halvings > max_halvings * 4 or h < 2.0**-max_halvings:
                    return out + [None] * (R.size - len(out))
        out.append(last)
    return out


# ---------------------------------------------------------------------------- branch jumps


def branch_jumps(
    x: np.ndarray,
    R: np.ndarray,
    alpha: np.ndarray,
    re_delta0: float | None = None,
    tol: float = JUMP_TOL,
) -> np.ndarray:
    """Suspected discontinuities of the tracked branch along x (the screen of the map's
    continuity guard): ``J[i, k]`` is True when the step of row i (fixed F) from station k
    to k + 1 may be a jump to another branch.

    At fixed F the wavenumber ``alpha`` [1/L*] is close to linear in R (``alpha ~ F R /
    (c Re_delta0*)`` with a slowly varying phase speed c). A step is suspected when station
    k + 1 misses the linear extrapolation (in R) from stations k - 1, k and station k misses
    the one from k + 2, k + 1, both by more than ``tol`` relative (one of them at the ends of
    a row). Steps touching a lost (NaN) point are not suspected. :func:`growth_map` confirms
    or clears each suspect by continuation along x with step refinement. (``x`` and
    ``re_delta0`` are accepted for symmetry with the map's fields; the test uses R.)
    """
    a = np.asarray(alpha, dtype=complex)
    R = np.asarray(R, dtype=float)
    n = a.shape[1]
    J = np.zeros((a.shape[0], max(n - 1, 0)), dtype=bool)
    with np.errstate(invalid="ignore", divide="ignore"):
        for k in range(n - 1):
            ef = eb = None
            if k >= 1:
                p = a[:, k] + (a[:, k] - a[:, k - 1]) * (R[k + 1] - R[k]) / (R[k] - R[k - 1])
                ef = np.abs(a[:, k + 1] - p) / np.abs(a[:, k + 1])
            if k + 2 < n:
                p = a[:, k + 1] + (a[:, k + 1] - a[:, k + 2]) * (R[k] - R[k + 1]) / (
                    R[k + 1] - R[k + 2]
                )
                eb = np.abs(a[:, k] - p) / np.abs(a[:, k])
            if ef is None and eb is None:
                break
            ef = eb if ef is None else ef
            eb = ef if eb is None else eb
            miss_f = np.where(np.isfinite(ef), ef > tol, True)
            miss_b = np.where(np.isfinite(eb), eb > tol, True)
            J[:, k] = miss_f & miss_b & np.isfinite(a[:, k]) & np.isfinite(a[:, k + 1])
    return J


def _drop_jumps(J, R, alpha, c, labels, re_delta0, k_ref: int) -> tuple[int, int]:
    """Split each row at its branch jumps and keep one continuous segment; the other points
    become ``"lost"`` (NaN), so that the row repair re-tracks them along x from the kept
    segment, or they stay lost. The kept segment is, in this order of preference, labelled
    a Mack mode (first/second) at most of its points, the most amplified, the longest,
    the one through the seed station ``k_ref``. ``J``: the jumps (``J[i, k]``: between
    stations k and k + 1 of row i). Returns (number of jumps, points dropped)."""
    n_jumps, dropped = int(J.sum()), 0
    sig = -np.imag(alpha) * re_delta0 / np.asarray(R, dtype=float)[None, :]  # 1/delta0*
    for i in np.nonzero(J.any(axis=1))[0]:
        found = labels[i] != "lost"
        seg = np.zeros(found.size, dtype=int)  # segment id, -1 for lost points
        sid = 0
        for k in range(found.size):
            if k > 0 and (not found[k - 1] or J[i, k - 1]):
                sid += 1
            seg[k] = sid if found[k] else -1
        ids = [v for v in np.unique(seg) if v >= 0]

        def score(v, i=i, seg=seg):
            on = seg == v
            mack = np.mean(np.isin(labels[i, on], MACK_LABELS)) >= 0.5
            return (mack, float(np.nanmax(sig[i, on])), int(on.sum()), seg[k_ref] == v)

        keep = max(ids, key=score)
        drop = (seg != keep) & found
        alpha[i, drop] = np.nan + 1j * np.nan
        c[i, drop] = np.nan
        labels[i, drop] = "lost"
        dropped += int(drop.sum())
    return n_jumps, dropped


# ---------------------------------------------------------------------------- map

_WORKER: dict = {}
_BASES: dict[str, StationBaseFlow] = {}
"""Computed base flows known to this process, by token (a worker gets its map's one at start)."""


def solver_for(
    case: FlowCase, N: int, base_flow: StationBaseFlow | str | None = None
) -> tuple[LSTSolver, Scales]:
    """The process's LLST solver of ``case`` (on the similarity solution, or on the computed
    ``base_flow``, given or by its token, on the similarity solver's Chebyshev grid)."""
    if isinstance(base_flow, StationBaseFlow):
        _BASES[base_flow.token] = base_flow
        base_flow = base_flow.token
    key = (case, N, base_flow)
    if key not in _WORKER:
        base = SimilarityBaseFlow(case.base_config())
        lcfg = LSTConfig(N=N, wall_disturbance=case.wall_disturbance, lambda_mu=case.lambda_mu)
        solver = LSTSolver(base, lcfg)
        if base_flow is not None:
            if base_flow not in _BASES:
                raise FlowError(f"base flow {base_flow} is not known to this process")
            lcfg = replace(lcfg, y_max=solver.y_max, y_half=solver.y_half)
            solver = StationLSTSolver(_BASES[base_flow], lcfg)
        _WORKER.clear()
        _WORKER[key] = (solver, case.scales(base))
    return _WORKER[key]


def _worker_init(base_flow: StationBaseFlow | None = None) -> None:
    pool_worker_init()  # one thread; Ctrl-C left to the parent (WorkerPool.stop)
    if base_flow is not None:  # sent once per worker; the tasks carry its token
        _BASES.clear()
        _BASES[base_flow.token] = base_flow


def _station_task(args: tuple) -> tuple[int, np.ndarray, np.ndarray, list[str]]:
    """Continue the seed along F at one station (runs in a worker process)."""
    (case, token), N, k, R, omegas, j0, alpha0, q0 = args
    solver, _ = solver_for(case, N, token)
    nF = len(omegas)
    alpha = np.full(nF, np.nan + 1j * np.nan)
    try:
        seed = solver.refine(R, omegas[j0], alpha0, q0)
    except FlowError:
        return k, alpha, np.full(nF, np.nan), ["lost"] * nF
    modes: list[Mode | None] = [None] * nF
    up = continuation(solver, [R] * (nF - j0), omegas[j0:], seed)
    down = continuation(solver, [R] * (j0 + 1), omegas[j0::-1], seed)
    for i, m in enumerate(up):
        modes[j0 + i] = m
    for i, m in enumerate(down):
        modes[j0 - i] = m
    c = np.full(nF, np.nan)
    labels = []
    for i, m in enumerate(modes):
        if m is None:
            labels.append("lost")
            continue
        alpha[i] = m.alpha
        c[i] = m.c
        labels.append(classify(m, solver.mach, solver.base.delta99))
    return k, alpha, c, labels


def _mode_at(solver: LSTSolver, R: float, omega: float, alpha: complex) -> Mode:
    """The eigenpair of a map point (eigenvalue ``alpha``) recomputed at (R, omega)."""
    return solver.spatial_near(R, omega, alpha, radius=1e-5 * abs(alpha) + 1e-9)


def _repair_row_task(args: tuple) -> tuple[int, np.ndarray, np.ndarray, list[str]]:
    """Fill the lost points of one frequency row by continuation along x from the found
    neighbours: the mode at the last found point before a run of lost points is recomputed
    and continued (step-controlled Newton) through the run, so that a repaired row stays on
    the branch of its found points."""
    (case, token), N, i, R, omegas, alpha_row, labels = args
    solver, _ = solver_for(case, N, token)
    alpha = np.array(alpha_row, dtype=complex)
    labels = list(labels)
    c = np.real(omegas) / np.real(alpha)
    nx = alpha.size
    for direction in (1, -1):
        order = range(nx) if direction == 1 else range(nx - 1, -1, -1)
        for k in order:
            prev = k - direction
            if not (0 <= prev < nx) or labels[k] != "lost" or labels[prev] == "lost":
                continue
            try:
                m = _mode_at(solver, R[prev], omegas[prev], alpha[prev])
            except FlowError:
                continue
            run = [prev, k]
            kk = k + direction
            while 0 <= kk < nx and labels[kk] == "lost":
                run.append(kk)
                kk += direction
            prev2 = prev - direction
            prior = alpha[prev2] if 0 <= prev2 < nx and labels[prev2] != "lost" else None
            path = continuation(solver, R[run], omegas[run], m, prior=prior)
            for j, mm in zip(run[1:], path[1:], strict=False):
                if mm is None:
                    break
                lab = classify(mm, solver.mach, solver.base.delta99)
                if lab == "continuum":
                    break
                alpha[j], c[j], labels[j] = mm.alpha, mm.c, lab
    return i, alpha, c, labels


def _verify_row_task(args: tuple) -> tuple[int, list[int], list[int]]:
    """Step refinement of the suspicious steps of one row: the mode at station k is continued
    along x to station k + 1 (step-controlled); the step is a branch jump when that lands on
    another eigenvalue than the map's at k + 1 (1e-6 relative), unverified when the
    continuation cannot bridge the step. Returns (row, jumps, unverified steps)."""
    (case, token), N, i, R, omegas, alpha_row, steps = args
    solver, _ = solver_for(case, N, token)
    jumps, unverified = [], []
    for k in steps:
        a0, a1 = complex(alpha_row[k]), complex(alpha_row[k + 1])
        try:
            m = _mode_at(solver, R[k], omegas[k], a0)
            prior = alpha_row[k - 1] if k > 0 and (k - 1) not in steps else None
            end = continuation(solver, R[k : k + 2], omegas[k : k + 2], m, prior=prior)[-1]
        except FlowError:
            end = None
        if end is None:
            unverified.append(int(k))
        elif abs(end.alpha - a1) > 1e-6 * abs(a1):
            jumps.append(int(k))
    return i, jumps, unverified


def _find_seed(solver: LSTSolver, sc: Scales, x_ref: float, Fs: np.ndarray) -> tuple[float, Mode]:
    """The most amplified discrete Mack mode at station x_ref over the frequencies Fs."""
    R = sc.R(x_ref)
    best: tuple[float, Mode] | None = None
    for F in Fs:
        om = float(sc.omega(F, x_ref))
        spec = solver.spatial_spectrum(R, om)
        cands = [m for m in discrete_modes(solver, spec, max_modes=2) if m.label in MACK_LABELS]
        for m in cands:
            if best is None or m.growth_rate > best[1].growth_rate:
                best = (float(F), m)
    if best is None:
        raise FlowError(f"no discrete Mack mode found at the reference station x = {x_ref:g}")
    return best


def growth_map(
    case: FlowCase,
    config: MapConfig | None = None,
    log=None,
    base_flow: StationBaseFlow | None = None,
) -> GrowthMap:
    """Growth rates of the tracked Mack mode over (F, x) (see the module docstring).

    ``base_flow``: the map on a computed boundary layer (e.g. the Navier-Stokes base flow,
    :func:`~mackopt.flow.stability.stations.ns_station_base_flow`) instead of the similarity
    solution;
    its stations must span the map's x range; R, F and alpha stay in the case's units.

    ``log``: a callable for the progress lines (the seed, every tenth of the stations with
    the elapsed time and an estimate of the time left, the repairs); default: the logger
    ``mackopt.flow.stability.nfactor`` at INFO (the unresolved-jump warning at WARNING)."""
    config = config or MapConfig()
    say = reporter(log, logger)
    t0 = time.perf_counter()
    solver, sc = solver_for(case, config.N, base_flow)
    spec = (case, None if base_flow is None else base_flow.token)
    xr = config.x_range or case.x_range
    F = np.linspace(config.F_min, config.F_max, config.n_F)
    x = np.linspace(xr[0], xr[1], config.n_x)
    R = np.asarray(sc.R(x))
    rmin = solver.base.min_reynolds()
    if R[0] < rmin:
        raise FlowError(f"first station R = {R[0]:.4g} is below the minimum {rmin:.3g}")
    x_ref = config.x_ref if config.x_ref is not None else 0.5 * (x[0] + x[-1])
    k_ref = int(np.argmin(np.abs(x - x_ref)))
    Fs = np.linspace(F[0], F[-1], config.n_seed_F + 2)[1:-1]
    F_seed, seed = _find_seed(solver, sc, x[k_ref], Fs)
    j0 = int(np.argmin(np.abs(F - F_seed)))
    seed = continuation(
        solver, [R[k_ref]] * 2, [sc.omega(F_seed, x[k_ref]), sc.omega(F[j0], x[k_ref])], seed
    )[-1]
    if seed is None:
        raise FlowError("the seed mode was lost moving to the frequency grid")
    t_seed = time.perf_counter() - t0
    say(
        f"seed: F = {F[j0]:.4g} at x = {x[k_ref]:.4g} ({seed.label or 'mode'}), "
        f"alpha = {seed.alpha:.6g} [{t_seed:.1f} s]"
    )
    om_line = np.asarray(sc.omega(F[j0], x))
    seeds: list[Mode | None] = [None] * config.n_x
    dn = continuation(solver, R[k_ref::-1], om_line[k_ref::-1], seed)
    upm = continuation(solver, R[k_ref:], om_line[k_ref:], seed)
    for i, m in enumerate(dn):
        seeds[k_ref - i] = m
    for i, m in enumerate(upm):
        seeds[k_ref + i] = m
    tasks = []
    for k in range(config.n_x):
        m = seeds[k]
        if m is None:
            continue
        omegas = np.asarray(sc.omega(F, x[k]))
        tasks.append((spec, config.N, k, float(R[k]), omegas, j0, m.alpha, m.q))
    alpha = np.full((config.n_F, config.n_x), np.nan + 1j * np.nan)
    c = np.full((config.n_F, config.n_x), np.nan)
    labels = np.full((config.n_F, config.n_x), "lost", dtype=object)
    t1 = time.perf_counter()
    omega_grid = np.asarray(sc.omega(F[:, None], x[None, :]))
    timing: dict[str, float] = {}

    jumps: dict[str, int] = {}
    unverified: list[tuple[int, int]] = []

    def confirm_jumps(mapper) -> tuple[np.ndarray, int]:
        """Screen (:func:`branch_jumps`), then step refinement of the suspects (the
        unverified ones, where continuation along x cannot bridge the step, are counted)."""
        t_g = time.perf_counter()
        S = branch_jumps(x, R, alpha, sc.re_delta0)
        J = np.zeros_like(S)
        rows = [
            (spec, config.N, i, R, omega_grid[i], alpha[i], np.nonzero(S[i])[0].tolist())
            for i in range(config.n_F)
            if S[i].any()
        ]
        unverified.clear()
        for i, ks, un in mapper(_verify_row_task, rows):
            J[i, ks] = True
            unverified.extend((int(i), k) for k in un)
        timing["guard_s"] = timing.get("guard_s", 0.0) + time.perf_counter() - t_g
        return J, int(S.sum())

    def repair(mapper, only: set[int] | None = None) -> None:
        rows = [
            (spec, config.N, i, R, omega_grid[i], alpha[i], list(labels[i]))
            for i in range(config.n_F)
            if np.any(labels[i] == "lost") and (only is None or i in only)
        ]
        if rows:
            n_lost = sum(int(np.sum(labels[r[2]] == "lost")) for r in rows)
            say(f"  repairing {n_lost} lost points in {len(rows)} rows")
        t_rep = time.perf_counter()
        for i, a, cc, lab in mapper(_repair_row_task, rows):
            alpha[i], c[i], labels[i] = a, cc, lab
        timing["repair_s"] = timing.get("repair_s", 0.0) + time.perf_counter() - t_rep

    def run_all(mapper) -> None:
        _collect(mapper(_station_task, tasks), alpha, c, labels, say, Progress(len(tasks)))
        # continuity guard: confirmed branch jumps along x split a row; its best continuous
        # segment is kept and the rest re-tracked along x from it (rounds, since a repair
        # may bridge a gap of lost points between two branches)
        jumps.update(suspected=0, detected=0, points_retracked=0, rounds=0)
        for rnd in range(JUMP_ROUNDS + 1):
            J, n_sus = confirm_jumps(mapper)
            if rnd == JUMP_ROUNDS:  # still jumping: drop, never keep silently
                jumps["unresolved"], jumps["points_dropped"] = _drop_jumps(
                    J, R, alpha, c, labels, sc.re_delta0, k_ref
                )
                break
            n_j, n_d = _drop_jumps(J, R, alpha, c, labels, sc.re_delta0, k_ref)
            jumps["suspected"] += n_sus
            jumps["detected"] += n_j
            jumps["points_retracked"] += n_d
            if rnd > 0 and n_j == 0:
                jumps["unresolved"], jumps["points_dropped"] = 0, 0
                break
            if n_j:
                say(f"  {n_j} branch jumps along x: re-tracking {n_d} points")
            jumps["rounds"] = rnd + 1
            # first round: every row with lost points; then the rows that jumped
            repair(mapper, None if rnd == 0 else set(np.nonzero(J.any(axis=1))[0].tolist()))
        jumps["unverified_steps"] = len(unverified)
        if unverified:
            say(
                f"  {len(unverified)} suspected steps could not be bridged by continuation "
                "along x (kept, counted in meta['branch_jumps']['unverified_steps'])"
            )
        if jumps["unresolved"]:
            say(
                f"  WARNING: {jumps['unresolved']} branch jumps remain after "
                f"{JUMP_ROUNDS} repairs; {jumps['points_dropped']} points set to NaN",
                logging.WARNING,
            )

    if config.workers == 1:
        run_all(map)
    else:
        with environ(dict.fromkeys(THREAD_VARS, "1")):
            methods = mp.get_all_start_methods()
            ctx = mp.get_context("forkserver" if "forkserver" in methods else "spawn")
            with WorkerPool(
                config.workers, mp_context=ctx, initializer=_worker_init, initargs=(base_flow,)
            ) as pool:
                try:
                    run_all(lambda fn, it: pool.map(fn, it, chunksize=1))
                except KeyboardInterrupt:
                    pool.stop()
                    raise
    t_map = time.perf_counter() - t1
    meta = {
        "case": case.name,
        "base_flow": "similarity" if base_flow is None else base_flow.describe(),
        "mach": case.freestream.mach,
        "wall_disturbance": case.wall_disturbance,
        "bulk_viscosity": viscosity_convention(case.lambda_mu),
        "config": asdict(config),
        "seed": {"F": float(F[j0]), "x": float(x[k_ref]), "label": seed.label},
        "time_seed_s": t_seed,
        "time_stations_s": t_map,
        "time_repair_s": timing.get("repair_s", 0.0),
        "time_guard_s": timing.get("guard_s", 0.0),
        "time_total_s": time.perf_counter() - t0,
        "lost_points": int(np.sum(labels == "lost")),
        "branch_jumps": dict(jumps),
    }
    return GrowthMap(F, x, R, alpha, c, labels.astype(str), sc.re_delta0, sc.x0, meta)


def _collect(results, alpha, c, labels, say, prog: Progress) -> None:
    n = prog.total
    for k, a, cc, lab in results:
        alpha[:, k] = a
        c[:, k] = cc
        labels[:, k] = lab
        suffix = prog.step()
        if prog.done % max(1, n // 10) == 0 or prog.done == n:
            say(f"  stations {prog.done}/{n} ({suffix})")


# ---------------------------------------------------------------------------- N-factors


def n_factors(x: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """``N[i, k] = int_{x_I} ^{x_k} sigma[i] dx`` (trapezoidal; x_I: first branch I of row
    i, linearly interpolated; 0 upstream of it and for rows never amplified)."""
    x = np.asarray(x, dtype=float)
    sig = np.nan_to_num(np.asarray(sigma, dtype=float), nan=-np.inf)
    N = np.zeros_like(sig)
    for i in range(sig.shape[0]):
        s = sig[i]
        pos = np.nonzero(s > 0)[0]
        if pos.size == 0:
            continue
        k = int(pos[0])
        s = np.where(np.isfinite(s), s, 0.0)
        if k == 0:
            xI, acc = x[0], 0.0
        else:
            xI = x[k - 1] + (x[k] - x[k - 1]) * (-s[k - 1]) / (s[k] - s[k - 1])
            acc = 0.5 * s[k] * (x[k] - xI)
        N[i, k] = acc
        for kk in range(k + 1, x.size):
            acc += 0.5 * (s[kk] + s[kk - 1]) * (x[kk] - x[kk - 1])
            N[i, kk] = acc
    return N


def neutral_points(gm: GrowthMap) -> list[dict]:
    """Branch I / II crossings along x of every frequency of the map, with the mode label."""
    out = []
    sig = gm.sigma
    for i, F in enumerate(gm.F):
        s = sig[i]
        for k in range(1, s.size):
            a, b = s[k - 1], s[k]
            if not (np.isfinite(a) and np.isfinite(b)) or (a > 0) == (b > 0):
                continue
            xc = gm.x[k - 1] + (gm.x[k] - gm.x[k - 1]) * a / (a - b)
            label = gm.label[i, k] if b > 0 else gm.label[i, k - 1]
            out.append(
                {
                    "F": float(F),
                    "x": float(xc),
                    "branch": "I" if b > 0 else "II",
                    "mode": str(label),
                }
            )
    return out


def unstable_band(gm: GrowthMap, x: float, mode: str | None = None) -> list[tuple[float, float]]:
    """Intervals of F where the tracked mode is amplified at station ``x`` (interpolated
    linearly between stations and frequencies); optionally only points labelled ``mode``."""
    k = int(np.searchsorted(gm.x, x))
    k = min(max(k, 1), gm.x.size - 1)
    w = (x - gm.x[k - 1]) / (gm.x[k] - gm.x[k - 1])
    s = (1 - w) * gm.sigma[:, k - 1] + w * gm.sigma[:, k]
    if mode is not None:
        keep = (gm.label[:, k - 1] == mode) | (gm.label[:, k] == mode)
        s = np.where(keep, s, -np.inf)
    bands = []
    start = None
    for i in range(s.size):
        if s[i] > 0 and start is None:
            start = gm.F[0] if i == 0 else _cross(gm.F, s, i - 1)
        if s[i] <= 0 and start is not None:
            bands.append((float(start), float(_cross(gm.F, s, i - 1))))
            start = None
    if start is not None:
        bands.append((float(start), float(gm.F[-1])))
    return bands


def peak_frequency(gm: GrowthMap, x: float, of: str = "N") -> float:
    """F of the largest N-factor (``of="N"``, the envelope's frequency) or growth rate
    (``of="sigma"``) at station ``x``: linear in x between stations, parabolic peak in F."""
    if of not in ("N", "sigma"):
        raise FlowError(f"peak_frequency: of must be 'N' or 'sigma', got {of!r}")
    vals = gm.n_factor() if of == "N" else gm.sigma
    k = min(max(int(np.searchsorted(gm.x, x)), 1), gm.x.size - 1)
    w = (x - gm.x[k - 1]) / (gm.x[k] - gm.x[k - 1])
    v = np.nan_to_num((1 - w) * vals[:, k - 1] + w * vals[:, k], nan=-np.inf)
    i = int(np.argmax(v))
    if 0 < i < v.size - 1 and np.all(np.isfinite(v[i - 1 : i + 2])):
        a, b, c = v[i - 1], v[i], v[i + 1]
        den = a - 2 * b + c
        if den < 0:
            return float(gm.F[i] + 0.5 * (a - c) / den * (gm.F[i + 1] - gm.F[i]))
    return float(gm.F[i])


def _cross(F, s, i):
    a, b = s[i], s[i + 1]
    if not (np.isfinite(a) and np.isfinite(b)):
        return F[i] if np.isfinite(a) else F[i + 1]
    return F[i] + (F[i + 1] - F[i]) * a / (a - b)


# ---------------------------------------------------------------------------- plots


def plot_stability_diagram(
    gm: GrowthMap, path: str | Path | None = None, *, ax: Axes | None = None
) -> Figure:
    """Figure 2(a): growth rate -alpha_i [1/delta0*] over (x, F), alpha_i = 0 in red.
    ``ax``: one Axes to draw into (a colour bar beside it; default: a new figure); ``path``:
    the PNG to write (None: none). Returns the figure (:mod:`mackopt._plot`)."""
    sig = gm.sigma
    fig, (ax,), own = panels(ax, what="plot_stability_diagram", figsize=(7.0, 4.2))
    vmax = np.nanmax(sig) if np.isfinite(np.nanmax(sig)) else 1.0
    levels = np.linspace(0.0, vmax, 11) if vmax > 0 else 10
    cs = ax.contourf(gm.x, gm.F, np.where(sig > 0, sig, np.nan), levels=levels, cmap="viridis")
    fig.colorbar(cs, ax=ax, label=r"$-\alpha_i\,\delta_0^*$")
    ax.contour(gm.x, gm.F, np.nan_to_num(sig, nan=-1.0), levels=[0.0], colors="r", linewidths=1.5)
    ax.set_xlabel(r"$x/\delta_0^*$")
    ax.set_ylabel(r"$F = 2\pi f \delta_0^*/U_\infty$")
    ax.set_title(f"LLST stability diagram ({gm.meta.get('case', '')})")
    return finish(fig, own, path, dpi=130)


def plot_n_factors(
    gm: GrowthMap, path: str | Path | None = None, every: int = 2, *, ax: Axes | None = None
) -> Figure:
    """Figure 2(b): N-factor curves N(F, x) (black, every ``every``-th frequency) and their
    envelope max_F N (red) against x [delta0*]. ``ax``: one Axes to draw into (default: a
    new figure); ``path``: the PNG to write (None: none). Returns the figure
    (:mod:`mackopt._plot`)."""
    N = gm.n_factor()
    fig, (ax,), own = panels(ax, what="plot_n_factors", figsize=(7.0, 4.2))
    for i in range(0, N.shape[0], every):
        if np.any(N[i] > 0):
            ax.plot(gm.x, np.where(N[i] > 0, N[i], np.nan), "k-", lw=0.7)
    ax.plot(gm.x, np.nanmax(N, axis=0), "r-", lw=2.0, label=r"$\widetilde{N} = \max_F N$")
    ax.set_xlabel(r"$x/\delta_0^*$")
    ax.set_ylabel("N")
    ax.legend(loc="upper left")
    ax.set_title("N-factors")
    return finish(fig, own, path, dpi=130)
