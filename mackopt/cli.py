"""Command-line interface: ``mackopt COMMAND ...``.

Commands:

* ``mackopt synth PROBLEM.toml``: multi-start structured synthesis of a problem file
  (see ``docs/problem-files.md``).
* ``mackopt run PROBLEM.toml``: the main job: the same batch, then the LQG baseline, the
  evaluation on the file's ``[full_model]`` and a report (``report.md``, ``result.json``,
  PNG figures; :mod:`mackopt.analysis.report`).
* ``mackopt compare A.json B.json ...``: results of ``run`` side by side.
* ``mackopt gl data|romset|evaluate``: the Ginzburg-Landau benchmark: DATA.npz, identified
  ROM set, evaluation of a controller on the full model (``docs/ginzburg-landau.md``).
* ``mackopt ident DATA.npz``: ROM set from impulse responses (``docs/identification.md``).
* ``mackopt lst``, ``mackopt lst-map``: local stability of the similarity boundary layer
  (``docs/flow-lst.md``).
* ``mackopt flow base|responses``: base flow and frequency-response sweep of the linearized
  Navier-Stokes model (``docs/flow-ns.md``).

Each command is a ``_add_<name>(subparsers)`` function that registers its parser and sets
``handler`` (called with the parsed namespace; ``args.solver_factory`` carries the test
override of :func:`main`); adding one to :data:`COMMANDS` is all a new command (ident, lst, run...)
needs. Handlers return the exit status: 0 on success, 1 when the run finished without a
usable result (``synth``: no start verified), 2 for invalid input (a one-line
``mackopt: error: ...`` on stderr, as for argparse's own usage errors), 130 when
interrupted. Logs go to stderr; ``--json`` output is one JSON object on stdout.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["main", "build_parser", "COMMANDS"]

PROG = "mackopt"


class _Fail(Exception):
    """An error to report as ``mackopt: error: ...`` with exit status 2."""


def _user_errors() -> tuple[type[BaseException], ...]:
    """Exceptions that mean invalid input (reported in one line, no traceback)."""
    from .problems import ProblemError
    from .synthesis.multistart import BatchError
    from .synthesis.plant import PlantError
    from .synthesis.requirements import RequirementError
    from .synthesis.structures import StructureError

    errors: list[type[BaseException]] = [
        ProblemError,
        PlantError,
        RequirementError,
        StructureError,
        BatchError,
        _Fail,
    ]
    try:
        from .romset import RomSetError

        errors.append(RomSetError)
    except ImportError:  # pragma: no cover
        pass
    try:
        from .synthesis.nlp import SolveError

        errors.append(SolveError)
    except ImportError:  # pragma: no cover
        pass
    from .ident.errors import IdentError

    errors.append(IdentError)
    from .flow.gas import FlowError

    errors.append(FlowError)
    from .analysis.closedloop import ClosedLoopError
    from .analysis.margins import MarginError
    from .analysis.report import ReportError
    from .synthesis.baselines import BaselineError

    errors += [ClosedLoopError, MarginError, ReportError, BaselineError]
    return tuple(errors)


# ---------------------------------------------------------------------------- synth


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {v}")
    return v


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {v}")
    return v


def _add_batch_args(p: argparse.ArgumentParser) -> None:
    """The arguments of a multi-start batch (``synth`` and ``run``)."""
    p.add_argument("problem", metavar="PROBLEM.toml", help="problem file (docs/problem-files.md)")
    p.add_argument(
        "--starts", type=_positive_int, help="number of starts (default: [starts].count, or 10)"
    )
    p.add_argument(
        "--jobs",
        type=_positive_int,
        help="local worker processes (default: [starts].jobs, or all cores; 1: no pool)",
    )
    p.add_argument("--seed", type=_seed, help="seed of the random starts (default: [starts].seed)")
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
    p.add_argument("-q", "--quiet", action="store_true", help="no per-start progress lines")


def _add_synth(sub: Any) -> None:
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
    from .problems import load_problem_file
    from .synthesis.multistart import run_batch

    pf = load_problem_file(args.problem)
    run = pf.run
    n_starts = args.starts if args.starts is not None else run.starts
    seed = args.seed if args.seed is not None else run.seed
    jobs = args.jobs if args.jobs is not None else run.jobs
    out = _out_dir(args)
    if n_starts < len(run.initial):
        raise _Fail(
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
        progress=not args.quiet,
        solver_factory=args.solver_factory,
        retry_errors=args.retry_errors,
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
            "resumed": s["resumed"],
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


def _summary_text(pf: Any, result: Any, out: Path) -> str:
    """A readable report of a finished batch."""
    import numpy as np

    prob, s = pf.problem, result.summary
    lines = [
        f"problem {prob.name} ({pf.path})",
        f"  {s['starts']} starts: {s['succeeded']} succeeded, {s['verified']} verified, "
        f"{s['errors']} errors ({s['resumed']} resumed) in {s['wall_time_s']:.1f} s "
        f"[{s['backend']}]",
        f"  results in {out}/",
    ]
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


def _add_run(sub: Any) -> None:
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

    from .analysis.report import write_report

    t0 = time.perf_counter()
    try:
        pf, result, out, _seed = _batch(args)
    except KeyboardInterrupt:
        return _interrupted(args)
    if not args.quiet:
        print(_summary_text(pf, result, out), file=sys.stderr)
    if result.best_verified is None and result.best_unverified is None:
        print(f"{PROG}: no start produced a controller: no report", file=sys.stderr)
        return 1
    log = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    doc = write_report(pf, result, out, lqg=args.lqg, full_model=args.full_model, log=log)
    for w in doc.get("warnings") or []:  # also with -q: they qualify the report
        print(f"{PROG}: warning: {w}", file=sys.stderr)
    total = time.perf_counter() - t0
    if args.json:
        json.dump({**doc, "out_dir": str(out), "wall_time_s": total}, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(f"report: {out / 'report.md'} ({total:.1f} s in all)")
    if result.best_verified is None:
        print(f"{PROG}: no start verified; the report shows the best unverified one",
              file=sys.stderr)  # fmt: skip
        return 1
    return 0


def _add_compare(sub: Any) -> None:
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
    from .analysis.report import compare_results, compare_table, write_compare

    docs = compare_results(args.results)
    print(compare_table(docs), end="")
    if args.out is not None:
        md, png = write_compare(docs, args.out)
        print(f"wrote {md} and {png}")
    return 0


# ---------------------------------------------------------------------------- gl


def _add_gl(sub: Any) -> None:
    p = sub.add_parser(
        "gl",
        help="Ginzburg-Landau benchmark: DATA.npz, identified ROM set, full-model evaluation",
        description=(
            "data: write the impulse responses (DATA.npz, docs/identification.md); romset: "
            "identify them into a ROM set (docs/romset-format.md); evaluate: close the loop "
            "of a controller (a start record or summary.json of `mackopt synth`) on the full "
            "440-state model (docs/ginzburg-landau.md)."
        ),
    )
    p.add_argument("action", choices=("data", "romset", "evaluate"))
    p.add_argument("--setup", choices=("feedback", "feedforward"), default="feedback")
    p.add_argument("--out", metavar="PATH", type=Path, help="file to write (data, romset)")
    p.add_argument("--dt", type=float, default=0.5, help="sample time of the impulse data")
    p.add_argument("--samples", type=_positive_int, default=1400, help="samples per response")
    p.add_argument(
        "--controller", metavar="JSON", type=Path, help="evaluate: start record or summary.json"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(handler=_gl)


def _gl(args: argparse.Namespace) -> int:
    import shlex

    from .flow.ginzburg_landau import GinzburgLandau

    gl = GinzburgLandau.for_setup(args.setup)
    doc: dict[str, Any] = {"action": args.action, "setup": args.setup}
    if args.action in ("data", "romset"):
        if args.out is None:
            raise _Fail(f"gl {args.action} needs --out")
        if args.action == "data":
            gl.write_data(args.out, args.dt, args.samples)
            text = f"wrote {args.out}"
        else:
            command = (
                f"mackopt gl romset --setup {args.setup} --out {shlex.quote(str(args.out))}"
                f" --dt {args.dt:g} --samples {args.samples}"
            )
            res = gl.identify(args.dt, args.samples, command=command)
            res.romset.save(args.out)
            doc["total_order"] = res.romset.total_order
            doc["fit_errors"] = {k: q.h2_error for k, q in res.quality.items()}
            text = f"{res.romset.summary()}\nwrote {args.out}"
        doc["out"] = str(args.out)
    else:
        from .analysis.closedloop import evaluate_controller
        from .synthesis.multistart import controller_from_record

        if args.controller is None:
            raise _Fail("gl evaluate needs --controller JSON")
        try:
            rec = json.loads(args.controller.read_text())
        except json.JSONDecodeError as exc:
            raise _Fail(f"{args.controller}: not a JSON file: {exc}") from None
        rec = rec.get("best_verified") or rec.get("best_unverified") or rec
        if not isinstance(rec, dict) or not rec.get("controller"):
            raise _Fail(f"{args.controller}: no controller record found")
        ev = evaluate_controller(gl.state_space(), controller_from_record(rec), args.setup)
        doc.update(ev.to_dict())
        text = ev.summary()
    if args.json:
        json.dump(doc, sys.stdout, default=str)
        sys.stdout.write("\n")
    else:
        print(text)
    return 0


# ---------------------------------------------------------------------------- parser

from .flow.cli import add_flow, add_lst, add_lst_map  # noqa: E402  (flow's parsers live with flow)
from .ident.cli import add_ident  # noqa: E402  (ident's parser lives with ident)

COMMANDS: tuple[Callable[[Any], None], ...] = (
    _add_synth,
    _add_run,
    _add_compare,
    add_ident,
    add_lst,
    add_lst_map,
    add_flow,
    _add_gl,
)
"""Parser registration functions, one per subcommand (``mackopt COMMAND --help``)."""


def build_parser() -> argparse.ArgumentParser:
    """The ``mackopt`` argument parser with every command of :data:`COMMANDS`."""
    from . import __version__

    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Data-driven robust flow control: structured H2/H-infinity synthesis.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for register in COMMANDS:
        register(sub)
    return parser


def main(argv: Sequence[str] | None = None, *, solver_factory: Callable | None = None) -> int:
    """Run the command line ``argv`` (default: ``sys.argv[1:]``); returns the exit status.

    ``solver_factory`` replaces the synthesis solver (tests).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    args.solver_factory = solver_factory
    try:
        return int(args.handler(args))
    except _user_errors() as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
