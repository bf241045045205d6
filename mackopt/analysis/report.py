"""Reports of a synthesis run (``mackopt run``) and side-by-side comparisons (``mackopt compare``).

:func:`write_report` takes a loaded problem file (its :class:`SynthesisProblem`, ROM set and
optional ``[full_model]``) and the :class:`~mackopt.synthesis.multistart.BatchResult` of its
multi-start batch, and writes into an output directory

* ``report.md``: the figures first (relative links), then the paper's Table 2 row (our
  reading of it: set-up, controller, objective, H2 ratio per sensor on the ROM and the full
  model, ``||S||inf``, ``||KS||inf``, margins), requirements against their bounds, H2 per
  sensor with and without control, margins (structured vs LQG), controller matrices, batch;
* ``result.json`` (format :data:`RESULT_FORMAT`, read by :func:`compare_results`);
* ``sensitivity.png`` (``|S|``, ``|KS|`` against ``bound / |W|``), ``nyquist.png``
  (:func:`~mackopt.analysis.margins.plot_nyquist` of ``L = -T_yu K``, feedback only),
  ``h2.png`` (H2 per sensor with and without control: along ``x`` when the positions are
  known) and ``controller_bode.png``; with a ``frequency-data`` full model also
  ``h2_along_x.png`` (local H2 along x on the data, normalized by the uncontrolled value at
  the first sensor, :func:`mackopt.flow.evaluate.plot_h2_along_x`) and, in feedback,
  ``nyquist_full.png`` (the Nyquist verdict on the data).

Full models: ``ginzburg-landau`` (a state space: closed-loop eigenvalues, exact norms) or
``frequency-data`` (a ``responses.npz``: the closed loop by algebra on the data,
:func:`mackopt.flow.evaluate.evaluate_responses`; stability by the generalized Nyquist
criterion, which may be *undetermined*; peaks of ``S``/``KS`` and local H2 norms on the
data grid, so band-limited to it). An unstable loop gets no closed-loop values.

Conventions: ``u = K y`` (positive feedback), frequencies in rad per time unit of the ROM
set, H2 norms for unit-intensity white ``w`` (:mod:`mackopt.analysis.closedloop`), margins
of ``L = -T_yu K`` (:mod:`mackopt.analysis.margins`). Infinite values are written to JSON as
the strings ``"inf"``/``"-inf"``, NaN as ``null``.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import control
import numpy as np

from mackopt._plot import subplots

from ..synthesis.multistart import controller_from_record, problem_fingerprint, write_json_atomic
from ..synthesis.plant import LFTPlant, ss_matrices
from ..synthesis.verify import (
    _jsonable,
    h2_norm,
    h2_norms_per_output,
    structural_minimal,
    verify,
)
from .closedloop import (
    NoiseEvaluation,
    controller_response,
    evaluate_controller,
    evaluate_sensor_noise,
    h2_from_frequency_response,
    minimal_model,
    noise_amplifier_model,
)
from .margins import comparison_table, loop_margins, plot_nyquist
from .nyquist import plot_nyquist as plot_nyquist_data

__all__ = [
    "RESULT_FORMAT",
    "ReportError",
    "FullModel",
    "load_full_model",
    "frequency_data_evaluation",
    "frequency_band_check",
    "table2_quantity",
    "loop_plant",
    "full_loop_plant",
    "lqg_baseline",
    "sensor_positions",
    "h2_profile",
    "sensor_noise_study",
    "write_report",
    "load_result",
    "compare_results",
    "write_compare",
]

RESULT_FORMAT = "mackopt-result/1"


class ReportError(ValueError):
    """A report or comparison that cannot be made: no controller, unreadable or
    incompatible result files..."""


# ---------------------------------------------------------------------------- helpers
def _num(v: Any) -> float:
    """A number of a result file (``"inf"`` strings and None included) as a float."""
    if v is None:
        return float("nan")
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def _f(v: Any, digits: int = 4) -> str:
    x = _num(v)
    if np.isnan(x):
        return "-"
    if np.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.{digits}g}"


def _ss_dict(K: control.StateSpace) -> dict[str, list]:
    A, B, C, D = ss_matrices(K)
    return {"A": A.tolist(), "B": B.tolist(), "C": C.tolist(), "D": D.tolist()}


def _scalars(m: dict | None) -> dict[str, float]:
    """The scalar entries of a (JSON) margins dict as floats (the crossing lists left out)."""
    return {k: _num(v) for k, v in (m or {}).items() if not isinstance(v, list)}


def _margins_json(m: dict | None) -> dict | None:
    return None if m is None else _jsonable(m)


# ---------------------------------------------------------------------------- models
@dataclass
class FullModel:
    """A full linear model to evaluate designs on (``[full_model]`` of a problem file).

    ``system``: named ``StateSpace`` (inputs ``w, u``; outputs ``y, z_1..``), as
    :func:`~mackopt.analysis.closedloop.evaluate_controller` takes it (None for frequency
    data); ``positions``: performance sensor -> streamwise position (or None); ``config``:
    the model's parameters (``GLConfig`` for ``ginzburg-landau``). ``frequency-data``:
    ``blocks`` (:class:`mackopt.flow.evaluate.FlowBlocks` of the set-up: ``T(i omega)`` on
    the data grid, omega in rad per time unit of the ROM set), ``path`` (the responses
    file) and ``plant_unstable`` (the unstable poles of the model behind the data).
    """

    kind: str
    setup: str
    system: control.StateSpace | None
    positions: dict[str, float] | None
    config: Any = None
    blocks: Any = None
    path: Path | None = None
    plant_unstable: int = 0

    def along_x(self, x: Sequence[float]) -> control.StateSpace:
        """The same model with performance sensors at the positions ``x`` (increasing)."""
        from ..flow.ginzburg_landau import GinzburgLandau

        if self.kind != "ginzburg-landau":
            raise ReportError(f"a {self.kind} full model has no sensors to move along x")

        cfg = dataclasses.replace(self.config, x_z=tuple(float(v) for v in x), sensors=None)
        return GinzburgLandau(cfg).state_space()


def load_full_model(spec: Any) -> FullModel:
    """The :class:`FullModel` of a validated ``[full_model]`` table
    (:class:`mackopt.problems.FullModelSpec`): the Ginzburg-Landau state space, or the
    frequency-response blocks of a ``responses.npz`` (already checked against the ROM set
    by the problem loader) for the set-up."""
    if spec.kind == "frequency-data":
        from ..flow.evaluate import flow_blocks
        from ..flow.gas import FlowError

        try:
            fb = flow_blocks(spec.responses, spec.setup)
        except FlowError as exc:
            raise ReportError(f"full model {spec.path}: {exc}") from None
        pos = {s: float(fb.x[k]) for k, s in enumerate(fb.names) if not fb.is_probe[k]}
        pos = {s: x for s, x in pos.items() if np.isfinite(x)} or None
        return FullModel(
            spec.kind, spec.setup, None, pos, blocks=fb, path=spec.path,
            plant_unstable=int(spec.plant_unstable),
        )  # fmt: skip
    if spec.kind != "ginzburg-landau":
        raise ReportError(f"full model kind {spec.kind!r} is not available")
    from ..flow.ginzburg_landau import GinzburgLandau

    gl = GinzburgLandau(spec.config)
    pos = dict(zip(gl.sensors, spec.config.z_positions, strict=True))
    return FullModel(spec.kind, spec.setup, gl.state_space(), pos, spec.config)


def loop_plant(plant: LFTPlant) -> control.StateSpace | None:
    """``T_yu`` (``u -> y`` of the plant, structurally minimal) for a SISO loop; None when
    the loop is not SISO or ``y`` is blind to ``u`` (feedforward: no loop to give margins)."""
    if plant.ny != 1 or plant.nu != 1:
        return None
    G = structural_minimal(control.ss(plant.A, plant.B2, plant.C2, plant.D22))
    if G.nstates == 0 and not np.any(np.asarray(G.D)):
        return None
    return G


def full_loop_plant(full: FullModel, u: str = "u", y: str = "y") -> control.StateSpace:
    """``T_yu`` of the full model (``u -> y``, all its coupling: in a feedforward geometry
    the small upstream one, so its margins are those of the true loop), as a numerically
    minimal realization (:func:`~mackopt.analysis.closedloop.minimal_model`)."""
    sys = full.system
    iu, iy = list(sys.input_labels).index(u), list(sys.output_labels).index(y)
    A, B, C, D = ss_matrices(sys)
    G = control.ss(A, B[:, [iu]], C[[iy], :], D[np.ix_([iy], [iu])], inputs=[u], outputs=[y])
    return minimal_model(G)


def lqg_baseline(plant: LFTPlant) -> control.StateSpace:
    """The LQG controller of a noise-amplifier plant: the full-order H2 optimum of the
    channels ``Zall`` (all performance sensors) and ``KS`` (unit control penalty, unit sensor
    noise), by :func:`mackopt.synthesis.baselines.lqg_from_channels` with cross terms."""
    from ..synthesis.baselines import lqg_from_channels

    missing = [c for c in ("Zall", "KS") if c not in plant.channels]
    if missing:
        raise ReportError(f"the LQG baseline needs a noise-amplifier plant (no channels {missing})")
    return lqg_from_channels(plant, ["Zall", "KS"], cross_terms=True)


def sensor_positions(romset: Any) -> tuple[dict[str, float] | None, str]:
    """Performance sensor -> position from a ROM set's meta (``ginzburg_landau.x_z`` or
    ``sensor_positions``, in the order of all the set's sensors), and the position unit."""
    if romset is None:
        return None, ""
    meta = romset.meta
    gl = meta.get("ginzburg_landau")
    if isinstance(gl, dict) and gl.get("x_z") is not None:
        xs, unit = gl["x_z"], "x (Ginzburg-Landau units)"
    elif meta.get("sensor_positions") is not None:
        xs, unit = meta["sensor_positions"], str(meta.get("position_unit", "x"))
    else:
        return None, ""
    if len(xs) != len(romset.sensors):
        return None, ""
    return dict(zip(romset.sensors, (float(v) for v in xs), strict=True)), unit


def h2_profile(
    full: FullModel, controllers: dict[str, control.StateSpace], x: Sequence[float]
) -> dict[str, list[float]]:
    """Local H2 norm of ``T_{z(x) w}`` along ``x`` on the full model: ``"open"`` (no control)
    and one entry per controller (``u = K y``), one Gramian per closed loop."""
    plant = noise_amplifier_model(full.along_x(x), full.setup)
    zero = control.ss([], [], [], np.zeros((plant.nu, plant.ny)))
    out = {"x": [float(v) for v in x]}
    for name, K in {"open": zero, **controllers}.items():
        out[name] = h2_norms_per_output(
            structural_minimal(plant.closed_loop_channel(K, "Zall"))
        ).tolist()
    return out


def table2_quantity(
    x: Sequence[float],
    h2_open: Sequence[float],
    h2_closed: Sequence[float] | None,
    ref_open: float,
    x_range: tuple[float, float] | None,
    reference: str = "z1",
) -> dict:
    """The paper's Table 2 quantity: ``max_{x1 <= x <= xS} ||T_{z(x) w}||_2 / ||T_{z1 w}||_2``,
    the local H2 norm along ``x`` (sensors and probes) over the sensors' span ``[x1, xS]``,
    normalized by the *uncontrolled* value at the first sensor ``z1``, without control
    (``open``) and with it (``closed``; NaN when ``h2_closed`` is None or NaN).

    ``x``: the positions of the values (NaN: unknown, left out unless ``x_range`` is None,
    when every value counts); ``x_range``: ``(x1, xS)``, both ends included (a relative
    margin of 1e-9). Returns ``reference``, ``x_range``, ``open``, ``closed``, their
    positions ``x_open``/``x_closed`` and ``points`` (how many values were in the span).
    """
    xv = np.asarray(x, dtype=float)
    ho = np.asarray(h2_open, dtype=float)
    hc = np.full_like(ho, np.nan) if h2_closed is None else np.asarray(h2_closed, dtype=float)
    if x_range is None:
        sel = np.ones(xv.size, dtype=bool)
    else:
        lo, hi = float(min(x_range)), float(max(x_range))
        tol = 1e-9 * max(1.0, abs(lo), abs(hi))
        sel = np.isfinite(xv) & (xv >= lo - tol) & (xv <= hi + tol)
    out: dict[str, Any] = {
        "reference": reference,
        "reference_open": float(ref_open),
        "x_range": None if x_range is None else [float(v) for v in x_range],
        "points": int(sel.sum()),
        "open": float("nan"),
        "x_open": float("nan"),
        "closed": float("nan"),
        "x_closed": float("nan"),
    }
    if not sel.any() or not (np.isfinite(ref_open) and ref_open > 0):
        return out
    for key, vals in (("open", ho), ("closed", hc)):
        v = np.where(sel, vals, np.nan)
        if np.all(np.isnan(v)):
            continue
        k = int(np.nanargmax(v))
        out[key], out[f"x_{key}"] = float(v[k] / ref_open), float(xv[k])
    return out


def _rom_closure_check(rom_loop: control.StateSpace, K, om: np.ndarray, end_gain: float):
    """The largest ROM loop gain ``|T_yu K|`` outside the data grid (above its last
    frequency, and below its first when that is not 0), and where: the Nyquist verdict on
    the data assumes it small there."""
    w = [np.geomspace(om[-1], om[-1] * 1e3, 400)[1:]]
    if om[0] > 0:
        w.append(np.geomspace(om[0] * 1e-3, om[0], 200)[:-1])
    w = np.sort(np.concatenate(w))
    L = controller_response(rom_loop, w)[:, 0, 0] * controller_response(K, w)[:, 0, 0]
    k = int(np.argmax(np.abs(L)))
    return float(np.abs(L[k])), float(w[k])


def frequency_data_evaluation(
    full: FullModel,
    K: control.StateSpace,
    sensors: Sequence[str],
    rom_loop: control.StateSpace | None = None,
    end_gain: float = 0.5,
    span_sensors: Sequence[str] | None = None,
) -> tuple[dict, Any]:
    """The closed loop ``u = K (y + n)`` (positive feedback) on a ``frequency-data`` full
    model, by :func:`mackopt.flow.evaluate.evaluate_responses` (algebra on the data, Nyquist
    stability), summarized like :meth:`ClosedLoopEvaluation.to_dict` for the report.

    ``sensors``: the problem's performance sensors (all in the data). Returns the summary
    (``method = "frequency-data"``; ``stable`` True/False/None = undetermined, ``verdict``,
    ``reasons``; per sensor ``h2_open``, ``h2_closed``, ``h2_ratio`` (local H2 by the
    trapezoid rule on the grid, band-limited to it); ``hinf_S``, ``hinf_KS``: the largest
    singular values on the grid (lower bounds of the norms) and their frequencies;
    ``modulus_margin_grid = 1/hinf_S``; ``table2`` (:func:`table2_quantity` over every
    output with a known position between the first and the last sensor); ``grid``; the
    Nyquist results ``stability`` (feedback) and ``true_loop`` (feedforward); ``messages``)
    and the :class:`~mackopt.flow.evaluate.FlowEvaluation`. An unstable loop has no
    closed-loop values (None in JSON); an undetermined one has them, ``meaningful`` False.
    Frequencies in rad per time unit of the ROM set.

    ``rom_loop``: the ROM's ``T_yu`` (feedback): the Nyquist verdict closes the curve outside
    the grid by the small-gain assumption ``||T_yu K|| < 1``; when the ROM's loop gain
    exceeds ``end_gain`` (the end-gain test of :func:`~mackopt.analysis.nyquist.nyquist_winding`)
    outside the grid, the assumption is contradicted and a "stable"/"unstable" verdict is
    turned into undetermined, with the reason.

    ``span_sensors``: the sensors whose span ``[x1, xS]`` and first sensor (the reference)
    define the Table 2 quantity (default ``sensors``; ``mackopt run`` passes all the ROM
    set's sensors, as the paper's Table 2 does for designs on a subset: the span z1..z6,
    normalized by z1). ``table2_used``: the largest local H2 norm over ``sensors`` over the
    same reference (the Table's "max over used z_i").
    """
    from ..flow.evaluate import evaluate_responses
    from ..flow.gas import FlowError

    try:
        ev = evaluate_responses(full.blocks, K, full.setup, plant_unstable=full.plant_unstable)
    except FlowError as exc:
        raise ReportError(f"full model {full.path}: {exc}") from None
    if rom_loop is not None and ev.stability is not None:
        g, w = _rom_closure_check(rom_loop, K, ev.omegas, end_gain)
        if g > end_gain:
            why = (
                f"the ROM's loop gain |T_yu K| reaches {g:.3g} at omega = {w:.4g}, outside the "
                f"data grid [{ev.omegas[0]:.4g}, {ev.omegas[-1]:.4g}]: the small-gain closure "
                "of the Nyquist curve is not credible (extend the grid)"
            )
            ev.stability.reasons.append(why)
            ev.messages.append(f"stability undetermined: {why}")
            if ev.stable is not None:
                ev.stable = None
                ev.stability.stable = None
                ev.stability.winding = None
                ev.stability.closed_loop_unstable = None
    span = [s for s in (span_sensors or sensors) if s in ev.names] or list(sensors)
    idx = {s: ev.names.index(s) for s in [*sensors, *span]}
    nan = float("nan")
    cl = ev.stable is not False
    xs = [float(ev.x[idx[s]]) for s in span]
    known = span and all(np.isfinite(xs))
    if known:
        order = np.argsort(xs, kind="stable")
        span, xs = [span[i] for i in order], [xs[i] for i in order]
    ref = span[0] if span else ev.names[0]
    ref_open = float(ev.h2_open[ev.names.index(ref)])
    if known:
        t2 = table2_quantity(ev.x, ev.h2_open, ev.h2_closed if cl else None, ref_open,
                             (xs[0], xs[-1]), ref)  # fmt: skip
    else:  # positions unknown: the sensors only
        k = [idx[s] for s in span]
        t2 = table2_quantity(np.full(len(k), nan), ev.h2_open[k],
                             ev.h2_closed[k] if cl else None, ref_open, None, ref)  # fmt: skip
    # N-factor saving ln(max|T_zw| / max|T^c_zw|) at the sensors and at the most downstream
    # output with a known position (the paper's figure 8 quantity at the end of the domain)
    dn = {s: (float(ev.n_factor_saving[idx[s]]) if cl else nan) for s in span}
    xfin = np.where(np.isfinite(ev.x), ev.x, -np.inf)
    iend = int(np.argmax(xfin)) if np.isfinite(xfin).any() else None
    dn_end = {
        "name": ev.names[iend] if iend is not None else None,
        "x": float(ev.x[iend]) if iend is not None else nan,
        "saving": float(ev.n_factor_saving[iend]) if iend is not None and cl else nan,
    }
    ku = [idx[s] for s in sensors]
    t2_used = table2_quantity(np.full(len(ku), nan), ev.h2_open[ku],
                              ev.h2_closed[ku] if cl else None, ref_open, None, ref)  # fmt: skip
    reasons = list(ev.stability.reasons) if ev.stability is not None else []
    d = {
        "method": "frequency-data",
        "setup": ev.setup,
        "measurement": ev.y,
        "stable": ev.stable,
        "verdict": ev.verdict(),
        "meaningful": ev.meaningful,
        "reasons": reasons,
        "max_real": None,
        "controller_stable": ev.controller_unstable == 0,
        "controller_unstable_poles": ev.controller_unstable,
        "max_real_controller": ev.controller_max_real,
        "sensors": list(sensors),
        "h2_open": {s: float(ev.h2_open[k]) for s, k in idx.items()},
        "h2_closed": {s: float(ev.h2_closed[k]) if cl else nan for s, k in idx.items()},
        "h2_ratio": {s: float(ev.h2_ratio[k]) if cl else nan for s, k in idx.items()},
        "hinf_S": ev.peak_S,
        "hinf_S_frequency": ev.peak_S_frequency,
        "hinf_KS": ev.peak_KS,
        "hinf_KS_frequency": ev.peak_KS_frequency,
        "hinf_on_grid": True,
        "modulus_margin_grid": 1.0 / ev.peak_S if cl and ev.peak_S > 0 else nan,
        "table2": t2,
        "table2_used": t2_used,
        "n_factor_saving": dn,
        "n_factor_saving_end": dn_end,
        "grid": {
            "n": int(ev.omegas.size),
            "omega_min": float(ev.omegas[0]),
            "omega_max": float(ev.omegas[-1]),
        },  # fmt: skip
        "stability": ev.stability.to_dict() if ev.stability is not None else None,
        "true_loop": ev.true_loop.to_dict() if ev.true_loop is not None else None,
        "messages": list(ev.messages),
    }
    return _jsonable(d), ev


def frequency_band_check(
    plant: LFTPlant, sensors: Sequence[str], omegas: np.ndarray, tol: float = 0.01
) -> list[str]:
    """Whether a data grid covers the ROM's band: for each performance sensor, the ROM's
    ``||T_{z w}||_2^2`` by the trapezoid rule on ``omegas`` against its Lyapunov value
    (a message when they differ by more than ``tol`` relative: the grid misses part of the
    band, or under-resolves it). Returns the messages (empty: covered). Frequencies in rad
    per time unit of the ROM set, which the data must share."""
    om = np.asarray(omegas, dtype=float)
    zero = control.ss([], [], [], np.zeros((plant.nu, plant.ny)))
    msgs = []
    for s in sensors:
        G = structural_minimal(plant.closed_loop_channel(zero, s))
        exact = h2_norm(G)
        if not (np.isfinite(exact) and exact > 0):
            continue
        quad = float(h2_from_frequency_response(om, controller_response(G, om))[0])
        frac = (quad / exact) ** 2
        if abs(frac - 1.0) > tol:
            why = "misses part of the ROM band" if frac < 1 else "under-resolves the ROM band"
            msgs.append(
                f"the data grid [{om[0]:.4g}, {om[-1]:.4g}] ({om.size} frequencies) holds "
                f"{100 * frac:.1f} % of the ROM's ||T_{s}w||_2^2 (Lyapunov {exact**2:.4g}): it "
                f"{why}; the full model's local H2 norms are band-limited to the grid"
            )
    return msgs


def _peak_outside(name: str, freq: float, om: np.ndarray) -> str | None:
    f = _num(freq)
    if not np.isfinite(f) or om[0] <= f <= om[-1]:
        return None
    return (
        f"the ROM's {name} peaks at omega = {f:.4g}, outside the data grid "
        f"[{om[0]:.4g}, {om[-1]:.4g}]: the full model's grid peak is a lower bound there"
    )


def _frd_profile(evs: dict[str, Any]) -> dict | None:
    """Local H2 along x on the probes (sorted by x) of frequency-data evaluations: ``x``,
    ``names``, ``open`` and one entry per controller (None for an unstable loop)."""
    ev = next(iter(evs.values()))
    sel = ev.is_probe & np.isfinite(ev.x)
    if not sel.any():
        return None
    k = np.flatnonzero(sel)[np.argsort(ev.x[sel])]
    out: dict[str, Any] = {
        "x": ev.x[k].tolist(),
        "names": [ev.names[i] for i in k],
        "open": ev.h2_open[k].tolist(),
    }
    for name, e in evs.items():
        out[name] = e.h2_closed[k].tolist() if e.stable is not False else None
        out[f"{name}_stable"] = e.stable
    return out


# ---------------------------------------------------------------------------- sensor noise
def _noise_from_flow(fe: Any, sensors: Sequence[str]) -> NoiseEvaluation:
    """A :class:`~mackopt.analysis.closedloop.NoiseEvaluation` from a
    :class:`mackopt.flow.evaluate.FlowEvaluation` computed with ``noise_rms`` (band r.m.s.
    by the trapezoid rule on the data grid, band-limited to it)."""
    idx = {s: fe.names.index(s) for s in sensors}
    om = fe.omegas
    return NoiseEvaluation(
        setup=fe.setup, band=fe.noise_band, noise_rms=fe.noise_rms, noise_psd=fe.noise_psd,
        stable=fe.stable, y_open_rms=fe.rms["y_from_w_open"], y_rms=fe.rms["y_from_w"],
        y_rms_noise=fe.rms["y_from_n"], u_rms=fe.rms["u_from_w"], u_rms_noise=fe.rms["u_from_n"],
        sensors=list(sensors), z_open_rms={s: float(fe.h2_open[k]) for s, k in idx.items()},
        z_rms={s: float(fe.h2_closed[k]) for s, k in idx.items()},
        z_rms_noise={s: float(fe.rms_z_noise[k]) for s, k in idx.items()},
        method=f"frequency data: trapezoid rule on the grid [{om[0]:.4g}, {om[-1]:.4g}] "
        f"({om.size} frequencies; band-limited to it)",
        psd={"omegas": om, **fe.psd}, messages=list(fe.messages),
    )  # fmt: skip


def sensor_noise_study(
    plant: LFTPlant,
    setup: str,
    controllers: dict[str, control.StateSpace],
    fraction: float | None,
    band: float | None = None,
    full: FullModel | None = None,
    sensors: Sequence[str] = (),
    positions: dict[str, float] | None = None,
    profile_x: Sequence[float] | None = None,
    stable_override: dict[str, bool | None] | None = None,
    options: Any = None,
    noise_rms: float | None = None,
) -> tuple[dict, dict]:
    """The noisy-estimation-sensor study of the paper (section "performance robustness",
    figure 11): white noise ``n`` on the measurement, ``y_m = y + n``, of r.m.s.
    ``sigma = fraction * rms(y_0)``, ``y_0`` the measurement without control and without
    noise for the disturbance ``w`` as unit white noise (two-sided PSD 1 per rad/s), both
    r.m.s. over the band ``|omega| <= band`` (rad per time unit). The noise is white in the
    band, two-sided PSD ``Phi_n = pi sigma^2 / band`` per rad/s
    (:func:`mackopt.flow.evaluate.noise_psd`); variances are ``(1/pi) int_0^band Phi``.

    ``rms(y_0)`` is the full model's when ``full`` is given (the true sensor), else the ROM's;
    the same ``sigma`` then acts on the ROM and on the full model, for every controller
    (``controllers``: label -> ``K``, ``u = K y_m``, positive feedback). ``band`` None: the
    frequency-data grid's last frequency, else the upper end of the report's frequency
    grid (:func:`_omega`). State spaces (ROM, Ginzburg-Landau): exact band integrals
    (:func:`~mackopt.analysis.closedloop.evaluate_sensor_noise`, frequency-limited
    Gramians; the full model through its numerically minimal realization); frequency data:
    :func:`mackopt.flow.evaluate.evaluate_responses` with ``noise_rms = sigma``, band-limited
    to the grid. ``profile_x``: positions of the along-x profile on a Ginzburg-Landau full
    model; frequency data use their probes; otherwise the sensors at ``positions``.
    ``stable_override``: label -> the report's verdict on frequency data (which may be
    undetermined where the data's own Nyquist count is not).

    ``noise_rms``: the noise r.m.s. itself instead of ``fraction`` (None); the fraction is
    then reported as ``noise_rms / rms(y_0)``.

    Returns the ``result.json`` part (``robustness.sensor_noise``) and the figure data
    (label -> the PSD-carrying evaluation; the profile)."""
    from ..flow.evaluate import evaluate_responses, noise_psd
    from ..flow.gas import FlowError

    if (fraction is None) == (noise_rms is None):
        raise ReportError("give the sensor-noise fraction or noise_rms (one of them)")
    f = float(fraction if fraction is not None else noise_rms)
    if not (np.isfinite(f) and f >= 0):
        what = "fraction" if fraction is not None else "noise_rms"
        raise ReportError(f"the sensor-noise {what} must be finite and >= 0, got {f}")
    if not controllers:
        raise ReportError("the sensor-noise study needs at least one controller")
    is_frd = full is not None and full.kind == "frequency-data"
    if band is not None:
        B, source = float(band), "[robustness].noise_band"
    elif is_frd:
        B, source = float(full.blocks.omegas[-1]), "the last frequency of the data grid"
    else:
        B, source = float(_omega(plant, options)[-1]), "the upper end of the report's grid"
    if not (np.isfinite(B) and B > 0):
        raise ReportError(f"the noise band must be finite and > 0, got {B}")
    K0 = next(iter(controllers.values()))
    y0_rom = evaluate_sensor_noise(plant, K0, 0.0, B, setup).y_open_rms
    full_ss = None
    y0_full = None
    if full is not None and full.system is not None:
        full_ss = minimal_model(full.system)
        y0_full = evaluate_sensor_noise(full_ss, K0, 0.0, B, full.setup).y_open_rms
    elif is_frd:
        try:
            ev0 = evaluate_responses(full.blocks, K0, full.setup, 0.0, B, full.plant_unstable)
        except FlowError as exc:
            raise ReportError(f"full model {full.path}: {exc}") from None
        y0_full = float(ev0.rms["y_from_w_open"])
    y0 = y0_full if y0_full is not None else y0_rom
    if noise_rms is not None:
        sigma = float(noise_rms)
        f = sigma / y0 if y0 > 0 else float("nan")
    else:
        sigma = f * y0
    notes = []
    if is_frd and B > full.blocks.omegas[-1] * (1 + 1e-12):
        notes.append(
            f"the noise band {B:.4g} exceeds the data grid (last frequency "
            f"{full.blocks.omegas[-1]:.4g}): on the full model the noise above the grid is not "
            "counted"
        )
    psd_grid = np.linspace(0.0, B, 401)
    parts: dict[str, dict] = {}
    figs: dict[str, Any] = {"psd": {}, "model": "full model" if full is not None else "ROM"}
    fes: dict[str, Any] = {}
    for label, K in controllers.items():
        rom = evaluate_sensor_noise(plant, K, sigma, B, setup,
                                    omegas=psd_grid if full is None else None)  # fmt: skip
        fe = None
        if full_ss is not None:
            fe = evaluate_sensor_noise(full_ss, K, sigma, B, full.setup, omegas=psd_grid)
        elif is_frd:
            try:
                flow = evaluate_responses(full.blocks, K, full.setup, sigma, B,
                                          full.plant_unstable)  # fmt: skip
            except FlowError as exc:
                raise ReportError(f"full model {full.path}: {exc}") from None
            if stable_override and label in stable_override:
                flow.stable = stable_override[label]
            fes[label] = flow
            fe = _noise_from_flow(flow, sensors)
        parts[label] = {"rom": rom.to_dict(), "full": fe.to_dict() if fe is not None else None}
        figs["psd"][label] = fe if fe is not None else rom
    # -- along x: local r.m.s. with and without noise
    prof: dict[str, Any] | None = None
    ref = sensors[0] if sensors else None
    if full_ss is not None and profile_x is not None and full.kind == "ginzburg-landau":
        along = minimal_model(full.along_x(profile_x))
        prof = {"model": "full model", "x": [float(v) for v in profile_x], "names": None}
        for label, K in controllers.items():
            e = evaluate_sensor_noise(along, K, sigma, B, full.setup)
            prof["names"] = list(e.sensors)
            prof["open"] = [e.z_open_rms[s] for s in e.sensors]
            prof[label] = [e.z_rms[s] for s in e.sensors]
            prof[f"{label}_noisy"] = [e.z_rms_noisy[s] for s in e.sensors]
        pts = [positions[s] for s in sensors] if positions and sensors else []
        full_parts = {k: v["full"] for k, v in parts.items()}
        sens_vals = {
            "open": [full_parts[next(iter(parts))]["z_open_rms"][s] for s in sensors],
            **{lab: [full_parts[lab]["z_rms"][s] for s in sensors] for lab in parts},
            **{f"{lab}_noisy": [full_parts[lab]["z_rms_noisy"][s] for s in sensors]
               for lab in parts},
        }  # fmt: skip
        prof["sensors"] = {"names": list(sensors), "x": pts, **sens_vals}
    elif is_frd:
        fe0 = next(iter(fes.values()))
        sel = fe0.is_probe & np.isfinite(fe0.x)
        k = np.flatnonzero(sel)[np.argsort(fe0.x[sel])] if sel.any() else np.flatnonzero(sel)
        kn = [i for i, s in enumerate(fe0.names) if not fe0.is_probe[i]]
        if k.size or kn:
            prof = {
                "model": "full model",
                "x": fe0.x[k].tolist(),
                "names": [fe0.names[i] for i in k],
                "open": fe0.h2_open[k].tolist(),
            }
            sx = [float(fe0.x[i]) for i in kn]
            prof["sensors"] = {"names": [fe0.names[i] for i in kn], "x": sx,
                               "open": fe0.h2_open[kn].tolist()}  # fmt: skip
            for label, fl in fes.items():
                cl = fl.stable is not False
                nom, noisy = fl.h2_closed, np.hypot(fl.h2_closed, fl.rms_z_noise)
                prof[label] = nom[k].tolist() if cl else None
                prof[f"{label}_noisy"] = noisy[k].tolist() if cl else None
                prof["sensors"][label] = nom[kn].tolist() if cl else None
                prof["sensors"][f"{label}_noisy"] = noisy[kn].tolist() if cl else None
    elif positions and sensors and all(s in positions for s in sensors):
        prof = {"model": "ROM", "x": [], "names": [], "open": []}
        r0 = parts[next(iter(parts))]["rom"]
        prof["sensors"] = {"names": list(sensors), "x": [positions[s] for s in sensors],
                           "open": [r0["z_open_rms"][s] for s in sensors]}  # fmt: skip
        for label, d in parts.items():
            prof[label] = []
            prof[f"{label}_noisy"] = []
            prof["sensors"][label] = [d["rom"]["z_rms"][s] for s in sensors]
            prof["sensors"][f"{label}_noisy"] = [d["rom"]["z_rms_noisy"][s] for s in sensors]
    # -- the Table 2 quantity with the r.m.s. values (nominal and noisy sensors)
    table2: dict[str, Any] = {}
    if prof is not None and ref is not None:
        sp = prof["sensors"]
        xs = [_num(v) for v in sp["x"]] if sp.get("x") else []
        span = (min(xs), max(xs)) if xs and all(np.isfinite(xs)) else None
        x_all = [*xs, *prof["x"]] if span else [float("nan")] * len(sp["open"])
        ref_open = (float(sp["open"][list(sp["names"]).index(ref)]) if ref in sp["names"]
                    else float("nan"))  # fmt: skip
        for label in parts:
            row = {}
            for key, name in ((label, "nominal"), (f"{label}_noisy", "noisy")):
                vals = sp.get(key)
                if vals is None:
                    row[name] = None
                    continue
                ho = [*sp["open"], *(prof["open"] if span else [])]
                hc = [*vals, *(prof[key] if span else [])]
                row[name] = table2_quantity(x_all, ho, hc, ref_open, span, ref)
            table2[label] = row
    doc = {
        "fraction": f,
        "given": "noise_rms" if noise_rms is not None else "fraction",
        "band": B,
        "band_source": source,
        "reference": "full model" if y0_full is not None else "ROM",
        "y_open_rms": y0,
        "y_open_rms_rom": y0_rom,
        "y_open_rms_full": y0_full,
        "noise_rms": sigma,
        "noise_psd": noise_psd(B, sigma, B)[0],
        "convention": (
            "y_m = y + n, u = K y_m; w unit white noise (two-sided PSD 1 per rad/s); n white, "
            "band-limited to |omega| <= band, two-sided PSD pi noise_rms^2/band per rad/s; "
            "noise_rms = fraction * y_open_rms (y without control, from w); every r.m.s. "
            "value is over the band: sqrt((1/pi) int_0^band PSD d omega); *_noisy = "
            "sqrt(from w^2 + from n^2)"
        ),
        "controllers": parts,
        "profile": prof,
        "table2": table2,
        "warnings": notes,
    }
    figs["profile"] = prof
    figs["reference"] = ref
    return _jsonable(doc), figs


# ---------------------------------------------------------------------------- figures
def _figure(nrows: int = 1, ncols: int = 1, size=(7.0, 4.5)):
    fig, axes = subplots(nrows, ncols, figsize=size, squeeze=False)
    return fig, list(axes.ravel())


def _omega(plant: LFTPlant, options: Any) -> np.ndarray:
    """Plot grid (rad/time unit): the solver's grid range, else two decades around the
    plant's pole magnitudes."""
    rng = getattr(options, "grid_range", None)
    if rng:
        lo, hi = float(rng[0]), float(rng[1])
    else:
        mags = np.abs(np.linalg.eigvals(plant.A)) if plant.nx else np.array([1.0])
        mags = mags[mags > 0] if np.any(mags > 0) else np.array([1.0])
        lo, hi = mags.min() / 10, mags.max() * 10
    return np.logspace(np.log10(lo), np.log10(hi), 500)


def _mag(sys: control.StateSpace, om: np.ndarray) -> np.ndarray:
    return np.abs(controller_response(sys, om)[:, 0, 0])


def _plot_bounds(
    path: Path, prob: Any, om: np.ndarray, loops: dict[str, tuple], data: dict | None = None
) -> bool:
    """|G| of every SISO H-infinity requirement's channel against bound / |W_L W_R|.

    ``loops``: label -> (plant, K, linestyle); ``data``: label -> (omegas, {channel:
    magnitude on omegas}, linestyle), curves from frequency data (channels ``S``, ``KS``).
    False when there is nothing to plot."""
    reqs = [r for r in prob.requirements if r.kind == "hinf"]
    reqs = [r for r in reqs if prob.channel_sizes(r) == (1, 1)]
    if not reqs:
        return False
    fig, axes = _figure(1, len(reqs), size=(5.0 * len(reqs), 4.2))
    for ax, r in zip(axes, reqs, strict=True):
        for label, (plant, K, style) in loops.items():
            if r.channel in plant.channels:
                G = structural_minimal(plant.closed_loop_channel(K, r.channel))
                ax.loglog(om, _mag(G, om), style, lw=1.2, label=label)
        for label, (w, curves, style) in (data or {}).items():
            if r.channel in curves:
                pos = np.asarray(w) > 0
                ax.loglog(np.asarray(w)[pos], np.asarray(curves[r.channel])[pos], style,
                          lw=1.2, label=label)  # fmt: skip
        w = np.ones_like(om)
        for side in ("left", "right"):
            resp = r.weight_response(om, side)
            if resp is not None:
                w = w * np.abs(resp[:, 0, 0])
        if r.bound is not None:
            ax.loglog(om, r.bound / w, "r--", lw=1.0, label=f"{_f(r.bound)}/|W|")
        ax.set_title(f"{r.name}: |{r.channel}|")
        ax.set_xlabel("omega [rad/time unit]")
        ax.grid(True, which="both", color="0.9", lw=0.5)
        ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return True


def _plot_h2(path: Path, sensors: list[str], doc: dict, positions: dict | None, unit: str):
    fig, (ax,) = _figure()
    rom = doc["rom"]
    lqg = (doc.get("lqg") or {}).get("rom")
    full = (doc.get("full_model") or {}).get("evaluation")
    prof = (doc.get("full_model") or {}).get("profile")
    if positions and all(s in positions for s in sensors):
        xs = [positions[s] for s in sensors]
        if prof:
            px = np.array([_num(v) for v in prof["x"]])
            for key, style, label in (("open", "k-", "full model, no control"),
                                      ("structured", "b-", "full model, K"),
                                      ("lqg", "g:", "full model, LQG")):  # fmt: skip
                if prof.get(key) is not None:
                    ax.plot(px, [_num(v) for v in prof[key]], style, lw=1.2, label=label)
        mk = "o" if len(xs) == 1 else "o--"
        ax.plot(xs, [_num(rom["h2_open"][s]) for s in sensors], "k" + mk, ms=5, mfc="none",
                label="ROM, no control")  # fmt: skip
        ax.plot(xs, [_num(rom["h2_closed"][s]) for s in sensors], "b" + mk, ms=5, mfc="none",
                label="ROM, K")  # fmt: skip
        if lqg:
            ax.plot(xs, [_num(lqg["h2_closed"][s]) for s in sensors], "g" + mk, ms=4,
                    mfc="none", label="ROM, LQG")  # fmt: skip
        ax.set_xlabel(f"sensor position {unit}".strip())
    else:
        idx = np.arange(len(sensors))
        bars = [("no control", rom["h2_open"], "0.5"), ("K", rom["h2_closed"], "tab:blue")]
        if lqg:
            bars.append(("LQG", lqg["h2_closed"], "tab:green"))
        if full:
            bars.append(("K, full model", full["h2_closed"], "tab:cyan"))
        width = 0.8 / len(bars)
        for i, (label, vals, col) in enumerate(bars):
            ax.bar(idx + i * width, [_num(vals[s]) for s in sensors], width, color=col,
                   label=label)  # fmt: skip
        ax.set_xticks(idx + 0.4 - width / 2, sensors)
    ax.set_ylabel("H2 norm of T_zw")
    ax.set_title("H2 norm per performance sensor, with and without control")
    ax.grid(True, color="0.9", lw=0.5)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


_NOISE_STYLE = {"structured": ("b", "K"), "lqg": ("g", "LQG")}


def _plot_noise_psd(path: Path, figs: dict, doc: dict) -> None:
    """PSDs of the measurement ``y_m`` and of ``u`` with nominal and noisy sensors (the
    paper's figure 11(b, c)): two-sided, per rad/s, on ``omega >= 0``."""
    fig, (a1, a2) = _figure(2, 1, size=(7.0, 6.5))
    first = True
    for i, (label, ev) in enumerate(figs["psd"].items()):
        col, name = _NOISE_STYLE.get(label, (f"C{i}", label))
        p = ev.psd
        om = np.asarray(p["omegas"])
        if first:
            a1.semilogy(om, p["y_from_w_open"], "k-", lw=1.0, label="y without control")
            if ev.noise_psd > 0:
                a1.axhline(ev.noise_psd, color="0.5", ls=":", lw=1.0,
                           label=f"noise PSD (r.m.s. {ev.noise_rms:.3g})")  # fmt: skip
            first = False
        if ev.stable is False:
            continue
        a1.semilogy(om, p["y_from_w"], col + "-", lw=1.2, label=f"{name}, nominal sensor")
        a1.semilogy(om, p["y"], col + "--", lw=1.2, label=f"{name}, noisy sensor")
        a2.semilogy(om, p["u_from_w"], col + "-", lw=1.2, label=f"{name}, nominal sensor")
        a2.semilogy(om, p["u"], col + "--", lw=1.2, label=f"{name}, noisy sensor")
    a1.set_ylabel("PSD of y_m")
    a2.set_ylabel("PSD of u")
    a2.set_xlabel("omega [rad/time unit]")
    a1.set_title(
        f"{figs['model']}: noise {_f(doc['fraction'])} x r.m.s. of y without control, band "
        f"[0, {_f(doc['band'])}] (two-sided PSD per rad/s)", fontsize=9,
    )  # fmt: skip
    for a in (a1, a2):
        a.grid(True, which="both", color="0.9", lw=0.5)
        a.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def _plot_noise_profile(path: Path, figs: dict, unit: str) -> bool:
    """Local r.m.s. of the performance outputs along x with nominal and noisy sensors,
    normalized by the uncontrolled value at the first sensor (the paper's figure 11(d)
    analogue, wall-pressure r.m.s. instead of max_y u'_rms). False when nothing to plot."""
    prof, ref = figs.get("profile"), figs.get("reference")
    if not prof or ref is None:
        return False
    sp = prof["sensors"]
    if ref not in sp["names"]:
        return False
    r0 = _num(sp["open"][sp["names"].index(ref)])
    if not (np.isfinite(r0) and r0 > 0):
        return False
    has_sx = bool(sp.get("x")) and all(np.isfinite([_num(v) for v in sp["x"]]))
    sx = np.array([_num(v) for v in sp["x"]]) if has_sx else np.arange(len(sp["names"]), float)
    px = np.array([_num(v) for v in prof["x"]])
    fig, (ax,) = _figure()
    keys = [("open", "k", "without control")]
    for label in figs["psd"]:
        col, name = _NOISE_STYLE.get(label, ("C5", label))
        keys += [(label, col, f"{name}, nominal sensor"), (f"{label}_noisy", col, f"{name}, noisy")]
    for key, col, lab in keys:
        ls = "--" if key.endswith("_noisy") else "-"
        if px.size and prof.get(key) is not None:
            ax.plot(px, np.array([_num(v) for v in prof[key]]) / r0, col + ls, lw=1.2, label=lab)
            lab = None
        if sp.get(key) is not None:
            ax.plot(sx, np.array([_num(v) for v in sp[key]]) / r0, col + "o", ms=5,
                    mfc="none" if key.endswith("_noisy") else col, label=lab)  # fmt: skip
    ax.set_yscale("log")
    ax.set_xlabel((unit or "x") if has_sx else "sensor index")
    ax.set_ylabel(f"local r.m.s. / uncontrolled r.m.s. at {ref}")
    ax.set_title(f"{prof['model']}: local r.m.s. along x, nominal and noisy sensor", fontsize=9)
    ax.grid(True, which="both", color="0.9", lw=0.5)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return True


def _plot_bode(path: Path, om: np.ndarray, controllers: dict[str, control.StateSpace]) -> None:
    fig, (a1, a2) = _figure(2, 1, size=(7.0, 5.5))
    for (label, K), style in zip(controllers.items(), ("b-", "g:"), strict=False):
        resp = controller_response(K, om)[:, 0, 0]
        a1.loglog(om, np.abs(resp), style, lw=1.2, label=label)
        a2.semilogx(om, np.degrees(np.unwrap(np.angle(resp))), style, lw=1.2, label=label)
    a1.set_ylabel("|K|")
    a2.set_ylabel("phase K [deg]")
    a2.set_xlabel("omega [rad/time unit]")
    a1.set_title("Bode plot of the controller (u = K y)")
    for a in (a1, a2):
        a.grid(True, which="both", color="0.9", lw=0.5)
        a.legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


# ---------------------------------------------------------------------------- report
def _requirements(prob: Any, K: control.StateSpace, rec: dict) -> list[dict]:
    """The requirements with their exact values (the record's verification, else verify)."""
    v = rec.get("verification") or {}
    norms = v.get("norms") or {}
    sat = v.get("satisfied") or {}
    if not norms:  # a record without its verification: verify again
        ver = verify(prob, K)
        norms, sat = ver.norms, ver.satisfied
    out = []
    for r in prob.requirements:
        out.append(
            {
                "name": r.name,
                "kind": r.kind,
                "channel": r.channel,
                "role": r.role,
                "bound": r.bound,
                "weight": r.weight,
                "value": _num(norms.get(r.name)),
                "satisfied": sat.get(r.name),
            }
        )
    return out


def _table2_row(label: str, doc_part: dict, sensors: list[str], setup: str) -> dict:
    rom = doc_part.get("rom") or {}
    full = doc_part.get("full") or {}
    m = doc_part.get("margins") or {}
    return {
        "design": label,
        "setup": setup,
        "controller": doc_part.get("controller_label"),
        "objective": doc_part.get("objective"),
        "h2_ratio_rom": {s: (rom.get("h2_ratio") or {}).get(s) for s in sensors},
        "h2_ratio_full": {s: (full.get("h2_ratio") or {}).get(s) for s in sensors}
        if full
        else None,
        "hinf_S": rom.get("hinf_S"),
        "hinf_KS": rom.get("hinf_KS"),
        "hinf_S_full": full.get("hinf_S") if full else None,
        "hinf_KS_full": full.get("hinf_KS") if full else None,
        "modulus_margin": m.get("modulus_margin"),
        "gain_margin_db": m.get("gain_margin_db"),
        "phase_margin": m.get("phase_margin"),
        "delay_margin": m.get("delay_margin"),
        "table2_rom": (doc_part.get("table2_rom") or {}).get("closed"),
        "table2_full": (full.get("table2") or {}).get("closed") if full else None,
        "table2_full_reference": (full.get("table2") or {}).get("reference") if full else None,
        "table2_full_used": (full.get("table2_used") or {}).get("closed") if full else None,
        "loop_full": _loop_verdict(full) if full else None,
    }


def _loop_verdict(ev: dict) -> str:
    """stable / UNSTABLE / undetermined of a full-model evaluation (either kind)."""
    if ev.get("stable") is None:
        return "undetermined"
    return "stable" if ev["stable"] else "UNSTABLE"


def _table2_md(rows: list[dict], sensors: list[str]) -> str:
    has_full = any(r.get("h2_ratio_full") for r in rows)

    def pair(a: Any, b: Any) -> str:
        return f"{_f(a)} / {_f(b)}" if has_full else _f(a)

    tag = " (ROM / full)" if has_full else " (ROM)"
    head = ["design", "set-up", "controller", "objective"]
    head += [f"H2 ratio {s}{tag}" for s in sensors]
    ref = sensors[0] if sensors else "z1"
    head += [f"max_x H2(x)/H2₀({ref}){tag}"]
    head += [f"‖S‖∞{tag}", f"‖KS‖∞{tag}", "modulus margin", "GM [dB]", "PM [deg]"]
    if has_full:
        head += ["loop (full)"]
    refs = {r.get("table2_full_reference") for r in rows} - {None}
    paper = has_full and bool(refs) and refs != {ref}  # the Table 2 span differs
    if paper:
        head += [f"Table 2 (full, / H2₀({sorted(refs)[0]})): used z / span"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        full = r.get("h2_ratio_full") or {}
        cells = [r["design"], r["setup"], str(r["controller"]), _f(r["objective"], 5)]
        cells += [pair(r["h2_ratio_rom"][s], full.get(s)) for s in sensors]
        cells += [pair(r.get("table2_rom"), None if paper else r.get("table2_full"))]
        cells += [
            pair(r["hinf_S"], r["hinf_S_full"]),
            pair(r["hinf_KS"], r["hinf_KS_full"]),
            _f(r["modulus_margin"]),
            _f(r["gain_margin_db"]),
            _f(r["phase_margin"]),
        ]
        if has_full:
            cells += [r.get("loop_full") or "-"]
        if paper:
            cells += [f"{_f(r.get('table2_full_used'))} / {_f(r.get('table2_full'))}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _matrix_md(K: dict) -> str:
    lines = ["```text"]
    with np.printoptions(precision=6, linewidth=100, suppress=False):
        for key in ("A", "B", "C", "D"):
            lines.append(f"{key} = " + np.array2string(np.array(K[key]), prefix=f"{key} = "))
    return "\n".join(lines + ["```"])


def _rom_table2(ev: Any, sensors: list[str], positions: dict | None) -> dict:
    """:func:`table2_quantity` of a ROM evaluation (its sensors only)."""
    known = bool(positions) and all(s in positions for s in sensors)
    xs = [positions[s] for s in sensors] if known else None
    closed = [ev.h2_closed[s] for s in sensors] if ev.stable else None
    return table2_quantity(
        xs if xs else [float("nan")] * len(sensors), [ev.h2_open[s] for s in sensors], closed,
        ev.h2_open[sensors[0]], (xs[0], xs[-1]) if xs else None, sensors[0],
    )  # fmt: skip


def _gl_table2(ev: dict, prof: dict, key: str, sensors: list[str], xs: list[float]) -> dict:
    """:func:`table2_quantity` of a state-space full model: its sensors and the profile's
    points along x."""
    x = [*xs, *prof["x"]]
    ho = [_num(ev["h2_open"][s]) for s in sensors] + list(prof["open"])
    hc = [_num(ev["h2_closed"][s]) for s in sensors] + list(prof[key])
    return table2_quantity(x, ho, hc, _num(ev["h2_open"][sensors[0]]), (xs[0], xs[-1]), sensors[0])


def _frequency_data_full(
    fm: FullModel, K, K_lqg, sensors: list[str], structured: dict, lqg_doc: dict | None,
    fevs: dict, rom_loop: control.StateSpace | None, span: list[str] | None = None,
) -> dict:  # fmt: skip
    """The ``full_model`` part of result.json for frequency data; fills ``structured["full"]``,
    ``lqg_doc["full"]`` and ``fevs`` (label -> FlowEvaluation, for the figures). ``span``:
    the sensors of the Table 2 span (all the ROM set's; default the problem's)."""
    ev_d, fev = frequency_data_evaluation(fm, K, sensors, rom_loop, span_sensors=span)
    structured["full"] = ev_d
    fevs["K"] = fev
    if K_lqg is not None and lqg_doc is not None:
        lq_d, lq_ev = frequency_data_evaluation(fm, K_lqg, sensors, rom_loop, span_sensors=span)
        lqg_doc["full"] = lq_d
        lqg_doc["margins_full"] = None
        fevs["LQG"] = lq_ev
    fb = fm.blocks
    prof = _frd_profile({"structured": fev, **({"lqg": fevs["LQG"]} if "LQG" in fevs else {})})
    return {
        "kind": fm.kind,
        "setup": fm.setup,
        "path": str(fm.path),
        "states": None,
        "config": None,
        "case": fb.case,
        "flow_profile": fb.profile,
        "measurement": fb.y,
        "outputs": list(fb.names),
        "grid": ev_d["grid"],
        "plant_unstable": fm.plant_unstable,
        "positions": fm.positions,
        "evaluation": ev_d,
        "margins": None,
        "profile": prof,
    }


def write_report(
    pf: Any,
    batch: Any,
    out_dir: str | Path,
    lqg: bool = True,
    full_model: bool = True,
    log: Callable[[str], None] | None = None,
) -> dict:
    """Evaluate the best controller of ``batch`` and write the report (module docstring).

    ``pf``: a :class:`mackopt.problems.ProblemFile` (its ``romset`` and ``full_model`` are
    used when present); ``batch``: the :class:`BatchResult` of its batch; ``lqg``: compute
    the LQG baseline (:func:`lqg_baseline`) of a noise-amplifier plant; ``full_model``:
    evaluate on ``pf.full_model`` when the file names one (a state space, or frequency data:
    :func:`frequency_data_evaluation`, with :func:`frequency_band_check` of the data grid
    against the ROM). Returns the ``result.json`` document; its ``warnings`` (strings that
    name the problem file and the data file) are also in ``report.md``. Raises
    :class:`ReportError` when the batch produced no controller.
    """
    t0 = time.perf_counter()
    say = log or (lambda _line: None)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    prob = pf.problem
    rec = batch.best_verified or batch.best_unverified
    if rec is None or not rec.get("controller"):
        raise ReportError("the batch produced no controller: nothing to report")
    K = controller_from_record(rec)
    romset = getattr(pf, "romset", None)
    setup = romset.setup if romset is not None else "feedback"
    plant = prob.plant
    noise_amp = all(c in plant.channels for c in ("S", "KS"))
    sensors = [c for c in plant.channels if c not in ("P", "Zall", "S", "KS")]
    sensors = [s for s in sensors if len(plant.channels[s].z_idx) == 1] if noise_amp else []
    positions, unit = sensor_positions(romset)
    st = prob.structure
    timings: dict[str, float] = {"batch_s": float(batch.summary.get("wall_time_s", 0.0))}

    # -- ROM: requirements, per-sensor H2, margins
    t = time.perf_counter()
    reqs = _requirements(prob, K, rec)
    rom_ev = evaluate_controller(plant, K, setup) if noise_amp else None
    G = loop_plant(plant) if setup == "feedback" else None
    margins = loop_margins(G, K) if G is not None else None
    timings["rom_evaluation_s"] = time.perf_counter() - t
    structured = {
        "controller_label": f"{st.kind} order {st.order}",
        "objective": _num(rec.get("objective")),
        "rom": rom_ev.to_dict() if rom_ev else None,
        "margins": _margins_json(margins),
    }
    if rom_ev is not None and sensors:
        structured["table2_rom"] = _rom_table2(rom_ev, sensors, positions)

    # -- LQG baseline on the same plant
    lqg_doc = None
    K_lqg = None
    if lqg and noise_amp:
        t = time.perf_counter()
        say("LQG baseline (full-order H2 optimum of Zall and KS) on the ROM plant ...")
        K_lqg = lqg_baseline(plant)
        v = verify(prob, K_lqg)
        lqg_ev = evaluate_controller(plant, K_lqg, setup)
        m_lqg = loop_margins(G, K_lqg) if G is not None else None
        lqg_doc = {
            "controller_label": f"LQG order {K_lqg.nstates}",
            "order": int(K_lqg.nstates),
            "objective": v.objective,
            "norms": v.norms,
            "satisfied": v.satisfied,
            "meets_requirements": v.verified,
            "rom": lqg_ev.to_dict(),
            "margins": _margins_json(m_lqg),
            "controller": _ss_dict(K_lqg),
        }
        if sensors:
            lqg_doc["table2_rom"] = _rom_table2(lqg_ev, sensors, positions)
        timings["lqg_s"] = time.perf_counter() - t

    # -- full model
    full_doc = None
    fm = None
    G_full = None
    fevs: dict[str, Any] = {}  # frequency data: label -> FlowEvaluation
    warnings: list[str] = []
    spec = getattr(pf, "full_model", None)
    if full_model and spec is not None and noise_amp:
        t = time.perf_counter()
        say(f"evaluating on the full model ({spec.kind}, {spec.setup}) ...")
        fm = load_full_model(spec)
        if fm.kind == "frequency-data":
            span = list(pf.romset.sensors) if getattr(pf, "romset", None) is not None else None
            full_doc = _frequency_data_full(fm, K, K_lqg, sensors, structured, lqg_doc, fevs, G,
                                            span)  # fmt: skip
            om_d = fm.blocks.omegas
            where = f"{pf.path}: [full_model].path {fm.path}"
            warnings += [f"{where}: {m}" for m in frequency_band_check(plant, sensors, om_d)]
            for name, key in (("||S||inf", "hinf_S_frequency"), ("||KS||inf", "hinf_KS_frequency")):
                msg = _peak_outside(name, (structured["rom"] or {}).get(key), om_d)
                if msg and not (name == "||S||inf" and setup == "feedforward"):
                    warnings.append(f"{where}: {msg}")
            ev_d = full_doc["evaluation"]
            if ev_d["stable"] is not True:
                warnings.append(
                    f"{where}: the structured controller's loop on the full model is "
                    f"{_loop_verdict(ev_d)}" + (f" ({'; '.join(ev_d['reasons'])})"
                                            if ev_d["reasons"] else "")
                )  # fmt: skip
            full_doc["warnings"] = list(warnings)
        else:
            ev = evaluate_controller(fm.system, K, fm.setup)
            structured["full"] = ev.to_dict()
            full_doc = {
                "kind": fm.kind,
                "setup": fm.setup,
                "states": int(fm.system.nstates),
                "config": _jsonable(dataclasses.asdict(fm.config))
                if fm.config is not None
                else None,
                "positions": fm.positions,
                "evaluation": structured["full"],  # the same dict (gets the table2 below)
            }
            ctrl = {"structured": K}
            G_full = full_loop_plant(fm)
            m_full = loop_margins(G_full, K)
            full_doc["margins"] = _margins_json(m_full)
            if K_lqg is not None:
                lqg_doc["full"] = evaluate_controller(fm.system, K_lqg, fm.setup).to_dict()
                lqg_doc["margins_full"] = _margins_json(loop_margins(G_full, K_lqg))
                ctrl["lqg"] = K_lqg
            if fm.kind == "ginzburg-landau" and ev.stable:
                cfg = fm.config
                x = np.linspace(cfg.x_w - 4.0, max(cfg.z_positions) + 12.0, 49)
                full_doc["profile"] = h2_profile(fm, ctrl, x)
                xs = [positions[s] for s in sensors] if positions else None
                for part, key in ((structured, "structured"), (lqg_doc, "lqg")):
                    if part is not None and key in full_doc["profile"] and xs:
                        part["full"]["table2"] = _gl_table2(
                            part["full"], full_doc["profile"], key, sensors, xs
                        )
        timings["full_model_s"] = time.perf_counter() - t

    # -- noisy estimation sensor (the paper's performance-robustness study)
    noise_doc, noise_figs = None, None
    rob = getattr(pf, "robustness", None)
    if rob is not None and (rob.sensor_noise, rob.noise_rms) != (None, None) and noise_amp:
        t = time.perf_counter()
        if rob.sensor_noise is not None:
            say(f"sensor noise: {rob.sensor_noise:g} x the uncontrolled r.m.s. of y ...")
        else:
            say(f"sensor noise: r.m.s. {rob.noise_rms:g} ...")
        ctrls = {"structured": K, **({"lqg": K_lqg} if K_lqg is not None else {})}
        prof_x = None
        if fm is not None and fm.kind == "ginzburg-landau" and (full_doc or {}).get("profile"):
            prof_x = full_doc["profile"]["x"]
        override = {lab: fevs[k].stable for lab, k in (("structured", "K"), ("lqg", "LQG"))
                    if k in fevs}  # fmt: skip
        noise_doc, noise_figs = sensor_noise_study(
            plant, setup, ctrls, rob.sensor_noise, rob.noise_band, fm, sensors,
            positions or (fm.positions if fm is not None else None), prof_x, override,
            prob.options, noise_rms=rob.noise_rms,
        )  # fmt: skip
        warnings += [f"{pf.path}: [robustness]: {m}" for m in noise_doc["warnings"]]
        timings["sensor_noise_s"] = time.perf_counter() - t

    # -- off-design full models (the paper's figures 10 and 12)
    off_doc, off_figs = None, None
    if rob is not None and rob.off_design and noise_amp:
        if not fevs:
            warnings.append(
                f"{pf.path}: [robustness].off_design: needs the nominal [full_model] as "
                "frequency data (the reference level and margins); not evaluated"
            )
        else:
            from .offdesign import off_design_study

            t = time.perf_counter()
            say(f"off design: {', '.join(rob.off_design)} ...")
            ctrls = {"K": K, **({"LQG": K_lqg} if "LQG" in fevs else {})}
            span = list(romset.sensors) if romset is not None else None
            off_doc, off_figs = off_design_study(rob.off_design, ctrls, sensors, span, fevs, G)
            for c in off_doc["conditions"]:
                ev_k = c["controllers"]["K"]
                if ev_k["stable"] is not True:
                    warnings.append(
                        f"{pf.path}: [robustness].off_design {c['name']!r} ({c['path']}): the "
                        f"structured controller's loop is {ev_k['verdict']}"
                    )
            timings["off_design_s"] = time.perf_counter() - t

    # -- document
    rob_doc = {
        **({"sensor_noise": noise_doc} if noise_doc is not None else {}),
        **({"off_design": off_doc} if off_doc is not None else {}),
    }
    doc: dict[str, Any] = {
        "format": RESULT_FORMAT,
        "problem": prob.name,
        "problem_file": str(pf.path),
        "description": getattr(pf, "description", ""),
        "problem_fingerprint": problem_fingerprint(prob),
        "batch_fingerprint": batch.summary.get("fingerprint"),
        "setup": setup,
        "family": {
            "sensors": sensors,
            "positions": [positions[s] for s in sensors] if positions else None,
            "time_unit": romset.time_unit if romset is not None else None,
            "set_sensors": list(romset.sensors) if romset is not None else None,
            "set_positions": (
                [positions[s] for s in romset.sensors]
                if positions and romset is not None and all(s in positions for s in romset.sensors)
                else None
            ),
        },
        "structure": {
            "kind": st.kind,
            "order": st.order,
            "strictly_proper": st.strictly_proper,
            "stable": prob.controller_stable,
        },
        "start": rec.get("start"),
        "objective": structured["objective"],
        "verified": bool(rec.get("verified")),
        "verification": rec.get("verification"),
        "requirements": reqs,
        "rom": structured["rom"],
        "table2_rom": structured.get("table2_rom"),
        "margins": structured["margins"],
        "controller": _ss_dict(K),
        "lqg": lqg_doc,
        "full_model": full_doc,
        **({"robustness": rob_doc} if rob_doc else {}),
        "warnings": warnings,
        "batch": {
            k: batch.summary.get(k)
            for k in (
                "starts",
                "succeeded",
                "verified",
                "errors",
                "resumed",
                "wall_time_s",
                "backend",
                "jobs",
                "seed",
                "out_dir",
            )
        },  # fmt: skip
        "timings": timings,
        "figures": [],
    }

    # -- figures
    t = time.perf_counter()
    say("writing figures ...")
    om = _omega(plant, prob.options)
    loops: dict[str, tuple] = {"K (ROM)": (plant, K, "b-")}
    if K_lqg is not None:
        loops["LQG (ROM)"] = (plant, K_lqg, "g:")
    data_curves: dict[str, tuple] = {}
    if full_doc is not None and fm.system is not None:
        loops["K (full model)"] = (noise_amplifier_model(fm.system, fm.setup), K, "c--")
    for (label, fev), style in zip(fevs.items(), ("c--", "m-."), strict=False):
        if fev.stable is not False:  # no closed-loop curves of an unstable loop
            sv = {c: np.linalg.svd(M, compute_uv=False)[:, 0] for c, M in
                  (("S", fev.S), ("KS", fev.KS))}  # fmt: skip
            tag = "" if fev.meaningful else f", {fev.verdict()}"
            data_curves[f"{label} (full model, data{tag})"] = (fev.omegas, sv, style)
    if _plot_bounds(out / "sensitivity.png", prob, om, loops, data_curves):
        doc["figures"].append("sensitivity.png")
    fev = fevs.get("K")
    if G is not None or G_full is not None:  # feedforward: the full model's true loop
        plot_nyquist(G if G is not None else G_full, K, out / "nyquist.png", annotate=True)
        doc["figures"].append("nyquist.png")
    elif fev is not None and fev.true_loop is not None:  # feedforward on data: the true loop
        plot_nyquist_data(fev.true_loop, out / "nyquist.png",
                          f"true loop through {fev.y} (full model, data): "
                          f"{fev.true_loop.verdict()}")  # fmt: skip
        doc["figures"].append("nyquist.png")
    if fev is not None and fev.stability is not None:
        title = f"det(I - T_yu K) on the full model's data: {fev.stability.verdict()}"
        plot_nyquist_data(fev.stability, out / "nyquist_full.png", title)
        doc["figures"].append("nyquist_full.png")
    if rom_ev is not None:
        pos_plot = positions or (fm.positions if fm is not None else None)
        _plot_h2(out / "h2.png", sensors, _jsonable(doc), pos_plot, unit)
        doc["figures"].append("h2.png")
    if fev is not None:
        from ..flow.evaluate import plot_h2_along_x

        plot_h2_along_x(fevs, out / "h2_along_x.png", unit or "x",
                        sensors[0] if sensors else "z1")  # fmt: skip
        doc["figures"].append("h2_along_x.png")
    if noise_figs is not None:
        _plot_noise_psd(out / "noise_psd.png", noise_figs, noise_doc)
        doc["figures"].append("noise_psd.png")
        if _plot_noise_profile(out / "noise_along_x.png", noise_figs, unit or "x"):
            doc["figures"].append("noise_along_x.png")
    if off_figs is not None:
        from .offdesign import plot_off_design, plot_off_design_nyquist

        plot_off_design(off_figs, off_doc["reference_open"], out / "h2_off_design.png",
                        unit or "x")  # fmt: skip
        doc["figures"].append("h2_off_design.png")
        if plot_off_design_nyquist(off_figs, "K", out / "nyquist_off_design.png"):
            doc["figures"].append("nyquist_off_design.png")
    bode = {"K": K, **({"LQG": K_lqg} if K_lqg is not None else {})}
    _plot_bode(out / "controller_bode.png", om, bode)
    doc["figures"].append("controller_bode.png")
    timings["figures_s"] = time.perf_counter() - t
    timings["report_s"] = time.perf_counter() - t0

    doc = _jsonable(doc)
    write_json_atomic(out / "result.json", doc)
    (out / "report.md").write_text(_report_md(doc, pf, structured, lqg_doc, sensors, unit))
    say(f"wrote {out / 'report.md'} and {out / 'result.json'}")
    return doc


def _frequency_data_md(fm: dict, lqg_doc: dict | None, sensors: list[str]) -> list[str]:
    """The report section of a frequency-data full model: verdict, peaks, local H2."""
    e = fm["evaluation"]
    g = fm["grid"]
    parts = [("structured", e)] + ([("LQG", lqg_doc["full"])] if lqg_doc and lqg_doc.get("full")
                                   else [])  # fmt: skip
    lines = [
        "## Full model from frequency data",
        "",
        f"`{fm['path']}` (case {fm['case'] or '-'}, profile {fm['flow_profile'] or '-'}): "
        f"{g['n']} frequencies in [{_f(g['omega_min'])}, {_f(g['omega_max'])}] rad/time unit, "
        f"set-up {fm['setup']} (y = {fm['measurement']}). The closed loop is computed by "
        "algebra on the data (T^c = T_zw + T_zu K S T_yw, "
        + (
            "S = (I - T_yu K)^-1); stability by the generalized Nyquist criterion on "
            f"det(I - T_yu K) (plant with {fm['plant_unstable']} unstable poles)"
            if fm["setup"] == "feedback"
            else "S = I: y is blind to u in the design); with a stable plant the loop is "
            "stable iff K is, and the true loop through the measured T_yu is checked by "
            "the Nyquist criterion"
        )
        + "; norms on the grid only (peaks: lower bounds; local H2: band-limited).",
        "",
        "| controller | loop | ‖S‖ grid peak (at ω) | ‖KS‖ grid peak (at ω) | "
        + " | ".join(f"H2 {s}: open / K (ratio)" for s in sensors)
        + " | max_x H2(x)/H2₀ open / K |",
        "|" + "|".join("---" for _ in range(5 + len(sensors))) + "|",
    ]
    for name, d in parts:
        t2 = d.get("table2") or {}
        cells = [name, d["verdict"] + ("" if d["meaningful"] or d["stable"] is False
                                       else " (values valid only if stable)"),  # fmt: skip
                 f"{_f(d['hinf_S'])} ({_f(d['hinf_S_frequency'])})",
                 f"{_f(d['hinf_KS'])} ({_f(d['hinf_KS_frequency'])})"]  # fmt: skip
        cells += [
            f"{_f(d['h2_open'][s])} / {_f(d['h2_closed'][s])} ({_f(d['h2_ratio'][s])})"
            for s in sensors
        ]
        cells += [f"{_f(t2.get('open'))} / {_f(t2.get('closed'))}"]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    for name, d in parts:
        end = d.get("n_factor_saving_end") or {}
        if end.get("name") is not None:
            per = ", ".join(f"{k} {_f(v)}" for k, v in (d.get("n_factor_saving") or {}).items())
            lines.append(
                f"* {name}: N-factor saving ln(max|T_zw| / max|T^c_zw|) = {_f(end['saving'])} "
                f"at {end['name']} (x = {_f(end['x'])}, the most downstream point)"
                + (f"; at the sensors: {per}" if per else "")
            )
    lines.append("")
    for name, d in parts:
        nyq = d.get("stability") or d.get("true_loop")
        if nyq is not None:
            what = "Nyquist" if d.get("stability") else "true loop (Nyquist)"
            lines.append(
                f"* {name}: {what} {nyq['verdict']}"
                + (f", N = {nyq['winding']}, Z = {nyq['closed_loop_unstable']}"
                   if nyq.get("winding") is not None else "")
                + (f"; undetermined because: {'; '.join(nyq['reasons'])}" if nyq["reasons"]
                   else "")
                + (f"; assumes: {'; '.join(nyq['assumptions'])}" if nyq.get("assumptions")
                   else "")
                + "."
            )  # fmt: skip
        if d["stable"] is False:
            lines.append(f"* {name}: closed loop UNSTABLE: no closed-loop values are given.")
    prof = fm.get("profile")
    if prof:
        lines.append(
            f"* Local H2 along x on {len(prof['x'])} probes (x from {_f(prof['x'][0])} to "
            f"{_f(prof['x'][-1])}): `h2_along_x.png` (normalized by the uncontrolled value at "
            f"{sensors[0] if sensors else 'z1'}), values in result.json `full_model.profile`."
        )
    return lines + [""]


def _sensor_noise_md(nd: dict, sensors: list[str], full_kind: str | None) -> list[str]:
    """The report section of the noisy-estimation-sensor study (a short table)."""
    ref = sensors[0] if sensors else "z1"
    lines = [
        "## Noisy estimation sensor",
        "",
        f"White noise on the measurement (y_m = y + n, u = K y_m) of r.m.s. "
        f"**{_f(nd['noise_rms'])}** = {_f(nd['fraction'])} x the r.m.s. of y without control "
        f"({_f(nd['y_open_rms'])}, {nd['reference']}; ROM {_f(nd['y_open_rms_rom'])}), "
        f"w unit white noise; noise band |ω| <= {_f(nd['band'])} rad/time unit "
        f"({nd['band_source']}), two-sided PSD Φ_n = {_f(nd['noise_psd'])} per rad/s. "
        "Every r.m.s. value is over that band (state spaces: exact, frequency-limited "
        "Gramians; frequency data: trapezoid rule on the grid). nominal / noisy.",
        "",
        f"| controller | model | loop | u r.m.s. | y_m r.m.s. | {ref} r.m.s. (no control) | "
        f"max_x r.m.s.(x)/r.m.s.₀({ref}) |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, part in nd["controllers"].items():
        name = {"structured": "structured", "lqg": "LQG"}.get(label, label)
        t2 = nd["table2"].get(label) or {}
        for model in ("rom", "full"):
            e = part.get(model)
            if not e:
                continue
            where = "ROM" if model == "rom" else f"full ({full_kind})"
            loop = {True: "stable", False: "UNSTABLE", None: "undetermined"}[e["stable"]]
            zs = (f"{_f(e['z_rms'].get(ref))} / {_f(e['z_rms_noisy'].get(ref))} "
                  f"({_f(e['z_open_rms'].get(ref))})") if ref in e["z_rms"] else "-"  # fmt: skip
            prof_model = "full" if (nd.get("profile") or {}).get("model") == "full model" else "rom"
            t2s = "-"
            if model == prof_model and t2.get("nominal") is not None:
                t2s = f"{_f(t2['nominal']['closed'])} / {_f((t2.get('noisy') or {}).get('closed'))}"
            lines.append(
                f"| {name} | {where} | {loop} | {_f(e['u_rms'])} / {_f(e['u_rms_noisy'])} | "
                f"{_f(e['y_rms'])} / {_f(e['y_rms_noisy'])} | {zs} | {t2s} |"
            )
    lines += [
        "",
        "Figures: `noise_psd.png` (PSDs of y_m and u, nominal and noisy sensor) and "
        "`noise_along_x.png` (local r.m.s. along x); numbers in result.json "
        "`robustness.sensor_noise`.",
        "",
    ]
    return lines


def _report_md(doc: dict, pf: Any, structured: dict, lqg_doc: dict | None, sensors, unit) -> str:
    setup = doc["setup"]
    title = f"# {doc['problem']}: structured {setup} design"
    lines = [title, ""]
    if doc.get("description"):
        lines += [doc["description"], ""]
    figs = " ".join(f"![{Path(f).stem}]({f})" for f in doc["figures"])
    lines += [figs, ""]
    tag = "verified" if doc["verified"] else "**NOT verified** (best unverified start)"
    lines += [
        f"Problem file `{doc['problem_file']}`, fingerprint `{doc['problem_fingerprint'][:16]}`;"
        f" best start {doc['start']} ({tag}), objective **{_f(doc['objective'], 6)}**.",
        "",
        "## Summary (the paper's Table 2 row)",
        "",
    ]
    if doc.get("warnings"):
        lines[-2:-2] = ["**Warnings:**", ""] + [f"* {w}" for w in doc["warnings"]] + [""]
    rows = [_table2_row("structured", _jsonable(structured), sensors, setup)]
    if lqg_doc is not None:
        rows.append(_table2_row("LQG", _jsonable(lqg_doc), sensors, setup))
    lines += [_table2_md(rows, sensors), ""]
    ref = sensors[0] if sensors else "z1"
    lines += [
        f"`max_x H2(x)/H2₀({ref})`: the largest local H2 norm with control between the first "
        f"and the last performance sensor, over the uncontrolled H2 norm at {ref} (ROM: at "
        "the sensors; full model: the sensors and the points along x in that span, over the "
        "span of all the ROM set's sensors and normalized by the first of them, as in the "
        "paper's Table 2, when the problem uses a subset: then the last column gives the "
        "largest value over the sensors used / over that span).",
        "",
    ]
    fm_doc = doc.get("full_model") or {}
    if fm_doc.get("kind") == "frequency-data":
        lines += _frequency_data_md(fm_doc, lqg_doc, sensors)
    noise = (doc.get("robustness") or {}).get("sensor_noise")
    if noise:
        lines += _sensor_noise_md(noise, sensors, fm_doc.get("kind"))
    off = (doc.get("robustness") or {}).get("off_design")
    if off:
        from .offdesign import off_design_md

        lines += off_design_md(off)
    lines += ["## Requirements (exact norms)", ""]
    lines += ["| requirement | kind | channel | role | value | bound / weight | satisfied |"]
    lines += ["|---|---|---|---|---|---|---|"]
    for r in doc["requirements"]:
        bw = f"< {_f(r['bound'])}" if r["role"] == "constraint" else f"weight {_f(r['weight'])}"
        ok = {True: "yes", False: "**no**", None: "-"}[r["satisfied"]]
        lines.append(
            f"| {r['name']} | {r['kind']} | {r['channel']} | {r['role']} | {_f(r['value'], 6)} "
            f"| {bw} | {ok} |"
        )
    if lqg_doc is not None:
        lqg_vals = ", ".join(f"{k} = {_f(v)}" for k, v in lqg_doc["norms"].items())
        meets = "meets" if lqg_doc["meets_requirements"] else "does **not** meet"
        lines += [
            "",
            f"LQG (order {lqg_doc['order']}) on the same requirements: {lqg_vals} ({meets} them).",
        ]
    lines += ["", "## H2 norm per performance sensor (T_zw, unit white w)", ""]
    fm = doc.get("full_model")
    head = ["sensor", f"position {unit}".strip(), "no control (ROM)", "K (ROM)", "ratio (ROM)"]
    if fm:
        head += ["no control (full)", "K (full)", "ratio (full)"]
    if lqg_doc is not None:
        head += ["LQG ratio (ROM)"] + (["LQG ratio (full)"] if fm else [])
    lines += ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    pos = dict(zip(sensors, doc["family"]["positions"] or [None] * len(sensors), strict=True))
    rom = doc["rom"]
    for s in sensors:
        cells = [s, _f(pos[s]), _f(rom["h2_open"][s]), _f(rom["h2_closed"][s])]
        cells += [_f(rom["h2_ratio"][s])]
        if fm:
            e = fm["evaluation"]
            cells += [_f(e["h2_open"][s]), _f(e["h2_closed"][s]), _f(e["h2_ratio"][s])]
        if lqg_doc is not None:
            cells += [_f(lqg_doc["rom"]["h2_ratio"][s])]
            if fm:
                cells += [_f(lqg_doc["full"]["h2_ratio"][s])]
        lines.append("| " + " | ".join(cells) + " |")
    if fm and fm["kind"] == "frequency-data":
        e = fm["evaluation"]
        g = fm["grid"]
        lines += [
            "",
            f"Full model: frequency data `{fm['path']}` ({g['n']} frequencies in "
            f"[{_f(g['omega_min'])}, {_f(g['omega_max'])}], {fm['setup']}, y = "
            f"{fm['measurement']}): closed loop **{e['verdict']}**; grid peaks ‖S‖ = "
            f"{_f(e['hinf_S'])}, ‖KS‖ = {_f(e['hinf_KS'])} (lower bounds of the norms); local "
            "H2 norms band-limited to the grid.",
        ]
    elif fm:
        e = fm["evaluation"]
        lines += [
            "",
            f"Full model: {fm['kind']} ({fm['states']} states, {fm['setup']}): closed loop "
            f"{'stable' if e['stable'] else '**UNSTABLE**'} (max Re pole {_f(e['max_real'])}),"
            f" ‖S‖∞ = {_f(e['hinf_S'])}, ‖KS‖∞ = {_f(e['hinf_KS'])}.",
        ]
    lines += ["", "## Margins of L = -T_yu K", ""]
    mrows = []
    cons = {r["name"]: r["value"] for r in doc["requirements"]}
    lqg_cons = {k: _num(v) for k, v in (lqg_doc or {}).get("norms", {}).items()}
    order, lqg_order = doc["structure"]["order"], (lqg_doc or {}).get("order")

    for name, m, o, obj, c in (
        ("structured (ROM)", doc["margins"], order, doc["objective"], cons),
        ("LQG (ROM)", (lqg_doc or {}).get("margins"), lqg_order, (lqg_doc or {}).get("objective"),
         lqg_cons),
        ("structured (full model)", (fm or {}).get("margins"), order, None, None),
        ("LQG (full model)", (lqg_doc or {}).get("margins_full"), lqg_order, None, None),
    ):  # fmt: skip
        if m:
            mrows.append(
                {"name": name, "order": o, "objective": _num(obj), "constraints": c,
                 "margins": _scalars(m)}
            )  # fmt: skip
    if doc["margins"] is None:
        lines += [
            "No loop in the design model: in the feedforward set-up the measurement is blind "
            "to the actuator (T_yu = 0), so S = 1 and the margins are not defined."
            + (
                " The full-model rows are the true loop: the small upstream T_yu of the "
                "geometry, which the design neglects (Nyquist plot)."
                if fm and fm.get("margins")
                else ""
            )
            + (
                " On the full model's data the true loop (through the measured T_yu of "
                f"{fm['measurement']}) is {fm['evaluation']['true_loop']['verdict']} (Nyquist "
                "plot of det(I - T_yu K))."
                if fm and (fm.get("evaluation") or {}).get("true_loop")
                else ""
            ),
            "",
        ]
    m = doc["margins"] or (fm or {}).get("margins")
    if mrows and m:
        lines.append(comparison_table(mrows))
        lines.append(
            f"Structured ({'ROM' if doc['margins'] else 'full model'}): phase crossover "
            f"{_f(m['phase_crossover'])}, gain crossover {_f(m['gain_crossover'])}, "
            f"‖S‖∞ = {_f(m['sensitivity_peak'])} at {_f(m['modulus_margin_freq'])} rad/time "
            f"unit; closed loop {'stable' if m['closed_loop_stable'] else '**unstable**'}; "
            "delays in time units."
        )
    st = doc["structure"]
    lines += ["", f"## Controller ({st['kind']}, order {st['order']}; u = K y)", ""]
    lines += [_matrix_md(doc["controller"])]
    b, tm = doc["batch"], doc["timings"]
    lines += [
        "",
        "## Batch and timings",
        "",
        f"{b['starts']} starts ({b['succeeded']} succeeded, {b['verified']} verified, "
        f"{b['errors']} errors, {b['resumed']} resumed) on {b['backend']}; "
        + ", ".join(f"{k} {_f(v, 3)} s" for k, v in tm.items())
        + ".",
        "",
    ]
    return "\n".join(lines)


# ---------------------------------------------------------------------------- compare
def load_result(path: str | Path) -> dict:
    """A ``result.json`` of ``mackopt run`` (format :data:`RESULT_FORMAT`)."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ReportError(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ReportError(f"{p}: not a readable JSON file ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != RESULT_FORMAT:
        raise ReportError(
            f"{p}: not a result of `mackopt run` (format {RESULT_FORMAT!r} expected; "
            "summary.json and start records are not result files)"
        )
    doc["_path"] = str(p)
    return doc


def _family_text(doc: dict) -> str:
    f = doc["family"]
    sets = f" of the set {f['set_sensors']}" if f.get("set_sensors") else ""
    return (f"problem {doc['problem']!r}: sensors {f['sensors']}{sets}, time unit "
            f"{f['time_unit']!r}")  # fmt: skip


def _same_family(a: dict, b: dict) -> bool:
    """Same flow and sensors: the same ROM-set sensors (names and positions when both know
    them; designs may use different subsets of them, as the paper's Table 2 does), or, for
    results without that record, the same problem sensors."""
    fa, fb = a["family"], b["family"]
    key = "set_sensors" if fa.get("set_sensors") and fb.get("set_sensors") else "sensors"
    pkey = "set_positions" if key == "set_sensors" else "positions"
    if fa[key] != fb[key] or fa["time_unit"] != fb["time_unit"]:
        return False
    if fa.get(pkey) and fb.get(pkey):
        pa, pb = np.asarray(fa[pkey], float), np.asarray(fb[pkey], float)
        return bool(np.allclose(pa, pb, rtol=1e-9, atol=1e-12))
    return True


def _compare_sensors(docs: list[dict]) -> list[str]:
    """The performance sensors of the results, in the ROM set's order."""
    used = {s for d in docs for s in d["family"]["sensors"]}
    order = docs[0]["family"].get("set_sensors") or docs[0]["family"]["sensors"]
    return [s for s in order if s in used] + sorted(used - set(order))


def compare_results(paths: Sequence[str | Path]) -> list[dict]:
    """Load result files and check that they can be put side by side: same performance
    sensors (names, and positions when both know them) and the same time unit, i.e. the
    same flow and sensors whatever the set-up (feedback, feedforward), structure or
    requirements. Raises :class:`ReportError` naming both files otherwise."""
    if len(paths) < 1:
        raise ReportError("compare needs at least one result file")
    docs = [load_result(p) for p in paths]
    ref = docs[0]
    for d in docs[1:]:
        if not _same_family(ref, d):
            raise ReportError(
                f"{d['_path']} ({_family_text(d)}) cannot be compared with {ref['_path']} "
                f"({_family_text(ref)}): compare needs results on the same performance sensors "
                "and time unit"
            )
    return docs


def _compare_rows(docs: list[dict]) -> list[dict]:
    rows = []
    for d in docs:
        label = Path(d["_path"]).parent.name or d["problem"]
        st = d["structure"]
        fm = d.get("full_model") or {}
        parts = [("structured", d, f"{st['kind']} {st['order']}", d.get("margins"))]
        if d.get("lqg"):
            q = d["lqg"]
            parts.append(("LQG", q, f"LQG {q['order']}", q.get("margins")))
        for kind, part, ctrl, m in parts:
            rom = part["rom"] or {}
            full = fm.get("evaluation") if kind == "structured" else part.get("full")
            rows.append(
                {
                    "result": label,
                    "problem": d["problem"],
                    "design": kind,
                    "setup": d["setup"],
                    "controller": ctrl,
                    "order": st["order"] if kind == "structured" else part["order"],
                    "objective": _num(part.get("objective")),
                    "h2_ratio_rom": rom.get("h2_ratio") or {},
                    "h2_ratio_full": (full or {}).get("h2_ratio") or {},
                    "hinf_S": _num(rom.get("hinf_S")),
                    "hinf_KS": _num(rom.get("hinf_KS")),
                    "margins": _scalars(m),
                    "full_model": (f"{fm.get('kind')}: {_loop_verdict(full)}" if full else "-"),
                    "table2_used": ((full or {}).get("table2_used") or {}).get("closed"),
                    "table2_span": ((full or {}).get("table2") or {}).get("closed"),
                    "table2_reference": ((full or {}).get("table2") or {}).get("reference"),
                    "sensors": list(d["family"]["sensors"]),
                    "off_design": _off_design_cells(d, "K" if kind == "structured" else "LQG"),
                }
            )
    return rows


def _off_design_cells(doc: dict, label: str) -> dict[str, dict]:
    """Condition -> ``{table2, amplification, stable}`` of one controller of a result's
    ``robustness.off_design`` (empty without it)."""
    od = (doc.get("robustness") or {}).get("off_design") or {}
    out = {}
    for c in od.get("conditions", []):
        e = (c.get("controllers") or {}).get(label)
        if e is not None:
            out[c["name"]] = {k: e.get(k) for k in ("table2", "amplification", "stable")}
    return out


def compare_table(docs: list[dict]) -> str:
    """Markdown table of the results side by side (one row per controller)."""
    sensors = _compare_sensors(docs)
    rows = _compare_rows(docs)
    refs = sorted({r["table2_reference"] for r in rows} - {None})
    head = ["result", "design", "set-up", "controller", "objective"]
    head += [f"H2 ratio {s} (ROM / full)" for s in sensors]
    head += ["‖S‖∞", "‖KS‖∞", "GM [dB]", "PM [deg]", "modulus margin", "delay margin"]
    head += ["full model: loop"]
    if refs:
        head += [f"Table 2 (full, / H2₀({', '.join(refs)})): used z / span"]
    conds = list(dict.fromkeys(c for r in rows for c in r["off_design"]))
    head += [f"{c}: Table 2 / amplification" for c in conds]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        m = r["margins"]
        cells = [r["result"], r["design"], r["setup"], r["controller"], _f(r["objective"], 5)]
        cells += [
            f"{_f(r['h2_ratio_rom'].get(s))} / {_f(r['h2_ratio_full'].get(s))}"
            if s in r["sensors"] else "-"
            for s in sensors
        ]  # fmt: skip
        cells += [_f(r["hinf_S"]), _f(r["hinf_KS"])]
        cells += [_f(m.get(k)) for k in ("gain_margin_db", "phase_margin", "modulus_margin",
                                          "delay_margin")]  # fmt: skip
        cells += [r["full_model"]]
        if refs:
            cells += [f"{_f(r['table2_used'])} / {_f(r['table2_span'])}"]
        for c in conds:
            e = r["off_design"].get(c)
            cells.append(
                "-" if e is None else "UNSTABLE" if e["stable"] is False
                else f"{_f(e['table2'])} / {_f(e['amplification'])}"
            )  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_compare(docs: list[dict], out_dir: str | Path) -> tuple[Path, Path]:
    """Write ``compare.md`` (the table of :func:`compare_table`) and ``compare_h2.png``
    (H2 ratio per sensor and controller: full model where known, else ROM) into
    ``out_dir``; returns both paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sensors = _compare_sensors(docs)
    rows = _compare_rows(docs)
    fig, (ax,) = _figure(size=(max(6.0, 1.2 * len(rows) * len(sensors) + 2), 4.5))
    idx = np.arange(len(sensors))
    width = 0.8 / max(len(rows), 1)
    for i, r in enumerate(rows):
        src = r["h2_ratio_full"] if r["h2_ratio_full"] else r["h2_ratio_rom"]
        tag = "full" if r["h2_ratio_full"] else "ROM"
        ax.bar(idx + i * width, [_num(src.get(s)) for s in sensors], width,
               label=f"{r['result']} {r['design']} ({tag})")  # fmt: skip
    ax.set_xticks(idx + 0.4 - width / 2, sensors)
    ax.axhline(1.0, color="0.5", lw=0.8)
    ax.set_ylabel("H2 ratio with / without control")
    ax.set_title("H2 reduction per performance sensor")
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    png = out / "compare_h2.png"
    fig.savefig(png, dpi=110)
    md = out / "compare.md"
    files = ", ".join(f"`{d['_path']}`" for d in docs)
    md.write_text(
        f"# Comparison\n\n![H2 ratios](compare_h2.png)\n\nResults: {files}.\n\n"
        + compare_table(docs)
        + "\nH2 ratio: H2 norm of T_zw with / without control (ROM; full model when the run "
        "evaluated one). Margins of L = -T_yu K (none in feedforward).\n"
    )
    return md, png
