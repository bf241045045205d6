"""Temporary environment variables (for libraries that read their settings from the
environment: MKL PARDISO's out-of-core mode, thread counts of spawned workers)."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Mapping


@contextlib.contextmanager
def environ(values: Mapping[str, str]) -> Iterator[None]:
    """Set the variables ``values`` for the body of the ``with`` block; restore the previous
    values (or their absence) afterwards, also on an exception."""
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, old in saved.items():
            if old is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = old
