"""Benchmark: the offline closed loop with the live view (``tether simulate --live``) and one
subscribed client, against the same run without it, in one process on one loaded FMU.

1. baseline: :func:`cosim.loop.simulate` of ``backswing`` 800 s at h = 0.01 s with the paper's
   optimised gains, no recording;
2. the same with :class:`cosim.liveview.LiveView` on a :class:`msgs_conv.live.LiveServer`
   (127.0.0.1, a free port) and one client in another process (tests/foxglove_client.py receiving
   every message without decoding it, as the Foxglove app would on its own cores) subscribed to the scene, the transforms and the outputs, at the
   default display rate of 20 Hz of wall time; target <= 1.10x the baseline;
3. the same server with no client subscribed (the messages are then not even built);
4. the observer alone (no server: the per-sample call of the loop's hook).

Interleaved ``--repeat`` times; medians and minima of the loop's wall time and the ratios to
the baseline's of the same repetition, and the ratio of the loop's process CPU time (all
threads: the server's sending included; less sensitive to the machine's load than wall time); the results of 1 and 2 are checked to be identical
(criteria J_E, J_L bit for bit), and the client's message count is printed.

    python bench/bench_live.py [--t-end 800] [--repeat 5]
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

CLIENT = r"""
import sys, time
sys.path.insert(0, sys.argv[2])
from foxglove_client import FoxgloveClient
c = FoxgloveClient(sys.argv[1])
c.decode = lambda ch, payload: len(payload)  # receive like a viewer, decode nothing: the viewer's own cost
topics = ["/tether/live/scene", "/tether/live/tf", "/tether/live/outputs"]
c.wait_advertised(topics)
c.subscribe(topics)
print("subscribed", flush=True)
c.drain(600)
by = {}
for m in c.messages:
    by[m.topic] = by.get(m.topic, 0) + 1
print("received", len(c.messages), by, flush=True)
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--t-end", type=float, default=800.0, help="simulated time [s] (default 800)")
    ap.add_argument("--repeat", type=int, default=5, help="repetitions (default 5)")
    ap.add_argument("--rate", type=float, default=20.0, help="display rate [Hz] (default 20)")
    args = ap.parse_args(argv)

    from cosim import loop as C
    from cosim import plants
    from cosim.config import RunConfig
    from cosim.liveview import LiveView
    from msgs_conv.live import LiveServer

    cfg = RunConfig(scenario="backswing", n=20, t_end=args.t_end, step=0.01)
    cfg = cfg.with_normalised_gains(-0.275, 101.08).validate()
    plant = plants.load_plant(cfg)
    C.simulate(replace(cfg, t_end=1.0), plant=plant)  # JIT warm-up

    def plain():
        res = C.simulate(cfg, plant=plant)
        assert not res.diverged, res.message
        return res

    def live(with_client: bool):
        server = LiveServer("127.0.0.1", 0)
        client = None
        try:
            if with_client:
                client = subprocess.Popen([sys.executable, "-c", CLIENT, server.url, str(ROOT / "tests")],
                                          stdout=subprocess.PIPE, text=True)
                assert client.stdout.readline().strip() == "subscribed"
                while not server.watched():
                    time.sleep(0.01)
            res = C.simulate(cfg, plant=plant, observer=LiveView(server, rate=args.rate))
        finally:
            server.close()
        got = ""
        if client is not None:
            got = client.communicate(timeout=60)[0].strip()
        assert not res.diverged, res.message
        return res, server.published, got

    rows = {"closed loop (baseline)": [], "+ live view, 1 client": [], "+ live view, no client": [],
            "+ observer only (no server)": []}
    ratios = {k: [] for k in rows}
    cpu = {k: [] for k in rows}
    last = {}
    for _ in range(args.repeat):
        base = plain()
        a, pub, got = live(True)
        b, _, _ = live(False)
        o = C.simulate(cfg, plant=plant, observer=LiveView(None))
        assert (a.J_E, a.J_L, a.F_min, a.F_max) == (base.J_E, base.J_L, base.F_min, base.F_max)
        for k, r in zip(rows, (base, a, b, o)):
            rows[k].append(r.wall)
            ratios[k].append(r.wall / base.wall)
            cpu[k].append(r.cpu / base.cpu)
        last = {"published": pub, "client": got}
    plants.clear_cache()
    N = cfg.n_steps()
    print(f"backswing {cfg.horizon():g} s, h = {cfg.step:g} s ({N} steps), n = 20, display rate {args.rate:g} Hz; "
          f"{args.repeat} interleaved repetitions (machine shared and loaded)")
    print(f"{'run':28s} {'median [s]':>11s} {'min [s]':>9s} {'ratio median':>13s} {'ratio min':>10s} "
          f"{'CPU ratio median':>17s}")
    for k in rows:
        print(f"{k:28s} {statistics.median(rows[k]):11.3f} {min(rows[k]):9.3f} "
              f"{statistics.median(ratios[k]):13.3f} {min(ratios[k]):10.3f} {statistics.median(cpu[k]):17.3f}")
    print(f"last live run: {last['published']} samples published; client: {last['client']}")
    print("results with and without the live view: identical (J_E, J_L, F_min, F_max)")
    micro(plant_n=20)
    return 0


def micro(plant_n: int, calls: int = 80000, publishes: int = 200) -> None:
    """Thread CPU of the per-sample hook (no server) and of one publication with a client."""
    import numpy as np

    from cosim.liveview import LiveView
    from fmu_tether import layout as L
    from msgs_conv.live import LiveServer

    class _Plant:
        n = plant_n

        def outputs(self):
            return np.zeros(L.N_SCALAR_OUT + 3 * plant_n)

    f = LiveView(None).bind(_Plant(), None)
    t = time.thread_time()
    for k in range(calls):
        f(k, k * 10_000_000)
    hook = (time.thread_time() - t) / calls
    server = LiveServer("127.0.0.1", 0)
    client = subprocess.Popen([sys.executable, "-c", CLIENT, server.url, str(ROOT / "tests")],
                              stdout=subprocess.PIPE, text=True)
    try:
        client.stdout.readline()
        while not server.watched():
            time.sleep(0.01)
        sc = np.linspace(1.0, 2.0, L.N_SCALAR_OUT)
        r = u = w = np.linspace(0.0, 2e4, plant_n)
        busy = 0.0
        for i in range(publishes):
            t = time.thread_time()
            server.publish(i * 10_000_000, sc, r, u, w)
            busy += time.thread_time() - t
            time.sleep(0.005)
    finally:
        server.close()
        client.communicate(timeout=60)
    print(f"per-sample hook without a server: {hook * 1e6:.2f} us thread CPU per sample; "
          f"one publication (3 messages, a client subscribed): {busy / publishes * 1e6:.0f} us thread CPU")


if __name__ == "__main__":
    raise SystemExit(main())
