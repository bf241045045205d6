"""The tables that make the synthesis problem besides the plant: ``[controller]`` (structure,
order, properness, stability), ``[[requirement]]`` (h2/hinf, objective/constraint, bound,
weights), ``[solver]`` (:class:`mackopt.synthesis.requirements.SolverOptions`, every field
by its type) and ``[starts]`` (count, seed, jobs, initial controllers:
:class:`RunSettings`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mackopt.errors import RequirementError, StructureError
from mackopt.problems.schema import (
    CONTROLLER_KEYS,
    DEFAULT_STARTS,
    INITIAL_KEYS,
    POLE_REQUIREMENT_KEYS,
    REQUIREMENT_KEYS,
    STARTS_KEYS,
    ParseContext,
    get_bool,
    get_float,
    get_int,
    get_matrix,
    get_str,
    get_vector,
    is_number,
    parse_weight_value,
    required_choice,
    suggest,
    type_name,
)
from mackopt.synthesis.plant import LFTPlant
from mackopt.synthesis.regions import POLE_KINDS, PoleRequirement
from mackopt.synthesis.requirements import Requirement, SolverOptions
from mackopt.synthesis.structures import MAX_ORDER, STRUCTURES, ControllerStructure

__all__ = [
    "RunSettings",
    "parse_structure",
    "parse_requirements",
    "solver_kind",
    "parse_solver",
    "parse_initial_point",
    "parse_run",
]


@dataclass
class RunSettings:
    """How to run the multi-start batch (the ``[starts]`` table).

    ``starts``: total number of starts (initial controllers included); ``seed``: seed of
    the random initial points; ``jobs``: local worker processes (None: all cores);
    ``initial``: user-given initial points (parameter vectors of the controller
    structure), run first.
    """

    starts: int = DEFAULT_STARTS
    seed: int = 0
    jobs: int | None = None
    initial: list[np.ndarray] = field(default_factory=list)


def parse_structure(
    ctx: ParseContext, data: Mapping, plant: LFTPlant
) -> tuple[ControllerStructure, bool]:
    where = "[controller]"
    if "controller" not in data:
        raise ctx.error(where, "required table missing")
    t = ctx.table(data["controller"], where)
    ctx.check_keys(t, CONTROLLER_KEYS, where)
    kind = required_choice(ctx, t, "structure", where, STRUCTURES)
    fixed = {"static": 0, "pid": 2}
    order = get_int(ctx, t, "order", where, None, minimum=0)
    if kind in fixed:
        if order is not None and order != fixed[kind]:
            raise ctx.error(f"{where}.order", f"a {kind} controller has order {fixed[kind]}")
        order = fixed[kind]
    elif order is None:
        raise ctx.error(f"{where}.order", f"required key missing for a {kind} controller")
    elif order < 1:
        raise ctx.error(f"{where}.order", f"a {kind} controller needs order >= 1, got {order}")
    elif order > MAX_ORDER:
        raise ctx.error(
            f"{where}.order",
            f"is {order}; orders above {MAX_ORDER} are not supported (reduce the plant or the "
            "order)",
        )
    proper_default = kind not in fixed
    strictly_proper = get_bool(ctx, t, "strictly_proper", where, proper_default)
    if kind in fixed and strictly_proper:
        raise ctx.error(
            f"{where}.strictly_proper", f"a {kind} controller has a feedthrough; set it to false"
        )
    stable = get_bool(ctx, t, "stable", where, False)
    if stable and kind == "pid":
        raise ctx.error(f"{where}.stable", "a PID has an integrator: it cannot be required stable")
    ny = get_int(ctx, t, "ny", where, plant.ny, minimum=1)
    nu = get_int(ctx, t, "nu", where, plant.nu, minimum=1)
    if ny != plant.ny:
        raise ctx.error(f"{where}.ny", f"is {ny} but the plant has {plant.ny} measurement(s) y")
    if nu != plant.nu:
        raise ctx.error(f"{where}.nu", f"is {nu} but the plant has {plant.nu} control input(s) u")
    try:
        s = ControllerStructure(
            kind=kind, order=order, ny=ny, nu=nu, strictly_proper=strictly_proper
        )
    except StructureError as exc:
        raise ctx.error(where, str(exc)) from None
    return s, stable


def parse_pole_requirement(ctx: ParseContext, t: Mapping, where: str, kind: str) -> PoleRequirement:
    """A ``kind = "poles"`` or ``"controller_poles"`` block (rad/s; damping ratio)."""
    ctx.check_keys(t, POLE_REQUIREMENT_KEYS, where)
    vals = {}
    for key in ("min_decay", "min_damping", "max_frequency"):
        v = get_float(ctx, t, key, where, None)
        if v is None:
            continue
        if key == "max_frequency" and v <= 0:
            raise ctx.error(f"{where}.{key}", f"must be positive (rad/s), got {v}")
        if key != "max_frequency" and v < 0:
            raise ctx.error(f"{where}.{key}", f"must be >= 0, got {v}")
        if key == "min_damping" and v >= 1:
            raise ctx.error(f"{where}.{key}", f"must be < 1 (a damping ratio), got {v}")
        vals[key] = v
    if not vals:
        raise ctx.error(
            where, f"a {kind} requirement needs min_decay, min_damping or max_frequency"
        )
    try:
        return PoleRequirement(kind=kind, name=get_str(ctx, t, "name", where, ""), **vals)
    except RequirementError as exc:
        raise ctx.error(where, str(exc)) from None


def parse_requirements(
    ctx: ParseContext, data: Mapping, plant: LFTPlant, order: int | None = None
) -> list[Requirement | PoleRequirement]:
    """The ``[[requirement]]`` blocks: norm requirements and pole regions (``order``: the
    controller's, to refuse ``controller_poles`` of a static controller)."""
    if "requirement" not in data:
        raise ctx.error("[[requirement]]", "at least one [[requirement]] block is needed")
    blocks = data["requirement"]
    if isinstance(blocks, dict):
        raise ctx.error(
            "[requirement]", "requirements are an array of tables: write [[requirement]]"
        )
    if not isinstance(blocks, list) or not blocks:
        raise ctx.error("[[requirement]]", "at least one [[requirement]] block is needed")
    reqs: list[Requirement | PoleRequirement] = []
    names: dict[str, int] = {}
    for i, t in enumerate(blocks):
        where = f"[[requirement]][{i}]"
        t = ctx.table(t, where)
        kind = get_str(ctx, t, "kind", where, None, choices=("h2", "hinf", *POLE_KINDS))
        if kind is None:
            raise ctx.error(
                f"{where}.kind",
                "required key missing ('h2', 'hinf', 'poles' or 'controller_poles')",
            )
        if kind in POLE_KINDS:
            if kind == "controller_poles" and order == 0:
                raise ctx.error(
                    f"{where}.kind",
                    "a static controller has no poles (controller_poles needs "
                    "[controller].order >= 1)",
                )
            pr = parse_pole_requirement(ctx, t, where, kind)
            if pr.name in names:
                raise ctx.error(
                    f"{where}.name",
                    f"requirement name {pr.name!r} is already used by "
                    f"[[requirement]][{names[pr.name]}]; give the requirements distinct names",
                )
            names[pr.name] = i
            reqs.append(pr)
            continue
        ctx.check_keys(t, REQUIREMENT_KEYS, where)
        channel = get_str(ctx, t, "channel", where)
        if channel is None:
            raise ctx.error(f"{where}.channel", "required key missing")
        if channel not in plant.channels:
            known = sorted(plant.channels)
            raise ctx.error(
                f"{where}.channel",
                f"unknown channel {channel!r}{suggest(channel, known)}; "
                f"known channels: {', '.join(known)}",
            )
        role = get_str(ctx, t, "role", where, "objective", choices=("objective", "constraint"))
        bound = get_float(ctx, t, "bound", where, None, positive=True)
        if role == "constraint" and bound is None:
            raise ctx.error(f"{where}.bound", "required for a constraint (norm < bound)")
        if role == "objective" and bound is not None:
            raise ctx.error(
                f"{where}.bound", 'only constraints take a bound; set role = "constraint"'
            )
        if role == "constraint" and "weight" in t:
            raise ctx.error(
                f"{where}.weight",
                "only objectives take a weight (use left_weight/right_weight to shape a "
                "constraint)",
            )
        weight = get_float(ctx, t, "weight", where, 1.0, positive=True)
        lw = (
            parse_weight_value(ctx, t["left_weight"], f"{where}.left_weight")
            if "left_weight" in t
            else None
        )
        rw = (
            parse_weight_value(ctx, t["right_weight"], f"{where}.right_weight")
            if "right_weight" in t
            else None
        )
        ch = plant.channels[channel]
        for key, W, need, side in (
            ("left_weight", lw, len(ch.z_idx), 0),
            ("right_weight", rw, len(ch.w_idx), 1),
        ):
            if W is None or (W.ninputs == 1 and W.noutputs == 1):
                continue
            have = (W.ninputs, W.noutputs)[side]
            if have != need:
                what = ("inputs", "outputs")[side]
                sig = ("outputs z", "inputs w")[side]
                raise ctx.error(
                    f"{where}.{key}",
                    f"has {have} {what} but channel {channel!r} has {need} {sig} "
                    "(or use a 1x1 weight)",
                )
        name = get_str(ctx, t, "name", where, "")
        try:
            r = Requirement(
                kind=kind,
                channel=channel,
                role=role,
                bound=bound,
                weight=weight,
                left_weight=lw,
                right_weight=rw,
                name=name,
            )
        except RequirementError as exc:
            raise ctx.error(where, str(exc)) from None
        if r.name in names:
            raise ctx.error(
                f"{where}.name",
                f"requirement name {r.name!r} is already used by [[requirement]][{names[r.name]}]"
                + ("" if name else "; give the requirements distinct names"),
            )
        names[r.name] = i
        reqs.append(r)
    if not any(r.role == "objective" for r in reqs):
        raise ctx.error("[[requirement]]", 'at least one requirement needs role = "objective"')
    return reqs


def solver_kind(f: dataclasses.Field) -> str:
    """The TOML type of a SolverOptions field, from its default."""
    if f.name == "grid_range":
        return "range"
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return "table"
    d = f.default
    if isinstance(d, bool):
        return "bool"
    if isinstance(d, int):
        return "int"
    if isinstance(d, float):
        return "float"
    if isinstance(d, str):
        return "str"
    return "any"


def parse_solver(ctx: ParseContext, data: Mapping) -> SolverOptions:
    where = "[solver]"
    t = ctx.table(data.get("solver", {}), where)
    fields = {f.name: f for f in dataclasses.fields(SolverOptions)}
    ctx.check_keys(t, tuple(fields), where)
    kw: dict[str, Any] = {}
    for key in t:
        kind = solver_kind(fields[key])
        if kind == "bool":
            kw[key] = get_bool(ctx, t, key, where)
        elif kind == "int":
            kw[key] = get_int(ctx, t, key, where)
        elif kind == "float":
            kw[key] = get_float(ctx, t, key, where)
        elif kind == "str":
            kw[key] = get_str(ctx, t, key, where)
        elif kind == "range":
            v = t[key]
            if (
                not isinstance(v, list)
                or len(v) != 2
                or not all(is_number(x) for x in v)
                or not 0 < v[0] < v[1]
                or not math.isfinite(v[1])
            ):
                raise ctx.error(f"{where}.{key}", "expected [w_min, w_max] with 0 < w_min < w_max")
            kw[key] = (float(v[0]), float(v[1]))
        elif kind == "table":
            v = ctx.table(t[key], f"{where}.{key}")
            for k2, x in v.items():
                if not isinstance(x, (str, int, float)):
                    raise ctx.error(
                        f"{where}.{key}.{k2}", f"expected a string or a number, got {type_name(x)}"
                    )
            kw[key] = dict(v)
        else:
            kw[key] = t[key]
    for key, value in kw.items():  # attribute each error to its key
        try:
            SolverOptions(**{key: value})
        except (RequirementError, ValueError, TypeError) as exc:
            raise ctx.error(f"{where}.{key}", str(exc)) from None
    try:
        return SolverOptions(**kw)
    except (RequirementError, ValueError, TypeError) as exc:
        raise ctx.error(where, str(exc)) from None


def parse_initial_point(
    ctx: ParseContext, t: Any, where: str, s: ControllerStructure
) -> np.ndarray:
    import control

    t = ctx.table(t, where)
    ctx.check_keys(t, INITIAL_KEYS, where)
    pid_keys = [k for k in ("Kp", "Ki", "Kd", "N") if k in t]
    ss_keys = [k for k in ("A", "B", "C", "D") if k in t]
    given = [bool(pid_keys), bool(ss_keys), "theta" in t]
    if sum(given) != 1:
        raise ctx.error(
            where, "give exactly one of: A/B/C/D (state space), theta (parameters), Kp/Ki/Kd/N"
        )
    if "theta" in t:
        theta = get_vector(ctx, t["theta"], f"{where}.theta")
        if theta.size != s.n_params:
            raise ctx.error(
                f"{where}.theta",
                f"has {theta.size} entries; the {s.kind} structure has {s.n_params} parameters",
            )
        return theta
    if pid_keys:
        if s.kind != "pid":
            raise ctx.error(where, f"Kp/Ki/Kd/N describe a pid controller, not {s.kind}")
        vals = [get_float(ctx, t, k, where, 0.0) for k in ("Kp", "Ki", "Kd")]
        N = get_float(ctx, t, "N", where, None, positive=True)
        if N is None:
            raise ctx.error(f"{where}.N", "required key missing (derivative filter 1/Tf)")
        return np.array(vals + [N])
    if s.kind == "pid":
        raise ctx.error(where, "give a pid initial point as Kp, Ki, Kd, N (or theta)")
    n = s.order
    A = get_matrix(ctx, t["A"], f"{where}.A") if "A" in t else np.zeros((n, n))
    B = get_matrix(ctx, t["B"], f"{where}.B") if "B" in t else np.zeros((n, s.ny))
    C = get_matrix(ctx, t["C"], f"{where}.C") if "C" in t else np.zeros((s.nu, n))
    D = get_matrix(ctx, t["D"], f"{where}.D") if "D" in t else np.zeros((s.nu, s.ny))
    if n and not all(k in t for k in ("A", "B", "C")):
        missing = [k for k in ("A", "B", "C") if k not in t]
        raise ctx.error(f"{where}.{missing[0]}", "required key missing (A, B, C)")
    expect = {"A": (n, n), "B": (n, s.ny), "C": (s.nu, n), "D": (s.nu, s.ny)}
    for k, M in zip("ABCD", (A, B, C, D), strict=True):
        if k in t and M.shape != expect[k] and not (n == 0 and M.size == 0):
            raise ctx.error(
                f"{where}.{k}", f"has shape {M.shape}; the controller needs {expect[k]}"
            )
    if n == 0:
        A, B, C = np.zeros((0, 0)), np.zeros((0, s.ny)), np.zeros((s.nu, 0))
    try:
        K = control.ss(A, B, C, D)
        return s.params_from_ss(K)
    except (StructureError, ValueError, np.linalg.LinAlgError) as exc:
        raise ctx.error(where, str(exc)) from None


def parse_run(ctx: ParseContext, data: Mapping, s: ControllerStructure) -> RunSettings:
    where = "[starts]"
    t = ctx.table(data.get("starts", {}), where)
    ctx.check_keys(t, STARTS_KEYS, where)
    count = get_int(ctx, t, "count", where, None, minimum=1)
    seed = get_int(ctx, t, "seed", where, 0, minimum=0)
    jobs = get_int(ctx, t, "jobs", where, None, minimum=1)
    initial: list[np.ndarray] = []
    if "initial" in t:
        v = t["initial"]
        if not isinstance(v, list):
            raise ctx.error(f"{where}.initial", "expected an array of tables")
        initial = [parse_initial_point(ctx, x, f"{where}.initial[{i}]", s) for i, x in enumerate(v)]
    if count is None:
        count = max(DEFAULT_STARTS, len(initial))
    elif count < len(initial):
        raise ctx.error(
            f"{where}.count",
            f"is {count}, fewer than the {len(initial)} initial controllers (they count as starts)",
        )
    return RunSettings(starts=count, seed=seed, jobs=jobs, initial=initial)
