"""The exit codes of the project's processes: ``tether``, ``tether-bridge``, ``tether-controller``
(table of the cases and their messages: docs/ros.md, "Errors: messages and exit codes").
Every non-zero exit comes with one line on stderr."""

EXIT_OK = 0
#: a run or a place failed: timeout, FMU or parameter error, missing/invalid FMU, a full disk
EXIT_ERROR = 1
#: bad input refused before any run: arguments, parameter values, output places
EXIT_USAGE = 2
#: the plant diverged (a refused step or a non-finite command)
EXIT_DIVERGED = 3
#: ``tether optimise --target``: the aim missed its target (by more than the tolerance)
EXIT_MISSED = 3
EXIT_SIGINT = 130  # interrupted (Ctrl-C)
EXIT_SIGTERM = 143  # terminated

#: a finished run's status -> its exit code
STATUS_CODES = {"ok": EXIT_OK, "diverged": EXIT_DIVERGED, "error": EXIT_ERROR}
