"""Exception types and the exit codes they map to.

Every error a user can cause is an :class:`EcobenchError` with a one-line message that names the
file, key, column or value and says what was expected. The CLI prints that line and exits with
the error's ``exit_code``; a traceback only appears in debug mode.

Exit codes (relied on by CI pipelines, documented in the README):

* 0 success
* 1 a requested check or threshold failed, or a fit did not converge (:class:`CheckFailed`,
  :class:`FitFailed`)
* 2 bad input or usage (:class:`InputError`)
* 3 internal error (a bug in ecobench; rerun in debug mode and report it)
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_CHECK_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 3


class EcobenchError(Exception):
    """Base class of the errors ecobench reports to users."""

    exit_code = EXIT_BAD_INPUT


class InputError(EcobenchError, ValueError):
    """Bad input: a missing or malformed file, an invalid option value, an invalid parameter set."""

    exit_code = EXIT_BAD_INPUT


class CheckFailed(EcobenchError):
    """A check the user asked for (a largest RMS error, a distance error...) did not pass."""

    exit_code = EXIT_CHECK_FAILED


class FitFailed(EcobenchError):
    """An estimate could not be made (no convergence, degenerate data); the message says why."""

    exit_code = EXIT_CHECK_FAILED
