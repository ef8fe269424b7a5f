"""Baselines of the benchmarks that are no longer part of the package, loaded from a pinned git
revision of this repository (nothing frozen ships in the installed ``fmu_tether``).

:func:`legacy_kernel` is ``fmu_tether/kernel_legacy.py`` as of :data:`LEGACY_KERNEL_REV`: the kernel
before the slack-event location (``rk4_advance_legacy``), written once to
``<cache>/baselines/<rev>/`` (``<cache>`` = :func:`fmu_tether.numba_cache.cache_root`, a private
folder; numba caches its compiled code next to it) with its relative imports pointed at the
installed ``fmu_tether`` (it uses the kernel's own helpers: ``_rigid_body`` and the like) and
imported as a module. Needs ``git`` and this repository's history; otherwise
:class:`BaselineUnavailable` says so in one line.
"""
from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: the last revision of main with fmu_tether/kernel_legacy.py in the package
LEGACY_KERNEL_REV = "951796d212155afe85f4af1b08aee370bf8b484b"


class BaselineUnavailable(RuntimeError):
    """The pinned baseline cannot be loaded (no git, not a clone, revision missing)."""


def git_source(rev: str, path: str) -> str:
    """The text of ``path`` at the revision ``rev`` of this repository (``git show``)."""
    git = shutil.which("git")
    if git is None:
        raise BaselineUnavailable(f"the baseline {path}@{rev[:7]} needs git, which is not installed")
    r = subprocess.run([git, "-C", str(ROOT), "show", f"{rev}:{path}"], capture_output=True, text=True)
    if r.returncode != 0:
        raise BaselineUnavailable(f"the baseline {path}@{rev[:7]} is not in this repository's history "
                                  f"(a clone with its history is needed): {r.stderr.strip().splitlines()[-1:]}")
    return r.stdout


def legacy_kernel():
    """The module ``kernel_legacy`` of :data:`LEGACY_KERNEL_REV` (see the module doc)."""
    from fmu_tether.numba_cache import cache_root, private_dir

    rev = LEGACY_KERNEL_REV
    name = f"kernel_legacy_{rev[:12]}"
    if name in sys.modules:
        return sys.modules[name]
    src = git_source(rev, "fmu_tether/kernel_legacy.py")
    src = re.sub(r"^from \. import ", "from fmu_tether import ", src, flags=re.MULTILINE)
    src = re.sub(r"^from \.(\w+) import ", r"from fmu_tether.\1 import ", src, flags=re.MULTILINE)
    # the layout is plain data now: the kernels' compiled copy of it is dynamics.L
    src = re.sub(r"^from fmu_tether import layout as L$", "from fmu_tether.dynamics import L", src, flags=re.MULTILINE)
    folder = private_dir(cache_root() / "baselines" / rev[:12], "benchmark baselines")
    if folder is None:
        raise BaselineUnavailable(f"the cache folder {cache_root()} is not private: not writing the baseline there")
    path = folder / f"{name}.py"
    if not path.is_file() or path.read_text() != src:  # written once: numba's cache stamp stays valid
        tmp = path.with_suffix(".tmp")
        tmp.write_text(src)
        tmp.replace(path)
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    try:
        spec.loader.exec_module(mod)
    except ImportError as e:  # the kernel's helpers changed since the pinned revision
        del sys.modules[name]
        raise BaselineUnavailable(f"the baseline kernel of {rev[:7]} no longer fits fmu_tether.dynamics: {e}") from e
    return mod


def legacy_kernel_or_exit():
    """:func:`legacy_kernel` for a benchmark script: one line on stderr and exit 2 if unavailable."""
    try:
        return legacy_kernel()
    except BaselineUnavailable as e:
        print(f"{Path(sys.argv[0]).name}: {e}", file=sys.stderr)
        raise SystemExit(2) from None
