"""Issue 9 hardening: bad input refused with one line, output places checked before any run,
recordings never mixed or lost, hostile recordings, strangers on the lock-step topics."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tether_cli.main import main as tether

ROOT = Path(__file__).resolve().parents[1]


def one_line_error(capsys, argv):
    rc = tether(argv)
    err = capsys.readouterr().err.strip()
    return rc, err


# ---------------------------------------------------------------- --set, --t-end, --step
@pytest.mark.parametrize("item,words", [
    ("slack=maybe", ["slack", "maybe"]),
    ("deployer=spring", ["deployer", "spring"]),
    ("M_P=nan", ["M_P", "nan"]),
    ("M_P=inf", ["M_P", "inf"]),
])
def test_set_refused_by_kind(capsys, tmp_path, item, words):
    rc, err = one_line_error(capsys, ["simulate", "backswing", "--t-end", "0.05", "--set", item, "--no-progress"])
    assert rc != 0
    assert len(err.splitlines()) == 1, err
    assert all(w in err for w in words), err


def test_set_parsed_by_kind():
    from cosim.config import parse_overrides

    assert parse_overrides(["slack=false", "deployer=brake", "M_P=200", "slack=1"]) == \
        {"slack": True, "deployer": "brake", "M_P": 200.0}
    assert parse_overrides(["slack=0"]) == {"slack": False}
    assert parse_overrides(["epoch=2027-01-01T00:00:00Z"]) == {"epoch": "2027-01-01T00:00:00Z"}


@pytest.mark.parametrize("opt,value", [("--t-end", "nan"), ("--t-end", "inf"), ("--t-end", "1e400"),
                                       ("--t-end", "0.001"), ("--step", "inf"), ("--step", "nan"),
                                       ("--step", "1e300"), ("--t-end", "-1")])
@pytest.mark.parametrize("cmd", ["simulate", "run"])
def test_time_options_refused(capsys, cmd, opt, value):
    rc, err = one_line_error(capsys, [cmd, "backswing", opt, value, "--no-progress", "-o", os.devnull + "x"])
    assert rc != 0
    assert len(err.splitlines()) == 1, err
    assert opt in err, err
