"""What keeps resumable records honest: the software versions they were made with, the
check that refuses to resume records of other versions, and corrupt files set aside.

Every resumable output directory of mackopt (a synthesis batch, a frequency or resolvent
sweep, an impulse run) stores :func:`software_versions` next to the fingerprint of its
problem. Resuming compares them with :func:`check_versions`: a difference raises
:class:`~mackopt.errors.StaleRecordsError`, one line naming what changed
(``records in results/x were made with casadi 3.6.5, this is casadi 3.6.7``) and the two
ways on, ``--fresh`` (start afresh) and ``--resume-anyway`` (keep the records). A file
that cannot be read (half-written, truncated) is renamed by :func:`set_aside` to
``NAME.corrupt`` with a warning that names it, and its result is computed again.
"""

from __future__ import annotations

import importlib.metadata
import logging
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from mackopt._version import __version__
from mackopt.errors import StaleRecordsError

__all__ = ["software_versions", "stale_message", "check_versions", "set_aside", "FLAGS"]

logger = logging.getLogger(__name__)

FLAGS = "start afresh with --fresh or accept them with --resume-anyway"
"""The two ways on from stale records (``fresh=True``, ``resume_anyway=True`` in Python)."""

_DISPLAY = {"control": "python-control"}


def software_versions(
    packages: Sequence[str] = ("numpy", "scipy"), extra: Mapping[str, str | None] | None = None
) -> dict[str, str]:
    """The versions that decide the numbers of a record.

    Parameters
    ----------
    packages:
        Distribution names read with :func:`importlib.metadata.version` (``"control"`` is
        reported as ``"python-control"``; a missing one as ``"not installed"``).
    extra:
        Further entries, e.g. the IPOPT library's version (None: ``"unknown"``).

    Returns
    -------
    dict
        ``{"mackopt": ..., name: version, ...}``.
    """
    out = {"mackopt": __version__}
    for dist in packages:
        try:
            out[_DISPLAY.get(dist, dist)] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[_DISPLAY.get(dist, dist)] = "not installed"
    for k, v in (extra or {}).items():
        out[k] = "unknown" if v is None else str(v)
    return out


def stale_message(where: str | Path, old: Mapping | None, new: Mapping[str, str]) -> str | None:
    """The one-line refusal for records in ``where`` made with the versions ``old`` when this
    is ``new`` (None when they agree on every entry of ``new``)."""
    if not isinstance(old, Mapping):
        now = ", ".join(f"{k} {v}" for k, v in new.items())
        return f"the records in {where} carry no software versions; this is {now}: {FLAGS}"
    changed = [k for k in new if str(old.get(k)) != str(new[k])]
    if not changed:
        return None
    there = " and ".join(f"{k} {old.get(k, 'unknown')}" for k in changed)
    here = " and ".join(f"{k} {new[k]}" for k in changed)
    return f"records in {where} were made with {there}, this is {here}: {FLAGS}"


def check_versions(
    where: str | Path,
    old: Mapping | None,
    new: Mapping[str, str],
    *,
    resume_anyway: bool = False,
    log: Callable[..., None] | None = None,
) -> bool:
    """Refuse to resume records of other software versions.

    Parameters
    ----------
    where:
        The output directory (named in the message).
    old, new:
        The versions stored with the records (None: none stored) and this run's.
    resume_anyway:
        Accept a difference: a warning instead of the error.
    log:
        ``log(message, level)`` for that warning (default: this module's logger).

    Returns
    -------
    bool
        True when the versions differ and ``resume_anyway`` accepted it.

    Raises
    ------
    StaleRecordsError
        When they differ and ``resume_anyway`` is False.
    """
    msg = stale_message(where, old, new)
    if msg is None:
        return False
    if not resume_anyway:
        raise StaleRecordsError(msg)
    text = msg.split(": " + FLAGS)[0]
    _warn(f"warning: {text}; resuming anyway (--resume-anyway)", log)
    return True


def set_aside(path: Path, reason: str, log: Callable[..., None] | None = None) -> Path:
    """Rename the unreadable file ``path`` to ``NAME.corrupt`` (``NAME.corrupt.1``, ... when
    taken) so that it is never read as a result, with a warning naming both; returns the new
    path."""
    path = Path(path)
    target = path.with_name(path.name + ".corrupt")
    k = 0
    while target.exists():
        k += 1
        target = path.with_name(f"{path.name}.corrupt.{k}")
    os.replace(path, target)
    _warn(f"warning: {path} is unreadable ({reason}); moved to {target.name}, recomputing it", log)
    return target


def _warn(text: str, log: Callable[..., None] | None) -> None:
    """``text`` at WARNING level: through ``log(text, level)``, else this module's logger."""
    if log is None:
        logger.warning(text)
    else:
        log(text, logging.WARNING)
