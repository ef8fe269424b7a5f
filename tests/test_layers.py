"""The package graph points one way (docs/README "Layout"):

    tether_cli -> optimisation -> analysis / ros_nodes -> cosim -> control, msgs_conv -> fmu_tether -> orbit

A package imports only packages on a lower floor (packages on one floor do not import each
other). Checked twice: statically, every import statement of every module (function-local ones
included) parsed with ``ast``; and for real, every module imported in a fresh interpreter and its
``sys.modules`` inspected (what actually loads, e.g. through a library's own imports)."""
from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: floor of every package of the project (0 = ground floor)
FLOORS = {
    "orbit": 0,
    "fmu_tether": 1,
    "control": 2, "msgs_conv": 2,
    "cosim": 3,
    "analysis": 4, "ros_nodes": 4,
    "optimisation": 5,
    "tether_cli": 6, "tether_sim": 6,  # the CLI and the Python API: the top, beside each other
}

PROBE = r"""
import importlib, json, sys
for name in sys.argv[1:]:
    importlib.import_module(name)
print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] in %r)))
"""


def _modules(pkg: str) -> list[str]:
    return sorted(f"{pkg}.{p.stem}" for p in (ROOT / pkg).glob("*.py") if p.stem != "__init__")


def _forbidden(pkg: str) -> tuple[str, ...]:
    """The project's packages ``pkg`` may not import: its own floor and every one above."""
    return tuple(p for p, f in FLOORS.items() if p != pkg and f >= FLOORS[pkg])


def static_imports(path: Path, pkg: str) -> set[tuple[str, int]]:
    """(top-level package, line) of every import in the file ``path`` of the package ``pkg``,
    relative imports resolved (they stay inside ``pkg``)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {(a.name.split(".")[0], node.lineno) for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            out.add((pkg if node.level else (node.module or "").split(".")[0], node.lineno))
    return out


def _imported(module: str, packages) -> list[str]:
    r = subprocess.run([sys.executable, "-c", PROBE % (tuple(packages),), module], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, f"importing {module} failed:\n{r.stderr[-2000:]}"
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_every_package_has_a_floor():
    """No package of the project is left out of the check (a new one must be placed)."""
    found = {p.parent.name for p in ROOT.glob("*/__init__.py")} - {"tests", "bench", "docs"}
    assert found == set(FLOORS), f"packages without a floor: {found - set(FLOORS)}; gone: {set(FLOORS) - found}"


def test_no_import_statement_points_up_or_sideways():
    bad = []
    for pkg in FLOORS:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            for top, line in sorted(static_imports(path, pkg)):
                if top in _forbidden(pkg):
                    bad.append(f"{path.relative_to(ROOT)}:{line} imports {top}")
    assert not bad, "imports against the package graph:\n" + "\n".join(bad)


@pytest.mark.parametrize("pkg", list(FLOORS))
def test_importing_a_package_loads_nothing_above_it(pkg):
    """Every module of ``pkg`` imported in one fresh interpreter; a hit is traced to its module."""
    forbidden = _forbidden(pkg)
    if not forbidden:
        return
    mods = _modules(pkg)
    r = subprocess.run([sys.executable, "-c", PROBE % (forbidden,), *mods], cwd=ROOT,
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    if json.loads(r.stdout.strip().splitlines()[-1]):
        culprits = {m: _imported(m, forbidden) for m in mods}
        raise AssertionError(f"{pkg} loads packages above it: " + str({m: h for m, h in culprits.items() if h}))


def test_the_checks_see_an_upward_import(tmp_path):
    """Both checks can fail: the probe reports what a module loads (the CLI's simulate command
    loads the core, analysis.plots loads analysis.report), and the parser finds a function-local
    import."""
    assert "analysis.report" in _imported("analysis.plots", ("analysis",))
    assert "cosim.config" in _imported("tether_cli.cmd_simulate", ("cosim",))
    f = tmp_path / "m.py"
    f.write_text("import math\n\n\ndef late():\n    from tether_cli import main\n    from .x import y\n")
    assert static_imports(f, "orbit") == {("math", 1), ("tether_cli", 5), ("orbit", 6)}
    assert "tether_cli" in _forbidden("orbit") and "msgs_conv" in _forbidden("control")


def test_the_orbit_package_imports_no_project_code():
    """The ground floor: numpy, scipy, astropy, pymsis and the standard library only."""
    allowed = {"numpy", "scipy", "astropy", "pymsis", "__future__"} | set(sys.stdlib_module_names)
    tops = {top for p in (ROOT / "orbit").rglob("*.py") for top, _ in static_imports(p, "orbit")} - {"orbit"}
    assert tops <= allowed, tops - allowed


def test_the_launcher_and_the_laws_do_not_load_rclpy():
    """cosim.live (``tether run``) starts the ROS processes; it needs no rclpy itself, and the
    pure laws run without ROS."""
    assert _imported("cosim.live", ("rclpy",)) == []
    assert _imported("control.laws", ("rclpy",)) == []


def test_exit_codes_have_one_home():
    """The exit codes are defined once (cosim/exitcodes.py); the commands and nodes return the
    named codes, never a number."""
    bad = []
    for pkg in ("tether_cli", "ros_nodes", "cosim"):
        for path in sorted((ROOT / pkg).glob("*.py")):
            if path.name == "exitcodes.py":
                continue
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.Assign) and any(isinstance(t, (ast.Name, ast.Tuple)) and any(
                        n.id.startswith("EXIT_") for n in ast.walk(t) if isinstance(n, ast.Name)) for t in node.targets):
                    bad.append(f"{path.relative_to(ROOT)}:{node.lineno} defines an exit code")
                code = None
                if isinstance(node, ast.Return) and isinstance(node.value, ast.Constant):
                    code = node.value.value
                elif (isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", ""))
                      in ("exit", "SystemExit") and node.args and isinstance(node.args[0], ast.Constant)):
                    code = node.args[0].value
                if type(code) is int and pkg != "cosim":
                    bad.append(f"{path.relative_to(ROOT)}:{node.lineno} exits with the number {code}")
    assert not bad, "\n".join(bad)


#: developer tools inside a package, run as ``python -m``, that parse their own few options
ARGPARSE_TOOLS = {
    "fmu_tether/warm.py": "the kernels' compile warm-up before the suite (scripts/test.sh), not a command",
}


def test_only_the_command_line_parses_arguments():
    """argparse is the command line's (tether_cli: the ``tether`` commands and ``tether-bridge``);
    the core, the nodes and the Python API build a run from keywords
    (``cosim.config.config_from_options``). Exempt: :data:`ARGPARSE_TOOLS`."""
    bad = [f"{path.relative_to(ROOT)}:{line}" for pkg in FLOORS if pkg != "tether_cli"
           for path in sorted((ROOT / pkg).rglob("*.py")) if str(path.relative_to(ROOT)) not in ARGPARSE_TOOLS
           for top, line in static_imports(path, pkg) if top == "argparse"]
    assert not bad, "argparse outside tether_cli:\n" + "\n".join(bad)
    assert any(top == "argparse" for top, _ in static_imports(ROOT / "tether_cli" / "arguments.py", "tether_cli"))
