"""``mackopt flow base|responses|resolvent|evaluate|impulse|pse``: the linearized-NS model
(base flow, frequency sweep, optimal resolvent gains, closed-loop evaluation of a controller
on the sweep's responses, docs/flow-evaluate.md; CN impulse runs; the PSE of the base flow).

Registered in :data:`mackopt.cli.COMMANDS` by :func:`add_flow`.
Exit status: 0 success, 1 an unstable loop (``flow evaluate``),
2 invalid input (:class:`FlowError`), 3 stability undetermined (``flow evaluate``: the
frequency data cannot decide, see the reasons printed).
"""

from __future__ import annotations

import argparse
import json
import logging
import shlex
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mackopt._npz import NpzCheck, one_line, write_npz_atomic
from mackopt._plot import panels, save
from mackopt.analysis.fields import evaluate_fields_file, write_fields
from mackopt.analysis.flowdata import evaluate_file, write_evaluation
from mackopt.cli.common import add_resume_args
from mackopt.errors import FlowError
from mackopt.flow.case import off_design_case, paper_case, time_scale
from mackopt.flow.ns.impulse import (
    SETUP_SENSORS,
    impulse_ident_data,
    load_impulse,
    run_impulse,
    save_responses,
    tail_ratio,
)
from mackopt.flow.ns.mesh import Mesh, mesh_profile
from mackopt.flow.ns.operator import NSConfig, NSOperator
from mackopt.flow.ns.resolvent import PAPER_SUBDOMAIN, chu_norm, plot_gain_curve
from mackopt.flow.ns.resolvent_sweep import run_resolvent_sweep
from mackopt.flow.ns.steady import NewtonConfig, solve_base_flow
from mackopt.flow.ns.sweep import build_model, run_sweep
from mackopt.flow.stability.growth import llst_growth_rate
from mackopt.flow.stability.pse import ns_pse, plot_growth_rates, similarity_pse
from mackopt.jsonio import write_json_atomic
from mackopt.records import check_versions, set_aside, software_versions

if TYPE_CHECKING:
    from collections.abc import Sequence

    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "add_flow",
]

logger = logging.getLogger(__name__)


#: arrays of a base-flow file (``mackopt flow base``) that must be finite when present
BASE_FLOW_ARRAYS = ("Q", "x", "y", "delta_star", "delta_star_similarity", "history")


def read_base_flow(path: Path) -> tuple[str, str, str, np.ndarray, str]:
    """(profile, case, flow case, unknowns z, dissipation_of) of a ``mackopt flow base``
    file (a file without a ``dissipation_of`` entry: ``"state"``).

    Every array is checked (finite values, real dtypes, positive wall temperatures, the
    texts); a bad file is one :class:`FlowError` naming the file and the key."""

    check = NpzCheck.read(path, FlowError, "base-flow file")
    if "z" not in check or "profile" not in check:
        raise FlowError(f"{path} is not a base flow of 'mackopt flow base' (no z/profile)")
    z = check.real("z", ndim=1)
    prof, case = check.text("profile"), check.text("case")
    flow_case = check.text("flow_case", case)
    diss = check.text("dissipation_of", "state")
    if diss not in ("state", "deviation"):
        raise check.fail("dissipation_of", f"must be 'state' or 'deviation', got {diss!r}")
    for key in BASE_FLOW_ARRAYS:
        if key in check:
            check.real(key)
    for key in ("Tw", "Tw_similarity"):
        if key in check:
            check.real(key, positive=True)  # temperatures over T_inf
    return prof, case, flow_case, z, diss


def read_json(path: Path) -> dict:
    """A JSON object file that mackopt wrote (``base.json``, ``pse.json``); a damaged one is
    a FlowError naming it (delete it: it is written again)."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise FlowError(f"{path}: not a readable JSON file ({one_line(exc)})") from None
    if not isinstance(doc, dict):
        raise FlowError(f"{path}: a JSON object expected")
    return doc


def ns_config(dissipation_of: str | None):
    """NSConfig of the CLI (``--dissipation-of``; None: the NSConfig default)."""

    return NSConfig() if dissipation_of is None else NSConfig(dissipation_of=dissipation_of)


def base_operator(path: Path, profile: str, case, z: np.ndarray, dissipation_of: str):
    """The NS operator of ``profile`` for ``case``, checked against the unknowns ``z``: their
    number, and a physical state (density and temperature > 0 at every point)."""

    op = NSOperator(Mesh.build(mesh_profile(profile)), case, ns_config(dissipation_of))
    if z.shape != (op.n,):
        raise FlowError(f"{path} has {z.size} unknowns, the {profile} mesh {op.n}")
    if not np.all(np.isfinite(z)):
        raise FlowError(f"{path}: z has NaN or infinite entries")
    with np.errstate(all="ignore"):
        pr = op.primitives(op.full_state(z))
    for key, what in (("rho", "density"), ("T", "temperature")):
        v = pr[key]
        bad = ~(np.isfinite(v) & (v > 0))
        if np.any(bad):
            i, j = (int(k) for k in np.argwhere(bad)[0])
            raise FlowError(
                f"{path}: z is not a physical state: {what} {v[i, j]:.6g} at grid point "
                f"({i}, {j}) (x = {op.mesh.x[i]:.6g}, y = {op.mesh.y[j]:.6g}); must be > 0"
            )
    return op


# ---------------------------------------------------------------------------- flow


def _omega_list(text: str) -> list[float]:
    try:
        return [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--omegas expects comma-separated numbers, got {text!r}"
        ) from None


def _stride_arg(text: str) -> tuple[int, int]:
    try:
        v = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        v = []
    if len(v) == 1:
        v = v * 2
    if len(v) != 2 or min(v) < 1:
        raise argparse.ArgumentTypeError(
            f"--field-stride expects K or KX,KY (integers >= 1), got {text!r}"
        )
    return v[0], v[1]


def add_flow(sub: Any) -> None:
    p = sub.add_parser(
        "flow",
        help="linearized Navier-Stokes model: base flow, frequency responses, resolvent gains, "
        "closed-loop evaluation of a controller",
        description=(
            "base: Newton base flow on the mesh profile (residual history on stderr), "
            "DIR/base.npz, base.json (wall temperature and delta* vs similarity) and "
            "base_flow.png. responses: T(i omega) of every input (w = B_w, u = B_u) to every "
            "sensor (y_ff, y_fb, z1..z6, --probes wall probes) from DIR/base.npz (computed "
            "when missing), one file per frequency in DIR/responses/freq (resumable), "
            "assembled into DIR/responses/responses.npz. resolvent: optimal resolvent gains "
            "(Chu energy / momentum forcing, paper sub-domain) at the frequencies, "
            "DIR/resolvent/resolvent.json and gain.png. evaluate: a controller (--controller, "
            "u = K y positive feedback) closed on the responses (--responses, default "
            "DIR/responses/responses.npz) by algebra: Nyquist stability, T^c at every probe, "
            "local H2 and peak along x, N-factor saving, S, KS, PSDs of y and u; "
            "DIR/evaluate/NAME-SETUP/evaluate.json and PNGs. --fields: responses also store "
            "the primitive perturbation fields (rho', u', v', T') of the responses to w and u "
            "(DIR/responses/freq/q_*.npz, every --field-stride-th point); evaluate adds the "
            "r.m.s. fields without/with control (fields.json, rms_max_y.png, u_rms_map.png). "
            "impulse: Crank-Nicolson impulse responses of w and u to every sensor and probe "
            "(--dt, --samples; resumable from DIR/impulse/state.npz), DIR/impulse/impulse.npz, "
            "DATA files for `mackopt ident` (data-feedback.npz, data-feedforward.npz, "
            "sampling 'bilinear': exact at any step) and responses.npz at the --f-range/"
            "--omegas frequencies (default 0.005..0.5, 100) from the same samples. "
            "pse: the linear PSE (non-parallel second-mode growth) of the base flow at "
            "--omegas (default 0.237) over --x-range, DIR/pse/pse.json (alpha, wall-pressure "
            "growth rate and ln amplitude along x; resumable) and pse.png against the LLST. "
            "omega in U_inf/delta0* (= F)."
        ),
    )
    p.add_argument(
        "action",
        choices=("base", "responses", "resolvent", "evaluate", "impulse", "pse"),
        help="what to compute",
    )
    p.add_argument("--case", choices=("paper",), default="paper", help="flow case")
    p.add_argument(
        "--profile",
        choices=("coarse", "default", "fine", "paper"),
        default="coarse",
        help="mesh profile (default coarse)",
    )
    om = p.add_mutually_exclusive_group()
    om.add_argument(
        "--omegas",
        type=_omega_list,
        metavar="F1,F2,...",
        help="frequencies omega = F (comma-separated)",
    )
    om.add_argument(
        "--f-range",
        nargs=3,
        metavar=("LO", "HI", "N"),
        help="N equispaced frequencies in [LO, HI] (default 0.05 0.35 31)",
    )
    p.add_argument(
        "--dissipation-of",
        choices=("state", "deviation"),
        default=None,
        help="artificial dissipation of the state q or of its deviation from the "
        "reference (similarity) state, q - q_ref, when a base flow is computed "
        "(default: NSConfig's, 'deviation'); a stored base keeps its own",
    )
    p.add_argument(
        "--probes",
        type=int,
        default=0,
        help="extra equispaced wall-pressure probes along x (default 0)",
    )
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    p.add_argument(
        "--scheduler",
        metavar="ADDR",
        help="responses, resolvent: run the frequencies on the Dask cluster of this "
        "scheduler (tcp://host:8786) instead of local processes",
    )
    p.add_argument(
        "--k",
        type=int,
        default=1,
        help="resolvent: number of leading gains per frequency (default 1)",
    )
    p.add_argument(
        "--controller",
        type=Path,
        metavar="FILE",
        help="evaluate: result.json of `mackopt run`, summary.json or start record "
        "of a batch, or .npz with A, B, C, D (K maps y to u, u = K y)",
    )
    p.add_argument(
        "--setup",
        choices=("feedback", "feedforward"),
        default="feedback",
        help="evaluate: y = y_fb (feedback, default) or y_ff (feedforward)",
    )
    p.add_argument(
        "--responses",
        type=Path,
        metavar="PATH",
        help="evaluate: responses file (default DIR/responses/responses.npz)",
    )
    p.add_argument(
        "--noise-rms",
        type=float,
        default=0.0,
        help="evaluate: r.m.s. of the white sensor noise on y (default 0), "
        "band-limited to --noise-band",
    )
    p.add_argument(
        "--noise-band",
        type=float,
        metavar="OMEGA",
        help="evaluate: noise band |omega| <= OMEGA (default: last frequency)",
    )
    p.add_argument(
        "--plant-unstable",
        type=int,
        default=0,
        help="evaluate: unstable poles of the flow model (default 0: globally stable)",
    )
    p.add_argument(
        "--fields",
        action="store_true",
        help="responses: also store the primitive perturbation fields of the "
        "responses (about 2 MB per frequency on the coarse profile); evaluate: "
        "r.m.s. fields u'_rms, T'_rms without and with control from them",
    )
    p.add_argument(
        "--field-stride",
        type=_stride_arg,
        default=(1, 1),
        metavar="K[,KY]",
        help="responses --fields: keep every K-th point in x (and KY-th in y; "
        "default K) of the field (default 1)",
    )
    p.add_argument(
        "--U-change",
        dest="u_change",
        type=float,
        default=0.0,
        metavar="PCT",
        help="base/responses: off-design free-stream velocity change in percent "
        "(same T, sensors and actuator at the same physical positions; responses "
        "in the nominal time unit, so F is the nominal F)",
    )
    p.add_argument(
        "--rho-change",
        dest="rho_change",
        type=float,
        default=0.0,
        metavar="PCT",
        help="base/responses: off-design free-stream density change in percent",
    )
    p.add_argument(
        "--dt",
        type=float,
        default=1.0,
        help="impulse: sample time = CN step in delta0*/U_inf (default 1)",
    )
    p.add_argument(
        "--samples", type=int, default=3000, help="impulse: number of samples (default 3000)"
    )
    p.add_argument(
        "--checkpoint-every",
        type=int,
        default=100,
        help="impulse: resumable state every N samples (default 100)",
    )
    p.add_argument(
        "--x-range",
        type=float,
        nargs=2,
        metavar=("X0", "X1"),
        help="pse: first and last station [delta0*] (default 800 and the end "
        "of the useful domain; the start needs a second mode of the LLST)",
    )
    p.add_argument(
        "--similarity",
        action="store_true",
        help="pse: on the similarity layer of the case (its own V and streamwise "
        "growth; no base flow needed) instead of DIR/base.npz",
    )
    p.add_argument(
        "--pse-every",
        type=int,
        default=3,
        help="pse: step in grid columns (default 3; the step must exceed 1/alpha_r)",
    )
    p.add_argument(
        "--out",
        type=Path,
        help="output directory (default results/flow-CASE-PROFILE[-U+P][-rho+P])",
    )
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    add_resume_args(p)  # responses, resolvent, impulse: their records in DIR
    p.set_defaults(handler=_flow)


def _off_design(args: argparse.Namespace):
    """(case, time scale to the nominal units, directory suffix) of --U-change/--rho-change."""

    nominal = paper_case()
    case = off_design_case(nominal, args.u_change / 100.0, args.rho_change / 100.0)
    suffix = "".join(
        f"-{k}{v:+g}" for k, v in (("U", args.u_change), ("rho", args.rho_change)) if v != 0.0
    )
    return case, time_scale(case, nominal), suffix


def _f_range(v: list[str]) -> list[float]:

    try:
        lo, hi, n = float(v[0]), float(v[1]), int(v[2])
    except ValueError:
        raise FlowError(f"--f-range expects LO HI N (N an integer), got {' '.join(v)}") from None
    if not (0 < lo and (lo < hi or (n == 1 and lo == hi)) and n >= 1):
        raise FlowError(f"--f-range needs 0 < LO < HI and N >= 1, got {' '.join(v)}")
    return list(np.linspace(lo, hi, n))


def _flow(args: argparse.Namespace) -> int:

    if args.jobs < 1:
        raise FlowError(f"--jobs must be >= 1, got {args.jobs}")
    if args.probes < 0:
        raise FlowError(f"--probes must be >= 0, got {args.probes}")
    off = args.u_change != 0.0 or args.rho_change != 0.0
    if off and args.action not in ("base", "responses", "impulse"):
        raise FlowError(
            f"--U-change/--rho-change apply to 'base', 'responses' and 'impulse', not "
            f"{args.action!r} "
            "(evaluate a controller on the off-design responses with --responses)"
        )
    case, tscale, suffix = _off_design(args)
    args.flow_case = case
    name = f"flow-{args.case}-{args.profile}{suffix}"
    out = args.out if args.out is not None else Path("results") / name
    log = logger.info  # the library modules log to their own loggers
    if args.action == "evaluate":
        return _flow_evaluate(args, out, log)
    omegas = None
    if args.action in ("responses", "resolvent", "impulse", "pse"):
        default = ["0.005", "0.5", "100"] if args.action == "impulse" else ["0.05", "0.35", "31"]
        if args.action == "pse" and args.f_range is None:
            default = ["0.237", "0.237", "1"]
        omegas = (
            args.omegas
            if args.omegas is not None
            else _f_range(args.f_range if args.f_range is not None else default)
        )
        if not omegas or any(not (w > 0 and np.isfinite(w)) for w in omegas):
            raise FlowError(f"frequencies omega must be positive, got {omegas}")
    if args.fields and args.action not in ("responses", "evaluate"):
        raise FlowError(f"--fields applies to 'responses' and 'evaluate', not {args.action!r}")
    if args.action == "resolvent" and args.k < 1:
        raise FlowError(f"--k must be >= 1, got {args.k}")
    if args.action == "impulse" and not (np.isfinite(args.dt) and args.dt > 0):
        raise FlowError(f"--dt must be finite and > 0, got {args.dt}")
    if args.action == "impulse" and args.samples < 10:
        raise FlowError(f"--samples must be >= 10, got {args.samples}")
    if args.action == "pse" and args.pse_every < 1:
        raise FlowError(f"--pse-every must be >= 1, got {args.pse_every}")
    if args.x_range is not None and not args.x_range[0] < args.x_range[1]:
        raise FlowError(f"--x-range must be increasing, got {args.x_range}")
    if args.action == "pse" and args.similarity:
        op, z, summary = None, None, "similarity layer (no Navier-Stokes base flow)"
    elif args.similarity:
        raise FlowError(f"--similarity applies to 'pse', not {args.action!r}")
    else:
        op, z, summary = _base_flow(args, out, log)
    if args.action == "base":
        doc = summary
    elif args.action == "resolvent":
        doc = _flow_resolvent(args, op, z, omegas, out, log)
        doc["base"] = summary
    elif args.action == "pse":
        doc = _flow_pse(args, op, z, omegas, out, log)
        doc["base"] = summary
    else:
        t0 = time.perf_counter()
        model = build_model(
            op,
            z,
            args.probes,
            time_scale=tscale,
            fields=args.fields,
            field_stride=args.field_stride,
        )
        if tscale != 1.0:
            log(
                f"off-design case {case.name}: A and B scaled by U'/U = {tscale:.6g} "
                "(nominal time unit)"
            )
        log(
            f"model: n = {model.A.shape[0]}, A nnz = {model.A.nnz}, built in "
            f"{time.perf_counter() - t0:.1f} s"
        )
        if args.action == "impulse":
            return _flow_impulse(args, model, omegas, out, summary, log)
        info = run_sweep(
            model,
            omegas,
            out / "responses",
            jobs=args.jobs,
            fields=args.fields,
            scheduler=args.scheduler,
            fresh=args.fresh,
            resume_anyway=args.resume_anyway,
        )
        doc = {"base": summary, "sweep": info, "outputs": model.outputs, "inputs": model.inputs}
    if args.json:
        json.dump(doc, sys.stdout, default=float)
        sys.stdout.write("\n")
    elif args.action == "resolvent":
        g = ", ".join(f"{w:.4g}: {r[0]:.4g}" for w, r in zip(omegas, doc["gains"], strict=True))
        print(
            f"resolvent ({args.case}, {args.profile}): sigma_1 at F = {g}; "
            f"{doc['time_s']:.1f} s; files in {doc['out_dir']}/"
        )
    elif args.action == "pse":
        for F in (f"{w:g}" for w in omegas):
            e = doc["frequencies"][F]
            msg = (
                e["error"]
                if "error" in e
                else (
                    f"max d/dx ln|p_w| {e['max_rate']:.4g} at x = {e['x_max_rate']:.1f}, ln "
                    f"amplitude {e['N_end']:.3f} over [{e['x'][0]:.1f}, {e['x'][-1]:.1f}]"
                )
            )
            print(f"pse ({args.case}, {args.profile}) F = {F}: {msg}")
        print(f"files in {out / 'pse'}/")
    elif args.action == "base":
        print(
            f"base flow ({case.name}, {args.profile}): max|N| = {summary['residual_max']:.2e} "
            f"after {summary['newton_steps']} steps; T_w/T_inf {summary['Tw_range'][0]:.4f}.."
            f"{summary['Tw_range'][1]:.4f} (similarity {summary['Tw_similarity']:.4f}), "
            f"delta* error {summary['delta_star_err_max']:+.2%} (max |.|, x >= 300; "
            f"{summary['delta_star_err_edge_max']:+.2%} against the similarity layer of the "
            f"local edge state); "
            f"files in {out}/"
        )
    else:
        print(
            f"responses ({case.name}, {args.profile}): {len(omegas)} frequencies, "
            f"{len(info['computed'])} computed, {len(info['skipped'])} reused, "
            f"{info['time_s']:.1f} s; {info['path']}"
        )
    return 0


def _flow_pse(args, op, z, omegas, out: Path, log) -> dict:
    """The ``pse`` action: the PSE of the base flow (``op``, ``z``; ``None``: the similarity
    layer of the case at the mesh profile's columns) at each frequency, written per
    frequency to DIR/pse/pse.json (frequencies already there are skipped), and pse.png."""

    mesh = op.mesh if op is not None else Mesh.build(mesh_profile(args.profile))
    lo, hi = args.x_range if args.x_range is not None else (800.0, mesh.config.x_useful)
    d = out / "pse"
    d.mkdir(parents=True, exist_ok=True)
    path = d / "pse.json"
    key = {
        "x_range": [lo, hi],
        "every": args.pse_every,
        "profile": args.profile,
        "base_flow": "base.npz" if op is not None else "similarity",
    }
    key["case"] = args.flow_case.name
    doc = _pse_records(path, key, args)
    if op is not None:
        Q = op.full_state(z)
        run = lambda F: ns_pse(op, Q, F, (lo, hi), every=args.pse_every)  # noqa: E731
    else:
        xs = mesh.x[(mesh.x >= lo) & (mesh.x <= hi)][:: args.pse_every]
        run = lambda F: similarity_pse(args.flow_case, F, xs)  # noqa: E731
    for F in omegas:
        name = f"{F:g}"
        if name in doc["frequencies"] and "error" not in doc["frequencies"][name]:
            log(f"PSE F = {name}: in {path}, skipped")
            continue
        t0 = time.perf_counter()
        try:
            r = run(F)
        except FlowError as e:
            msg = f"{e} (a later start, --x-range, may have one)" if "mode" in str(e) else str(e)
            log(f"PSE F = {name} failed: {msg}")
            doc["frequencies"][name] = {"error": msg}
            write_json_atomic(path, doc)
            continue
        g, la = r.growth_rate(), r.log_amplitude()
        try:
            llst = llst_growth_rate(F, r.x, case=args.flow_case, x_seed=float(r.x[np.argmax(g)]))
            sigma = llst.sigma.tolist()
        except FlowError as e:
            log(f"LLST at F = {name}: {e}")
            sigma = None
        k = int(np.argmax(g))
        doc["frequencies"][name] = r.to_dict() | {
            "ln_amplitude_p_wall": la.tolist(),
            "max_rate": float(g[k]),
            "x_max_rate": float(r.x[k]),
            "N_end": float(la[-1] - la[0]),
            "llst_sigma": sigma,
            "time_s": time.perf_counter() - t0,
        }
        write_json_atomic(path, doc)
        log(
            f"PSE F = {name}: {r.x.size} stations in {time.perf_counter() - t0:.1f} s, max "
            f"rate {g[k]:.4g} at x = {r.x[k]:.1f}"
        )
    _plot_pse(
        doc, d / "pse.png", f"{args.profile} base flow" if op is not None else "similarity layer"
    )
    return doc | {"files": [str(path), str(d / "pse.png")]}


_PSE_SERIES = ("x", "alpha_r", "alpha_i", "growth_rate_p_wall", "ln_amplitude_p_wall")


def _pse_entry_problem(e: Any) -> str | None:
    """What is wrong with one frequency's entry of pse.json (None: a valid result or a
    recorded error)."""
    if not isinstance(e, dict):
        return "not a table"
    if "error" in e:
        return None if isinstance(e["error"], str) else "'error' is not a text"
    n = None
    for k in _PSE_SERIES:
        v = e.get(k)
        if not isinstance(v, list) or not v:
            return f"{k!r} missing or empty"
        try:
            a = np.array(v, dtype=float)
        except (TypeError, ValueError):
            return f"{k!r} is not numbers"
        if a.ndim != 1 or (n is not None and a.size != n):
            return f"{k!r} has {a.size} values, 'x' {n}"
        if k != "ln_amplitude_p_wall" and not np.all(np.isfinite(a)):
            return f"{k!r} has NaN or infinite values"
        n = a.size
    for k in ("max_rate", "x_max_rate", "N_end"):
        if not isinstance(e.get(k), (int, float)) or isinstance(e.get(k), bool):
            return f"{k!r} is not a number"
    sigma = e.get("llst_sigma")
    if sigma is not None and (not isinstance(sigma, list) or len(sigma) != n):
        return "'llst_sigma' does not have one value per station"
    return None


def _pse_records(path: Path, key: dict, args: argparse.Namespace) -> dict:
    """The resumable content of DIR/pse/pse.json for the settings ``key``: the earlier
    frequencies when the file was made with the same settings and software versions
    (:func:`mackopt.records.check_versions`: other versions are refused unless
    ``--resume-anyway``; ``--fresh`` starts afresh); results of other settings are
    refused (FlowError: nothing is overwritten), an unreadable file is set aside, an entry
    that is not a valid result dropped (computed again), each with a warning."""
    versions = software_versions()
    fresh = key | {"versions": versions, "frequencies": {}}
    if not path.exists() or args.fresh:
        return fresh
    try:
        doc = read_json(path)
    except FlowError as exc:
        set_aside(path, str(exc).split(": ", 1)[-1])
        return fresh
    if not isinstance(doc.get("frequencies"), dict):
        set_aside(path, "no 'frequencies' table")
        return fresh
    changed = [k for k in key if doc.get(k) != key[k]]
    if changed:
        there = ", ".join(f"{k} {doc.get(k)!r}" for k in changed)
        here = ", ".join(f"{k} {key[k]!r}" for k in changed)
        raise FlowError(
            f"{path} holds PSE results of other settings ({there}; this run: {here}): "
            "choose another --out, or --fresh to replace them"
        )
    check_versions(path.parent, doc.get("versions"), versions, resume_anyway=args.resume_anyway)
    for F, e in list(doc["frequencies"].items()):
        why = _pse_entry_problem(e)
        if why is not None:
            logger.warning(f"warning: {path}: frequency {F}: {why}; computing it again")
            del doc["frequencies"][F]
    return doc | {"versions": versions}


def _plot_pse(
    doc: dict, path: Path | None = None, base: str = "similarity layer", *, ax: Axes | None = None
) -> Figure:
    """PSE (solid) and LLST (dashed) growth rates of every frequency of ``doc``
    (:func:`plot_growth_rates`, same ``ax``/``path`` handling)."""

    series = []
    for i, (F, e) in enumerate(doc["frequencies"].items()):
        if "error" in e:
            continue
        c = f"C{i % 10}"
        series.append((e["x"], e["growth_rate_p_wall"], f"PSE, F = {F}", {"color": c}))
        if e.get("llst_sigma") is not None:
            series.append(
                (e["x"], e["llst_sigma"], f"LLST, F = {F}", {"color": c, "ls": "--", "lw": 0.8})
            )
    title = f"second-mode growth: PSE of the {base}, LLST (similarity)"
    return plot_growth_rates(series, path, title, ax=ax)


def _git_commit() -> str | None:
    """The commit of the source tree (with ``+dirty`` when it has changes), if it is a git
    checkout with git available."""
    import subprocess

    here = Path(__file__).resolve().parent
    try:
        run = {"cwd": here, "capture_output": True, "text": True, "timeout": 10}
        rev = subprocess.run(["git", "rev-parse", "HEAD"], check=True, **run).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "-uno"], **run).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    return rev + ("+dirty" if dirty.strip() else "")


def _flow_impulse(args, model, omegas, out: Path, summary: dict, log) -> int:
    """The ``impulse`` action: CN run, DATA files of both set-ups, responses.npz."""

    path = run_impulse(
        model,
        args.dt,
        args.samples,
        out,
        args.checkpoint_every,
        fresh=args.fresh,
        resume_anyway=args.resume_anyway,
    )
    imp = load_impulse(path)
    d = path.parent
    files = [str(path)]
    source = {
        "flow_case": args.flow_case.name,
        "command": "mackopt " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
        "commit": _git_commit(),
        "dissipation_of": summary["dissipation_of"],
    }
    for setup in SETUP_SENSORS:
        data = impulse_ident_data(imp, setup, source)
        files.append(str(data.save(d / f"data-{setup}.npz")))
    files.append(str(save_responses(imp, omegas, d / "responses.npz")))
    tails = tail_ratio(imp["Y"])
    names = imp["outputs"]
    worst = int(np.argmax(tails.max(axis=1)))
    doc = {
        "base": summary,
        "dt": imp["dt"],
        "samples": int(imp["Y"].shape[-1]),
        "t_lu": float(imp["t_lu"]),
        "t_steps": float(imp["t_steps"]),
        "files": files,
        "tail_ratio_max": float(tails.max()),
        "tail_ratio_worst_output": names[worst],
        "tail_ratio": {n: tails[i].tolist() for i, n in enumerate(names)},
    }
    write_json_atomic(d / "impulse.json", doc, default=float)
    if args.json:
        json.dump(doc, sys.stdout, default=float)
        sys.stdout.write("\n")
    else:
        print(
            f"impulse ({args.flow_case.name}, {args.profile}): {doc['samples']} samples, "
            f"dt = {imp['dt']:g}, largest tail ratio {doc['tail_ratio_max']:.2e} "
            f"({names[worst]}); files in {d}/"
        )
    return 0


def _base_flow(args: argparse.Namespace, out: Path, log):
    """The base flow of DIR/base.npz (checked against --case/--profile) or a new one
    (``base`` always recomputes); returns (operator, z, summary dict)."""

    path = out / "base.npz"
    if args.action != "base" and path.exists():
        prof, case, flow_case, z, diss = read_base_flow(path)
        if prof != args.profile or case != args.case or flow_case != args.flow_case.name:
            raise FlowError(
                f"{path} is a base flow of case {flow_case!r}, profile {prof!r}, not "
                f"{args.flow_case.name!r}/{args.profile!r}: use another --out or run "
                "'flow base'"
            )
        if args.dissipation_of is not None and args.dissipation_of != diss:
            raise FlowError(
                f"{path} is a base flow with the dissipation of the {diss}, not of the "
                f"{args.dissipation_of}: use another --out or run 'flow base'"
            )
        op = base_operator(path, args.profile, args.flow_case, z, diss)
        log(f"base flow read from {path}")
        summary = read_json(out / "base.json") if (out / "base.json").exists() else {}
        summary.setdefault("dissipation_of", diss)  # a base.json without the entry: base.npz's form
        return op, z, summary

    t0 = time.perf_counter()
    op = NSOperator(
        Mesh.build(mesh_profile(args.profile)), args.flow_case, ns_config(args.dissipation_of)
    )
    log(
        f"Newton base flow, case {op.case.name}, profile {args.profile}: {op.nx} x {op.ny} "
        f"points, n = {op.n}, dissipation of the {op.config.dissipation_of}"
    )
    bf = solve_base_flow(op, NewtonConfig(reuse_ratio=0.3))  # a line per step: its logger
    log(f"  converged: max|N| = {bf.residual_max:.3e} ({time.perf_counter() - t0:.1f} s)")
    x = op.mesh.x
    tw = bf.wall_temperature()
    ds = bf.displacement_thickness()
    ds_sim = op.base.delta_star * np.asarray(op.scales.lstar(x))
    out.mkdir(parents=True, exist_ok=True)
    hist = np.array(
        [[h.iteration, h.res_max, h.res_l2, h.step_max, h.t_jacobian, h.t_lu] for h in bf.history]
    )
    write_npz_atomic(
        path,
        {
            "z": bf.z,
            "Q": bf.Q,
            "x": x,
            "y": op.mesh.y,
            "Tw": tw,
            "delta_star": ds,
            "delta_star_similarity": ds_sim,
            "Tw_similarity": op.base.Tw_Te,
            "history": hist,
            "profile": args.profile,
            "case": args.case,
            "flow_case": op.case.name,
            "dissipation_of": op.config.dissipation_of,
        },
    )
    summary = {
        "case": args.case,
        "flow_case": op.case.name,
        "mach": op.mach,
        "Re_delta0": op.Re,
        "x0": op.scales.x0,
        "profile": args.profile,
        "n": op.n,
        "shape": [op.nx, op.ny],
        "dissipation": op.config.dissipation,
        "dissipation_of": op.config.dissipation_of,
        "residual_max": bf.residual_max,
        "newton_steps": len(bf.history) - 1,
        "history_max_residual": [h.res_max for h in bf.history],
        "Tw_similarity": op.base.Tw_Te,
        **bf.similarity_errors(),
        "time_s": time.perf_counter() - t0,
        "files": ["base.npz", "base.json", "base_flow.png"],
    }
    write_json_atomic(out / "base.json", summary)
    _plot_base(op, bf, ds, ds_sim, out / "base_flow.png")
    return op, bf.z, summary


def _plot_base(
    op, bf, ds, ds_sim, path: Path | None = None, *, ax: Sequence[Axes] | None = None
) -> Figure:
    """The Newton base flow: three Axes (u, T over (x, y), delta* along x against the
    similarity solution); default: a new figure; PNG at ``path`` unless None."""
    x, y = op.mesh.x, op.mesh.y
    pr = bf.primitives()
    ymax = min(float(y[-1]), 3.0 * float(ds_sim.max()))
    jy = int(np.searchsorted(y, ymax)) + 1
    fig, ax, _ = panels(ax, 3, what="_plot_base", figsize=(9, 8), constrained_layout=True)
    for a, key, lab in ((ax[0], "u", "u/U_inf"), (ax[1], "T", "T/T_inf")):
        c = a.contourf(x, y[:jy], np.real(pr[key][:, :jy]).T, levels=30, cmap="viridis")
        fig.colorbar(c, ax=a, label=lab)
        a.set_ylabel("y [delta0*]")
        a.set_title(f"base flow {lab} ({op.mesh.config.name})")
    ax[2].plot(x, ds, label="Newton base flow")
    ax[2].plot(x, ds_sim, "--", label="similarity")
    ax[2].set_xlabel("x [delta0*]")
    ax[2].set_ylabel("delta* [delta0*]")
    ax[2].legend()
    save(fig, path, dpi=110)
    return fig


def _flow_resolvent(args, op, z, omegas, out: Path, log) -> dict:
    """``flow resolvent``: the ``--k`` leading gains at each frequency (one complex LU each;
    ``--jobs`` processes or ``--scheduler``), resumable in ``DIR/resolvent/`` (one file per
    frequency), progress on stderr, ``DIR/resolvent/resolvent.json`` and ``gain.png`` of every
    frequency computed there."""

    t0 = time.perf_counter()
    A = op.jacobian(z)
    norm = chu_norm(op, op.full_state(z), PAPER_SUBDOMAIN)
    m = norm.P.shape[1]
    if not args.k < m - 1:
        raise FlowError(f"--k {args.k} too large: the sub-domain has {m} forcing unknowns")
    log(
        f"resolvent: n = {op.n}, {m} forcing unknowns, {len(omegas)} frequencies, k = {args.k} "
        f"(Jacobian {time.perf_counter() - t0:.1f} s)"
    )
    res_dir = out / "resolvent"
    sub = PAPER_SUBDOMAIN
    desc = {
        "case": args.case,
        "flow_case": op.case.name,
        "profile": args.profile,
        "subdomain": {"x": [sub.x_min, sub.x_max], "y": [sub.y_min, sub.y_max]},
    }
    res = run_resolvent_sweep(
        A,
        norm,
        omegas,
        res_dir,
        k=args.k,
        jobs=args.jobs,
        scheduler=args.scheduler,
        meta=desc,
        fresh=args.fresh,
        resume_anyway=args.resume_anyway,
    )
    gains = np.array(res["gains"])
    plot_gain_curve(
        res["omegas"],
        gains,
        res_dir / "gain.png",
        title=f"optimal resolvent gain ({args.case}, {args.profile})",
    )
    doc = {
        "case": args.case,
        "profile": args.profile,
        "n": op.n,
        "forcing_unknowns": m,
        "subdomain": desc["subdomain"],
        "conventions": "omega = F in U_inf/delta0*; gains sigma_k = ||q||_E/||f||_F (Chu "
        "energy over momentum-forcing energy, docs/flow-ns.md); energy gain = sigma_1^2",
        "omegas": res["omegas"],
        "gains": gains.tolist(),
        "energy_gain": (gains[:, 0] ** 2).tolist(),
        "t_lu": res["t_lu"],
        "t_arpack": res["t_arpack"],
        "n_apply": res["n_apply"],
        "computed": res["computed"],
        "skipped": res["skipped"],
        "time_s": time.perf_counter() - t0,
        "out_dir": str(res_dir),
        "files": ["resolvent.json", "gain.png"],
    }
    write_json_atomic(res_dir / "resolvent.json", doc)
    return doc


def _flow_evaluate(args, out: Path, log) -> int:
    """``flow evaluate``: a controller closed on ``responses.npz`` by algebra
    (:mod:`mackopt.analysis.flowdata`); with ``--fields`` also the r.m.s. fields
    (:mod:`mackopt.analysis.fields`) from the field responses stored next to it."""

    if args.controller is None:
        raise FlowError(
            "flow evaluate needs --controller FILE (result.json, summary.json, "
            "start record or .npz with A, B, C, D)"
        )
    if args.plant_unstable < 0:
        raise FlowError(f"--plant-unstable must be >= 0, got {args.plant_unstable}")
    resp = args.responses if args.responses is not None else out / "responses" / "responses.npz"
    log(f"evaluate: controller {args.controller}, {args.setup} set-up, responses {resp}")
    fe = None
    if args.fields:
        ev, fe = evaluate_fields_file(
            resp, args.controller, args.setup, args.noise_rms, args.noise_band, args.plant_unstable
        )
    else:
        ev = evaluate_file(
            resp, args.controller, args.setup, args.noise_rms, args.noise_band, args.plant_unstable
        )
    if ev.profile and ev.profile != args.profile:
        log(f"  note: the responses are of profile {ev.profile!r} (--profile {args.profile})")
    dest = out / "evaluate" / f"{args.controller.stem}-{args.setup}"
    extra = {
        "controller_file": str(args.controller),
        "responses_file": str(resp),
        "out_dir": str(dest),
    }
    if fe is not None:
        fdoc = write_fields(fe, dest, extra={"controller_file": str(args.controller)})
        extra["fields"] = {
            "files": fdoc["files"],
            "band": fdoc["band"],
            "grid": {k: v for k, v in fdoc["grid"].items() if k != "x"},
            **{
                f"{v}_peak_open": fdoc["variables"][v]["peak_open"]
                for v in ("u", "T")
                if v in fdoc["variables"]
            },
            **{
                f"{v}_peak_closed": fdoc["variables"][v].get("peak_closed")
                for v in ("u", "T")
                if v in fdoc["variables"]
            },
        }
    doc = write_evaluation(ev, dest, extra=extra)
    log(f"  {ev.verdict()}; files in {dest}/")
    if args.json:
        json.dump(doc, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(ev.summary())
        if fe is not None:
            f = extra["fields"]
            print(
                f"  fields ({f['grid']['n_x']} x {f['grid']['n_y']} points, band F in "
                f"[{f['band'][0]:.4g}, {f['band'][1]:.4g}]): max u'_rms "
                f"{f.get('u_peak_open', float('nan')):.4g} without control -> "
                f"{f.get('u_peak_closed') or float('nan'):.4g} with control"
            )
        print(f"files in {dest}/")
    return {True: 0, False: 1, None: 3}[ev.stable]
