"""Test-wide isolation: a unique ROS 2 domain per test run, localhost-only discovery.

Set at import time so every process a test starts (nodes, fmpy, tools) inherits it.
"""
import os
import random

os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random(os.getpid()).randint(1, 101)))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("MPLBACKEND", "Agg")
