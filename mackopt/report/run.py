"""The report of a synthesis run (``mackopt run``).

:func:`write_report` takes a loaded problem file (its :class:`SynthesisProblem`, ROM set and
optional ``[full_model]`` and ``[robustness]``) and the
:class:`~mackopt.synthesis.multistart.BatchResult` of its multi-start batch; it evaluates the
design once (:func:`mackopt.analysis.design.evaluate_design`, a
:class:`~mackopt.analysis.design.DesignEvaluation`) and renders it
(:func:`render_report`, which computes nothing: no norm, evaluation, margin, baseline or
frequency response) into an output directory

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
  the first sensor, :func:`mackopt.analysis.flowdata.plot_h2_along_x`) and, in feedback,
  ``nyquist_full.png`` (the Nyquist verdict on the data).

Full models: ``ginzburg-landau`` (a state space: closed-loop eigenvalues, exact norms) or
``frequency-data`` (a ``responses.npz``: the closed loop by algebra on the data,
:func:`mackopt.analysis.flowdata.evaluate_responses`; stability by the generalized Nyquist
criterion, which may be *undetermined*; peaks of ``S``/``KS`` and local H2 norms on the
data grid, so band-limited to it). An unstable loop gets no closed-loop values.

Conventions: ``u = K y`` (positive feedback), frequencies in rad per time unit of the ROM
set, H2 norms for unit-intensity white ``w`` (:mod:`mackopt.analysis.closedloop`), margins
of ``L = -T_yu K`` (:mod:`mackopt.analysis.margins`). Infinite values are written to JSON as
the strings ``"inf"``/``"-inf"``, NaN as ``null``.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mackopt._progress import reporter
from mackopt.analysis.design import ControllerEvaluation, DesignEvaluation, evaluate_design
from mackopt.analysis.flowdata import plot_h2_along_x
from mackopt.analysis.margins import draw_nyquist
from mackopt.analysis.nyquist import plot_nyquist as plot_nyquist_data
from mackopt.analysis.offdesign import plot_off_design, plot_off_design_nyquist
from mackopt.errors import ReportError
from mackopt.jsonio import jsonable, write_json_atomic, write_text_atomic
from mackopt.problems import ProblemFile
from mackopt.report.figures import (
    plot_bode,
    plot_bounds,
    plot_h2,
    plot_noise_profile,
    plot_noise_psd,
)
from mackopt.report.fmt import RESULT_FORMAT, margins_json, ss_dict
from mackopt.report.markdown import report_md
from mackopt.synthesis.multistart import BatchResult

__all__ = [
    "ReportError",
    "render_report",
    "write_report",
]

logger = logging.getLogger(__name__)

_BATCH_KEYS = (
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


# ---------------------------------------------------------------------------- document
def _structured_part(ev: DesignEvaluation) -> dict:
    """The structured controller's part of the Table 2 row (its ROM and full-model values)."""
    s = ev.structured
    part: dict[str, Any] = {
        "controller_label": s.label,
        "objective": s.objective,
        "rom": s.rom.to_dict() if s.rom else None,
        "margins": margins_json(s.margins),
    }
    if s.table2_rom is not None:
        part["table2_rom"] = s.table2_rom
    if ev.full_model is not None:
        part["full"] = s.full
    return part


def _lqg_part(ev: DesignEvaluation, q: ControllerEvaluation) -> dict:
    """``result.json``'s ``lqg``: the baseline's verification, ROM and full-model values."""
    v = q.verification
    part: dict[str, Any] = {
        "controller_label": q.label,
        "order": int(q.controller.nstates),
        "objective": q.objective,
        "norms": v.norms,
        "satisfied": v.satisfied,
        "meets_requirements": v.verified,
        "rom": q.rom.to_dict(),
        "margins": margins_json(q.margins),
        "controller": ss_dict(q.controller),
    }
    if q.table2_rom is not None:
        part["table2_rom"] = q.table2_rom
    if ev.full_model is not None:
        part["full"] = q.full
        part["margins_full"] = margins_json(q.margins_full)
    return part


def _full_model_part(ev: DesignEvaluation) -> dict | None:
    """``result.json``'s ``full_model`` (None when not evaluated)."""
    full = ev.full_model
    if full is None:
        return None
    fm = full.model
    s = ev.structured
    if fm.kind == "frequency-data":
        fb = fm.blocks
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
            "grid": s.full["grid"],
            "plant_unstable": fm.plant_unstable,
            "positions": fm.positions,
            "evaluation": s.full,
            "margins": None,
            "profile": full.profile,
            "warnings": list(full.warnings),
        }
    doc: dict[str, Any] = {
        "kind": fm.kind,
        "setup": fm.setup,
        "states": int(fm.system.nstates),
        "config": jsonable(dataclasses.asdict(fm.config)) if fm.config is not None else None,
        "positions": fm.positions,
        "evaluation": s.full,
        "margins": margins_json(s.margins_full),
    }
    if full.profile is not None:
        doc["profile"] = full.profile
    return doc


def _document(ev: DesignEvaluation, structured: dict, lqg_doc: dict | None) -> dict[str, Any]:
    """The ``result.json`` document (before its figures and last timings)."""
    prob, romset, rec = ev.problem, ev.romset, ev.record
    st = prob.structure
    sensors, positions = ev.sensors, ev.positions
    rob_doc = {
        **({"sensor_noise": ev.sensor_noise} if ev.sensor_noise is not None else {}),
        **({"off_design": ev.off_design} if ev.off_design is not None else {}),
    }
    return {
        "format": RESULT_FORMAT,
        "problem": prob.name,
        "problem_file": ev.source,
        "description": ev.description,
        "problem_fingerprint": ev.problem_fingerprint,
        "batch_fingerprint": ev.batch_summary.get("fingerprint"),
        "setup": ev.setup,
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
        "requirements": [r.to_dict() for r in ev.requirements],
        "rom": structured["rom"],
        "table2_rom": structured.get("table2_rom"),
        "margins": structured["margins"],
        "controller": ss_dict(ev.controller),
        "lqg": lqg_doc,
        "full_model": _full_model_part(ev),
        **({"robustness": rob_doc} if rob_doc else {}),
        "warnings": list(ev.warnings),
        "batch": {k: ev.batch_summary.get(k) for k in _BATCH_KEYS},
        "timings": {k: v for k, v in ev.timings.items() if k != "figure_data_s"},
        "figures": [],
    }


# ---------------------------------------------------------------------------- figures
def _figures(ev: DesignEvaluation, doc: dict, out: Path) -> list[str]:
    """Draw the PNGs of ``ev`` into ``out``; returns their names (in report order)."""
    names: list[str] = []
    fd = ev.figures
    unit = ev.position_unit
    sensors = ev.sensors
    fm = ev.full_model.model if ev.full_model is not None else None
    if plot_bounds(fd.bounds, out / "sensitivity.png") is not None:
        names.append("sensitivity.png")
    fev = ev.structured.flow
    if fd.nyquist is not None:  # the ROM loop (feedforward: the full model's true loop)
        draw_nyquist(fd.nyquist, out / "nyquist.png", annotate=True)
        names.append("nyquist.png")
    elif fev is not None and fev.true_loop is not None:  # feedforward on data: the true loop
        plot_nyquist_data(
            fev.true_loop,
            out / "nyquist.png",
            f"true loop through {fev.y} (full model, data): {fev.true_loop.verdict()}",
        )
        names.append("nyquist.png")
    if fev is not None and fev.stability is not None:
        title = f"det(I - T_yu K) on the full model's data: {fev.stability.verdict()}"
        plot_nyquist_data(fev.stability, out / "nyquist_full.png", title)
        names.append("nyquist_full.png")
    if ev.structured.rom is not None:
        pos_plot = ev.positions or (fm.positions if fm is not None else None)
        plot_h2(sensors, jsonable(doc), pos_plot, unit, out / "h2.png")
        names.append("h2.png")
    if fev is not None:
        ref = sensors[0] if sensors else "z1"
        plot_h2_along_x(ev.flow_evaluations, out / "h2_along_x.png", unit or "x", ref)
        names.append("h2_along_x.png")
    if ev.sensor_noise_curves is not None:
        plot_noise_psd(ev.sensor_noise_curves, ev.sensor_noise, out / "noise_psd.png")
        names.append("noise_psd.png")
        path = out / "noise_along_x.png"
        if plot_noise_profile(ev.sensor_noise_curves, unit or "x", path) is not None:
            names.append("noise_along_x.png")
    if ev.off_design_curves is not None:
        ref = ev.off_design["reference_open"]
        plot_off_design(ev.off_design_curves, ref, out / "h2_off_design.png", unit or "x")
        names.append("h2_off_design.png")
        path = out / "nyquist_off_design.png"
        if plot_off_design_nyquist(ev.off_design_curves, "K", path) is not None:
            names.append("nyquist_off_design.png")
    plot_bode(fd.omegas, fd.bode, out / "controller_bode.png")
    names.append("controller_bode.png")
    return names


# ---------------------------------------------------------------------------- report
def render_report(
    evaluation: DesignEvaluation,
    out_dir: str | Path,
    log: Callable[[str], None] | None = None,
) -> dict:
    """Write ``report.md``, ``result.json`` and the PNGs of ``evaluation`` into ``out_dir``
    (module docstring), from the evaluation only. Returns the ``result.json`` document;
    ``timings`` gets ``figures_s`` (the figures' curves in the evaluation plus their
    drawing) and ``report_s`` (the evaluation and this rendering). Progress lines go to
    ``log`` if given, else to the logger ``mackopt.report.run`` at INFO."""
    t0 = time.perf_counter()
    say = reporter(log, logger)
    ev = evaluation
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    structured = _structured_part(ev)
    lqg_doc = _lqg_part(ev, ev.lqg) if ev.lqg is not None else None
    doc = _document(ev, structured, lqg_doc)
    timings = doc["timings"]

    t = time.perf_counter()
    say("writing figures ...")
    for name in _figures(ev, doc, out):
        doc["figures"].append(name)
    timings["figures_s"] = ev.timings.get("figure_data_s", 0.0) + time.perf_counter() - t
    timings["report_s"] = ev.elapsed_s + time.perf_counter() - t0

    doc = jsonable(doc)
    write_json_atomic(out / "result.json", doc)
    text = report_md(doc, structured, lqg_doc, ev.sensors, ev.position_unit)
    write_text_atomic(out / "report.md", text)
    say(f"wrote {out / 'report.md'} and {out / 'result.json'}")
    return doc


def write_report(
    pf: ProblemFile,
    batch: BatchResult,
    out_dir: str | Path,
    lqg: bool = True,
    full_model: bool = True,
    log: Callable[[str], None] | None = None,
) -> dict:
    """Evaluate the best controller of ``batch`` and write the report (module docstring):
    :func:`~mackopt.analysis.design.evaluate_design` then :func:`render_report`.

    ``pf``: the :class:`~mackopt.problems.ProblemFile` of the batch (its ``romset``,
    ``full_model`` and ``robustness`` are used when present); ``batch``: the
    :class:`BatchResult` of its batch; ``lqg``: compute the LQG baseline of a
    noise-amplifier plant; ``full_model``: evaluate on ``pf.full_model`` when the file
    names one (a state space, or frequency data, with the band check of the data grid
    against the ROM). Returns the ``result.json`` document; its ``warnings`` (strings that
    name the problem file and the data file) are also in ``report.md``. Raises
    :class:`ReportError` when the batch produced no controller. Progress lines ("LQG
    baseline ...", "evaluating on the full model ...") go to ``log`` if given, else to the
    loggers ``mackopt.analysis.design`` and ``mackopt.report.run`` at INFO.
    """
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    evaluation = evaluate_design(
        pf.problem,
        batch,
        romset=pf.romset,
        full_model=pf.full_model,
        robustness=pf.robustness,
        source=str(pf.path),
        description=pf.description,
        lqg=lqg,
        evaluate_full_model=full_model,
        log=log,
    )
    return render_report(evaluation, out_dir, log=log)
