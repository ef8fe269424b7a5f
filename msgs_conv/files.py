"""Output files written safely: staged beside their final path, moved into place only when
complete, never through a symbolic link, never over anything but a regular file.

Used by the recording writer (:mod:`msgs_conv.writer`), the figures and the animation
(:mod:`analysis`). Errors are :class:`UnsafeOutputError` (an ``OSError`` subclass would be
caught as a disk error; this is a ``ValueError``) with one line naming the path.
"""
from __future__ import annotations

import contextlib
import os
import stat
import tempfile

#: the longest file name the usual file systems take (ext4, xfs, tmpfs, btrfs: 255 bytes)
NAME_MAX = 255
#: bytes a staged recording's name adds to the final one (``.partial``; the other staged
#: files have short names of their own)
STAGE_EXTRA = len(".partial")


class UnsafeOutputError(ValueError):
    """An output path that must not be written (not a regular file, a link, a name too long)."""


def target_problem(path, stage_extra: int = STAGE_EXTRA) -> str | None:
    """Why ``path`` must not be (over)written, or None: it is a symbolic link (dangling or not),
    a folder, a device, a FIFO or a socket, or its name (plus the staging suffix) is too long.
    Raises nothing; a path whose folder cannot be searched is reported as such."""
    p = os.fspath(path)
    name = os.path.basename(p.rstrip("/")) or p
    if len(os.fsencode(name)) + stage_extra > NAME_MAX:
        return (f"the file name {name[:40]}... is {len(os.fsencode(name))} bytes long; at most "
                f"{NAME_MAX - stage_extra} (the file system takes {NAME_MAX}"
                + (f", staging adds {stage_extra})" if stage_extra else ")"))
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        return None
    except NotADirectoryError:
        return None  # the folder check reports it
    except OSError as e:
        return f"cannot look at {p}: {e.strerror}"
    if stat.S_ISLNK(st.st_mode):
        return f"{p} is a symbolic link; give the path of a regular file (links are never written through)"
    if stat.S_ISDIR(st.st_mode):
        return f"{p} is a folder; give a file name"
    if not stat.S_ISREG(st.st_mode):
        kind = ("a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
                else "a FIFO" if stat.S_ISFIFO(st.st_mode) else "a socket" if stat.S_ISSOCK(st.st_mode)
                else "not a regular file")
        return f"{p} is {kind}, not a regular file; refused (even with --overwrite)"
    return None


def lexists(path) -> bool:
    """True if anything is at ``path`` (a dangling link too); False if not or if it cannot be
    looked at (the caller's checks report that)."""
    try:
        os.lstat(path)
        return True
    except OSError:
        return False


def check_target(path, overwrite: bool) -> None:
    """UnsafeOutputError unless ``path`` may be written: nothing there, or a regular file and
    ``overwrite``."""
    why = target_problem(path)
    if why:
        raise UnsafeOutputError(why)
    if not overwrite and lexists(path):
        raise UnsafeOutputError(f"{os.fspath(path)} exists; choose another output or pass --overwrite")


def publish(staged, path, overwrite: bool) -> None:
    """Move the complete file ``staged`` to ``path`` (same folder: atomic). With ``overwrite``
    an existing regular file is replaced; a link, folder, device... never is; without it
    nothing existing is (``os.link`` fails if the path appeared meanwhile). OSError or
    UnsafeOutputError; ``staged`` is then left as it is."""
    staged, path = os.fspath(staged), os.fspath(path)
    why = target_problem(path)
    if why:
        raise UnsafeOutputError(why)
    if overwrite:
        os.replace(staged, path)
    else:
        os.link(staged, path)
        os.unlink(staged)


@contextlib.contextmanager
def staged_output(path, overwrite: bool = False, suffix: str = ""):
    """``with staged_output(p, overwrite) as tmp: write(tmp)``: the body writes the new file
    ``tmp`` (a fresh name in ``p``'s folder, ending in ``suffix`` so that writers that go by the
    extension pick the right format); on success it is moved to ``p`` (:func:`publish`), on any
    error it is removed and ``p`` is untouched. The checks run before the body too, so a bad
    target is refused before any work."""
    path = os.fspath(path)
    check_target(path, overwrite)
    folder = os.path.dirname(path) or "."
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path)[:40] + ".", suffix=".tmp" + suffix,
                               dir=folder)
    os.close(fd)
    try:
        yield tmp
        if overwrite or not lexists(path):
            publish(tmp, path, overwrite)
        else:
            raise UnsafeOutputError(f"{path} appeared while it was being written; the new file was not kept")
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


__all__ = ["UnsafeOutputError", "target_problem", "check_target", "publish", "staged_output", "lexists",
           "NAME_MAX"]
