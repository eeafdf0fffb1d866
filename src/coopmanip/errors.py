"""Exceptions a user may see, and the exit codes of the ``coopmanip`` command.

Every error caused by the user's input (a scenario field, a file, a command-line option,
an output location) is a :class:`CoopmanipError`; the CLI prints its message on one line
and exits with :data:`EXIT_USAGE`. Any other exception is a bug: the CLI shows its
traceback and asks for a report (:data:`EXIT_BUG`).
"""

from __future__ import annotations

__all__ = [
    "EXIT_OK",
    "EXIT_RHO_BELOW_BOUND",
    "EXIT_USAGE",
    "EXIT_ESTIMATION_FAILED",
    "EXIT_DIVERGED",
    "EXIT_ROBOT_FAULT",
    "EXIT_BUG",
    "EXIT_SIGINT",
    "EXIT_SIGTERM",
    "NoSamplesError",
    "CoopmanipError",
    "ScenarioError",
    "InputFileError",
    "OptionError",
    "OutputError",
    "RunDirError",
    "DivergedError",
    "AnimationError",
    "one_line",
]

#: success
EXIT_OK = 0
#: ``tune``: controller.rho is below the bound
EXIT_RHO_BELOW_BOUND = 1
#: a user error (:class:`CoopmanipError`), one line on stderr
EXIT_USAGE = 2
#: the estimator failed
EXIT_ESTIMATION_FAILED = 3
#: the run diverged (saved up to the first non-finite state, ``completed = false``)
EXIT_DIVERGED = 4
#: ``launch``/``world``: a robot process died, hung or could not start (partial run saved)
EXIT_ROBOT_FAULT = 5
#: an internal error (a bug): traceback shown
EXIT_BUG = 70
#: interrupted by SIGINT (Ctrl-C); what was computed is saved
EXIT_SIGINT = 130
#: terminated by SIGTERM; what was computed is saved
EXIT_SIGTERM = 143


class CoopmanipError(ValueError):
    """Base class of every user-facing error in coopmanip: the message is one line that
    names the field, file or option, what is allowed and what was given."""


class ScenarioError(CoopmanipError):
    """A scenario field has a bad value. The message names the field and what is allowed."""

    def __init__(self, field: str, problem: str) -> None:
        self.field = field
        self.problem = problem
        super().__init__(f"scenario field '{field}': {problem}")


class InputFileError(CoopmanipError):
    """An input file (scenario, CSV, run directory) cannot be read; the message names it."""


class OptionError(CoopmanipError):
    """A command-line option has a bad value; the message names the option."""

    def __init__(self, option: str, problem: str) -> None:
        self.option = option
        self.problem = problem
        super().__init__(f"option {option}: {problem}")


class OutputError(CoopmanipError):
    """An output location cannot be written (a file where a directory is wanted, no
    permission, no space, a name too long); the message names the path."""


class RunDirError(OutputError):
    """A run directory cannot be used as asked (e.g. it is not empty and ``overwrite`` was
    not given)."""


class DivergedError(CoopmanipError):
    """A run diverged before anything could be saved (exit :data:`EXIT_DIVERGED`)."""


class NoSamplesError(CoopmanipError):
    """A run stopped before its first logged sample (a fault or an interrupt at once), so
    there is nothing to measure or save; ``exit_code`` is the status its stop calls for."""

    def __init__(self, message: str, exit_code: int = EXIT_USAGE) -> None:
        self.exit_code = exit_code
        super().__init__(message)


class AnimationError(CoopmanipError):
    """A bad animation option (fps, speed, window, output) or a failed video writer.
    The message names the option and the allowed range."""


def one_line(exc: BaseException) -> str:
    """``"TypeName: message"`` of ``exc`` on one line (whitespace runs folded), for tables
    and messages that quote a caught error."""
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
