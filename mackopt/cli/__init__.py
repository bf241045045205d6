"""Command-line interface: ``mackopt COMMAND ...``.

Commands:

* ``mackopt synth PROBLEM.toml``: multi-start structured synthesis of a problem file
  (see ``docs/problem-files.md``).
* ``mackopt run PROBLEM.toml``: the main job: the same batch, then the LQG baseline, the
  evaluation on the file's ``[full_model]`` and a report (``report.md``, ``result.json``,
  PNG figures; :mod:`mackopt.report.run`).
* ``mackopt compare A.json B.json ...``: results of ``run`` side by side.
* ``mackopt gl data|romset|evaluate``: the Ginzburg-Landau benchmark: DATA.npz, identified
  ROM set, evaluation of a controller on the full model (``docs/ginzburg-landau.md``).
* ``mackopt ident DATA.npz``: ROM set from impulse responses (``docs/identification.md``).
* ``mackopt lst``, ``mackopt lst-map``: local stability of the similarity boundary layer
  (``docs/flow-lst.md``).
* ``mackopt flow base|responses``: base flow and frequency-response sweep of the linearized
  Navier-Stokes model (``docs/flow-ns.md``).

Each command is an ``add_<name>(subparsers)`` function (one module per command group:
:mod:`~mackopt.cli.synth`, :mod:`~mackopt.cli.gl`, :mod:`~mackopt.cli.ident`,
:mod:`~mackopt.cli.flow`) that registers its parser and sets
``handler`` (called with the parsed namespace; ``args.solver_factory`` carries the test
override of :func:`main`); adding one to :data:`COMMANDS` is all a new command (ident, lst, run...)
needs. Handlers return the exit status: 0 on success, 1 when the run finished without a
usable result (``synth``: no start verified), 2 for invalid input (a one-line
``mackopt: error: ...`` on stderr, as for argparse's own usage errors), 130 when
interrupted. Logs go to stderr; ``--json`` output is one JSON object on stdout.

Logging: :func:`main` configures it once per command (:func:`~mackopt.cli.common.cli_logging`:
a handler on the ``mackopt`` logger that writes the plain messages to stderr); every command
has ``-v/--verbose`` (DEBUG) and ``-q/--quiet`` (WARNING: no progress lines), added to each
command's parser by :func:`build_parser`. Library code only logs, to
``logging.getLogger(__name__)`` (progress at INFO).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import Any

from mackopt._npz import one_line
from mackopt._version import __version__
from mackopt.cli.common import PROG, USER_ERRORS, add_log_args, cli_logging, log_level
from mackopt.cli.flow import add_flow
from mackopt.cli.gl import add_gl
from mackopt.cli.ident import add_ident
from mackopt.cli.lst import add_lst, add_lst_map
from mackopt.cli.synth import add_compare, add_run, add_synth

__all__ = ["main", "build_parser", "COMMANDS", "resumes"]

COMMANDS: tuple[Callable[[Any], None], ...] = (
    add_synth,
    add_run,
    add_compare,
    add_ident,
    add_lst,
    add_lst_map,
    add_flow,
    add_gl,
)
"""Parser registration functions, one per subcommand (``mackopt COMMAND --help``)."""


def build_parser() -> argparse.ArgumentParser:
    """The ``mackopt`` argument parser with every command of :data:`COMMANDS`, each with
    ``-v/--verbose`` and ``-q/--quiet``."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Data-driven robust flow control: structured H2/H-infinity synthesis.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for register in COMMANDS:
        register(sub)
    for command in sub.choices.values():
        add_log_args(command)
    return parser


def main(argv: Sequence[str] | None = None, *, solver_factory: Callable | None = None) -> int:
    """Run the command line ``argv`` (default: ``sys.argv[1:]``); returns the exit status.

    ``solver_factory`` replaces the synthesis solver (tests).
    """
    try:
        args = build_parser().parse_args(argv)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    args.solver_factory = solver_factory
    with cli_logging(log_level(args)):
        try:
            return int(args.handler(args))
        except KeyboardInterrupt:
            hint = "; rerun the same command to resume" if resumes(args) else ""
            print(f"{PROG}: interrupted{hint}", file=sys.stderr)
            return 130
        except USER_ERRORS as exc:
            print(f"{PROG}: error: {one_line(exc, None)}", file=sys.stderr)
            return 2
        except OSError as exc:
            print(f"{PROG}: error: {one_line(exc, None)}", file=sys.stderr)
            return 2


#: ``mackopt flow`` actions that keep their finished work and go on from it when rerun
RESUMABLE_FLOW_ACTIONS = frozenset({"responses", "resolvent", "impulse", "pse"})


def resumes(args: argparse.Namespace) -> bool:
    """Whether the command of ``args`` goes on from its finished work when rerun (what
    the interruption line says): the batches of ``synth`` and ``run``, and the sweeps,
    impulse runs and PSE of ``mackopt flow``."""
    if args.command in ("synth", "run"):
        return True
    return args.command == "flow" and getattr(args, "action", None) in RESUMABLE_FLOW_ACTIONS
