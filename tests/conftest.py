"""Test-wide isolation and the two tiers of the suite.

Isolation: a ROS 2 domain per test process, localhost-only discovery, set at import time so
every process a test starts (nodes, fmpy, tools) inherits it. Under pytest-xdist every worker
draws its domains from its own residue class (domain id mod the number of workers), so two
workers never share a domain, and :func:`free_domain` also skips domains in use on the machine.

Order (under pytest-xdist): the test files run costliest first, by the table
``tests/file_costs.json`` (``scripts/suite_costs.py`` makes it from a ``--durations=0`` report), so
that with ``--dist loadfile`` the long files start at once and the last files handed out are short
(longest-processing-time-first); xdist's own reordering (by number of tests) is turned off for that.

Tiers: a test that starts a process (``subprocess``, a process pool, a ROS node, the ``tether``
command) is marked ``proc``, automatically: its own code, the module's helpers it calls and the
fixtures it uses are read (``ast``) for the names that start processes. ``bash scripts/test.sh
--fast`` runs the others (``-m "not proc and not slow"``, the edit-test loop); every run checks that
a test not marked ``proc`` did start no process (else it fails, naming what to mark).
"""
import ast
import json
import os
import random
import signal
import sys
from functools import lru_cache

import pytest

_WORKER = os.environ.get("PYTEST_XDIST_WORKER", "")
_N_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1") or 1)
_WORKER_INDEX = int(_WORKER[2:]) if _WORKER.startswith("gw") else 0


def worker_domains() -> list[int]:
    """The ROS domain ids (1..101) this test process may use."""
    return [d for d in range(1, 102) if d % _N_WORKERS == _WORKER_INDEX % _N_WORKERS]


if _WORKER:  # the controller's environment is inherited by every worker: choose again here
    os.environ["ROS_DOMAIN_ID"] = str(random.Random(os.getpid()).choice(worker_domains()))
else:
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random(os.getpid()).randint(1, 101)))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("MPLBACKEND", "Agg")
# a suite started as a background job of a non-interactive shell (`cmd &` in a script, nohup)
# inherits SIGINT ignored, and so would every process a test starts: Python then installs no
# KeyboardInterrupt handler in them and the Ctrl-C tests' SIGINT does nothing. Tests run as
# from a terminal: SIGINT raises KeyboardInterrupt here, and children start with the default.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def free_domain_for_this_worker() -> int:
    """A domain of :func:`worker_domains` whose DDS ports no process on this machine uses."""
    from cosim.live import free_domain_id

    mine = set(worker_domains())
    rng = random.Random()
    for _ in range(500):
        d = free_domain_id(rng)
        if d in mine:
            return d
    raise RuntimeError(f"no free ROS domain among {sorted(mine)}")


@pytest.fixture(scope="module")
def free_domain():
    """A ROS domain no other DDS participant on this machine uses (the id above is random and
    may collide with a concurrent test session); modules that start nodes use it for all their
    tests (``pytestmark = pytest.mark.usefixtures("free_domain")``)."""
    old = os.environ.get("ROS_DOMAIN_ID")
    os.environ["ROS_DOMAIN_ID"] = str(free_domain_for_this_worker())
    try:
        yield os.environ["ROS_DOMAIN_ID"]
    finally:
        if old is None:
            os.environ.pop("ROS_DOMAIN_ID", None)
        else:
            os.environ["ROS_DOMAIN_ID"] = old


# ------------------------------------------------------------------------- the proc marker
#: names whose use in a test, a helper or a fixture means: it starts processes
PROC_NAMES = frozenset({
    "subprocess", "Popen", "executable", "run_live", "free_domain", "free_domain_id", "make_executor",
    "ProcessPoolExecutor", "multiprocessing", "LocalCluster", "Client", "fork", "spawn",
    "tether_process",  # tests/cli_helpers.py: the command in a fresh interpreter (tether_here: in this one)
})
#: conftest fixtures that start processes
PROC_FIXTURES = frozenset({"free_domain"})


@lru_cache(maxsize=None)
def _proc_functions(path: str) -> frozenset:
    """Names of the module-level functions (tests, helpers, fixtures) of the test file ``path``
    that use a process-starting name, directly or through another function of the module."""
    with open(path) as f:
        tree = ast.parse(f.read(), path)
    funcs = {}
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            funcs[node.name] = node
        elif isinstance(node, ast.ClassDef):
            funcs.update({f"{node.name}.{n.name}": n for n in node.body if isinstance(n, ast.FunctionDef)})
    # names imported under another name keep their kind: ``from cli_helpers import tether_process as tether``
    starts = set(PROC_NAMES)
    for node in tree.body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            starts.update(a.asname for a in node.names if a.asname and a.name.split(".")[-1] in PROC_NAMES)
    used = {}
    for name, node in funcs.items():
        names = set()
        for sub in ast.walk(node):
            if isinstance(sub, ast.Name):
                names.add(sub.id)
            elif isinstance(sub, ast.Attribute):
                names.add(sub.attr)
            elif isinstance(sub, ast.alias):
                names.update(sub.name.split("."))
            elif isinstance(sub, ast.Constant) and isinstance(sub.value, str) and sub.value in PROC_FIXTURES:
                names.add(sub.value)  # usefixtures("free_domain")
        used[name] = names | {a.arg for a in node.args.args}  # fixtures as arguments
    proc = {n for n, names in used.items() if names & starts}
    grew = True
    while grew:  # helpers and fixtures of the module that start processes
        new = {n for n, names in used.items() if n not in proc and names & proc}
        grew = bool(new)
        proc |= new
    return frozenset(proc)


#: seconds of each test file (tests/file_costs.json), the order of the files under xdist
FILE_COSTS_PATH = os.path.join(os.path.dirname(__file__), "file_costs.json")
#: seconds assumed for a file missing from the table (a new file: cheap until measured)
UNKNOWN_FILE_COST = 5.0


def pytest_configure(config):
    # xdist's loadscope/loadfile scheduler hands the files out in collection order, after sorting
    # them by their number of tests unless told not to: keep the order made below
    if hasattr(config.option, "loadscopereorder"):
        config.option.loadscopereorder = False


def _costliest_files_first(items) -> None:
    """Reorder ``items`` in place: whole files, by cost (descending), each file's tests in order."""
    try:
        with open(FILE_COSTS_PATH) as f:
            costs = json.load(f)
    except (OSError, ValueError):
        return
    first = {}
    for i, item in enumerate(items):
        first.setdefault(item.path, i)
    items.sort(key=lambda it: (-float(costs.get(it.path.name, UNKNOWN_FILE_COST)), first[it.path]))


def pytest_collection_modifyitems(config, items):
    if _WORKER:  # every xdist worker collects, all in the same order: the scheduler's order
        _costliest_files_first(items)
    for item in items:
        fn = getattr(item, "originalname", item.name)
        cls = item.cls.__name__ + "." if getattr(item, "cls", None) else ""
        proc = _proc_functions(str(item.path))
        if cls + fn in proc or set(item.fixturenames) & (proc | PROC_FIXTURES):
            item.add_marker(pytest.mark.proc)


_STARTS = []  # (event, what): process starts seen by the audit hook
#: helper programs libraries run for themselves (ctypes.util.find_library: ldconfig -p)
LIBRARY_HELPERS = frozenset({"ldconfig", "uname"})


def _audit(event, args):
    if event in ("subprocess.Popen", "os.fork", "os.forkpty", "os.posix_spawn", "os.spawn", "os.system",
                 "os.exec"):
        argv = args[1] if event == "subprocess.Popen" and len(args) > 1 else None
        exe = os.path.basename(str(argv[0] if isinstance(argv, (list, tuple)) and argv else argv or ""))
        _STARTS.append((event, exe, str(argv)[:120] if argv is not None else ""))


sys.addaudithook(_audit)


def _children() -> set:
    """PIDs of this process's live children (all threads)."""
    out = set()
    try:
        for tid in os.listdir(f"/proc/{os.getpid()}/task"):
            with open(f"/proc/{os.getpid()}/task/{tid}/children") as f:
                out.update(f.read().split())
    except OSError:
        pass
    return out


@pytest.fixture(autouse=True)
def _no_process_unless_marked(request):
    """A test not marked ``proc`` must start no process (the fast tier's promise)."""
    if request.node.get_closest_marker("proc"):
        yield
        return
    n0, kids0, cpu0 = len(_STARTS), _children(), os.times()
    yield
    t = os.times()
    reaped = (t.children_user + t.children_system) - (cpu0.children_user + cpu0.children_system)
    seen = _STARTS[n0:]
    started = [f"{e} {what}".strip() for e, exe, what in seen if exe not in LIBRARY_HELPERS]
    if not seen:  # e.g. a spawned multiprocessing worker: no audit event, but a child ran
        started = [f"child {pid}" for pid in sorted(_children() - kids0)] or (
            ["a child process (its CPU time)"] if reaped > 0 else [])
    if started:
        pytest.fail(f"{request.node.nodeid} started a process ({started[0]}) but is not marked proc: "
                    "use a process-starting name tests/conftest.py knows, or mark it @pytest.mark.proc", pytrace=False)


@pytest.fixture()
def exit_counts(request):
    """{name: (non-zero exits, runs)} of tests/test_exit.py, printed in the terminal summary."""
    return request.config.stash.setdefault(_EXIT_COUNTS, {})


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    counts = config.stash.get(_EXIT_COUNTS, {})
    if counts:
        terminalreporter.write_sep("-", "plain interpreter exits of processes that ran the FMU")
        for name, (bad, runs) in counts.items():
            terminalreporter.write_line(f"{name}: {bad} of {runs} exits non-zero (SIGABRT after finishing)")


_EXIT_COUNTS = pytest.StashKey[dict]()
