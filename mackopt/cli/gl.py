"""``mackopt gl data|romset|evaluate``: the Ginzburg-Landau benchmark chain
(``docs/ginzburg-landau.md``)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from mackopt.analysis.closedloop import evaluate_controller
from mackopt.cli.common import CliError, positive_int
from mackopt.flow.models.ginzburg_landau import GinzburgLandau
from mackopt.formats.controller import load_controller
from mackopt.ident.data import identify

__all__ = ["add_gl"]


def add_gl(sub: Any) -> None:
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
    p.add_argument("--samples", type=positive_int, default=1400, help="samples per response")
    p.add_argument(
        "--controller", metavar="JSON", type=Path, help="evaluate: start record or summary.json"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(handler=_gl)


def _gl(args: argparse.Namespace) -> int:
    import shlex

    gl = GinzburgLandau.for_setup(args.setup)
    doc: dict[str, Any] = {"action": args.action, "setup": args.setup}
    if args.action in ("data", "romset"):
        if args.out is None:
            raise CliError(f"gl {args.action} needs --out")
        if args.action == "data":
            gl.write_data(args.out, args.dt, args.samples)
            text = f"wrote {args.out}"
        else:
            command = (
                f"mackopt gl romset --setup {args.setup} --out {shlex.quote(str(args.out))}"
                f" --dt {args.dt:g} --samples {args.samples}"
            )
            res = identify(
                gl.ident_data(args.dt, args.samples),
                command=command,
                meta=gl.romset_meta(args.dt, args.samples),
            )
            res.romset.save(args.out)
            doc["total_order"] = res.romset.total_order
            doc["fit_errors"] = {k: q.h2_error for k, q in res.quality.items()}
            text = f"{res.romset.summary()}\nwrote {args.out}"
        doc["out"] = str(args.out)
    else:
        if args.controller is None:
            raise CliError("gl evaluate needs --controller JSON")
        K, _ = load_controller(args.controller)  # every matrix checked
        ev = evaluate_controller(gl.state_space(), K, args.setup)
        doc.update(ev.to_dict())
        text = ev.summary()
    if args.json:
        json.dump(doc, sys.stdout, default=str)
        sys.stdout.write("\n")
    else:
        print(text)
    return 0
