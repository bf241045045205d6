"""Reading and writing ``.npz`` data files: checked reading with errors that name the file
and the key, atomic writing.

Every ``.npz`` file mackopt reads goes through :func:`read_npz` (the file is readable, an
archive of arrays, no pickled objects) and then through the checks of an :class:`NpzCheck`
(required and known keys, dtype, number of dimensions, shape, finite values, ranges), so
that a bad file is reported as one error of the reader's own type, ``"<what> <path>: <key> <what is
wrong>"``, before any work starts. :func:`write_npz_atomic` writes a file that is
never seen half-written.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from mackopt.jsonio import atomic_open

__all__ = ["read_npz", "NpzCheck", "one_line", "write_npz_atomic"]

#: dtype kinds of the checked readers: real numbers (booleans, integers, floats), complex
#: numbers (reals too), integers, text
REAL_KINDS = "biuf"
COMPLEX_KINDS = "biufc"
INT_KINDS = "iu"


def one_line(text: object, limit: int | None = 300) -> str:
    """``text`` as one line (runs of blanks and line breaks made one space) of at most
    ``limit`` characters (None: no limit); for a message inside a message."""
    s = " ".join(str(text).split())
    return s if limit is None or len(s) <= limit else s[: limit - 3] + "..."


def read_npz(
    path: str | Path, error: type[Exception], what: str, only: Iterable[str] | None = None
) -> dict[str, np.ndarray]:
    """All arrays of the ``.npz`` file ``path``, read with ``allow_pickle=False``.

    Parameters
    ----------
    path
        The file.
    error
        The exception raised for a file that cannot be read (a missing, empty, truncated
        file, one that is not an ``.npz`` archive, an array holding pickled objects).
    what
        What the file is (``"ROM-set file"``): the message starts with it and the path.
    only
        Read only these keys (those the file has; default: every key).

    Returns
    -------
    dict
        ``{key: array}``; no check of the keys or values (see :class:`NpzCheck`).
    """
    path = Path(path)
    if not path.is_file():
        raise error(f"{what} {path} does not exist")
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise error(f"{what} {path} cannot be read: {one_line(exc)}") from None
    if size == 0:
        raise error(f"{what} {path} is empty (0 bytes): not an .npz archive")
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the same user error
        raise error(
            f"{what} {path} is not a readable .npz file (an archive of arrays written by "
            f"numpy.savez): {one_line(exc)}"
        ) from None
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise error(f"{what} {path} is a single array (.npy), not an .npz archive of named arrays")
    out: dict[str, np.ndarray] = {}
    with data:
        wanted = None if only is None else set(only)
        for key in data.files:
            if wanted is not None and key not in wanted:
                continue
            try:
                out[key] = np.array(data[key])
            except Exception as exc:  # noqa: BLE001 - a damaged member of the archive
                raise error(
                    f"{what} {path} is not a readable .npz file: array {key} cannot be read "
                    f"(truncated or damaged file, or pickled objects): {one_line(exc)}"
                ) from None
    return out


class NpzCheck:
    """The checks of the arrays of one file, each failure one ``error`` naming the file and
    the key.

    Parameters
    ----------
    arrays
        The arrays (:func:`read_npz`).
    error
        The exception type of the reader (a :class:`mackopt.errors.MackoptError`).
    where
        The file as messages name it, e.g. ``"ROM-set file results/a.npz"``.
    """

    def __init__(self, arrays: Mapping[str, np.ndarray], error: type[Exception], where: str):
        self.arrays = {k: np.asarray(v) for k, v in arrays.items()}
        self.error = error
        self.where = where

    @classmethod
    def read(
        cls, path: str | Path, error: type[Exception], what: str, only: Iterable[str] | None = None
    ) -> NpzCheck:
        """:func:`read_npz` of ``path`` (``only``: these keys) with checks named
        ``"<what> <path>"``."""
        return cls(read_npz(path, error, what, only), error, f"{what} {Path(path)}")

    def __contains__(self, key: str) -> bool:
        return key in self.arrays

    def fail(self, key: str | None, message: str) -> Exception:
        """The error ``"<where>: <key> <message>"`` (to raise)."""
        return self.error(f"{self.where}: {key} {message}" if key else f"{self.where}: {message}")

    def keys(self, required: Iterable[str], known: Iterable[str] | None = None) -> None:
        """The file has every key of ``required`` and, when ``known`` is given, no other."""
        missing = [k for k in required if k not in self.arrays]
        if missing:
            raise self.fail(None, f"missing key(s) {missing} (has {sorted(self.arrays)})")
        if known is not None:
            allowed = set(known) | set(required)
            unknown = sorted(k for k in self.arrays if k not in allowed)
            if unknown:
                raise self.fail(None, f"unknown key(s) {unknown}; known {sorted(allowed)}")

    def _get(self, key: str) -> np.ndarray:
        if key not in self.arrays:
            raise self.fail(key, "is missing")
        return self.arrays[key]

    def _dims(self, key: str, a: np.ndarray, ndim: int | tuple[int, ...] | None, shape) -> None:
        if ndim is not None:
            dims = (ndim,) if isinstance(ndim, int) else tuple(ndim)
            if a.ndim not in dims:
                want = " or ".join(f"{d}-D" for d in dims)
                raise self.fail(key, f"must be a {want} array, got shape {a.shape}")
        if shape is not None:
            shape = tuple(shape)
            if a.shape != shape:
                raise self.fail(key, f"has shape {a.shape}, expected {shape}")

    def _finite(self, key: str, a: np.ndarray) -> None:
        bad = ~np.isfinite(a)
        if np.any(bad):
            idx = tuple(int(i) for i in np.argwhere(bad)[0])
            v = a[idx] if idx else a[()]
            where = f" at index {idx}" if idx else ""
            raise self.fail(key, f"has a non-finite value ({v}){where}; finite numbers expected")

    def real(
        self,
        key: str,
        ndim: int | tuple[int, ...] | None = None,
        shape: Iterable[int] | None = None,
        *,
        finite: bool = True,
        positive: bool = False,
        minimum: float | None = None,
        kinds: str = REAL_KINDS,
    ) -> np.ndarray:
        """The array ``key`` as float64, checked.

        Parameters
        ----------
        key
            The key (missing: an error).
        ndim, shape
            Allowed number(s) of dimensions, exact shape (None: any).
        finite
            Every entry finite (default).
        positive, minimum
            Every entry ``> 0``; every entry ``>= minimum``.
        kinds
            Accepted dtype kinds (default booleans, integers, floats: a complex or text
            array is an error, never cast).

        Returns
        -------
        numpy.ndarray
            A float64 copy.
        """
        a = self._get(key)
        if a.dtype.kind not in kinds:
            what = {"c": "complex", "U": "text", "S": "bytes", "O": "objects", "V": "records"}
            raise self.fail(
                key,
                f"has dtype {a.dtype} ({what.get(a.dtype.kind, a.dtype.kind)}); "
                "real numbers are expected",
            )
        self._dims(key, a, ndim, shape)
        a = a.astype(np.float64)
        if finite:
            self._finite(key, a)
        if positive and a.size and not np.all(a > 0):
            raise self.fail(key, f"must be > 0, got {a.min():.6g}")
        if minimum is not None and a.size and not np.all(a >= minimum):
            raise self.fail(key, f"must be >= {minimum:g}, got {a.min():.6g}")
        return a

    def complex(
        self,
        key: str,
        ndim: int | tuple[int, ...] | None = None,
        shape: Iterable[int] | None = None,
        *,
        finite: bool = True,
    ) -> np.ndarray:
        """The array ``key`` as complex128 (real arrays accepted), checked like :meth:`real`."""
        a = self._get(key)
        if a.dtype.kind not in COMPLEX_KINDS:
            raise self.fail(key, f"has dtype {a.dtype}; numbers are expected")
        self._dims(key, a, ndim, shape)
        a = a.astype(np.complex128)
        if finite:
            self._finite(key, a)
        return a

    def integer(self, key: str, minimum: int | None = None) -> int:
        """The 0-d (or one-element) integer ``key`` as an int (``>= minimum`` when given)."""
        a = self._get(key)
        if a.dtype.kind not in INT_KINDS or a.size != 1:
            raise self.fail(key, f"must be one integer, got dtype {a.dtype} and shape {a.shape}")
        v = int(a.ravel()[0])
        if minimum is not None and v < minimum:
            raise self.fail(key, f"must be >= {minimum}, got {v}")
        return v

    def scalar(self, key: str, *, positive: bool = False) -> float:
        """The 0-d (or one-element) real ``key`` as a finite float (``> 0`` with ``positive``)."""
        a = self.real(key, positive=positive)
        if a.size != 1:
            raise self.fail(key, f"must be one number, got shape {a.shape}")
        return float(a.ravel()[0])

    def text(self, key: str, default: str | None = None) -> str:
        """The 0-d text ``key`` as a str (``default`` when absent and not None)."""
        if key not in self.arrays and default is not None:
            return default
        a = self._get(key)
        if a.dtype.kind != "U" or a.shape != ():
            raise self.fail(
                key, f"must be one text string, got dtype {a.dtype} and shape {a.shape}"
            )
        return str(a[()])

    def names(self, key: str, length: int | None = None, *, unique: bool = True) -> list[str]:
        """The 1-D text array ``key`` as a list of non-empty str (``length`` of them when
        given; no name twice with ``unique``)."""
        a = self._get(key)
        if a.dtype.kind != "U" or a.ndim != 1:
            if not (a.size == 0 and a.ndim == 1):  # an empty array of any dtype: no names
                raise self.fail(
                    key,
                    f"must be a 1-D array of names (text), got dtype {a.dtype}, shape {a.shape}",
                )
        out = [str(s) for s in a]
        if length is not None and len(out) != length:
            raise self.fail(key, f"has {len(out)} names, expected {length}")
        blank = [s for s in out if not s.strip()]
        if blank:
            raise self.fail(key, "has an empty name")
        if unique:
            dup = sorted({s for s in out if out.count(s) > 1})
            if dup:
                raise self.fail(key, f"names {dup} appear more than once")
        return out


def write_npz_atomic(path: str | Path, arrays: Mapping[str, Any], compressed: bool = False) -> Path:
    """Write ``arrays`` as an ``.npz`` file exactly at ``path``, atomically.

    Parameters
    ----------
    path
        The destination (no ``.npz`` is appended).
    arrays
        ``{key: array-like}`` (as for ``numpy.savez``).
    compressed
        ``numpy.savez_compressed`` instead of ``numpy.savez``.

    Returns
    -------
    Path
        ``path``.
    """
    with atomic_open(path) as fh:
        (np.savez_compressed if compressed else np.savez)(fh, **arrays)
    return Path(path)
