"""The caches: the FMU's numba kernels load from the cache in a fresh
process; corrupt, planted or foreign entries are deleted and recompiled, never unpickled; a
cache folder that others can write is not used; a damaged or foreign cached FMU is rebuilt.

Every numba case runs real numba in a fresh process (the locator is picked when a module's
``@njit(cache=True)`` decorators run): the FMU's own kernels through PlantFMU where the case is
about the FMU, else a two-function package that registers the same locator.
"""
from __future__ import annotations

import json
import os
import pickle
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest

from fmu_tether import build
from fmu_tether.numba_cache import SIGNED_MAGIC, cache_root

ROOT = Path(__file__).resolve().parents[1]
N = 20

# Loads the FMU through PlantFMU, takes one step, reads every output; prints, per numba
# dispatcher of the bundled package that was used: [cache hits, cache misses, cache path].
PROBE = textwrap.dedent("""
    import json, sys
    from fmu_tether.host import PlantFMU, ensure_fmu
    overrides = json.loads(sys.argv[2]) if len(sys.argv) > 2 else None
    with PlantFMU(ensure_fmu(int(sys.argv[1])), "stationkeeping" if overrides else "backswing", overrides) as p:
        assert p.step(1.0, 0.01)
        p.outputs()
    stats = {}
    for name, m in list(sys.modules.items()):
        if name.startswith("tether_fmu_") and name.count(".") == 1:
            for fn, f in list(vars(m).items()):
                if hasattr(f, "stats") and getattr(f, "signatures", None):
                    s = f.stats
                    stats[name.split(".")[1] + "." + fn] = [sum(s.cache_hits.values()),
                                                           sum(s.cache_misses.values()), s.cache_path]
    print(json.dumps(stats))
""")


def _env(cache: Path) -> dict:
    env = dict(os.environ, TETHER_SIM_CACHE=str(cache))
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    return env


def probe(cache: Path, overrides: dict | None = None):
    extra = [json.dumps(overrides)] if overrides else []
    res = subprocess.run([sys.executable, "-c", PROBE, str(N), *extra], env=_env(cache), capture_output=True,
                         text=True, timeout=600, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads(res.stdout.strip().splitlines()[-1]), res.stderr


def snapshot(folder: Path) -> dict:
    return {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in sorted(folder.iterdir())}


@pytest.fixture(scope="module")
def warm_cache(tmp_path_factory):
    """A private copy of a warm cache (key, numba entries of this bundle, the FMU): the
    user's cache is warmed first by ``python -m fmu_tether.warm --fmu``, as the test script does
    (cheap when it already ran)."""
    res = subprocess.run([sys.executable, "-m", "fmu_tether.warm", "--fmu", "--n", str(N)], env=_env(cache_root()),
                         capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert res.returncode == 0 and "FMU kernels ready" in res.stdout, res.stderr[-3000:]
    pkg = build.package_name()
    src = cache_root()
    dst = tmp_path_factory.mktemp("cache") / "tether-sim"
    dst.mkdir(mode=0o700)
    shutil.copy2(src / "key", dst / "key")
    shutil.copytree(src / "numba" / pkg, dst / "numba" / pkg)
    shutil.copytree(build.cached_fmu_path(N).parent, dst / "fmu" / build.cached_fmu_path(N).parent.name)
    return dst, dst / "numba" / pkg


def fresh_copy(warm_cache, tmp_path):
    src, numba_dir = warm_cache
    dst = tmp_path / "tether-sim"
    shutil.copytree(src, dst)
    return dst, dst / numba_dir.relative_to(src)


def test_fresh_process_loads_the_kernels_from_the_cache(warm_cache, tmp_path):
    cache, numba_dir = fresh_copy(warm_cache, tmp_path)
    before = snapshot(numba_dir)
    stats, err = probe(cache)
    hits = {k: v[0] for k, v in stats.items()}
    misses = {k: v[1] for k, v in stats.items() if v[1]}
    assert hits["dynamics.advance_step"] >= 1 and hits["dynamics.compute_outputs_work"] >= 1, stats
    assert not misses, misses  # nothing compiled
    assert {v[2] for v in stats.values()} == {str(numba_dir)}
    assert snapshot(numba_dir) == before  # nothing rewritten
    assert err == ""


def test_the_warm_up_covers_the_environment_variant(warm_cache, tmp_path):
    """J2 + drag compile a second variant of the kernels (fmu_tether.warm): loaded, not compiled."""
    cache, numba_dir = fresh_copy(warm_cache, tmp_path)
    stats, err = probe(cache, {"gravity": "j2", "atmosphere": "exponential", "CdA_S": 1.0})
    misses = {k: v[1] for k, v in stats.items() if v[1]}
    assert stats["dynamics.advance_step"][0] >= 1 and not misses and err == "", (misses, err)


def test_corrupt_entries_are_rebuilt_not_fatal(warm_cache, tmp_path):
    # the two small kernels the host loads directly (the step choice), so that the rebuild
    # compiles seconds less than the stepping kernel would; the locator is the same for all
    cache, numba_dir = fresh_copy(warm_cache, tmp_path)
    data = sorted(numba_dir.glob("dynamics._auto_max_step-*.nbc"))
    index = sorted(numba_dir.glob("dynamics._highest_rate-*.nbi"))
    assert len(data) in (1, 2) and len(index) == 1  # one data file per variant (vacuum, environment)
    for f in data:
        blob = f.read_bytes()
        f.write_bytes(blob[:len(blob) // 2])  # truncated data files
    raw = bytearray(index[0].read_bytes())
    raw[-20] ^= 0xFF  # one flipped byte in an index
    index[0].write_bytes(bytes(raw))
    stats, err = probe(cache)
    assert stats["dynamics._auto_max_step"][1] == 1 and stats["dynamics._highest_rate"][1] >= 1, stats
    assert stats["dynamics.advance_step"][1] == 0, stats  # the intact entries still load
    assert len(err.strip().splitlines()) == 1 and "numba cache entry" in err and "recompiling" in err, err
    # rebuilt and signed again: the next fresh process compiles nothing
    stats, err = probe(cache)
    assert not {k: v for k, v in stats.items() if v[1]} and err == "", (stats, err)


# A package with two cached functions that registers the bundle's locator for itself.
PKG_INIT = """
from fmu_tether import numba_cache as _nc
INSTALLED = _nc.install(__path__[0], __name__)
"""
PKG_MOD = """
import numba as nb

@nb.njit(cache=True)
def twice(x):
    return 2.0 * x


@nb.njit(cache=True)
def thrice(x):
    return 3.0 * x
"""
PKG_RUN = """
import json, sys
import {pkg} as p
from {pkg}.kern import thrice, twice
assert twice(1.5) == 3.0 and thrice(1.5) == 4.5
st = [twice.stats, thrice.stats]
print(json.dumps([p.INSTALLED, sum(sum(s.cache_hits.values()) for s in st),
                  sum(sum(s.cache_misses.values()) for s in st), st[0].cache_path]))
"""


@pytest.fixture()
def mini(tmp_path):
    """(run, cache folder of the package): run() executes PKG_RUN in a fresh process."""
    pkg = f"tsmini_{os.getpid()}_{tmp_path.name[-12:].replace('-', '_')}"
    src = tmp_path / "src" / pkg
    src.mkdir(parents=True)
    (src / "__init__.py").write_text(PKG_INIT)
    (src / "kern.py").write_text(PKG_MOD)
    cache = tmp_path / "cache"
    env = _env(cache)
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path / "src"), env["PYTHONPATH"]])

    def run():
        res = subprocess.run([sys.executable, "-c", PKG_RUN.format(pkg=pkg)], env=env, capture_output=True,
                             text=True, timeout=300, cwd=tmp_path)
        assert res.returncode == 0, res.stderr[-3000:]
        return json.loads(res.stdout.strip().splitlines()[-1]), res.stderr

    return run, cache / "numba" / pkg


def _plant(path: Path, marker: Path, signed_format: bool) -> None:
    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))  # unpickling creates the marker file

    blob = pickle.dumps(Payload())
    path.write_bytes(SIGNED_MAGIC + b"\0" * 32 + blob if signed_format else blob)


def test_planted_entries_are_never_unpickled(mini, tmp_path):
    run, folder = mini
    (installed, hits, misses, where), _ = run()  # cold: compiled and saved
    assert installed and (hits, misses) == (0, 2) and where == str(folder)
    (_, hits, misses, _), err = run()
    assert (hits, misses) == (2, 0) and err == ""
    marker = tmp_path / "planted-code-ran"
    _plant(next(folder.glob("kern.twice-*.nbi")), marker, signed_format=False)  # numba's own format
    _plant(next(folder.glob("kern.thrice-*.nbc")), marker, signed_format=True)  # ours, wrong HMAC
    (_, hits, misses, _), err = run()
    assert not marker.exists()
    assert (hits, misses) == (0, 2) and "recompiling" in err and len(err.splitlines()) == 1, err
    (_, hits, misses, _), err = run()  # replaced by good entries
    assert (hits, misses) == (2, 0) and err == ""


def test_stamp_ignores_the_mtime_and_follows_the_content(mini, tmp_path):
    """fmpy extracts the FMU anew for every load (new files, new mtimes): the index stamp must
    not depend on the mtime (numba < 0.68 stamps mtime and size; checked with numba 0.59.1 in a
    scratch venv: the old locator never hit, this one does), but must change with the source."""
    run, folder = mini
    kern = next((tmp_path / "src").glob("*/kern.py"))
    assert run()[0][1:3] == [0, 2]
    os.utime(kern, (1.0e9, 1.0e9))  # as if extracted at another time
    assert run()[0][1:3] == [2, 0]
    kern.write_text(kern.read_text() + "\n# changed\n")  # same functions, other file content
    assert run()[0][1:3] == [0, 2]


@pytest.mark.parametrize("mode", [0o777, 0o770])
def test_cache_folder_writable_by_others_is_not_used(mini, tmp_path, mode):
    run, folder = mini
    run()
    marker = tmp_path / "planted-code-ran"
    for f in folder.glob("kern.*.nb?"):
        _plant(f, marker, signed_format=False)
    folder.chmod(mode)
    (installed, hits, misses, where), err = run()
    assert not installed and where != str(folder) and not marker.exists()
    assert (hits, misses) == (0, 2)  # compiled (into numba's own place)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and str(folder) in lines[0] and "writable by others" in lines[0], err


# ---------------------------------------------------------------------- the cached FMU
def _fmu_n(path: Path) -> int:
    from fmpy import read_model_description

    md = read_model_description(str(path), validate=False)
    return int(next(v for v in md.modelVariables if v.name == "n").start)


@pytest.fixture()
def fmu_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("TETHER_SIM_CACHE", str(tmp_path / "c"))
    return tmp_path / "c"


@pytest.mark.parametrize("damage", ["truncated", "flipped byte", "foreign"])
def test_damaged_cached_fmu_is_rebuilt(fmu_cache, damage):
    path = build.ensure_fmu(2)
    assert path.is_relative_to(fmu_cache) and _fmu_n(path) == 2
    good = path.read_bytes()
    if damage == "truncated":
        path.write_bytes(good[: len(good) // 3])
    elif damage == "flipped byte":
        bad = bytearray(good)
        bad[len(bad) // 2] ^= 0x01
        path.write_bytes(bytes(bad))
    else:  # a valid FMU, but not the one built here (e.g. planted): n = 3 under the n = 2 name
        shutil.copyfile(build.build_fmu(3, fmu_cache / "other"), path)
    assert build.ensure_fmu(2) == path
    with zipfile.ZipFile(path) as z:
        assert z.testzip() is None
    assert _fmu_n(path) == 2
    mtime = path.stat().st_mtime_ns
    assert build.ensure_fmu(2) == path and path.stat().st_mtime_ns == mtime  # intact: not rebuilt


def test_fmu_cache_folder_writable_by_others_is_not_used(fmu_cache, capfd):
    path = build.ensure_fmu(2)
    path.parent.chmod(0o777)
    path.write_bytes(b"planted")
    other = build.ensure_fmu(2)
    assert other != path and not other.is_relative_to(fmu_cache) and _fmu_n(other) == 2
    assert path.read_bytes() == b"planted"  # not used, not touched
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path.parent) in err[0] and "writable by others" in err[0], err
    assert build.ensure_fmu(2) == other  # once per process
