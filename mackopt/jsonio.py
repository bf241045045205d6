"""JSON of mackopt's records: plain types from numpy values, atomic writes.

:func:`jsonable` turns arrays, numpy scalars and complex numbers into JSON types
(complex as ``[re, im]``); :func:`write_json_atomic` writes a file that is never seen
half-written; :func:`as_float` reads a number back (``None`` and ``"inf"`` included).

Every file mackopt writes goes through :func:`atomic_open` (or its shorthands
:func:`write_json_atomic`, :func:`write_text_atomic`, :func:`write_bytes_atomic`,
:func:`mackopt._npz.write_npz_atomic` and the figures' ``mackopt._plot.save``): the data go
to a temporary file in the destination's directory, are flushed to disk, and the file is
moved onto the destination with ``os.replace``. A reader sees the old file or the new one,
never a half-written one, even when the writer is interrupted or killed.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np


def as_float(v: Any) -> float:
    """A number of a result file (``"inf"`` strings and None included) as a float."""
    if v is None:
        return float("nan")
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def jsonable(obj):
    """JSON-able copy: arrays to lists, complex to [re, im], inf to "inf", NaN to None."""
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, complex):
        return [jsonable(obj.real), jsonable(obj.imag)]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if np.isfinite(v) else (str(v) if not np.isnan(v) else None)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def json_default(obj: Any) -> Any:
    tolist = getattr(obj, "tolist", None)
    if callable(tolist):
        return tolist()
    return repr(obj)


@contextlib.contextmanager
def atomic_open(path: str | Path) -> Iterator[IO[bytes]]:
    """A binary file to write ``path`` through, atomically.

    Parameters
    ----------
    path
        The destination; its directory is created when missing.

    Yields
    ------
    IO[bytes]
        A new temporary file next to ``path`` (same directory, so the final move is a
        rename). When the ``with`` block ends normally the data are flushed to disk and the
        file replaces ``path`` (``os.replace``); when it raises (an error, Ctrl-C) the
        temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        with open(tmp, "xb") as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (:func:`atomic_open`); returns ``path``."""
    with atomic_open(path) as fh:
        fh.write(data)
    return Path(path)


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (:func:`atomic_open`); returns ``path``."""
    return write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: str | Path, obj: Any, indent: int | None = 1, **options: Any) -> Path:
    """Write ``obj`` as JSON (and a final newline) to ``path`` atomically (:func:`atomic_open`).

    Parameters
    ----------
    path
        The destination.
    obj
        The document; values JSON does not know go through :func:`json_default` unless
        ``options`` gives another ``default``.
    indent
        ``json.dumps``'s indentation (default 1).
    **options
        Further ``json.dumps`` options (``default``, ``allow_nan``, ...).

    Returns
    -------
    Path
        ``path``.
    """
    options.setdefault("default", json_default)
    return write_text_atomic(path, json.dumps(obj, indent=indent, **options) + "\n")
