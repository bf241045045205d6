"""Problem files: TOML descriptions of a synthesis problem and of its multi-start run.

The schema is documented in ``docs/problem-files.md``. Every validation error is a
:class:`ProblemError` whose message starts with the file and the key, e.g.::

    problem.toml: [controller].strucure: unknown key (did you mean 'structure'?)

Arrays of tables are indexed from 0: ``[[requirement]][1].bound`` is the ``bound`` of the
second ``[[requirement]]`` block. The tables are read by :mod:`.plant`, :mod:`.controller`
and :mod:`.evaluation` with the readers of :mod:`.schema`; this module puts them together.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

from mackopt.analysis.fullmodel import FullModelSpec, RobustnessSpec
from mackopt.errors import PlantError, ProblemError, RequirementError, StructureError
from mackopt.formats.romset import RomSet
from mackopt.problems.controller import (
    RunSettings,
    parse_requirements,
    parse_run,
    parse_solver,
    parse_structure,
)
from mackopt.problems.evaluation import parse_full_model, parse_robustness
from mackopt.problems.plant import parse_plant
from mackopt.problems.schema import OBJECTIVE_KEYS, PROBLEM_KEYS, TOP_KEYS, ParseContext, get_str
from mackopt.synthesis.requirements import SynthesisProblem

__all__ = [
    "FullModelSpec",
    "RobustnessSpec",
    "ProblemError",
    "ProblemFile",
    "load_problem",
    "load_problem_file",
    "parse_problem",
]


@dataclass
class ProblemFile:
    """A loaded problem file: the synthesis problem and its run settings.

    ``romset``: the ROM set of a ``[plant].romset`` plant (set-up applied, all its sensors:
    ``[plant].sensors`` selects the plant's; None for an LFT plant); ``full_model``: the
    ``[full_model]`` table (or None); ``robustness``: the ``[robustness]`` table (or None).
    :class:`FullModelSpec` and :class:`RobustnessSpec` are defined in
    :mod:`mackopt.analysis.fullmodel` (which evaluates them) and re-exported here.
    """

    path: Path
    problem: SynthesisProblem
    run: RunSettings
    description: str = ""
    romset: RomSet | None = None
    full_model: FullModelSpec | None = None
    robustness: RobustnessSpec | None = None


# ---------------------------------------------------------------------------- helpers


# ---------------------------------------------------------------------------- weights


# ---------------------------------------------------------------------------- sections


# ---------------------------------------------------------------------------- entry points


def parse_problem(
    data: Mapping[str, Any], file: str = "<problem>", base: str | Path = "."
) -> ProblemFile:
    """Build a :class:`ProblemFile` from already-parsed TOML data.

    ``file`` names the source in error messages; ``base`` is the directory relative
    paths are taken from.
    """
    ctx = ParseContext(file, Path(base))
    ctx.check_keys(data, TOP_KEYS, "")
    meta = ctx.table(data.get("problem", {}), "[problem]")
    ctx.check_keys(meta, PROBLEM_KEYS, "[problem]")
    stem = Path(file).stem if file and not file.startswith("<") else "problem"
    name = get_str(ctx, meta, "name", "[problem]", stem)
    description = get_str(ctx, meta, "description", "[problem]", "")
    plant = parse_plant(ctx, data)
    defects = plant.stabilizability_defects()
    if defects:
        raise ctx.error("[plant]", "no controller can stabilize this plant: " + "; ".join(defects))
    structure, stable = parse_structure(ctx, data, plant)
    reqs = parse_requirements(ctx, data, plant, structure.order)
    obj = ctx.table(data.get("objective", {}), "[objective]")
    ctx.check_keys(obj, OBJECTIVE_KEYS, "[objective]")
    combine = get_str(ctx, obj, "combine", "[objective]", "max", choices=("max", "sum"))
    options = parse_solver(ctx, data)
    run = parse_run(ctx, data, structure)
    full_model = parse_full_model(ctx, data)
    robustness = parse_robustness(ctx, data, plant)
    try:
        problem = SynthesisProblem(
            plant=plant,
            structure=structure,
            requirements=reqs,
            combine=combine,
            controller_stable=stable,
            options=options,
            name=name,
        )
    except (RequirementError, StructureError, PlantError) as exc:
        raise ctx.error("", str(exc)) from None
    return ProblemFile(
        path=Path(file),
        problem=problem,
        run=run,
        description=description,
        romset=ctx.romset_all,
        full_model=full_model,
        robustness=robustness,
    )


def load_problem_file(path: str | Path) -> ProblemFile:
    """Load and validate a problem file: the problem plus its run settings."""
    file = str(path)
    p = Path(path)
    if not p.is_file():
        raise ProblemError(file, "", "no such problem file" if not p.exists() else "not a file")
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(file, "", f"invalid TOML: {exc}") from None
    except UnicodeDecodeError as exc:  # pragma: no cover
        raise ProblemError(file, "", f"not UTF-8 text: {exc}") from None
    pf = parse_problem(data, file=file, base=p.resolve().parent)
    pf.path = p
    return pf


def load_problem(path: str | Path) -> SynthesisProblem:
    """Load a problem file and return its :class:`SynthesisProblem`.

    Use :func:`load_problem_file` to also get the run settings (``[starts]``).
    """
    return load_problem_file(path).problem
