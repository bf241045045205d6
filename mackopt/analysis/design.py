"""A design evaluated once, as a whole: :func:`evaluate_design` judges the best controller
of a multi-start batch (and the LQG baseline on the same plant) on the ROM and on the full
model, with the noisy-sensor and off-design studies of the problem file's
``[robustness]``, and returns a :class:`DesignEvaluation`, which holds every number and
every array that ``mackopt run``'s report (:mod:`mackopt.report.run`) renders: the report
computes nothing.

What is computed (in this order, each timed in ``timings``):

* ``rom_evaluation_s``: the requirements' exact values (the batch record's verification,
  else :func:`~mackopt.synthesis.verify.verify`), the ROM closed loop
  (:func:`~mackopt.analysis.closedloop.evaluate_controller`, noise-amplifier plants), the
  margins of ``L = -T_yu K`` (:func:`~mackopt.analysis.margins.loop_margins`, SISO
  feedback) and the Table 2 quantity on the ROM;
* ``lqg_s``: the LQG baseline (:func:`~mackopt.analysis.fullmodel.lqg_baseline`), its
  verification against the same requirements, its ROM evaluation and margins;
* ``full_model_s``: both controllers on the ``[full_model]`` (a Ginzburg-Landau state space:
  exact norms, margins of the true loop, local H2 along x; frequency data:
  :func:`~mackopt.analysis.fullmodel.frequency_data_evaluation`, the band checks and the
  warnings they give);
* ``sensor_noise_s``: :func:`~mackopt.analysis.fullmodel.sensor_noise_study`;
* ``off_design_s``: :func:`~mackopt.analysis.offdesign.off_design_study`;
* ``figure_data_s``: the curves of the figures (:class:`FigureData`): ``|S|``, ``|KS|`` and
  the other SISO H-infinity channels against ``bound / |W|``, the Nyquist curve of the
  loop, the controllers' frequency responses.

Conventions: ``u = K y`` (positive feedback), frequencies in rad per time unit of the ROM
set, H2 norms for unit-intensity white ``w`` (:mod:`mackopt.analysis.closedloop`), margins
of ``L = -T_yu K`` (:mod:`mackopt.analysis.margins`).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import control
import numpy as np

from mackopt._progress import reporter
from mackopt.analysis.closedloop import (
    ClosedLoopEvaluation,
    controller_response,
    evaluate_controller,
    noise_amplifier_model,
)
from mackopt.analysis.flowdata import FlowEvaluation
from mackopt.analysis.fullmodel import (
    FullModel,
    FullModelSpec,
    RobustnessSpec,
    evaluation_grid,
    frd_profile,
    frequency_band_check,
    frequency_data_evaluation,
    full_loop_plant,
    h2_profile,
    load_full_model,
    loop_plant,
    loop_verdict,
    lqg_baseline,
    peak_outside,
    sensor_noise_study,
    sensor_positions,
    table2_quantity,
)
from mackopt.analysis.margins import NyquistCurve, loop_margins, nyquist_curve
from mackopt.analysis.offdesign import off_design_study
from mackopt.errors import ReportError
from mackopt.formats.romset import RomSet
from mackopt.jsonio import as_float
from mackopt.lti import structural_minimal
from mackopt.synthesis.multistart import BatchResult, controller_from_record, problem_fingerprint
from mackopt.synthesis.plant import LFTPlant
from mackopt.synthesis.requirements import SynthesisProblem
from mackopt.synthesis.verify import Verification, verify

__all__ = [
    "BoundCurve",
    "BoundPanel",
    "ControllerEvaluation",
    "DesignEvaluation",
    "FigureData",
    "FullModelEvaluation",
    "RequirementValue",
    "requirement_values",
    "bound_panels",
    "controller_bode",
    "evaluate_design",
    "gl_table2",
    "rom_table2",
]

logger = logging.getLogger(__name__)


# ---------------------------------------------------------------------------- types
@dataclass
class RequirementValue:
    """One requirement of the problem with its exact value for the structured controller
    (``value``; NaN when unknown) and whether it is met (``satisfied``; None: unknown)."""

    name: str
    kind: str
    channel: str
    role: str
    bound: float | None
    weight: float
    value: float
    satisfied: bool | None
    region: str = ""  # pole requirements: the region; value = largest relative violation

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class ControllerEvaluation:
    """One controller judged on the ROM and, when evaluated, on the full model.

    ``label``: e.g. ``"tridiagonal order 5"`` or ``"LQG order 12"``; ``objective``: the
    batch record's (structured) or the verification's (LQG); ``verification``: the
    :class:`~mackopt.synthesis.verify.Verification` of a controller that did not come with
    one (the LQG baseline; None for the structured controller, whose verification is in
    its batch record). ``rom``: the ROM closed loop (None unless a noise-amplifier plant);
    ``margins``: :func:`~mackopt.analysis.margins.loop_margins` of the ROM loop (None
    without a SISO feedback loop); ``table2_rom``: :func:`rom_table2`.

    Full model: ``full``, its summary as ``result.json`` writes it
    (:meth:`ClosedLoopEvaluation.to_dict` with its Table 2 quantity on a state space, the
    summary of :func:`~mackopt.analysis.fullmodel.frequency_data_evaluation` on frequency
    data); ``full_evaluation``, the typed evaluation behind it; ``margins_full``, the margins
    of the true loop on a state-space full model (None on frequency data).
    """

    label: str
    controller: control.StateSpace
    objective: float
    rom: ClosedLoopEvaluation | None
    margins: dict | None
    table2_rom: dict | None = None
    verification: Verification | None = None
    full: dict | None = None
    full_evaluation: ClosedLoopEvaluation | FlowEvaluation | None = None
    margins_full: dict | None = None

    @property
    def flow(self) -> FlowEvaluation | None:
        """The frequency-data evaluation on the full model (None otherwise)."""
        fe = self.full_evaluation
        return fe if isinstance(fe, FlowEvaluation) else None


@dataclass
class FullModelEvaluation:
    """The full model the design was judged on: ``model`` (:class:`FullModel`), the local
    H2 norm along x (``profile``: :func:`~mackopt.analysis.fullmodel.h2_profile` on a
    Ginzburg-Landau model with a stable loop, else None; on frequency data
    :func:`~mackopt.analysis.fullmodel.frd_profile` of the probes) and, on frequency data,
    the warnings of the band checks and of the loop's verdict (``warnings``)."""

    model: FullModel
    profile: dict | None = None
    warnings: list[str] = field(default_factory=list)


@dataclass
class BoundCurve:
    """One curve of a :class:`BoundPanel`: ``|G|`` of the channel for ``controller``
    (``"K"``, ``"LQG"``) on ``model`` (``"ROM"``, ``"full model"``: the full model's state
    space, ``"data"``: the largest singular value on its frequency data, positive
    frequencies only), legend ``label``."""

    controller: str
    model: str
    label: str
    omegas: np.ndarray
    values: np.ndarray


@dataclass
class BoundPanel:
    """A SISO H-infinity requirement's channel against its bound: ``name`` and ``channel``
    of the requirement, ``bound`` (None for an objective), ``bound_curve`` = ``bound / |W_L
    W_R|`` on ``omegas`` (None without a bound) and the ``curves``, in drawing order."""

    name: str
    channel: str
    bound: float | None
    omegas: np.ndarray
    bound_curve: np.ndarray | None
    curves: list[BoundCurve] = field(default_factory=list)


@dataclass
class FigureData:
    """The arrays the report's figures draw that are not in the evaluations themselves:
    ``omegas``, the report's frequency grid (:func:`~mackopt.analysis.fullmodel.evaluation_grid`);
    ``bounds``, one :class:`BoundPanel` per SISO H-infinity requirement (``|S|``, ``|KS|``
    ...); ``nyquist``, the :class:`~mackopt.analysis.margins.NyquistCurve` of ``L = -T_yu
    K`` of the ROM loop (feedback) or of the full model's true loop (a feedforward design on
    a state-space full model), None without either; ``bode``, label -> ``K(j omega)`` on
    ``omegas`` (complex, SISO) of the structured controller and the LQG baseline."""

    omegas: np.ndarray
    bounds: list[BoundPanel]
    nyquist: NyquistCurve | None
    bode: dict[str, np.ndarray]


@dataclass
class DesignEvaluation:
    """Everything :func:`evaluate_design` computed about one design (module docstring).

    The problem: ``problem``, ``romset`` (None for an LFT plant), ``source`` (the problem
    file, for the warnings and the report), ``description``, ``problem_fingerprint``; the
    batch: ``record`` (the best start's record: verified, else the best unverified one) and
    ``batch_summary``; the set-up: ``setup``, ``noise_amplifier`` (whether the plant has
    the channels ``S`` and ``KS``), the performance ``sensors``, their ``positions`` (None
    when unknown) in ``position_unit``.

    The results: ``requirements`` (:class:`RequirementValue`), ``structured`` and ``lqg``
    (:class:`ControllerEvaluation`; ``lqg`` None when not computed), ``full_model``
    (:class:`FullModelEvaluation`, None when not evaluated), ``sensor_noise`` (the
    ``robustness.sensor_noise`` part of ``result.json``) with ``sensor_noise_curves`` (its
    figure data: the PSD-carrying evaluations and the profile), ``off_design`` (the
    ``robustness.off_design`` part) with ``off_design_curves`` (condition -> controller ->
    :class:`~mackopt.analysis.flowdata.FlowEvaluation`, ``"nominal"`` first), ``warnings``
    (strings that name the problem file and the data file), ``figures``
    (:class:`FigureData`), ``timings`` (seconds per part, module docstring; ``batch_s``:
    the batch's wall time) and ``elapsed_s`` (the whole evaluation).
    """

    problem: SynthesisProblem
    romset: RomSet | None
    source: str
    description: str
    problem_fingerprint: str
    record: dict
    batch_summary: dict
    setup: str
    noise_amplifier: bool
    sensors: list[str]
    positions: dict[str, float] | None
    position_unit: str
    requirements: list[RequirementValue]
    structured: ControllerEvaluation
    lqg: ControllerEvaluation | None
    full_model: FullModelEvaluation | None
    sensor_noise: dict | None
    sensor_noise_curves: dict | None
    off_design: dict | None
    off_design_curves: dict[str, dict[str, FlowEvaluation]] | None
    warnings: list[str]
    figures: FigureData
    timings: dict[str, float]
    elapsed_s: float = 0.0

    @property
    def controller(self) -> control.StateSpace:
        """The structured controller (``u = K y``)."""
        return self.structured.controller

    @property
    def flow_evaluations(self) -> dict[str, FlowEvaluation]:
        """Label (``"K"``, ``"LQG"``) -> the evaluation on the full model's frequency data
        (empty unless the full model is frequency data)."""
        out = {"K": self.structured.flow}
        if self.lqg is not None:
            out["LQG"] = self.lqg.flow
        return {k: v for k, v in out.items() if v is not None}


# ---------------------------------------------------------------------------- Table 2
def rom_table2(ev: ClosedLoopEvaluation, sensors: list[str], positions: dict | None) -> dict:
    """:func:`~mackopt.analysis.fullmodel.table2_quantity` of a ROM evaluation (its sensors
    only)."""
    known = bool(positions) and all(s in positions for s in sensors)
    xs = [positions[s] for s in sensors] if known else None
    closed = [ev.h2_closed[s] for s in sensors] if ev.stable else None
    return table2_quantity(
        xs if xs else [float("nan")] * len(sensors),
        [ev.h2_open[s] for s in sensors],
        closed,
        ev.h2_open[sensors[0]],
        (xs[0], xs[-1]) if xs else None,
        sensors[0],
    )


def gl_table2(ev: dict, prof: dict, key: str, sensors: list[str], xs: list[float]) -> dict:
    """:func:`~mackopt.analysis.fullmodel.table2_quantity` of a state-space full model (``ev``:
    its evaluation summary): its sensors and the profile's points along x."""
    x = [*xs, *prof["x"]]
    ho = [as_float(ev["h2_open"][s]) for s in sensors] + list(prof["open"])
    hc = [as_float(ev["h2_closed"][s]) for s in sensors] + list(prof[key])
    return table2_quantity(
        x, ho, hc, as_float(ev["h2_open"][sensors[0]]), (xs[0], xs[-1]), sensors[0]
    )


# ---------------------------------------------------------------------------- figure data
def bound_panels(
    problem: SynthesisProblem,
    omegas: np.ndarray,
    loops: Mapping[tuple[str, str], tuple[LFTPlant, control.StateSpace]],
    data: Mapping[str, FlowEvaluation] | None = None,
) -> list[BoundPanel]:
    """One :class:`BoundPanel` per SISO H-infinity requirement of ``problem`` on ``omegas``
    [rad per time unit]: ``|G|`` of its channel for each of ``loops`` ((controller, model)
    -> (plant, K); plants without the channel are left out) and, for the channels ``S`` and
    ``KS``, the largest singular value on the frequency data of ``data`` (controller label
    -> evaluation; an unstable loop is left out, an undetermined one marked in the label);
    ``bound / |W_L W_R|`` when the requirement has a bound."""
    om = np.asarray(omegas, dtype=float)
    curves: dict[str, tuple[np.ndarray, dict[str, np.ndarray]]] = {}
    labels: dict[str, str] = {}
    for ctrl, fev in (data or {}).items():
        if fev.stable is not False:  # no closed-loop curves of an unstable loop
            sv = {
                c: np.linalg.svd(M, compute_uv=False)[:, 0]
                for c, M in (("S", fev.S), ("KS", fev.KS))
            }
            tag = "" if fev.meaningful else f", {fev.verdict()}"
            curves[ctrl] = (fev.omegas, sv)
            labels[ctrl] = f"{ctrl} (full model, data{tag})"
    reqs = [r for r in problem.requirements if r.kind == "hinf"]
    reqs = [r for r in reqs if problem.channel_sizes(r) == (1, 1)]
    out = []
    for r in reqs:
        panel = BoundPanel(r.name, r.channel, r.bound, om, None)
        for (ctrl, model), (plant, K) in loops.items():
            if r.channel in plant.channels:
                G = structural_minimal(plant.closed_loop_channel(K, r.channel))
                mag = np.abs(controller_response(G, om)[:, 0, 0])
                panel.curves.append(BoundCurve(ctrl, model, f"{ctrl} ({model})", om, mag))
        for ctrl, (wd, sv) in curves.items():
            if r.channel in sv:
                pos = np.asarray(wd) > 0
                vals = np.asarray(sv[r.channel])[pos]
                panel.curves.append(
                    BoundCurve(ctrl, "data", labels[ctrl], np.asarray(wd)[pos], vals)
                )
        w = np.ones_like(om)
        for side in ("left", "right"):
            resp = r.weight_response(om, side)
            if resp is not None:
                w = w * np.abs(resp[:, 0, 0])
        if r.bound is not None:
            panel.bound_curve = r.bound / w
        out.append(panel)
    return out


def controller_bode(
    omegas: np.ndarray, controllers: Mapping[str, control.StateSpace]
) -> dict[str, np.ndarray]:
    """Label -> ``K(j omega)`` (complex, on ``omegas`` [rad per time unit]) of SISO
    controllers (``u = K y``), for their Bode plot."""
    return {label: controller_response(K, omegas)[:, 0, 0] for label, K in controllers.items()}


# ---------------------------------------------------------------------------- evaluation
def requirement_values(
    problem: SynthesisProblem, K: control.StateSpace, rec: dict
) -> list[RequirementValue]:
    """The requirements of ``problem`` with their exact values for ``K`` (those of the
    batch record ``rec``'s verification, else a new verification), pole requirements
    included (``region``; value: the largest relative violation, <= 0 inside)."""
    v = rec.get("verification") or {}
    norms = v.get("norms") or {}
    sat = v.get("satisfied") or {}
    if not norms:  # a record without its verification: verify again
        ver = verify(problem, K)
        norms, sat = ver.norms, ver.satisfied
    return [
        RequirementValue(
            name=r.name,
            kind=r.kind,
            channel=r.channel,
            role=r.role,
            bound=r.bound,
            weight=r.weight,
            value=as_float(norms.get(r.name)),
            satisfied=sat.get(r.name),
        )
        for r in problem.requirements
    ] + [
        RequirementValue(
            name=r.name,
            kind=r.kind,
            channel="K" if r.kind == "controller_poles" else "loop",
            role="constraint",
            bound=None,
            weight=1.0,
            value=as_float(norms.get(r.name)),
            satisfied=sat.get(r.name),
            region=r.describe(),
        )
        for r in problem.pole_requirements
    ]


def _frequency_data_full(
    fm: FullModel,
    structured: ControllerEvaluation,
    lqg: ControllerEvaluation | None,
    sensors: list[str],
    rom_loop: control.StateSpace | None,
    span: list[str] | None,
) -> dict | None:
    """Both controllers on frequency data (fills their ``full``, ``full_evaluation``);
    returns the local H2 profile of the probes. ``span``: the sensors of the Table 2 span
    (all the ROM set's; default the problem's)."""
    parts = {"structured": structured, **({"lqg": lqg} if lqg is not None else {})}
    for part in parts.values():
        d, fev = frequency_data_evaluation(
            fm, part.controller, sensors, rom_loop, span_sensors=span
        )
        part.full, part.full_evaluation = d, fev
    return frd_profile({k: p.full_evaluation for k, p in parts.items()})


def evaluate_design(
    problem: SynthesisProblem,
    batch: BatchResult,
    *,
    romset: RomSet | None = None,
    full_model: FullModelSpec | None = None,
    robustness: RobustnessSpec | None = None,
    source: str = "",
    description: str = "",
    lqg: bool = True,
    evaluate_full_model: bool = True,
    log: Callable[[str], None] | None = None,
) -> DesignEvaluation:
    """Evaluate the best controller of ``batch`` (module docstring), once.

    ``problem``: the synthesis problem of the batch; ``romset``: its ROM set (sensor
    positions, the Table 2 span; None for an LFT plant); ``full_model``: the
    ``[full_model]`` spec to judge on (a state space, or frequency data, with
    :func:`~mackopt.analysis.fullmodel.frequency_band_check` of the data grid against the
    ROM); ``robustness``: the ``[robustness]`` studies; ``source``: the problem file (named
    in the warnings); ``lqg``: compute the LQG baseline of a noise-amplifier plant;
    ``evaluate_full_model``: evaluate on ``full_model`` when given. Progress lines ("LQG
    baseline ...", "evaluating on the full model ...") go to ``log`` if given, else to the
    logger ``mackopt.analysis.design`` at INFO. Raises
    :class:`~mackopt.errors.ReportError` when the batch produced no controller.
    """
    t0 = time.perf_counter()
    say = reporter(log, logger)
    rec = batch.best_verified or batch.best_unverified
    if rec is None or not rec.get("controller"):
        raise ReportError("the batch produced no controller: nothing to report")
    K = controller_from_record(rec)
    setup = romset.setup if romset is not None else "feedback"
    plant = problem.plant
    noise_amp = all(c in plant.channels for c in ("S", "KS"))
    sensors = [c for c in plant.channels if c not in ("P", "Zall", "S", "KS")]
    sensors = [s for s in sensors if len(plant.channels[s].z_idx) == 1] if noise_amp else []
    positions, unit = sensor_positions(romset)
    st = problem.structure
    timings: dict[str, float] = {"batch_s": float(batch.summary.get("wall_time_s", 0.0))}

    # -- ROM: requirements, per-sensor H2, margins
    t = time.perf_counter()
    reqs = requirement_values(problem, K, rec)
    rom_ev = evaluate_controller(plant, K, setup) if noise_amp else None
    G = loop_plant(plant) if setup == "feedback" else None
    margins = loop_margins(G, K) if G is not None else None
    timings["rom_evaluation_s"] = time.perf_counter() - t
    structured = ControllerEvaluation(
        label=f"{st.kind} order {st.order}",
        controller=K,
        objective=as_float(rec.get("objective")),
        rom=rom_ev,
        margins=margins,
    )
    if rom_ev is not None and sensors:
        structured.table2_rom = rom_table2(rom_ev, sensors, positions)

    # -- LQG baseline on the same plant
    base = None
    if lqg and noise_amp:
        t = time.perf_counter()
        say("LQG baseline (full-order H2 optimum of Zall and KS) on the ROM plant ...")
        K_lqg = lqg_baseline(plant)
        v = verify(problem, K_lqg)
        lqg_ev = evaluate_controller(plant, K_lqg, setup)
        base = ControllerEvaluation(
            label=f"LQG order {K_lqg.nstates}",
            controller=K_lqg,
            objective=v.objective,
            rom=lqg_ev,
            margins=loop_margins(G, K_lqg) if G is not None else None,
            verification=v,
        )
        if sensors:
            base.table2_rom = rom_table2(lqg_ev, sensors, positions)
        timings["lqg_s"] = time.perf_counter() - t

    # -- full model
    full: FullModelEvaluation | None = None
    fm: FullModel | None = None
    G_full = None
    warnings: list[str] = []
    spec = full_model
    if evaluate_full_model and spec is not None and noise_amp:
        t = time.perf_counter()
        say(f"evaluating on the full model ({spec.kind}, {spec.setup}) ...")
        fm = load_full_model(spec)
        full = FullModelEvaluation(fm)
        if fm.kind == "frequency-data":
            span = list(romset.sensors) if romset is not None else None
            full.profile = _frequency_data_full(fm, structured, base, sensors, G, span)
            om_d = fm.blocks.omegas
            where = f"{source}: [full_model].path {fm.path}"
            warnings += [f"{where}: {m}" for m in frequency_band_check(plant, sensors, om_d)]
            for name, freq in (
                ("||S||inf", rom_ev.hinf_S_frequency if rom_ev else None),
                ("||KS||inf", rom_ev.hinf_KS_frequency if rom_ev else None),
            ):
                msg = peak_outside(name, freq, om_d)
                if msg and not (name == "||S||inf" and setup == "feedforward"):
                    warnings.append(f"{where}: {msg}")
            ev_d = structured.full
            if ev_d["stable"] is not True:
                warnings.append(
                    f"{where}: the structured controller's loop on the full model is "
                    f"{loop_verdict(ev_d)}"
                    + (f" ({'; '.join(ev_d['reasons'])})" if ev_d["reasons"] else "")
                )
            full.warnings = list(warnings)
        else:
            ev = evaluate_controller(fm.system, K, fm.setup)
            structured.full, structured.full_evaluation = ev.to_dict(), ev
            ctrl = {"structured": K}
            G_full = full_loop_plant(fm)
            structured.margins_full = loop_margins(G_full, K)
            if base is not None:
                ev_l = evaluate_controller(fm.system, base.controller, fm.setup)
                base.full, base.full_evaluation = ev_l.to_dict(), ev_l
                base.margins_full = loop_margins(G_full, base.controller)
                ctrl["lqg"] = base.controller
            if fm.kind == "ginzburg-landau" and ev.stable:
                cfg = fm.config
                x = np.linspace(cfg.x_w - 4.0, max(cfg.z_positions) + 12.0, 49)
                full.profile = h2_profile(fm, ctrl, x)
                xs = [positions[s] for s in sensors] if positions else None
                for part, key in ((structured, "structured"), (base, "lqg")):
                    if part is not None and key in full.profile and xs:
                        part.full["table2"] = gl_table2(part.full, full.profile, key, sensors, xs)
        timings["full_model_s"] = time.perf_counter() - t
    fevs = {  # frequency data: label -> FlowEvaluation (the nominal of the off-design study)
        k: p.flow
        for k, p in (("K", structured), ("LQG", base))
        if p is not None and p.flow is not None
    }

    # -- noisy estimation sensor (the paper's performance-robustness study)
    noise_doc, noise_figs = None, None
    rob = robustness
    if rob is not None and (rob.sensor_noise, rob.noise_rms) != (None, None) and noise_amp:
        t = time.perf_counter()
        if rob.sensor_noise is not None:
            say(f"sensor noise: {rob.sensor_noise:g} x the uncontrolled r.m.s. of y ...")
        else:
            say(f"sensor noise: r.m.s. {rob.noise_rms:g} ...")
        ctrls = {"structured": K, **({"lqg": base.controller} if base is not None else {})}
        prof_x = None
        if fm is not None and fm.kind == "ginzburg-landau" and full.profile:
            prof_x = full.profile["x"]
        override = {
            lab: fevs[k].stable for lab, k in (("structured", "K"), ("lqg", "LQG")) if k in fevs
        }
        noise_doc, noise_figs = sensor_noise_study(
            plant,
            setup,
            ctrls,
            rob.sensor_noise,
            rob.noise_band,
            fm,
            sensors,
            positions or (fm.positions if fm is not None else None),
            prof_x,
            override,
            problem.options,
            noise_rms=rob.noise_rms,
        )
        warnings += [f"{source}: [robustness]: {m}" for m in noise_doc["warnings"]]
        timings["sensor_noise_s"] = time.perf_counter() - t

    # -- off-design full models (the paper's figures 10 and 12)
    off_doc, off_figs = None, None
    if rob is not None and rob.off_design and noise_amp:
        if not fevs:
            warnings.append(
                f"{source}: [robustness].off_design: needs the nominal [full_model] as "
                "frequency data (the reference level and margins); not evaluated"
            )
        else:
            t = time.perf_counter()
            say(f"off design: {', '.join(rob.off_design)} ...")
            ctrls = {"K": K, **({"LQG": base.controller} if "LQG" in fevs else {})}
            span = list(romset.sensors) if romset is not None else None
            off_doc, off_figs = off_design_study(rob.off_design, ctrls, sensors, span, fevs, G)
            for c in off_doc["conditions"]:
                ev_k = c["controllers"]["K"]
                if ev_k["stable"] is not True:
                    warnings.append(
                        f"{source}: [robustness].off_design {c['name']!r} ({c['path']}): the "
                        f"structured controller's loop is {ev_k['verdict']}"
                    )
            timings["off_design_s"] = time.perf_counter() - t

    # -- the figures' curves
    t = time.perf_counter()
    om = evaluation_grid(plant, problem.options)
    loops: dict[tuple[str, str], tuple[LFTPlant, control.StateSpace]] = {("K", "ROM"): (plant, K)}
    if base is not None:
        loops[("LQG", "ROM")] = (plant, base.controller)
    if fm is not None and fm.system is not None:
        loops[("K", "full model")] = (noise_amplifier_model(fm.system, fm.setup), K)
    nyq = None
    if G is not None:
        nyq = nyquist_curve(G, K, margins=margins)
    elif G_full is not None:  # feedforward: the full model's true loop
        nyq = nyquist_curve(G_full, K, margins=structured.margins_full)
    bode = {"K": K, **({"LQG": base.controller} if base is not None else {})}
    figures = FigureData(
        omegas=om,
        bounds=bound_panels(problem, om, loops, fevs),
        nyquist=nyq,
        bode=controller_bode(om, bode),
    )
    timings["figure_data_s"] = time.perf_counter() - t

    return DesignEvaluation(
        problem=problem,
        romset=romset,
        source=source,
        description=description,
        problem_fingerprint=problem_fingerprint(problem),
        record=rec,
        batch_summary=dict(batch.summary),
        setup=setup,
        noise_amplifier=noise_amp,
        sensors=sensors,
        positions=positions,
        position_unit=unit,
        requirements=reqs,
        structured=structured,
        lqg=base,
        full_model=full,
        sensor_noise=noise_doc,
        sensor_noise_curves=noise_figs,
        off_design=off_doc,
        off_design_curves=off_figs,
        warnings=warnings,
        figures=figures,
        timings=timings,
        elapsed_s=time.perf_counter() - t0,
    )
