"""What a problem file may contain, and the typed readers of its values: the keys of every
table, the parse context that names the file and key of an error (:class:`ParseContext`, with
"did you mean" suggestions), readers of strings, booleans, numbers, matrices, vectors, signal
lists and weights (gain, transfer function or state space; :func:`parse_weight`).
Every reader raises :class:`mackopt.errors.ProblemError` with ``file: key: problem``.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mackopt.errors import ProblemError, RequirementError
from mackopt.synthesis.requirements import as_weight

__all__ = [
    "DEFAULT_STARTS",
    "TOP_KEYS",
    "PROBLEM_KEYS",
    "PLANT_KEYS",
    "CHANNEL_KEYS",
    "CONTROLLER_KEYS",
    "REQUIREMENT_KEYS",
    "OBJECTIVE_KEYS",
    "STARTS_KEYS",
    "WEIGHT_KEYS",
    "INITIAL_KEYS",
    "SETUPS",
    "FULL_MODEL_KINDS",
    "GL_FLOAT_KEYS",
    "GL_KEYS",
    "FRD_KEYS",
    "FULL_MODEL_KEYS",
    "ROBUSTNESS_KEYS",
    "OFF_DESIGN_KEYS",
    "suggest",
    "ParseContext",
    "type_name",
    "is_number",
    "get_str",
    "get_bool",
    "get_int",
    "get_float",
    "get_matrix",
    "get_vector",
    "parse_weight",
    "parse_weight_value",
    "get_names",
    "get_signals",
    "required_choice",
]


DEFAULT_STARTS = 10
"""Number of starts when neither ``[starts].count`` nor ``--starts`` is given."""


TOP_KEYS = (
    "problem",
    "plant",
    "controller",
    "requirement",
    "objective",
    "solver",
    "starts",
    "full_model",
    "robustness",
)


PROBLEM_KEYS = ("name", "description")


PLANT_KEYS = ("lft", "romset", "setup", "sensors", "channels", "w_names", "z_names")


CHANNEL_KEYS = ("w", "z")


CONTROLLER_KEYS = ("structure", "order", "strictly_proper", "stable", "ny", "nu")


REQUIREMENT_KEYS = (
    "kind",
    "channel",
    "role",
    "bound",
    "weight",
    "left_weight",
    "right_weight",
    "name",
)

#: keys of a pole-region requirement (kind "poles" or "controller_poles")
POLE_REQUIREMENT_KEYS = ("kind", "name", "min_decay", "min_damping", "max_frequency")


OBJECTIVE_KEYS = ("combine",)


STARTS_KEYS = ("count", "seed", "jobs", "initial")


WEIGHT_KEYS = ("gain", "num", "den", "A", "B", "C", "D")


INITIAL_KEYS = ("A", "B", "C", "D", "theta", "Kp", "Ki", "Kd", "N")


SETUPS = ("feedback", "feedforward")


FULL_MODEL_KINDS = ("ginzburg-landau", "frequency-data")


GL_FLOAT_KEYS = ("U", "c_u", "c_d", "mu0", "mu2", "b", "sigma", "x_w", "x_u", "x_y")


GL_KEYS = ("n", "x_z", "sensors", *GL_FLOAT_KEYS)


FRD_KEYS = ("path", "plant_unstable")


FULL_MODEL_KEYS = ("kind", "setup", *FRD_KEYS, *GL_KEYS)


ROBUSTNESS_KEYS = ("sensor_noise", "noise_rms", "noise_band", "off_design")


OFF_DESIGN_KEYS = ("name", "kind", *FRD_KEYS)


def suggest(word: str, choices: Sequence[str]) -> str:
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


class ParseContext:
    """Error context: the file as the user named it and the directory of paths."""

    def __init__(self, file: str, base: Path) -> None:
        self.file = file
        self.base = base
        self.romset: Any = None  # the ROM set of a romset plant, once loaded (sensors chosen)
        self.romset_all: Any = None  # the same with all its sensors

    def error(self, key: str, message: str) -> ProblemError:
        return ProblemError(self.file, key, message)

    def check_keys(self, table: Mapping[str, Any], allowed: Sequence[str], where: str) -> None:
        for key in table:
            if key not in allowed:
                hint = suggest(key, allowed) or f"; allowed: {', '.join(allowed)}"
                raise self.error(
                    f"{where}.{key}" if where else f"[{key}]",
                    ("unknown key" if where else "unknown table") + hint,
                )

    def table(self, value: Any, where: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.error(where, f"expected a table, got {type_name(value)}")
        return value

    def resolve(self, value: str) -> Path:
        p = Path(value).expanduser()
        return p if p.is_absolute() else self.base / p


def type_name(value: Any) -> str:
    if isinstance(value, bool):
        return f"a boolean ({str(value).lower()})"
    if isinstance(value, (int, float)):
        return f"a number ({value})"
    if isinstance(value, str):
        return f"a string ({value!r})"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


def is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def get_str(
    ctx: ParseContext, t: Mapping, key: str, where: str, default: Any = None, choices=None
) -> Any:
    if key not in t:
        return default
    v = t[key]
    if not isinstance(v, str):
        raise ctx.error(f"{where}.{key}", f"expected a string, got {type_name(v)}")
    if choices is not None and v not in choices:
        raise ctx.error(
            f"{where}.{key}",
            f"unknown value {v!r}{suggest(v, choices)}; use one of {', '.join(choices)}",
        )
    return v


def get_bool(ctx: ParseContext, t: Mapping, key: str, where: str, default: Any = None) -> Any:
    if key not in t:
        return default
    v = t[key]
    if not isinstance(v, bool):
        raise ctx.error(f"{where}.{key}", f"expected true or false, got {type_name(v)}")
    return v


def get_int(
    ctx: ParseContext,
    t: Mapping,
    key: str,
    where: str,
    default: Any = None,
    minimum: int | None = None,
) -> Any:
    if key not in t:
        return default
    v = t[key]
    if isinstance(v, bool) or not isinstance(v, int):
        raise ctx.error(f"{where}.{key}", f"expected an integer, got {type_name(v)}")
    if minimum is not None and v < minimum:
        raise ctx.error(f"{where}.{key}", f"must be >= {minimum}, got {v}")
    return v


def get_float(
    ctx: ParseContext, t: Mapping, key: str, where: str, default: Any = None, positive: bool = False
) -> Any:
    if key not in t:
        return default
    v = t[key]
    if not is_number(v):
        raise ctx.error(f"{where}.{key}", f"expected a number, got {type_name(v)}")
    v = float(v)
    if not math.isfinite(v):
        raise ctx.error(f"{where}.{key}", f"must be finite, got {v}")
    if positive and v <= 0:
        raise ctx.error(f"{where}.{key}", f"must be positive, got {v}")
    return v


def get_matrix(ctx: ParseContext, value: Any, where: str, allow_scalar: bool = True) -> np.ndarray:
    """A 2-D float array from a TOML number (1x1) or an array of rows."""
    if is_number(value) and allow_scalar:
        arr = np.array([[float(value)]])
    elif isinstance(value, list):
        if value and all(is_number(v) for v in value):
            raise ctx.error(
                where,
                "a matrix must be an array of rows, e.g. [[1.0, 2.0]] (a single row) "
                "or [[1.0], [2.0]] (a column)",
            )
        if not all(isinstance(r, list) and all(is_number(x) for x in r) for r in value):
            raise ctx.error(where, "a matrix must be an array of rows of numbers")
        lengths = {len(r) for r in value}
        if len(lengths) > 1:
            raise ctx.error(where, f"matrix rows have different lengths {sorted(lengths)}")
        arr = np.array(value, dtype=float).reshape(len(value), lengths.pop() if lengths else 0)
    else:
        raise ctx.error(where, f"expected a matrix (array of rows), got {type_name(value)}")
    if not np.all(np.isfinite(arr)):
        raise ctx.error(where, "matrix entries must be finite")
    return arr


def get_vector(ctx: ParseContext, value: Any, where: str) -> np.ndarray:
    if not isinstance(value, list) or not value or not all(is_number(v) for v in value):
        raise ctx.error(where, "expected a non-empty array of numbers")
    arr = np.array(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ctx.error(where, "entries must be finite")
    return arr


def parse_weight(value: Any, where: str = "weight", file: str = "<weight>"):
    """A requirement weight from its TOML value (see docs/problem-files.md).

    * a number: a constant gain;
    * an array of rows: a constant gain matrix;
    * ``{ gain = g }``: a constant gain (number or matrix);
    * ``{ num = [...], den = [...] }``: the SISO transfer function num(s)/den(s),
      coefficients in descending powers of s, optionally times ``gain``;
    * ``{ A = .., B = .., C = .., D = .. }``: a state-space weight, optionally times ``gain``.

    Returns a python-control StateSpace (validated by :func:`as_weight`).
    """
    return parse_weight_value(ParseContext(file, Path(".")), value, where)


def parse_weight_value(ctx: ParseContext, value: Any, where: str):
    import control

    if isinstance(value, bool):
        raise ctx.error(where, f"expected a number or a table, got {type_name(value)}")
    if is_number(value):
        v = float(value)
        if not math.isfinite(v) or v == 0:
            raise ctx.error(where, f"a constant weight must be finite and nonzero, got {v}")
        W: Any = v
    elif isinstance(value, list):
        W = get_matrix(ctx, value, where, allow_scalar=False)
    elif isinstance(value, dict):
        ctx.check_keys(value, WEIGHT_KEYS, where)
        gain = None
        if "gain" in value:
            g = value["gain"]
            gain = get_matrix(ctx, g, f"{where}.gain") if isinstance(g, list) else None
            if gain is None:
                if not is_number(g):
                    raise ctx.error(
                        f"{where}.gain", f"expected a number or a matrix, got {type_name(g)}"
                    )
                gain = float(g)
        tf_keys = [k for k in ("num", "den") if k in value]
        ss_keys = [k for k in ("A", "B", "C", "D") if k in value]
        if tf_keys and ss_keys:
            raise ctx.error(where, "give either num/den or A/B/C/D, not both")
        if tf_keys:
            if len(tf_keys) != 2:
                missing = "den" if "num" in value else "num"
                raise ctx.error(
                    f"{where}.{missing}", "required key missing (num and den go together)"
                )
            num = np.trim_zeros(get_vector(ctx, value["num"], f"{where}.num"), "f")
            den = np.trim_zeros(get_vector(ctx, value["den"], f"{where}.den"), "f")
            if den.size == 0:
                raise ctx.error(f"{where}.den", "the denominator is zero")
            if num.size == 0:
                raise ctx.error(f"{where}.num", "the numerator is zero")
            if num.size > den.size:
                raise ctx.error(
                    where,
                    f"improper weight: numerator degree {num.size - 1} > denominator degree "
                    f"{den.size - 1}",
                )
            if isinstance(gain, np.ndarray):
                raise ctx.error(f"{where}.gain", "a transfer-function weight takes a scalar gain")
            W = control.tf(num * (1.0 if gain is None else gain), den)
        elif ss_keys:
            missing = [k for k in ("A", "B", "C", "D") if k not in value]
            if missing:
                raise ctx.error(f"{where}.{missing[0]}", "required key missing (A, B, C, D)")
            mats = {k: get_matrix(ctx, value[k], f"{where}.{k}") for k in ("A", "B", "C", "D")}
            try:
                W = control.ss(mats["A"], mats["B"], mats["C"], mats["D"])
            except (ValueError, control.ControlDimension) as exc:
                raise ctx.error(where, f"invalid state-space weight: {exc}") from None
            if gain is not None:
                try:
                    W = (gain if np.ndim(gain) else float(gain)) * W
                except (ValueError, control.ControlDimension) as exc:
                    raise ctx.error(f"{where}.gain", f"cannot scale the weight: {exc}") from None
        elif gain is not None:
            if not isinstance(gain, np.ndarray) and gain == 0:
                raise ctx.error(f"{where}.gain", "a constant weight must be nonzero")
            W = gain
        else:
            raise ctx.error(where, "an empty weight table: give gain, num/den or A/B/C/D")
    else:
        raise ctx.error(where, f"expected a number or a table, got {type_name(value)}")
    try:
        return as_weight(W, where)
    except RequirementError as exc:
        raise ctx.error(where, str(exc).replace(f"{where} ", "", 1)) from None


def get_names(ctx: ParseContext, t: Mapping, key: str, where: str, n: int) -> list[str] | None:
    if key not in t:
        return None
    v = t[key]
    if not isinstance(v, list) or not all(isinstance(s, str) for s in v):
        raise ctx.error(f"{where}.{key}", "expected an array of strings")
    if len(v) != n:
        raise ctx.error(f"{where}.{key}", f"has {len(v)} names, the plant has {n} signals")
    if len(set(v)) != len(v):
        raise ctx.error(f"{where}.{key}", "names must be unique")
    return list(v)


def get_signals(
    ctx: ParseContext, value: Any, where: str, names: Sequence[str], n: int
) -> list[int]:
    if not isinstance(value, list) or not value:
        raise ctx.error(where, "expected a non-empty array of signal indices or names")
    out = []
    for item in value:
        if isinstance(item, str):
            if item not in names:
                raise ctx.error(
                    where,
                    f"unknown signal {item!r}{suggest(item, names)}; known: {', '.join(names)}",
                )
            out.append(list(names).index(item))
        elif isinstance(item, int) and not isinstance(item, bool):
            if not 0 <= item < n:
                raise ctx.error(where, f"index {item} outside 0..{n - 1}")
            out.append(item)
        else:
            raise ctx.error(where, f"expected signal indices or names, got {type_name(item)}")
    if len(set(out)) != len(out):
        raise ctx.error(where, "a signal is listed twice")
    return out


def required_choice(ctx: ParseContext, t: Mapping, key: str, where: str, choices) -> str:
    """A required string key that must be one of ``choices``."""
    v = get_str(ctx, t, key, where, None, choices=choices)
    if v is None:
        raise ctx.error(f"{where}.{key}", f"required key missing (one of {', '.join(choices)})")
    return v
