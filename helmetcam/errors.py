"""Errors that the CLI maps to exit codes and one-line messages.

``InputError`` (exit 2): bad input or usage; the message names the problem and the fix.
``InfeasibleError`` (exit 3): the path was planned but the robot cannot run it; the message
says what failed and where (pass/index).
Any other exception is a bug and is shown with its traceback.
"""

from __future__ import annotations


class HelmetcamError(Exception):
    """Base class of the errors the CLI reports as one line."""

    exit_code = 1


class InputError(HelmetcamError, ValueError):
    """Bad input file, option or cell file (exit code 2)."""

    exit_code = 2


class InfeasibleError(HelmetcamError):
    """The planned path is not feasible on the robot (exit code 3).

    failures: list of dicts ``{"pass": int, "index": int, "row": int, "reason": str}`` (may be empty).
    cell: the cell summary of the try that failed (robot, the placement ``T_base_scan`` it was
    checked at, the tool), or None.  all_failures: every failing point found (``failures`` lists
    the first ones, for the report), same dicts; ``failures`` when not given.
    """

    exit_code = 3

    def __init__(self, message: str, failures: list | None = None, cell: dict | None = None,
                 all_failures: list | None = None):
        super().__init__(message)
        self.failures = list(failures or [])
        self.cell = cell
        self.all_failures = list(all_failures) if all_failures is not None else self.failures


class StageError(HelmetcamError):
    """A pipeline stage failed: wraps the original error and names the stage."""

    def __init__(self, stage: str, error: HelmetcamError):
        super().__init__(f"{stage}: {error}")
        self.stage = stage
        self.error = error
        self.exit_code = error.exit_code


def exit_code_of(exc: HelmetcamError) -> int:
    """The command's exit code for a reported error: 3 when the robot cannot run the path (also
    inside a StageError), 2 for bad input, 1 for anything else."""
    inner = exc.error if isinstance(exc, StageError) else exc
    if isinstance(inner, InfeasibleError):
        return 3
    return exc.exit_code if exc.exit_code in (2, 3) else 1
