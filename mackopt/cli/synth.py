"""``mackopt synth``, ``mackopt run`` and ``mackopt compare``: the multi-start batch of a
problem file, the main job (batch, LQG baseline, full-model evaluation, report) and results
side by side."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Any

from mackopt.cli.common import PROG, CliError, add_resume_args, positive_int, seed_int
from mackopt.problems import load_problem_file
from mackopt.report.compare import compare_results, compare_table, write_compare
from mackopt.report.run import write_report
from mackopt.synthesis.multistart import run_batch

__all__ = ["add_synth", "add_run", "add_compare"]

logger = logging.getLogger(__name__)


def _add_batch_args(p: argparse.ArgumentParser) -> None:
    """The arguments of a multi-start batch (``synth`` and ``run``)."""
    p.add_argument("problem", metavar="PROBLEM.toml", help="problem file (docs/problem-files.md)")
    p.add_argument(
        "--starts", type=positive_int, help="number of starts (default: [starts].count, or 10)"
    )
    p.add_argument(
        "--jobs",
        type=positive_int,
        help="local worker processes (default: [starts].jobs, or all cores; 1: no pool)",
    )
    p.add_argument(
        "--seed", type=seed_int, help="seed of the random starts (default: [starts].seed)"
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDR",
        help="run on a Dask distributed cluster, e.g. tcp://host:8786 (needs dask[distributed])",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        type=Path,
        help="output directory (default: results/<problem file stem>/)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument(
        "--retry-errors", action="store_true", help="re-run the starts that ended in an error"
    )
    add_resume_args(p)
    # -q/--quiet (no per-start progress lines) and -v/--verbose: every command's, build_parser


def add_synth(sub: Any) -> None:
    p = sub.add_parser(
        "synth",
        help="multi-start structured H2/H-infinity synthesis of a problem file",
        description=(
            "Run a multi-start structured synthesis of PROBLEM.toml and report the best "
            "verified controller. Finished starts are kept in the output directory; "
            "rerunning the same command resumes the batch."
        ),
    )
    _add_batch_args(p)
    p.set_defaults(handler=_synth)


_BEST_KEYS = (
    "start",
    "origin",
    "objective",
    "constraints",
    "verified",
    "controller",
    "theta",
    "ipopt_status",
    "iterations",
    "time_s",
)


def _batch(args: argparse.Namespace) -> tuple[Any, Any, Path, int]:
    """Load the problem file and run (or resume) its batch as ``synth`` does:
    ``(problem file, BatchResult, output directory, seed)``. KeyboardInterrupt propagates."""

    pf = load_problem_file(args.problem)
    run = pf.run
    n_starts = args.starts if args.starts is not None else run.starts
    seed = args.seed if args.seed is not None else run.seed
    jobs = args.jobs if args.jobs is not None else run.jobs
    out = _out_dir(args)
    if n_starts < len(run.initial):
        raise CliError(
            f"--starts {n_starts} is fewer than the {len(run.initial)} initial controllers of "
            f"{args.problem} (they count as starts)"
        )
    result = run_batch(
        pf.problem,
        n_starts,
        seed=seed,
        jobs=jobs,
        scheduler=args.scheduler,
        out_dir=out,
        initial=run.initial,
        progress=True,  # the "mackopt" logger: -q (WARNING) drops the per-start lines
        solver_factory=args.solver_factory,
        retry_errors=args.retry_errors,
        fresh=args.fresh,
        resume_anyway=args.resume_anyway,
    )
    return pf, result, out, seed


def _out_dir(args: argparse.Namespace) -> Path:
    return args.out if args.out is not None else Path("results") / Path(args.problem).stem


def _interrupted(args: argparse.Namespace) -> int:
    print(
        f"{PROG}: interrupted; the finished starts are kept in {_out_dir(args)} "
        "(rerun the same command to resume)",
        file=sys.stderr,
    )
    return 130


def _synth(args: argparse.Namespace) -> int:
    try:
        pf, result, out, seed = _batch(args)
    except KeyboardInterrupt:
        return _interrupted(args)
    best = result.best_verified or result.best_unverified
    s = result.summary
    if args.json:
        doc = {
            "problem": pf.problem.name,
            "problem_file": str(args.problem),
            "out_dir": str(out),
            "starts": s["starts"],
            "succeeded": s["succeeded"],
            "verified": s["verified"],
            "errors": s["errors"],
            "ran_away": s.get("ran_away", 0),
            "resumed": s["resumed"],
            "crashed": s.get("crashed", []),
            "rerun_after_crash": s.get("rerun_after_crash", []),
            "wall_time_s": s["wall_time_s"],
            "seed": seed,
            "backend": s["backend"],
            "best_is_verified": result.best_verified is not None,
            "best": {k: best.get(k) for k in _BEST_KEYS} if best else None,
            "summary": s,
        }
        json.dump(doc, sys.stdout, default=str)
        sys.stdout.write("\n")
        sys.stdout.flush()
    else:
        print(_summary_text(pf, result, out))
    if result.best_verified is None:
        print(
            f"{PROG}: no start verified ({s['succeeded']} of {s['starts']} ran to the end); "
            "try more starts or looser bounds",
            file=sys.stderr,
        )
        return 1
    return 0


def _fmt(v: Any) -> str:
    return f"{v:.6g}" if isinstance(v, (int, float)) and not isinstance(v, bool) else str(v)


def _starts(ks: Any) -> str:
    return ", ".join(f"start {k}" for k in ks) if ks else "none"


def _summary_text(pf: Any, result: Any, out: Path) -> str:
    """A readable report of a finished batch."""
    import numpy as np

    prob, s = pf.problem, result.summary
    lines = [
        f"problem {prob.name} ({pf.path})",
        f"  {s['starts']} starts: {s['succeeded']} succeeded, {s['verified']} verified, "
        f"{s.get('ran_away', 0)} ran away, "
        f"{s['errors']} errors ({s['resumed']} resumed) in {s['wall_time_s']:.1f} s "
        f"[{s['backend']}]",
        f"  results in {out}/",
    ]
    if s.get("crashed") or s.get("rerun_after_crash"):
        lines.append(
            "  worker processes died: "
            + f"crashed (recorded as errors): {_starts(s.get('crashed'))}; "
            + f"run again: {_starts(s.get('rerun_after_crash'))}"
        )
    best = result.best_verified or result.best_unverified
    if best is None:
        lines.append("no start produced a controller")
        return "\n".join(lines)
    tag = "verified" if result.best_verified is not None else "NOT verified (best unverified)"
    lines.append(f"best: start {best['start']}, objective {_fmt(best.get('objective'))} ({tag})")
    norms = (best.get("verification") or {}).get("norms", {})
    width = max(len(r.name) for r in prob.requirements)
    for r in prob.requirements:
        value = best.get("constraints", {}).get(r.name, norms.get(r.name, "?"))
        bound = f"< {_fmt(r.bound)}" if r.role == "constraint" else f"weight {_fmt(r.weight)}"
        lines.append(f"  {r.name:<{width}}  {r.kind:<4}  {r.role:<10}  {_fmt(value):>10}  {bound}")
    sat = (best.get("verification") or {}).get("satisfied", {})
    for r in prob.pole_requirements:
        region = ", ".join(f"{k} {v:g}" for k, v in r.regions())
        met = "met" if sat.get(r.name) else "NOT met"
        lines.append(
            f"  {r.name}: {r.kind} in {region}: {met} (violation {_fmt(norms.get(r.name))})"
        )
    c = best.get("controller")
    if c:
        st = prob.structure
        lines.append(f"controller ({st.kind}, order {st.order}):")
        with np.printoptions(precision=5, suppress=False, linewidth=100):
            for key in ("A", "B", "C", "D"):
                M = np.array(c[key], dtype=float)
                text = np.array2string(M, prefix=f"  {key} = ")
                lines.append(f"  {key} = {text}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- run, compare


def add_run(sub: Any) -> None:
    p = sub.add_parser(
        "run",
        help="the main job: synthesis batch, LQG baseline, full-model evaluation, report",
        description=(
            "Run (or resume) the multi-start batch of PROBLEM.toml exactly as `mackopt synth`, "
            "then compute the LQG baseline on the same plant, evaluate both controllers on "
            "the full model named by the file's [full_model] table, and write report.md, "
            "result.json and PNG figures into the output directory."
        ),
    )
    _add_batch_args(p)
    p.add_argument(
        "--lqg",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="compute the LQG baseline (default: yes, for noise-amplifier plants)",
    )
    p.add_argument(
        "--full-model",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="evaluate on the problem file's [full_model] when it names one (default: yes)",
    )
    p.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    import time

    t0 = time.perf_counter()
    try:
        pf, result, out, _seed = _batch(args)
    except KeyboardInterrupt:
        return _interrupted(args)
    logger.info(_summary_text(pf, result, out))
    if result.best_verified is None and result.best_unverified is None:
        print(f"{PROG}: no start produced a controller: no report", file=sys.stderr)
        return 1
    doc = write_report(pf, result, out, lqg=args.lqg, full_model=args.full_model)
    for w in doc.get("warnings") or []:  # also with -q: they qualify the report
        print(f"{PROG}: warning: {w}", file=sys.stderr)
    total = time.perf_counter() - t0
    if args.json:
        json.dump({**doc, "out_dir": str(out), "wall_time_s": total}, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(f"report: {out / 'report.md'} ({total:.1f} s in all)")
    if result.best_verified is None:
        print(
            f"{PROG}: no start verified; the report shows the best unverified one", file=sys.stderr
        )
        return 1
    return 0


def add_compare(sub: Any) -> None:
    p = sub.add_parser(
        "compare",
        help="put several result.json files of `mackopt run` side by side",
        description=(
            "Read result.json files of `mackopt run` on one ROM set's performance sensors "
            "(e.g. feedback and feedforward designs of one flow, or designs on subsets of "
            "its sensors as in the paper's Table 2), print a table (objective, H2 ratios, "
            "||S||, ||KS||, margins, structured vs LQG, the Table 2 columns with frequency "
            "data) and write compare.md and compare_h2.png."
        ),
    )
    p.add_argument("results", metavar="RESULT.json", nargs="+", type=Path)
    p.add_argument("--out", metavar="DIR", type=Path, help="write compare.md and compare_h2.png")
    p.set_defaults(handler=_compare)


def _compare(args: argparse.Namespace) -> int:

    docs = compare_results(args.results)
    print(compare_table(docs), end="")
    if args.out is not None:
        md, png = write_compare(docs, args.out)
        print(f"wrote {md} and {png}")
    return 0
