"""A numba cache locator for the model code bundled inside TetherPlant.fmu.

fmpy extracts an FMU into a new temporary folder on every load, so numba's default
``__pycache__`` next to the source never hits and every process pays the JIT compile
(seconds). The FMU's bundled package has a unique, content-hashed name
(``tether_fmu_<hash>``), so its compiled functions can live in the user cache directory
under that name: :class:`BundleCacheLocator` does exactly that for files inside the
bundled package and declines everything else (numba then tries its usual locators).

numba also stamps every index file with a hash of the source file's content, so a stale
entry can never be loaded. If the cache directory is not writable, numba falls back to
its own locators (and, failing those, compiles without caching): never an error.
"""
from __future__ import annotations

import os
from pathlib import Path


def cache_root() -> Path:
    """The project's user cache directory: ``$TETHER_SIM_CACHE``, else
    ``$XDG_CACHE_HOME/tether-sim``, else ``~/.cache/tether-sim``."""
    env = os.environ.get("TETHER_SIM_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "tether-sim"


def install(package_dir: str, package_name: str) -> bool:
    """Register a locator that caches the functions of ``package_dir`` (the extracted,
    bundled package ``package_name``) under ``cache_root()/numba/<package_name>``.

    Must run before the package's ``@njit(cache=True)`` modules are imported (numba picks
    the locator when the decorator runs). Returns False (and changes nothing) when numba's
    internals are not as expected.
    """
    try:
        from numba.core import caching
    except Exception:  # pragma: no cover - numba missing or reorganised
        return False
    impl = getattr(caching, "_CacheImpl", None) or getattr(caching, "CacheImpl", None)
    base = getattr(caching, "_SourceFileBackedLocatorMixin", None)
    abstract = getattr(caching, "_CacheLocator", None)
    if impl is None or base is None or abstract is None or not hasattr(impl, "_locator_classes"):
        return False
    pkg_dir = os.path.realpath(package_dir)
    target = str(cache_root() / "numba" / package_name)

    class BundleCacheLocator(base, abstract):
        """Caches functions of one bundled package in the user cache directory."""

        def __init__(self, py_func, py_file):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            self._cache_path = target

        def get_cache_path(self):
            return self._cache_path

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
