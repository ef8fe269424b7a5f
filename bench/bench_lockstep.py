"""Benchmark: cost per lock-step of the live system vs a bare rclpy ping-pong.

Measured in the same run, on an isolated DDS domain (localhost discovery):

1. baseline: a bare rclpy ``sensor_msgs/JointState`` ping-pong between two processes
   (typed messages, reliable keep-last QoS, ``spin_once`` loops; the echo process republishes
   every sample it receives) -- the round trip any ROS 2 lock-step needs at least;
2. ``tether run backswing`` (bridge + controller processes, the paper's gains) at h = 0.01 s
   with ``--no-record`` (the bridge publishes every topic but writes no MCAP file);
3. the same writing the MCAP recording of every topic.

The lock-step figure is the bridge's own timer over its loop (discovery and start-up
excluded), divided by the number of steps; the ping-pong figure likewise excludes start-up
and 200 warm-up trips. The bridge also reports its CPU time (DDS threads included) and the time spent in the
recording's write calls, a figure that depends little on the machine's load. The three are interleaved ``--repeat`` times; medians and minima are
reported (the machine is shared, so the minimum is the less noisy figure). Targets:
lock-step <= 1.5x the ping-pong round trip; recording adds <= 15 %.

    python bench/bench_lockstep.py [--steps 3000] [--repeat 3]
"""
from __future__ import annotations

import argparse
import os
import random
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

PING = textwrap.dedent("""
    import sys, time
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
    from sensor_msgs.msg import JointState
    role, n = sys.argv[1], int(sys.argv[2])
    qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10)
    rclpy.init()
    node = rclpy.create_node("bench_" + role)
    if role == "echo":
        pub = node.create_publisher(JointState, "/bench/pong", qos)
        node.create_subscription(JointState, "/bench/ping", pub.publish, qos)
        try:
            while rclpy.ok():
                rclpy.spin_once(node, timeout_sec=0.1)
        except KeyboardInterrupt:
            pass
    else:
        got = []
        node.create_subscription(JointState, "/bench/pong", got.append, qos)
        pub = node.create_publisher(JointState, "/bench/ping", qos)
        t0 = time.monotonic()
        while (pub.get_subscription_count() == 0 or node.count_publishers("/bench/pong") == 0):
            rclpy.spin_once(node, timeout_sec=0.05)
            if time.monotonic() - t0 > 30: sys.exit("echo not discovered")
        time.sleep(0.5)
        m = JointState()
        m.name = ["winch", "tether_pitch", "tether_roll"]
        m.position = [950.0, 0.6, 0.0]; m.velocity = [0.0, 0.0, 0.0]; m.effort = [100.0, 0.0, 0.0]
        def trip(k):
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * 10_000_000, 1_000_000_000)
            n0 = len(got)
            pub.publish(m)
            while len(got) == n0:
                rclpy.spin_once(node, timeout_sec=1.0)
        for k in range(200):
            trip(k)
        t = time.perf_counter()
        for k in range(n):
            trip(k)
        print("RESULT", (time.perf_counter() - t) / n)
    node.destroy_node()
    rclpy.try_shutdown()
""")


def free_env():
    from cosim.live import run_environment

    return run_environment(dict(os.environ))


def ping_pong(n: int, env: dict) -> float:
    """Seconds per round trip of the bare ping-pong."""
    echo = subprocess.Popen([sys.executable, "-c", PING, "echo", "0"], env=env, start_new_session=True)
    try:
        out = subprocess.run([sys.executable, "-c", PING, "ping", str(n)], env=env, capture_output=True,
                             text=True, timeout=300)
        m = re.search(r"RESULT (\S+)", out.stdout)
        if not m:
            raise RuntimeError(f"ping-pong failed: {out.stderr[-2000:]}")
        return float(m.group(1))
    finally:
        echo.send_signal(signal.SIGINT)
        try:
            echo.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(echo.pid, signal.SIGKILL)
            echo.wait()


def lockstep(n: int, env: dict, record: bool, tmp: Path) -> tuple[float, float]:
    """(wall, bridge CPU) seconds per lock-step of `tether run backswing` (bridge loop only,
    from its own timers)."""
    out = tmp / f"bench_{random.randrange(1 << 30)}.mcap"
    cmd = [sys.executable, "-m", "tether_cli.main", "run", "backswing", "--t-end", f"{n * 0.01:.2f}",
           "--step", "0.01", "--k1n", "-0.275", "--k2n", "101.08", "-o", str(out), "--no-progress"]
    if not record:
        cmd.append("--no-record")
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    m = re.search(r"(\d+) us/step; bridge CPU (\d+) us/step; recording ([\d.]+) us/step", res.stderr + res.stdout)
    if res.returncode != 0 or not m:
        raise RuntimeError(f"tether run failed ({res.returncode}): {res.stderr[-2000:]}")
    if out.exists():
        out.unlink()
    return int(m.group(1)) * 1e-6, int(m.group(2)) * 1e-6, float(m.group(3)) * 1e-6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=3000, help="lock-steps / round trips per measurement")
    ap.add_argument("--repeat", type=int, default=3, help="repetitions (the median is reported)")
    args = ap.parse_args(argv)
    env = free_env()
    print(f"ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, {args.steps} steps x {args.repeat}, cpus={os.cpu_count()}")
    pp, ls, lr, cs, cr, wr = [], [], [], [], [], []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for r in range(args.repeat):
            pp.append(ping_pong(args.steps, env))
            for rec, wall, cpu in ((False, ls, cs), (True, lr, cr)):
                w, c, t_w = lockstep(args.steps, env, rec, tmp)
                wall.append(w)
                cpu.append(c)
                if rec:
                    wr.append(t_w)
            print(f"  run {r + 1}: ping-pong {pp[-1] * 1e6:6.0f} us  lock-step {ls[-1] * 1e6:6.0f} us "
                  f"(bridge CPU {cs[-1] * 1e6:4.0f} us)  with recording {lr[-1] * 1e6:6.0f} us "
                  f"(bridge CPU {cr[-1] * 1e6:4.0f} us)", flush=True)
    for label, f in (("median", statistics.median), ("min", min)):
        p, s, w = f(pp), f(ls), f(lr)
        print(f"[{label}] ping-pong round trip (bare rclpy JointState): {p * 1e6:6.0f} us")
        print(f"[{label}] lock-step, no recording:   {s * 1e6:6.0f} us/step  ratio to ping-pong {s / p:5.2f} (target <= 1.5)")
        print(f"[{label}] lock-step, recording:      {w * 1e6:6.0f} us/step  ratio to ping-pong {w / p:5.2f}; "
              f"recording adds {100 * (w / s - 1):+.1f} % (target <= 15 %)")
    c_s, c_r, s = statistics.median(cs), statistics.median(cr), statistics.median(ls)
    print(f"bridge CPU per step (median): {c_s * 1e6:.0f} us without, {c_r * 1e6:.0f} us with recording: "
          f"the recording costs {(c_r - c_s) * 1e6:.0f} us CPU per step = {100 * (c_r - c_s) / s:.1f} % "
          f"of the median lock-step")
    t_w = statistics.median(wr)
    print(f"time in the recording's write calls (median): {t_w * 1e6:.1f} us per step = "
          f"{100 * t_w / s:.1f} % of the median lock-step without recording")
    return 0


if __name__ == "__main__":
    sys.exit(main())
