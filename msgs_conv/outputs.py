"""Output places checked before any work starts: every command (and :mod:`tether_sim`) calls these on its recordings,
``-o`` folders and ``--plots`` folders first, so a long run never dies at its end for want of a
writable place. Each raises :class:`OutputError` with one line naming the place and the cause.

The check is a real one: the folder is created if missing (``-o``/``--plots`` folders) and a
probe file is created and removed in it, so a read-only mount, a path under a regular file or a
folder the user cannot write are all refused, whatever the permission bits say (root)."""
from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path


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


def check_output_dir(path, what: str = "output folder") -> Path:
    """A folder to write into: created if missing, refused unless writable."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputError(f"{what} {p} exists and is not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"cannot create {what} {p}: {_why(e)}") from None
    _probe(p, f"{what} {p}")
    return p


def check_output_file(path, overwrite: bool = False, what: str = "output") -> Path:
    """A file to write: not a folder, not existing unless ``overwrite``, its folder writable."""
    p = Path(path)
    if p.is_dir():
        raise OutputError(f"{what} {p} is a folder; give a file name")
    if p.exists() and not overwrite:
        raise OutputError(f"{p} exists; choose another -o/--output or pass --overwrite")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"the folder of {what} {p} does not exist" if not parent.exists()
                          else f"{parent} (the folder of {what} {p}) is not a folder")
    _probe(parent, f"{what} {p}")
    partial = Path(str(p) + ".partial")  # msgs_conv.writer.partial_path: a run writing p holds its lock
    if partial.exists():
        try:
            fd = os.open(partial, os.O_RDONLY)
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
