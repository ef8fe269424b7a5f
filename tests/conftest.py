"""Test-wide isolation: a unique ROS 2 domain per test run, localhost-only discovery.

Set at import time so every process a test starts (nodes, fmpy, tools) inherits it.
"""
import os
import random

import pytest

os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random(os.getpid()).randint(1, 101)))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="module")
def free_domain():
    """A ROS domain no other DDS participant on this machine uses (the id above is random and
    may collide with a concurrent test session); modules that start nodes use it for all their
    tests (``pytestmark = pytest.mark.usefixtures("free_domain")``)."""
    from cosim.live import free_domain_id

    old = os.environ.get("ROS_DOMAIN_ID")
    os.environ["ROS_DOMAIN_ID"] = str(free_domain_id())
    try:
        yield os.environ["ROS_DOMAIN_ID"]
    finally:
        if old is None:
            os.environ.pop("ROS_DOMAIN_ID", None)
        else:
            os.environ["ROS_DOMAIN_ID"] = old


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
