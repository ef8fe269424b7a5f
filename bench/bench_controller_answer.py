"""Benchmark: CPU cost of the controller node's answer to one sample (its joint-state callback:
decode, PT1 + law, encode, publish) for two checkouts of tether-sim, A/B in the same run.

Each measurement is a fresh process (``--old`` or ``--new`` source tree first on PYTHONPATH, the
same venv) that builds the real ``TetherController`` node (paper's gains, ``tether run``'s run
token) and calls its callback on ``--samples`` encoded joint-state messages with advancing
stamps (every call runs the whole control step and an rcl publish). The two trees alternate
``--repeat`` times; the ratio of the medians is printed. CPU-bound and interleaved, so the
machine's load cancels better than in the lock-step benchmark.

    git archive 951796d | tar -x -C /tmp/old
    python bench/bench_controller_answer.py --old /tmp/old --new . --repeat 7
"""
from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

CHILD = textwrap.dedent("""
    import sys, time
    import rclpy
    from rclpy.parameter import Parameter
    from msgs_conv import cdr
    from ros_nodes.controller import TetherController
    import ros_nodes.controller
    print("FILE", ros_nodes.controller.__file__)
    n = int(sys.argv[1])
    rclpy.init(args=["x", "--ros-args", "-p", "k1:=-9.1", "-p", "k2:=265.0", "-p", "l_ref:=952.0",
                     "-p", "run_token:=rbench01"])
    node = TetherController()
    tok = b"rbench01"
    data = [cdr.with_run_token(cdr.encode_joint_states(k * 10_000_000, 953.0 + 1e-3 * (k % 7), 0.01, 0.6, 0.0,
                                                       0.0, 0.0, 100.0), tok) for k in range(n + 2000)]
    cb = node._on_sample
    for d in data[:2000]:
        cb(d)
    t0 = time.process_time()
    for d in data[2000:]:
        cb(d)
    dt = time.process_time() - t0
    assert node.n_answered == n + 2000, node.n_answered
    print("RESULT", dt / n)
    node.destroy_node()
    rclpy.shutdown()
""")


def one(tree: str, n: int, env: dict) -> float:
    e = dict(env, PYTHONPATH=str(Path(tree).resolve()))  # absolute: the child runs elsewhere
    # cwd: `python -c` puts the working directory first on sys.path, so not a source tree
    out = subprocess.run([sys.executable, "-c", CHILD, str(n)], env=e, capture_output=True, text=True, timeout=600,
                         cwd=tempfile.gettempdir())
    m = re.search(r"RESULT (\S+)", out.stdout)
    if not m:
        raise RuntimeError(out.stderr[-2000:])
    f = re.search(r"FILE (\S+)", out.stdout).group(1)
    if not f.startswith(e["PYTHONPATH"]):
        raise RuntimeError(f"the controller came from {f}, not {tree}")
    return float(m.group(1))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--old", required=True)
    ap.add_argument("--new", default=".")
    ap.add_argument("--samples", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)
    args.old, args.new = str(Path(args.old).resolve()), str(Path(args.new).resolve())
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", "97")
    res = {"old": [], "new": []}
    for r in range(args.repeat):
        for name in (("old", "new") if r % 2 == 0 else ("new", "old")):
            res[name].append(one(getattr(args, name), args.samples, env))
        print(f"  run {r + 1}: old {res['old'][-1] * 1e6:6.2f} us  new {res['new'][-1] * 1e6:6.2f} us CPU per answer",
              flush=True)
    o, n = statistics.median(res["old"]), statistics.median(res["new"])
    print(f"[median] old {o * 1e6:.2f} us, new {n * 1e6:.2f} us CPU per answer: ratio {n / o:.3f}; "
          f"[min] ratio {min(res['new']) / min(res['old']):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
