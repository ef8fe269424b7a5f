"""The ``tether`` command in the tests, two ways.

:func:`tether_process` runs it in a fresh interpreter (``python -m tether_cli.main``), as a user's shell
does: exit code, stdout and stderr of a real process. :func:`tether_here` runs the same
:func:`tether_cli.main.main` in this process, with stdout and stderr captured and argparse's
``SystemExit`` turned into the exit code: the same code path without the ~0.4 CPU-s of an
interpreter start with its imports. The suite uses it for the many cases a command refuses
before any work (bad options, unsafe output places, hostile files); each such test file keeps
real-process cases too, so the console path itself stays checked. (Test files import
``tether_process as tether``; ``tests/conftest.py`` follows the alias to mark their tests ``proc``.)
"""
from __future__ import annotations

import contextlib
import io
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def tether_process(*argv, timeout: float = 300, prefix=(), **kw) -> subprocess.CompletedProcess:
    """``tether ARGV`` in a fresh interpreter (``prefix``: a wrapper such as setpriv)."""
    return subprocess.run([*prefix, sys.executable, "-m", "tether_cli.main", *map(str, argv)],
                          capture_output=True, text=True, timeout=timeout, **kw)


def tether_here(*argv, cwd=None, timeout: float | None = None) -> subprocess.CompletedProcess:
    """``tether ARGV`` in this process: a CompletedProcess like :func:`tether_process`'s (``timeout`` is
    accepted for the same call shape and not enforced)."""
    from tether_cli.main import main

    args = [str(a) for a in argv]
    out, err = io.StringIO(), io.StringIO()
    with contextlib.ExitStack() as stack:
        if cwd is not None:
            stack.enter_context(contextlib.chdir(cwd))
        stack.enter_context(contextlib.redirect_stdout(out))
        stack.enter_context(contextlib.redirect_stderr(err))
        try:
            rc = main(args)
        except SystemExit as e:  # argparse's errors and --help; what the interpreter does with it
            if e.code is None or isinstance(e.code, int):
                rc = e.code or 0
            else:
                print(e.code, file=sys.stderr)
                rc = 1
    return subprocess.CompletedProcess(["tether", *args], rc, out.getvalue(), err.getvalue())


def one_line(r: subprocess.CompletedProcess) -> str:
    """The stderr of a refusal, asserted to be one line and no traceback."""
    err = r.stderr.strip()
    assert "Traceback" not in err, err
    assert len(err.splitlines()) == 1, err
    return err
