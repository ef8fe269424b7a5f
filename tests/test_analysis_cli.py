"""tether analyse on the reference recordings (recordings/README.md): the paper's numbers,
JSON output, figures, and every kind of bad input."""
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from tether_cli import main as cli
from analysis.report import AnalysisError, load_run, summarise

REC = Path(__file__).resolve().parent.parent / "recordings"
SK, SW = REC / "stationkeeping.mcap", REC / "swing3d.mcap"
BI, BO = REC / "backswing_initial.mcap", REC / "backswing_optimised.mcap"


@pytest.fixture(scope="module")
def summaries():
    return {p.stem: summarise(load_run(p)) for p in (SK, SW, BI, BO)}


def test_stationkeeping_modes(summaries):
    s = summaries["stationkeeping"]
    f = s["frequencies"]
    assert 55.7 <= f["longitudinal"]["nu"] <= 55.9
    assert f["libration_in_plane"]["nu"] == pytest.approx(1.755, rel=0.01)
    assert f["libration_out_of_plane"] is None  # a vertical in-plane case: no out-of-plane motion
    assert s["orbits"] == pytest.approx(3.0, abs=0.01)
    assert s["J_E_rel_diff"] < 1e-3 and s["J_L_rel_diff"] < 1e-3
    assert not s["attitude"]["tumbling"] and s["slack"]["slack_time"] == 0.0
    assert s["source"] == "tether simulate" and s["status"] == "ok" and s["complete"]


def test_swing3d_tumbling_and_swing(summaries):
    s = summaries["swing3d"]
    assert s["attitude"]["tumbling"] and s["attitude"]["max_abs_beta_P"] > math.pi / 2
    f = s["frequencies"]
    # in-plane and out-of-plane swing at the large amplitudes of this case (0.5 / 0.3 rad)
    assert 1.4 < f["libration_in_plane"]["nu"] < 1.76
    assert 1.7 < f["libration_out_of_plane"]["nu"] < 2.1
    assert s["payload"]["max_abs_w_P"] > 5000.0 and s["slack"]["slack_episodes"] >= 1


def test_backswing_initial_vs_optimised(summaries):
    i, o = summaries["backswing_initial"], summaries["backswing_optimised"]
    assert i["gains_normalised"]["k2/d1"] == pytest.approx(10.0)
    assert o["gains_normalised"]["k1/c1"] == pytest.approx(-0.275)
    assert o["J_L"] < 0.95 * i["J_L"]  # the optimised gains damp the longitudinal vibration
    assert o["W_T"]["rate"] > i["W_T"]["rate"] and o["W_T"]["peak"] < i["W_T"]["peak"]
    for s in (i, o):
        assert s["J_E_rel_diff"] < 1e-3 and s["t_end"] == 800.0  # the recording ends with the state at t_N


def test_cli_table_json_and_figures(tmp_path, capsys):
    rc = cli.main(["analyse", str(BI), str(BO), "--json", "--plots", str(tmp_path), "--labels", "initial", "optimised"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert [r["label"] for r in doc["recordings"]] == ["initial", "optimised"]
    assert len(doc["figures"]) == 5 and all(Path(f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for f in doc["figures"])
    assert any("overlay" in f for f in doc["figures"])
    rc = cli.main(["analyse", str(SK)])
    out = capsys.readouterr().out
    assert rc == 0 and "nu longitudinal (r_P)" in out and "55.8" in out and "stationkeeping" in out


def _analyse(*args):
    return subprocess.run([sys.executable, "-m", "tether_cli.main", "analyse", *map(str, args)],
                          capture_output=True, text=True, timeout=120)


def test_bad_input_missing_and_not_mcap(tmp_path):
    p = _analyse(tmp_path / "nope.mcap")
    assert p.returncode == 2 and "no such" in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    junk = tmp_path / "junk.mcap"
    junk.write_text("this is not a recording\n")
    p = _analyse(junk)
    assert p.returncode == 2 and "not an MCAP file" in p.stderr and "Traceback" not in p.stderr


def test_bad_input_truncated_is_analysed_with_a_warning(tmp_path, capsys):
    cut = tmp_path / "cut.mcap"
    data = BI.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    rc = cli.main(["analyse", str(cut), "--json"])
    cap = capsys.readouterr()
    assert rc == 0 and "warning" in cap.err and "incomplete" in cap.err
    s = json.loads(cap.out)["recordings"][0]
    assert s["complete"] is False and 100.0 < s["t_end"] < 799.0


def test_bad_input_missing_topic(tmp_path, capsys):
    from msgs_conv import cdr
    from msgs_conv.writer import RecordingWriter

    p = tmp_path / "clock_only.mcap"
    with RecordingWriter(p, {"scenario": "backswing"}, topics=["/clock"]) as w:
        for k in range(20):
            w.write("/clock", cdr.encode_clock(k * 10_000_000), k * 10_000_000)
    rc = cli.main(["analyse", str(p)])
    err = capsys.readouterr().err
    assert rc == 2 and "/tether/plant/outputs" in err and len(err.strip().splitlines()) == 1
    with pytest.raises(AnalysisError):
        load_run(p)
