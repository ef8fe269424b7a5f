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


def pytest_sessionfinish(session, exitstatus):
    session.config.stash[_EXIT_STATUS] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """The test process ran the FMU in-process: end it like the console scripts do
    (:func:`fmu_tether.host.exit_process`), after pytest has reported everything, so that the
    intermittent abort in the shared libraries' C-level exit handlers cannot turn a green run
    into exit status -6."""
    import sys

    if "fmu_tether.host" in sys.modules and _EXIT_STATUS in config.stash:
        from fmu_tether.host import exit_process

        exit_process(config.stash[_EXIT_STATUS])


_EXIT_STATUS = pytest.StashKey[int]()
