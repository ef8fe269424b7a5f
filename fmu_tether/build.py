"""Build ``TetherPlant.fmu`` (FMI 2.0 co-simulation, pythonfmu runtime) and cache builds.

The FMU bundles a copy of the model code under a unique, content-hashed package name
``tether_fmu_<hash>`` (a module name already in ``sys.modules`` would shadow the bundled
one, and every host of this project imports ``fmu_tether``), the modules of the ``orbit``
package the model imports (as the subpackage ``tether_fmu_<hash>.orbit``: the model's
``from orbit.X import ...`` lines become ``from .orbit.X import ...`` in the bundle), an entry
module that pins the number of beads, pythonfmu's Python sources and its prebuilt binaries.

The model description is pythonfmu's, post-processed so that ``fmpy validate`` reports no
problem: ``<UnitDefinitions>`` directly after ``<CoSimulation>``, a unit on every variable,
``<DefaultExperiment>`` (backswing: 0..800 s, step 0.1 s), ``<InitialUnknowns>`` listing the
(calculated) outputs, and a GUID derived from the sources and n (same sources -> same GUID).

:func:`ensure_fmu` returns a cached build for n (``<cache>/fmu/n<n>-<hash>/TetherPlant.fmu``,
``<cache>`` from :func:`fmu_tether.numba_cache.cache_root`) and builds it if missing, damaged
or foreign (checked against its HMAC file ``TetherPlant.fmu.hmac``); the build goes to a
temporary name and is renamed into place, so concurrent callers are safe.
"""
from __future__ import annotations

import ast
import atexit
import hashlib
import io
import os
import re
import shutil
import tempfile
import threading
import uuid
import zipfile
from pathlib import Path
from xml.dom.minidom import parseString
from xml.etree.ElementTree import Element, SubElement, tostring

from . import params as P
from .numba_cache import cache_key, cache_root, mac, private_dir, verified

HERE = Path(__file__).resolve().parent
MODEL_IDENTIFIER = "TetherPlant"
#: model sources bundled into the FMU (the package's __init__ is generated)
SOURCES = ("layout.py", "params.py", "dynamics.py", "model.py", "slave.py", "numba_cache.py",
           "pythonfmu_exit.py", "environment.py")
FMU_OPTIONS = {"canGetAndSetFMUstate": True, "canSerializeFMUstate": True,
               "canHandleVariableCommunicationStepSize": True, "needsExecutionTool": True}
_GUID_NAMESPACE = uuid.UUID("5a0d8f2e-7c1b-4e2a-9d3f-1b6c0e4a7f21")

# SI base-unit exponents of every unit the FMU declares
_UNITS = {
    "m": dict(m=1), "m/s": dict(m=1, s=-1), "rad": dict(rad=1), "rad/s": dict(rad=1, s=-1),
    "N": dict(kg=1, m=1, s=-2), "N.s": dict(kg=1, m=1, s=-1), "J": dict(kg=1, m=2, s=-2),
    "J.s": dict(kg=1, m=2, s=-1), "kg": dict(kg=1), "kg/m": dict(kg=1, m=-1), "s": dict(s=1),
    "kg.m2": dict(kg=1, m=2), "m2": dict(m=2), "1": dict(),
}


def _orbit_dir() -> Path:
    import orbit
    return Path(orbit.__file__).resolve().parent


def _imports(path: Path, package: str | None) -> list[str]:
    """The modules of ``orbit`` imported by the source file ``path``: absolute ``orbit.X``
    imports (``package`` None, the model's sources) or relative ``.X`` ones (inside orbit)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import) and any(a.name.split(".")[0] == "orbit" for a in node.names):
            raise RuntimeError(f"{path.name}: write 'from orbit.X import ...' (the bundle rewrites only that form)")
        if not isinstance(node, ast.ImportFrom):
            continue
        mod = node.module or ""
        if package is None and node.level == 0 and mod.split(".")[0] == "orbit":
            names = [mod.split(".")[1]] if "." in mod else [a.name for a in node.names]
        elif package is not None and node.level == 1:
            names = [mod.split(".")[0]] if mod else [a.name for a in node.names]
        else:
            continue
        found += names
    return found


#: ast.parse in two threads at once can fail in CPython 3.11 ("SystemError: AST constructor
#: recursion depth mismatch", python/cpython#106905): concurrent builds parse one at a time
_PARSE = threading.Lock()


def orbit_sources() -> tuple[str, ...]:
    """File names of the ``orbit`` modules the bundled model imports, directly or through each
    other (sorted)."""
    with _PARSE:
        return _orbit_sources()


def _orbit_sources() -> tuple[str, ...]:
    todo = [m for name in SOURCES for m in _imports(HERE / name, None)]
    done: set[str] = set()
    while todo:
        m = todo.pop()
        if m in done:
            continue
        done.add(m)
        todo += _imports(_orbit_dir() / f"{m}.py", "orbit")
    return tuple(sorted(f"{m}.py" for m in done))


_ORBIT_IMPORT = re.compile(r"^(\s*)from orbit\b", re.MULTILINE)


def bundled_source(name: str) -> bytes:
    """A model source as the FMU holds it: its ``from orbit...`` imports made relative."""
    return _ORBIT_IMPORT.sub(r"\1from .orbit", (HERE / name).read_text()).encode()


def _pythonfmu_dir() -> Path:
    import pythonfmu
    return Path(pythonfmu.__file__).resolve().parent


def source_hash() -> str:
    """Hash of everything that goes into an FMU: bundled sources, this builder, pythonfmu."""
    h = hashlib.sha256()
    for name in (*SOURCES, "build.py"):
        h.update(name.encode() + b"\0" + (HERE / name).read_bytes() + b"\0")
    # every module of the orbit package, not only the bundled ones (orbit_sources parses the
    # sources: 0.4 s in every process that looks the FMU up): a change to another orbit module
    # only rebuilds the FMU once
    for f in sorted(_orbit_dir().glob("*.py")):
        h.update(b"orbit/" + f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    pf = _pythonfmu_dir()
    for f in sorted(pf.glob("*.py")):
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:12]


def check_n(n) -> int:
    """n as an int, or :class:`fmu_tether.params.ParameterError` naming its valid range."""
    P.validate(P.scenario_values(P.DEFAULT_SCENARIO), n)
    return int(n)


def package_name(digest: str | None = None) -> str:
    return f"tether_fmu_{digest or source_hash()}"


def fmu_guid(n: int, digest: str | None = None) -> str:
    return "{" + str(uuid.uuid5(_GUID_NAMESPACE, f"{digest or source_hash()}-n{n}")) + "}"


# ---------------------------------------------------------------------- model description
def model_description(n: int, digest: str | None = None) -> bytes:
    """The post-processed modelDescription.xml of an n-bead build."""
    from .slave import TetherPlantBase

    cls = type("TetherPlant", (TetherPlantBase,), {"N_BEADS": n})
    inst = cls(instance_name="build")
    root = inst.to_xml({k: v for k, v in FMU_OPTIONS.items()})
    root.set("guid", fmu_guid(n, digest))
    root.set("modelName", MODEL_IDENTIFIER)
    root.set("numberOfEventIndicators", "0")
    cosim = root.find("CoSimulation")
    cosim.set("modelIdentifier", MODEL_IDENTIFIER)

    # units, directly after <CoSimulation>
    used = sorted({u for u in inst.units.values() if u})  # "1": dimensionless (declared too)
    unit_defs = Element("UnitDefinitions")
    for u in used:
        ue = SubElement(unit_defs, "Unit", name=u)
        SubElement(ue, "BaseUnit", {k: str(v) for k, v in _UNITS[u].items()})
    root.insert(list(root).index(cosim) + 1, unit_defs)

    outputs = []
    for idx, sv in enumerate(root.find("ModelVariables").findall("ScalarVariable"), start=1):
        name = sv.get("name")
        unit = inst.units.get(name)
        real = sv.find("Real")
        if real is not None and unit:
            real.set("unit", unit)
        if sv.get("causality") == "output":
            outputs.append(idx)
    structure = root.find("ModelStructure")
    if structure.find("Outputs") is None:  # pragma: no cover - pythonfmu always writes it
        o = SubElement(structure, "Outputs")
        for i in outputs:
            SubElement(o, "Unknown", index=str(i))
    init = SubElement(structure, "InitialUnknowns")
    for i in outputs:
        SubElement(init, "Unknown", index=str(i))
    return parseString(tostring(root, "UTF-8")).toprettyxml(encoding="UTF-8")


# ---------------------------------------------------------------------- bundle
def _bundle_init(pkg: str, digest: str) -> str:
    return (
        f'"""tether-sim model code bundled into {MODEL_IDENTIFIER}.fmu (sources hash {digest})."""\n'
        "from . import numba_cache as _numba_cache\n\n"
        "_numba_cache.install(__path__[0], __name__)  # before any @njit(cache=True) module\n"
    )


def _entry_module(pkg: str, n: int) -> str:
    return (
        f'"""Entry module of {MODEL_IDENTIFIER}.fmu: pythonfmu loads it by name (slavemodule.txt)."""\n'
        "import ctypes as _ctypes\n\n"
        f"from {pkg}.slave import TetherPlantBase as _TetherPlantBase\n\n"
        "# pythonfmu 0.7.0 re-executes this file for every instance with the module's dict as\n"
        "# globals and then DECREFs that borrowed dict: add one reference per execution, owned\n"
        "# by nobody (a reference held in a list would be released again at interpreter exit).\n"
        "_ctypes.pythonapi.Py_IncRef(_ctypes.py_object(globals()))\n\n\n"
        f"class {MODEL_IDENTIFIER}(_TetherPlantBase):\n"
        f'    """{MODEL_IDENTIFIER} with n = {n} beads."""\n\n'
        f"    N_BEADS = {n}\n"
    )


def build_fmu(n: int = 20, out_dir: str | os.PathLike = ".", filename: str | None = None) -> Path:
    """Build ``TetherPlant.fmu`` for n beads into ``out_dir``; returns its path.

    Raises :class:`fmu_tether.params.ParameterError` for an invalid n (an integer >= 1).
    """
    n = check_n(n)
    digest = source_hash()
    pkg = package_name(digest)
    entry = f"tetherplant_{digest}_n{n}"
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    dest = out_dir / (filename or f"{MODEL_IDENTIFIER}.fmu")
    xml = model_description(n, digest)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", xml)
        bins = _pythonfmu_dir() / "resources" / "binaries"
        for lib in sorted([*bins.rglob("*.so"), *bins.rglob("*.dll"), *bins.rglob("*.dylib")]):
            rel = lib.relative_to(bins)
            z.write(lib, f"binaries/{rel.parent.as_posix()}/{MODEL_IDENTIFIER}{lib.suffix}")
        z.writestr("resources/slavemodule.txt", entry)
        z.writestr(f"resources/{entry}.py", _entry_module(pkg, n))
        z.writestr(f"resources/{pkg}/__init__.py", _bundle_init(pkg, digest))
        for name in SOURCES:
            z.writestr(f"resources/{pkg}/{name}", bundled_source(name))
        for name in ("__init__.py", *orbit_sources()):
            z.write(_orbit_dir() / name, f"resources/{pkg}/orbit/{name}")
        for f in sorted(_pythonfmu_dir().glob("*.py")):
            z.write(f, f"resources/pythonfmu/{f.name}")
    # write to a temporary name, then rename: readers never see a partial file
    fd, tmp = tempfile.mkstemp(prefix=".TetherPlant-", suffix=".fmu.part", dir=out_dir)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(buf.getvalue())
        os.replace(tmp, dest)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return dest


def cached_fmu_path(n: int = 20) -> Path:
    """Where :func:`ensure_fmu` keeps the build for n (it may not exist yet)."""
    return cache_root() / "fmu" / f"n{int(n)}-{source_hash()}" / f"{MODEL_IDENTIFIER}.fmu"


_PRIVATE_BUILDS: dict[int, Path] = {}


def _fmu_tag_ok(path: Path, key: bytes) -> bool:
    """True if ``path`` and its HMAC file ``<path>.hmac`` agree (the FMU is intact and was
    built by this user's tether-sim): the FMU is executable code, so a damaged or foreign one
    must not be loaded."""
    try:
        data = path.read_bytes()
        tag = Path(str(path) + ".hmac").read_bytes()
    except OSError:
        return False
    return verified(key, path.name, data, tag)


def _write_tag(path: Path, key: bytes) -> None:
    tag_path = Path(str(path) + ".hmac")
    fd, tmp = tempfile.mkstemp(prefix=".hmac-", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(mac(key, path.name, path.read_bytes()))
        os.replace(tmp, tag_path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def ensure_fmu(n: int = 20) -> Path:
    """A cached ``TetherPlant.fmu`` for n beads, built if missing, damaged or foreign
    (its HMAC file does not match: see :mod:`fmu_tether.numba_cache`); concurrent-safe.
    If the cache folder is not private (owned by the user, not writable by others), one
    warning line and the FMU is built into a private temporary folder (once per process)."""
    n = check_n(n)
    path = cached_fmu_path(n)
    key = cache_key()
    folder = private_dir(path.parent, "FMU") if key is not None else None
    if folder is None:
        tmp = _PRIVATE_BUILDS.get(n)
        if tmp is None or not tmp.is_file():
            d = tempfile.mkdtemp(prefix="tether-fmu-")
            atexit.register(shutil.rmtree, d, True)
            tmp = _PRIVATE_BUILDS[n] = build_fmu(n, d)
        return tmp
    if not _fmu_tag_ok(path, key):
        build_fmu(n, folder)
        _write_tag(path, key)
    return path
