"""What every command shares: the one-line user error, argument types, the user errors, the
``-v/--verbose`` and ``-q/--quiet`` flags and the logging set-up of a command."""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
from collections.abc import Iterator

from mackopt.errors import MackoptError

__all__ = [
    "PROG",
    "CliError",
    "USER_ERRORS",
    "positive_int",
    "seed_int",
    "add_log_args",
    "add_resume_args",
    "log_level",
    "cli_logging",
]

PROG = "mackopt"


class CliError(MackoptError):
    """An error to report as ``mackopt: error: ...`` with exit status 2."""


USER_ERRORS: tuple[type[BaseException], ...] = (MackoptError,)
"""Exceptions that mean invalid input (reported in one line, no traceback): every
:class:`mackopt.errors.MackoptError`."""


def positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {v}")
    return v


def seed_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {v}")
    return v


def add_resume_args(p: argparse.ArgumentParser) -> None:
    """``--fresh`` and ``--resume-anyway`` of a command that resumes its output directory."""
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--fresh",
        action="store_true",
        help="remove the earlier records in the output directory and start afresh",
    )
    g.add_argument(
        "--resume-anyway",
        action="store_true",
        help="resume records made with other software versions (default: refused)",
    )


# ---------------------------------------------------------------------------- logging


def add_log_args(p: argparse.ArgumentParser) -> None:
    """``-v/--verbose`` (DEBUG) and ``-q/--quiet`` (WARNING: no progress lines) of a command."""
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "-v", "--verbose", action="store_true", help="debug lines as well as progress (stderr)"
    )
    g.add_argument(
        "-q", "--quiet", action="store_true", help="no progress lines, only warnings and errors"
    )


def log_level(args: argparse.Namespace) -> int:
    """The level of the ``mackopt`` logger for the parsed flags (INFO by default)."""
    if getattr(args, "verbose", False):
        return logging.DEBUG
    if getattr(args, "quiet", False):
        return logging.WARNING
    return logging.INFO


class _StderrHandler(logging.StreamHandler):
    """Writes to the ``sys.stderr`` of the moment (tests replace it), plain messages."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)
        self.setFormatter(logging.Formatter("%(message)s"))

    @property  # type: ignore[override]
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass


@contextlib.contextmanager
def cli_logging(level: int) -> Iterator[logging.Logger]:
    """The logging of one command: a handler on the ``mackopt`` logger that writes the
    plain messages to stderr, the logger at ``level`` and not propagating (so a handler of
    the root logger does not print them twice); the previous state is restored afterwards.
    Library code only logs (``logging.getLogger(__name__)``); this is the one place that
    configures it."""
    root = logging.getLogger("mackopt")
    saved = (root.level, root.propagate)
    handler = _StderrHandler()
    root.addHandler(handler)
    root.setLevel(level)
    root.propagate = False
    try:
        yield root
    finally:
        root.removeHandler(handler)
        root.setLevel(saved[0])
        root.propagate = saved[1]
