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
  known) and ``controller_bode.png``.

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

from ..synthesis.multistart import controller_from_record, problem_fingerprint, write_json_atomic
from ..synthesis.plant import LFTPlant, ss_matrices
from ..synthesis.verify import _jsonable, h2_norms_per_output, structural_minimal, verify
from .closedloop import (
    controller_response,
    evaluate_controller,
    minimal_model,
    noise_amplifier_model,
)
from .margins import comparison_table, loop_margins, plot_nyquist

__all__ = [
    "RESULT_FORMAT",
    "ReportError",
    "FullModel",
    "load_full_model",
    "loop_plant",
    "full_loop_plant",
    "lqg_baseline",
    "sensor_positions",
    "h2_profile",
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
    :func:`~mackopt.analysis.closedloop.evaluate_controller` takes it; ``positions``:
    performance sensor -> streamwise position (or None); ``config``: the model's parameters
    (``GLConfig`` for ``ginzburg-landau``).
    """

    kind: str
    setup: str
    system: control.StateSpace
    positions: dict[str, float] | None
    config: Any = None

    def along_x(self, x: Sequence[float]) -> control.StateSpace:
        """The same model with performance sensors at the positions ``x`` (increasing)."""
        from ..flow.ginzburg_landau import GinzburgLandau

        cfg = dataclasses.replace(self.config, x_z=tuple(float(v) for v in x), sensors=None)
        return GinzburgLandau(cfg).state_space()


def load_full_model(spec: Any) -> FullModel:
    """The :class:`FullModel` of a validated ``[full_model]`` table
    (:class:`mackopt.problems.FullModelSpec`)."""
    if spec.kind != "ginzburg-landau":
        raise ReportError(f"full model kind {spec.kind!r} is not available yet")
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


# ---------------------------------------------------------------------------- figures
def _figure(nrows: int = 1, ncols: int = 1, size=(7.0, 4.5)):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(nrows, ncols, i + 1) for i in range(nrows * ncols)]
    return fig, axes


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


def _plot_bounds(path: Path, prob: Any, om: np.ndarray, loops: dict[str, tuple]) -> bool:
    """|G| of every SISO H-infinity requirement's channel against bound / |W_L W_R|.

    ``loops``: label -> (plant, K, linestyle). False when there is nothing to plot."""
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
            ax.plot(prof["x"], prof["open"], "k-", lw=1.2, label="full model, no control")
            ax.plot(prof["x"], prof["structured"], "b-", lw=1.2, label="full model, K")
            if "lqg" in prof:
                ax.plot(prof["x"], prof["lqg"], "g:", lw=1.2, label="full model, LQG")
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
    }


def _table2_md(rows: list[dict], sensors: list[str]) -> str:
    has_full = any(r.get("h2_ratio_full") for r in rows)

    def pair(a: Any, b: Any) -> str:
        return f"{_f(a)} / {_f(b)}" if has_full else _f(a)

    tag = " (ROM / full)" if has_full else " (ROM)"
    head = ["design", "set-up", "controller", "objective"]
    head += [f"H2 ratio {s}{tag}" for s in sensors]
    head += [f"‖S‖∞{tag}", f"‖KS‖∞{tag}", "modulus margin", "GM [dB]", "PM [deg]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        full = r.get("h2_ratio_full") or {}
        cells = [r["design"], r["setup"], str(r["controller"]), _f(r["objective"], 5)]
        cells += [pair(r["h2_ratio_rom"][s], full.get(s)) for s in sensors]
        cells += [
            pair(r["hinf_S"], r["hinf_S_full"]),
            pair(r["hinf_KS"], r["hinf_KS_full"]),
            _f(r["modulus_margin"]),
            _f(r["gain_margin_db"]),
            _f(r["phase_margin"]),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _matrix_md(K: dict) -> str:
    lines = ["```text"]
    with np.printoptions(precision=6, linewidth=100, suppress=False):
        for key in ("A", "B", "C", "D"):
            lines.append(f"{key} = " + np.array2string(np.array(K[key]), prefix=f"{key} = "))
    return "\n".join(lines + ["```"])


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
    evaluate on ``pf.full_model`` when the file names one. Returns the ``result.json``
    document. Raises :class:`ReportError` when the batch produced no controller.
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
        timings["lqg_s"] = time.perf_counter() - t

    # -- full model
    full_doc = None
    spec = getattr(pf, "full_model", None)
    if full_model and spec is not None and noise_amp:
        t = time.perf_counter()
        say(f"evaluating on the full model ({spec.kind}, {spec.setup}) ...")
        fm = load_full_model(spec)
        ev = evaluate_controller(fm.system, K, fm.setup)
        structured["full"] = ev.to_dict()
        full_doc = {
            "kind": fm.kind,
            "setup": fm.setup,
            "states": int(fm.system.nstates),
            "config": _jsonable(dataclasses.asdict(fm.config)) if fm.config is not None else None,
            "positions": fm.positions,
            "evaluation": ev.to_dict(),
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
        timings["full_model_s"] = time.perf_counter() - t

    # -- document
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
        "margins": structured["margins"],
        "controller": _ss_dict(K),
        "lqg": lqg_doc,
        "full_model": full_doc,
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
    if full_doc is not None:
        loops["K (full model)"] = (noise_amplifier_model(fm.system, fm.setup), K, "c--")
    if _plot_bounds(out / "sensitivity.png", prob, om, loops):
        doc["figures"].append("sensitivity.png")
    if G is not None or full_doc is not None:  # feedforward: the full model's true loop
        plot_nyquist(G if G is not None else G_full, K, out / "nyquist.png", annotate=True)
        doc["figures"].append("nyquist.png")
    if rom_ev is not None:
        _plot_h2(out / "h2.png", sensors, _jsonable(doc), positions, unit)
        doc["figures"].append("h2.png")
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
    rows = [_table2_row("structured", _jsonable(structured), sensors, setup)]
    if lqg_doc is not None:
        rows.append(_table2_row("LQG", _jsonable(lqg_doc), sensors, setup))
    lines += [_table2_md(rows, sensors), ""]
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
    if fm:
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
                if fm
                else ""
            ),
            "",
        ]
    if mrows:
        lines.append(comparison_table(mrows))
        m = doc["margins"] or (fm or {}).get("margins")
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
    return f"problem {doc['problem']!r}: sensors {f['sensors']}, time unit {f['time_unit']!r}"


def _same_family(a: dict, b: dict) -> bool:
    fa, fb = a["family"], b["family"]
    if fa["sensors"] != fb["sensors"] or fa["time_unit"] != fb["time_unit"]:
        return False
    if fa.get("positions") and fb.get("positions"):
        pa, pb = np.asarray(fa["positions"], float), np.asarray(fb["positions"], float)
        return bool(np.allclose(pa, pb, rtol=1e-9, atol=1e-12))
    return True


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
                }
            )
    return rows


def compare_table(docs: list[dict]) -> str:
    """Markdown table of the results side by side (one row per controller)."""
    sensors = docs[0]["family"]["sensors"]
    head = ["result", "design", "set-up", "controller", "objective"]
    head += [f"H2 ratio {s} (ROM / full)" for s in sensors]
    head += ["‖S‖∞", "‖KS‖∞", "GM [dB]", "PM [deg]", "modulus margin", "delay margin"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in _compare_rows(docs):
        m = r["margins"]
        cells = [r["result"], r["design"], r["setup"], r["controller"], _f(r["objective"], 5)]
        cells += [
            f"{_f(r['h2_ratio_rom'].get(s))} / {_f(r['h2_ratio_full'].get(s))}" for s in sensors
        ]
        cells += [_f(r["hinf_S"]), _f(r["hinf_KS"])]
        cells += [_f(m.get(k)) for k in ("gain_margin_db", "phase_margin", "modulus_margin",
                                          "delay_margin")]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_compare(docs: list[dict], out_dir: str | Path) -> tuple[Path, Path]:
    """Write ``compare.md`` (the table of :func:`compare_table`) and ``compare_h2.png``
    (H2 ratio per sensor and controller: full model where known, else ROM) into
    ``out_dir``; returns both paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sensors = docs[0]["family"]["sensors"]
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
