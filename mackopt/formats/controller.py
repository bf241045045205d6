"""Controller files: a controller ``K`` (``y -> u``, continuous time, positive feedback
``u = K y``) read from what mackopt writes (``result.json`` of ``mackopt run``, a start
record, a batch ``summary.json``, the ``--json`` output of ``mackopt synth``) or from an
``.npz`` of arrays ``A, B, C, D``; every matrix checked (shapes, finite values).
"""

from __future__ import annotations

import json
from pathlib import Path

import control
import numpy as np

from mackopt._npz import one_line, read_npz
from mackopt.errors import FlowError

__all__ = [
    "load_controller",
]


def _matrix(c: dict, key: str, src: str) -> np.ndarray:
    if key not in c:
        raise FlowError(f"{src}: the controller has no {key!r} matrix (needs A, B, C, D)")
    v = c[key]
    try:
        M = np.asarray(v)
    except (TypeError, ValueError):  # ragged nested lists
        raise FlowError(f"{src}: controller matrix {key} is not a numeric array") from None
    if M.dtype.kind not in "iuf":
        what = {"c": "complex", "U": "text", "O": "mixed or missing values", "b": "booleans"}
        raise FlowError(
            f"{src}: controller matrix {key} has dtype {M.dtype} "
            f"({what.get(M.dtype.kind, M.dtype.kind)}); real numbers are expected"
        )
    if M.ndim > 2:
        raise FlowError(f"{src}: controller matrix {key} has {M.ndim} dimensions (shape {M.shape})")
    return M.astype(float)


def _fit(M: np.ndarray, shape: tuple[int, int], key: str, src: str, c: dict) -> np.ndarray:
    """``M`` as an array of ``shape``: as it is, or a vector (or empty array) of the right
    size for a vector (or empty) block; any other reshaping would scramble the entries."""
    if M.shape == shape:
        return M
    vector = sum(d > 1 for d in M.shape) <= 1 and sum(d > 1 for d in shape) <= 1
    if M.size == int(np.prod(shape)) and (vector or M.size == 0):
        return M.reshape(shape)
    raise FlowError(
        f"{src}: controller matrices of inconsistent sizes: A {np.shape(c['A'])}, "
        f"B {np.shape(c['B'])}, C {np.shape(c['C'])}, D {np.shape(c['D'])} (D is nu x ny; "
        f"{key} should be {shape})"
    )


def _controller_from_matrices(c: dict, src: str) -> control.StateSpace:
    A, B, C, D = (_matrix(c, k, src) for k in ("A", "B", "C", "D"))
    D = np.atleast_2d(D)
    nu, ny = D.shape
    if A.size and (A.ndim != 2 or A.shape[0] != A.shape[1]):
        raise FlowError(f"{src}: controller A must be square, got shape {A.shape}")
    n = A.shape[0] if A.size else 0
    A = _fit(A, (n, n), "A", src, c)
    B = _fit(B, (n, ny), "B", src, c)
    C = _fit(C, (nu, n), "C", src, c)
    for key, M in zip("ABCD", (A, B, C, D), strict=True):
        if not np.all(np.isfinite(M)):
            raise FlowError(f"{src}: controller matrix {key} has NaN or infinite entries")
    return control.ss(A, B, C, D)


def load_controller(path: str | Path) -> tuple[control.StateSpace, str]:
    """The controller ``K`` (``y -> u``, continuous time, positive feedback ``u = K y``) of a
    file, and where in it it was found.

    JSON: a ``result.json`` of ``mackopt run`` (top-level ``controller``), a start record
    (``controller``), a batch ``summary.json`` (``best_verified`` or ``best_unverified``) or
    the ``--json`` output of ``mackopt synth`` (``best``); ``controller`` holds lists ``A, B,
    C, D``. ``.npz``: arrays ``A, B, C, D``. Raises :class:`FlowError` naming the problem."""
    p = Path(path)
    if not p.exists():
        raise FlowError(f"controller file {p}: no such file")
    if p.suffix == ".npz":
        c = read_npz(p, FlowError, "controller file")
        return _controller_from_matrices(c, f"controller file {p}"), "npz A, B, C, D"
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise FlowError(
            f"controller file {p}: not a readable JSON file ({one_line(exc)})"
        ) from None
    if not isinstance(doc, dict):
        raise FlowError(f"controller file {p}: a JSON object expected")
    for where in ("controller", "best_verified", "best_unverified", "best"):
        v = doc.get(where)
        if not isinstance(v, dict):
            continue
        if where == "controller":
            return _controller_from_matrices(v, f"controller file {p}"), "controller"
        if isinstance(v.get("controller"), dict):
            src = f"controller file {p}: {where}.controller"
            return _controller_from_matrices(v["controller"], src), f"{where}.controller"
    raise FlowError(
        f"controller file {p}: no controller found (looked for 'controller', "
        "'best_verified.controller', 'best_unverified.controller', 'best.controller')"
    )
