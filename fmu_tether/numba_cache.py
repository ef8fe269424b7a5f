"""The project's caches: a numba cache locator for the model code bundled inside
TetherPlant.fmu, and the checks that keep the cache folders private and their entries ours.

fmpy extracts an FMU into a new temporary folder on every load, so numba's default
``__pycache__`` next to the source never hits and every process pays the JIT compile
(seconds). The FMU's bundled package has a unique, content-hashed name
(``tether_fmu_<hash>``), so its compiled functions can live in the user cache directory
under that name: :class:`BundleCacheLocator` does exactly that for files inside the
bundled package and declines everything else (numba then tries its usual locators).

Freshness. The locator stamps every index with the package name (the hash of every bundled
source, see :mod:`fmu_tether.build`) and our own SHA-256 of the function's source file, not
with numba's stamp (file mtime and size before numba 0.68: an extracted file has a new mtime
in every process, so the cache never hit). The same in every numba version >= 0.59.

Safety. numba's cache entries are pickles: loading one runs whatever it says. So

* the cache folders (``cache_root()`` and everything below it that we use) must be owned by
  the user and not writable by group or others (:func:`private_dir`); otherwise the cache is
  not used (one warning line on stderr; numba then compiles, the FMU is built into a private
  temporary folder);
* every entry carries an HMAC-SHA256 (key: ``cache_root()/key``, 32 random bytes, mode
  0600, created on first use) of its file name and content, checked *before* anything is
  unpickled. An entry that fails the check (corrupt, truncated, planted, or written by a
  tether-sim without this check) is deleted and the function recompiled (one warning line).
"""
from __future__ import annotations

import contextlib
import hashlib
import hmac
import io
import os
import pickle
import stat
import sys
import time
from pathlib import Path

#: start of a signed numba cache file: magic, then the 32-byte HMAC, then numba's payload
SIGNED_MAGIC = b"TSNB1\0"
_MAC_LEN = 32
_WARNED: set = set()


def cache_root() -> Path:
    """The project's user cache directory: ``$TETHER_SIM_CACHE``, else
    ``$XDG_CACHE_HOME/tether-sim``, else ``~/.cache/tether-sim``."""
    env = os.environ.get("TETHER_SIM_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "tether-sim"


def warn_once(key: str, text: str) -> None:
    """One line on stderr, once per process and key."""
    if key in _WARNED:
        return
    _WARNED.add(key)
    try:
        sys.stderr.write(f"tether-sim: {text}\n")
        sys.stderr.flush()
    except Exception:  # noqa: BLE001 - a closed stderr must not stop a run
        pass


def unsafe_reason(path) -> str | None:
    """Why the existing folder or file ``path`` may not hold cache entries (others could
    plant code in it), or None if it is owned by the user and not group/world-writable."""
    st = os.stat(path)
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        return f"owned by uid {st.st_uid}, not by this user (uid {os.getuid()})"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f"writable by others (mode {stat.S_IMODE(st.st_mode):04o})"
    return None


def private_dir(path, what: str = "cache") -> Path | None:
    """Create ``path`` (a folder at or below :func:`cache_root`) with mode 0700 where missing
    and check it and every folder between it and the cache root (:func:`unsafe_reason`).
    Returns the path, or None after one warning line naming the folder and the reason."""
    root = cache_root()
    path = Path(path)
    try:
        rel = path.relative_to(root)
    except ValueError:
        rel = None
    if rel is None:
        chain = [path]
    else:
        chain = [root] + [root.joinpath(*rel.parts[:i + 1]) for i in range(len(rel.parts))]
    try:
        if not root.parent.exists():
            root.parent.mkdir(parents=True, exist_ok=True)
        for d in chain:
            try:
                d.mkdir(mode=0o700)
            except FileExistsError:
                pass
            reason = unsafe_reason(d)
            if reason is not None:
                warn_once(f"unsafe:{d}", f"cache folder {d} is {reason}: not using it for the {what} "
                          f"(chmod go-w it, or set TETHER_SIM_CACHE to a private folder)")
                return None
    except OSError as exc:
        warn_once(f"oserror:{path}", f"cache folder {path} is not usable ({exc}): not using it for the {what}")
        return None
    return path


def cache_key() -> bytes | None:
    """The user's secret for the cache entries' HMACs (``cache_root()/key``, created on first
    use), or None when the cache root or the key file is not private."""
    root = private_dir(cache_root(), "caches")
    if root is None:
        return None
    path = root / "key"
    for _ in range(50):
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        except FileExistsError:
            reason = unsafe_reason(path)
            if reason is not None:
                warn_once(f"unsafe:{path}", f"cache key {path} is {reason}: not using the caches")
                return None
            key = path.read_bytes()
            if len(key) == 32:
                return key
            if len(key) > 32 or time.time() - os.stat(path).st_mtime > 5.0:  # damaged: replace it
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(path)
            else:
                time.sleep(0.01)  # another process is writing it
            continue
        with os.fdopen(fd, "wb") as f:
            f.write(os.urandom(32))
    warn_once(f"nokey:{path}", f"cannot create the cache key {path}: not using the caches")
    return None


def mac(key: bytes, name: str, data: bytes) -> bytes:
    """HMAC-SHA256 of a cache entry: its file name and content."""
    return hmac.new(key, os.path.basename(name).encode() + b"\0" + data, hashlib.sha256).digest()


def verified(key: bytes, name: str, data: bytes, tag: bytes) -> bool:
    return hmac.compare_digest(mac(key, name, data), tag)


def install(package_dir: str, package_name: str) -> bool:
    """Register a locator that caches the functions of ``package_dir`` (the extracted,
    bundled package ``package_name``) under ``cache_root()/numba/<package_name>``, with
    signed entries (see the module doc).

    Must run before the package's ``@njit(cache=True)`` modules are imported (numba picks
    the locator when the decorator runs). Returns False (and changes nothing) when numba's
    internals are not as expected or the cache folder is not private (then numba compiles
    into its own default places: the fresh extraction folder).
    """
    try:
        from numba.core import caching
    except Exception:  # pragma: no cover - numba missing or reorganised
        return False
    impl = getattr(caching, "_CacheImpl", None) or getattr(caching, "CacheImpl", None)
    base = getattr(caching, "_SourceFileBackedLocatorMixin", None)
    abstract = getattr(caching, "_CacheLocator", None)
    files = getattr(caching, "IndexDataCacheFile", None)
    if (impl is None or base is None or abstract is None or files is None
            or not hasattr(impl, "_locator_classes")):
        return False
    pkg_dir = os.path.realpath(package_dir)
    key = cache_key()
    target = private_dir(cache_root() / "numba" / package_name, "compiled model code (numba)") if key else None
    if target is None:
        return False
    target = os.path.realpath(target)
    if not _install_signed_files(caching, files, target, key):
        return False

    class BundleCacheLocator(base, abstract):
        """Caches functions of one bundled package in the user cache directory."""

        def __init__(self, py_func, py_file):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            self._cache_path = target

        def get_cache_path(self):
            return self._cache_path

        def get_source_stamp(self):
            with open(self._py_file, "rb") as f:
                digest = hashlib.sha256(f.read()).hexdigest()
            return ("tether-sim bundle", package_name, os.path.basename(self._py_file), digest)

        @classmethod
        def from_function(cls, py_func, py_file):
            try:
                inside = os.path.commonpath([os.path.realpath(py_file), pkg_dir]) == pkg_dir
            except ValueError:
                inside = False
            if not inside:
                return None
            return super().from_function(py_func, py_file)  # None if not writable

    BundleCacheLocator.__qualname__ = BundleCacheLocator.__name__ = f"BundleCacheLocator_{package_name}"
    classes = impl._locator_classes
    if not any(getattr(c, "__name__", "") == BundleCacheLocator.__name__ for c in classes):
        classes.insert(0, BundleCacheLocator)
    return True


def _install_signed_files(caching, files, target: str, key: bytes) -> bool:
    """Make numba's ``IndexDataCacheFile`` sign what it writes to ``target`` and check the
    signature before it unpickles anything from there (other folders: unchanged behaviour).
    Several bundles in one process share one subclass (registry: ``_tether_sim_keys``)."""
    keys = getattr(files, "_tether_sim_keys", None)
    if keys is not None:
        keys[target] = key
        return True
    if not all(hasattr(files, a) for a in ("_load_index", "_load_data", "_open_for_write", "_data_path")):
        return False

    class SignedIndexDataCacheFile(files):
        """numba's index/data cache files; in tether-sim's folders signed and checked."""

        _tether_sim_keys = {target: key}

        def __init__(self, cache_path, filename_base, source_stamp):
            super().__init__(cache_path, filename_base, source_stamp)
            self._ts_key = self._tether_sim_keys.get(os.path.realpath(cache_path))

        def _ts_read(self, path):
            """Payload of the signed file ``path``; None if missing; discarded if bad."""
            try:
                with open(path, "rb") as f:
                    raw = f.read()
            except FileNotFoundError:
                return None
            head = len(SIGNED_MAGIC) + _MAC_LEN
            if raw[:len(SIGNED_MAGIC)] == SIGNED_MAGIC and len(raw) >= head:
                payload = raw[head:]
                if verified(self._ts_key, path, payload, raw[len(SIGNED_MAGIC):head]):
                    return payload
            self._ts_discard(path, "corrupt or not written by this user's tether-sim")
            return None

        def _ts_discard(self, path, why):
            warn_once("discard", f"numba cache entry {path} is {why}: deleted, recompiling"
                      " (and so any other such entry)")
            with contextlib.suppress(OSError):
                os.unlink(path)

        def _load_index(self):
            if self._ts_key is None:
                return super()._load_index()
            payload = self._ts_read(self._index_path)
            if payload is None:
                return {}
            try:
                f = io.BytesIO(payload)
                version = pickle.load(f)  # signed by us: written by this user's numba
                if version != self._version:
                    return {}
                stamp, overloads = pickle.loads(f.read())
            except Exception:  # noqa: BLE001 - signed but unreadable (e.g. other Python)
                self._ts_discard(self._index_path, "unreadable")
                return {}
            return overloads if stamp == self._source_stamp else {}

        def _load_data(self, name):
            if self._ts_key is None:
                return super()._load_data(name)
            path = self._data_path(name)
            payload = self._ts_read(path)
            if payload is None:
                raise FileNotFoundError(path)  # load() -> None: numba compiles and saves anew
            try:
                return pickle.loads(payload)
            except Exception:  # noqa: BLE001
                self._ts_discard(path, "unreadable")
                raise FileNotFoundError(path) from None

        @contextlib.contextmanager
        def _open_for_write(self, filepath):
            if self._ts_key is None:
                with super()._open_for_write(filepath) as f:
                    yield f
                return
            buf = io.BytesIO()
            yield buf
            payload = buf.getvalue()
            with super()._open_for_write(filepath) as f:  # temporary name, then rename
                f.write(SIGNED_MAGIC + mac(self._ts_key, filepath, payload) + payload)

    caching.IndexDataCacheFile = SignedIndexDataCacheFile
    return True
