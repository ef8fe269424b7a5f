"""Benchmark: lock-step cost per step of two checkouts of tether-sim in the same run (A/B).

Runs ``tether run backswing`` (bench_lockstep.lockstep: the bridge's own timer over its loop,
start-up excluded) alternately from ``--old`` and ``--new`` source trees (put first on
PYTHONPATH; the same venv), ``--repeat`` times each, with and without the recording, and prints
medians and the new/old ratios. The machine's load then cancels in the ratio as far as it can.
``--hide-tf2-msgs-for-old``: the old tree runs as on a machine without tf2_msgs (its /tf and
/tf_static recorded only, today's behaviour there), the new one publishes them live.

    git archive 951796d | tar -x -C /tmp/old
    python bench/bench_lockstep_ab.py --old /tmp/old --new . --hide-tf2-msgs-for-old --repeat 4
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_lockstep import free_env, lockstep  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--old", required=True, help="source tree of the baseline")
    ap.add_argument("--new", default=".", help="source tree measured against it")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--repeat", type=int, default=4)
    ap.add_argument("--hide-tf2-msgs-for-old", action="store_true")
    args = ap.parse_args(argv)
    args.old, args.new = str(Path(args.old).resolve()), str(Path(args.new).resolve())
    env = free_env()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        os.chdir(tmp)  # `python -m` puts the working directory first on sys.path: not a source tree
        hide = tmp / "hide"
        (hide / "tf2_msgs").mkdir(parents=True)
        (hide / "tf2_msgs" / "__init__.py").write_text("raise ImportError('hidden by the benchmark')\n")
        envs = {}
        for name, tree in (("old", args.old), ("new", args.new)):
            e = dict(env)
            paths = [str(Path(tree).resolve())]
            if name == "old" and args.hide_tf2_msgs_for_old:
                paths.insert(0, str(hide))
            e["PYTHONPATH"] = os.pathsep.join(paths)
            envs[name] = e
            import subprocess  # check that the children really run this tree's code

            where = subprocess.run([sys.executable, "-c", "import ros_nodes.bridge as b; print(b.__file__)"],
                                   env=e, capture_output=True, text=True).stdout.strip()
            if not where.startswith(paths[-1]):
                raise SystemExit(f"{name}: the bridge would come from {where}, not {tree}")
            print(f"{name}: {where}")
        res = {(n, rec): [] for n in envs for rec in (False, True)}
        print(f"ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, {args.steps} steps x {args.repeat}, cpus={os.cpu_count()}")
        for r in range(args.repeat):
            for rec in (False, True):
                for n in (("old", "new") if r % 2 == 0 else ("new", "old")):
                    w, c, _ = lockstep(args.steps, envs[n], rec, tmp)
                    res[(n, rec)].append((w, c))
            print(f"  run {r + 1}: " + "  ".join(
                f"{n}{'+rec' if rec else ''} {res[(n, rec)][-1][0] * 1e6:5.0f} us (CPU {res[(n, rec)][-1][1] * 1e6:4.0f})"
                for rec in (False, True) for n in ("old", "new")), flush=True)
    for rec in (False, True):
        o = [w for w, _ in res[("old", rec)]]
        n = [w for w, _ in res[("new", rec)]]
        oc = [c for _, c in res[("old", rec)]]
        nc = [c for _, c in res[("new", rec)]]
        what = "with recording" if rec else "no recording"
        print(f"[{what}] wall per step median old {statistics.median(o) * 1e6:.0f} us, new {statistics.median(n) * 1e6:.0f} us: "
              f"ratio {statistics.median(n) / statistics.median(o):.3f} (min ratio {min(n) / min(o):.3f}); "
              f"bridge CPU median old {statistics.median(oc) * 1e6:.0f} us, new {statistics.median(nc) * 1e6:.0f} us: "
              f"ratio {statistics.median(nc) / statistics.median(oc):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
