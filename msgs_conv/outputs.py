"""Output places checked before any work starts: every command (and :mod:`tether_sim`) calls these on its recordings,
``-o`` folders and ``--plots`` folders first, so a long run never dies at its end for want of a
writable place. Each raises :class:`OutputError` with one line naming the place and the cause.

The check is a real one: the folder is created if missing (``-o``/``--plots`` folders) and a
probe file is created and removed in it, so a read-only mount, a path under a regular file or a
folder the user cannot write are all refused, whatever the permission bits say (root)."""
from __future__ import annotations

import errno
import fcntl
import os
import stat
import tempfile
from pathlib import Path

from .files import lexists, target_problem


class OutputError(ValueError):
    """An output place that cannot be written (one line, naming it)."""


def _why(e: OSError) -> str:
    return e.strerror or type(e).__name__


def _probe(folder: Path, place: str) -> None:
    try:
        fd, name = tempfile.mkstemp(prefix=".tether_probe_", dir=folder)
        os.close(fd)
        os.unlink(name)
    except OSError as e:
        raise OutputError(f"cannot write {place}: {_why(e)}") from None


def _kind(p: Path) -> str | None:
    """"dir", "file", "other" or None (nothing there); OutputError if it cannot be looked at
    (a folder on the way the user may not search: ``Path.exists`` would raise)."""
    try:
        st = os.stat(p)
    except FileNotFoundError:
        return None
    except NotADirectoryError:
        raise OutputError(f"{p}: a part of the path is not a folder") from None
    except OSError as e:
        if e.errno == errno.ENAMETOOLONG:
            raise OutputError(f"{p}: file name too long") from None
        if e.errno == errno.ELOOP:
            return "other"
        raise OutputError(f"cannot look at {p}: {_why(e)}") from None
    return "dir" if stat.S_ISDIR(st.st_mode) else "file" if stat.S_ISREG(st.st_mode) else "other"


def check_output_dir(path, what: str = "output folder") -> Path:
    """A folder to write into: created if missing, refused unless writable."""
    p = Path(path)
    kind = _kind(p)
    if kind not in (None, "dir"):
        raise OutputError(f"{what} {p} exists and is not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"cannot create {what} {p}: {_why(e)}") from None
    _probe(p, f"{what} {p}")
    return p


def check_output_file(path, overwrite: bool = False, what: str = "output") -> Path:
    """A file to write: not a folder, a link (dangling or not), a device, a FIFO; not existing
    unless ``overwrite``; a name short enough to be staged; its folder writable."""
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    pk = _kind(parent)
    if pk != "dir":
        raise OutputError(f"the folder of {what} {p} does not exist" if pk is None
                          else f"{parent} (the folder of {what} {p}) is not a folder")
    if _kind(p) == "dir":
        raise OutputError(f"{what} {p} is a folder; give a file name")
    why = target_problem(p)
    if why:
        raise OutputError(f"{what}: {why}")
    if lexists(p) and not overwrite:
        raise OutputError(f"{p} exists; choose another -o/--output or pass --overwrite")
    _probe(parent, f"{what} {p}")
    partial = Path(str(p) + ".partial")  # msgs_conv.writer.partial_path: a run writing p holds its lock
    if lexists(partial):
        why = target_problem(partial, 0)
        if why:
            raise OutputError(f"{what}: {why}")
        try:
            fd = os.open(partial, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
        except OSError:
            return p
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            raise OutputError(f"{p} is being written by another run: choose another -o/--output") from None
        finally:
            os.close(fd)
        if not overwrite:
            raise OutputError(f"{partial} holds the partial recording of a run that died: "
                              "move it away or pass --overwrite")
    return p
