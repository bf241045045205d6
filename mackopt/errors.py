"""The errors of mackopt: one base, :class:`MackoptError`, and one error per stage.

Every error that means *bad input or an impossible request* derives from
:class:`MackoptError`; the command line reports it as one line ``mackopt: error: ...`` with
exit status 2 and no traceback. Each stage error also derives from the built-in exception
that describes it (``ValueError`` for invalid input, ``RuntimeError`` for a start that
cannot be set up), so ``except ValueError`` keeps working. Messages name the file, key or
quantity at fault.
"""

from __future__ import annotations

__all__ = [
    "MackoptError",
    "FlowError",
    "IdentError",
    "RomSetError",
    "PlantError",
    "StructureError",
    "RequirementError",
    "SolveError",
    "BaselineError",
    "BatchError",
    "ClosedLoopError",
    "NyquistError",
    "MarginError",
    "ProblemError",
    "ReportError",
    "StaleRecordsError",
]


class MackoptError(Exception):
    """Base of every mackopt error that means bad input or an impossible request."""


# ---------------------------------------------------------------------------- formats


class RomSetError(MackoptError, ValueError):
    """Raised for an ill-formed ROM set or ROM-set file; the message names the problem."""


# ---------------------------------------------------------------------------- stages


class FlowError(MackoptError, ValueError):
    """Invalid input to, or failure of, a flow computation (message names the problem)."""


class IdentError(MackoptError, ValueError):
    """Invalid identification input or a result that would be garbage; the message names it.

    Raised for: too few samples for the requested order or Hankel size, NaN/Inf in data,
    inconsistent sample times, a response that never rises above its noise level (no delay
    can be found), unstable identified modes (unless removal/reflection was requested),
    discrete modes without a real continuous-time equivalent, a malformed DATA file.
    """


class PlantError(MackoptError, ValueError):
    """Raised for an ill-formed plant: wrong shapes, unknown channel, unstable ROM..."""


class StructureError(MackoptError, ValueError):
    """Raised for an impossible controller structure or initial controller."""


class RequirementError(MackoptError, ValueError):
    """Raised for an ill-posed requirement (unknown channel, bad weight, bad bound...)."""


class SolveError(MackoptError, RuntimeError):
    """Raised when a start cannot be set up (e.g. a destabilizing initial controller)."""


class BaselineError(MackoptError, ValueError):
    """Raised when a baseline controller cannot be computed (not stabilizable, D11 != 0...)."""


class BatchError(MackoptError, ValueError):
    """A batch that cannot run: output directory of another problem, bad arguments,
    unreachable scheduler, solver that cannot be built in the workers..."""


# ---------------------------------------------------------------------------- analysis


class ClosedLoopError(MackoptError, ValueError):
    """Raised for an ill-formed evaluation: unknown signal, controller of the wrong size,
    discrete-time system, inconsistent frequency-response arrays..."""


class NyquistError(MackoptError, ValueError):
    """Ill-formed input: grid not increasing, array shapes inconsistent, non-square loop."""


class MarginError(MackoptError, ValueError):
    """Raised for a loop whose margins are undefined (not SISO, ill-posed...)."""


# ---------------------------------------------------------------------------- problems, report


class ProblemError(MackoptError, ValueError):
    """An invalid problem file. ``file`` and ``key`` locate the offending entry."""

    def __init__(self, file: str, key: str, message: str) -> None:
        self.file = file
        self.key = key
        self.message = message
        where = f"{file}: {key}: " if key else f"{file}: "
        super().__init__(where + message)

    def __reduce__(self):
        return (type(self), (self.file, self.key, self.message))


class ReportError(MackoptError, ValueError):
    """A report or comparison that cannot be made: no controller, unreadable or
    incompatible result files..."""


# ---------------------------------------------------------------------------- records


class StaleRecordsError(MackoptError, ValueError):
    """Resuming refused: the records in an output directory were made by other software
    versions (or their versions are unknown). The message says what changed and how to go
    on: ``--fresh`` (``fresh=True``) starts afresh, ``--resume-anyway``
    (``resume_anyway=True``) keeps the records."""
