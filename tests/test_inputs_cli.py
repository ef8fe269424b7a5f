"""Bad command-line input refused before any run, with one line on stderr and exit 2:
``--set NAME=VALUE`` by the parameter's kind, non-finite or absurd ``--t-end`` / ``--step``."""
import os
from pathlib import Path

import pytest

from cli_helpers import tether_here

ROOT = Path(__file__).resolve().parents[1]


def one_line_error(argv):
    r = tether_here(*argv)
    return r.returncode, r.stderr.strip()


# ---------------------------------------------------------------- --set, --t-end, --step
@pytest.mark.parametrize("item,words", [
    ("slack=maybe", ["slack", "maybe"]),
    ("deployer=spring", ["deployer", "spring"]),
    ("M_P=nan", ["M_P", "nan"]),
    ("M_P=inf", ["M_P", "inf"]),
])
def test_set_refused_by_kind(tmp_path, item, words):
    rc, err = one_line_error(["simulate", "backswing", "--t-end", "0.05", "--set", item, "--no-progress"])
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
def test_time_options_refused(cmd, opt, value):
    rc, err = one_line_error([cmd, "backswing", opt, value, "--no-progress", "-o", os.devnull + "x"])
    assert rc != 0
    assert len(err.splitlines()) == 1, err
    assert opt in err, err


def test_normalised_damping_gain_on_an_undamped_tether_is_refused():
    """D_T = 0 makes d1 = D_T/l0 = 0: ``--k2n`` would silently become k2 = 0, so it is refused
    (one line, exit 2); ``--k2`` in N s/m is the way."""
    rc, err = one_line_error(["simulate", "backswing", "--set", "D_T=0", "--k2n", "50", "--t-end", "0.1",
                                      "--no-progress"])
    assert rc == 2 and len(err.splitlines()) == 1 and "D_T = 0" in err and "--k2" in err, err


def test_an_undamped_tether_reports_no_normalised_damping_gain():
    """The default gains on an undamped tether: k2 = 0, and the summary says why there is no k2/d1
    (it used to print ``k2/d1 = nan``)."""
    r = tether_here("simulate", "backswing", "--set", "D_T=0", "--k2", "0", "--t-end", "0.1", "--no-progress")
    rc, out = r.returncode, r.stdout
    assert rc == 0 and "D_T = 0, so no k2/d1" in out and "nan" not in out, out
