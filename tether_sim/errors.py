"""The exceptions of the Python API: the one-line messages and exit codes of the ``tether`` command.

Every error a :mod:`tether_sim` call raises is a :class:`TetherError` whose ``str()`` is the
message the command prints after ``tether COMMAND: error:``, whose :attr:`~TetherError.line` is
that whole stderr line and whose :attr:`~TetherError.exit_code` is the command's exit code for
the same input. The library's own exception (``ParameterError``, ``OutputError``,
``AnalysisError``, ``EntryError``, ...) is kept as ``__cause__``.

* :class:`UsageError` (also a ``ValueError``): bad input -- an option, a plant parameter, an
  output place, a recording that cannot be read. Exit code 2 (``tether run``: 1).
* :class:`RunError` (also a ``RuntimeError``): a run that could not be done -- a recording that
  could not be written (disk full), a worker that died, a live run that failed. Exit code 1.
* :class:`DivergedError` (a :class:`RunError`): raised by :meth:`tether_sim.Run.check` for a
  run that diverged (the command's exit code 3; ``simulate`` itself returns the diverged run).
* :class:`NotAvailableError` (also a ``NotImplementedError``): a feature this installation
  does not have.
"""
from __future__ import annotations

from cosim.exitcodes import EXIT_DIVERGED, EXIT_ERROR, EXIT_USAGE


class TetherError(Exception):
    """An error of a :mod:`tether_sim` call: ``str(e)`` is the command's one-line message,
    :attr:`line` the whole line it prints on stderr, :attr:`exit_code` its exit code."""

    exit_code: int = EXIT_ERROR

    def __init__(self, message: str, *, command: str | None = None, exit_code: int | None = None,
                 line: str | None = None):
        message = str(message).splitlines()[0] if str(message) else type(self).__name__
        super().__init__(message)
        self.message = message
        self.command = command
        if exit_code is not None:
            self.exit_code = int(exit_code)
        #: the line ``tether COMMAND`` prints on stderr for the same input
        self.line = line if line is not None else (
            f"tether {command}: error: {message}" if command else f"tether: error: {message}")


class UsageError(TetherError, ValueError):
    """Bad input (an option, a plant parameter, an output place, an unreadable recording)."""

    exit_code = EXIT_USAGE


class RunError(TetherError, RuntimeError):
    """A run that could not be done (a recording not written, a worker died, a live run failed)."""

    exit_code = EXIT_ERROR


class DivergedError(RunError):
    """The run diverged (:meth:`tether_sim.Run.check`); ``diverged_at`` [s] the last good state."""

    exit_code = EXIT_DIVERGED

    def __init__(self, message: str, *, diverged_at: float | None = None, **kw):
        super().__init__(message, **kw)
        self.diverged_at = diverged_at


class NotAvailableError(TetherError, NotImplementedError):
    """A feature this installation does not provide."""

    exit_code = EXIT_USAGE


__all__ = ["TetherError", "UsageError", "RunError", "DivergedError", "NotAvailableError"]
