"""Peak memory of reading a large recording: ``tether analyse`` / ``entry`` / ``animate``'s
reading, eager (every wanted message's bytes kept, then decoded) against streamed (decoded chunk
by chunk, the bytes dropped): ``read_recording(..., stream=True)``.

The recording is synthetic and made here: the reference ``recordings/backswing_initial.mcap``'s
messages repeated with advancing stamps until the file holds ``--mb`` MB of messages
(uncompressed), every topic as the bridge records it. Each reading runs in a fresh process and
reports its peak RSS (``ru_maxrss``); ratios are streamed / eager in this same run (the machine's
load cancels). Usage: ``python bench/bench_recording_memory.py --mb 1000``."""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REF = ROOT / "recordings" / "backswing_initial.mcap"


def make_recording(path: Path, mb: float) -> dict:
    """Write the synthetic recording; returns its figures (bytes uncompressed, file size, samples)."""
    from msgs_conv.reader import read_recording
    from msgs_conv.writer import RecordingWriter

    rec = read_recording(REF)
    msgs = sorted(((t, topic, bytes(d)) for topic in rec.topics for t, d in rec.messages(topic)),
                  key=lambda m: m[0])
    span = msgs[-1][0] + 10_000_000  # one copy after the other, 10 ms apart
    per_copy = sum(len(d) + 31 for _, _, d in msgs)
    copies = max(1, int(mb * 1e6 / per_copy))
    md = dict(rec.metadata)
    md["n_steps"] = str(int(md["n_steps"]) * copies)
    with RecordingWriter(path, md) as w:
        for c in range(copies):
            off = c * span
            for t, topic, d in msgs:
                if c and t == 0 and topic != "/clock":
                    continue  # one sample per stamp
                w.write(topic, d, t + off)
    n_out = sum(1 for m in msgs if m[1] == "/tether/plant/outputs") * copies - (copies - 1)  # t = 0 once
    return {"uncompressed_MB": per_copy * copies / 1e6, "file_MB": path.stat().st_size / 1e6,
            "copies": copies, "output_samples": n_out}


#: the probes' own peak RSS (VmHWM): ru_maxrss would also count the image a probe was exec'd
#: from, i.e. the (large) parent a vfork/fork + exec started it from
_PEAK = r"""
def peak_rss_MB():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
"""

PROBE = r"""
import json, resource, sys, time
""" + _PEAK + r"""from msgs_conv.reader import read_recording
t0 = time.perf_counter()
rec = read_recording(sys.argv[1], topics=("/tether/plant/outputs", "/tether/beads"), stream=sys.argv[2] == "1")
o = rec.series("/tether/plant/outputs")
b = rec.series("/tether/beads")
decoded = sum(v.nbytes for v in o.values()) + sum(v.nbytes for v in b.values())
print(json.dumps({"peak_rss_MB": peak_rss_MB(),
                  "decoded_MB": decoded / 1e6, "samples": len(o["t"]), "wall_s": time.perf_counter() - t0}))
"""

BASE = r"""
import json, resource
""" + _PEAK + r"""import msgs_conv.reader, numpy, zstandard, mcap.reader
print(json.dumps({"peak_rss_MB": peak_rss_MB()}))
"""


def measure(path: Path, stream: bool) -> dict:
    r = subprocess.run([sys.executable, "-c", PROBE, str(path), "1" if stream else "0"], capture_output=True,
                       text=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    if r.returncode != 0:
        raise SystemExit(r.stderr)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mb", type=float, default=300.0, help="MB of messages (uncompressed) to read (default 300)")
    p.add_argument("--keep", metavar="PATH", help="write the synthetic recording here and keep it")
    a = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as d:
        path = Path(a.keep) if a.keep else Path(d) / "big.mcap"
        t0 = time.perf_counter()
        info = make_recording(path, a.mb)
        info["write_s"] = time.perf_counter() - t0
        base = json.loads(subprocess.run([sys.executable, "-c", BASE], capture_output=True, text=True, cwd=ROOT,
                                         env={**os.environ, "PYTHONPATH": str(ROOT)}).stdout)
        eager, streamed = measure(path, False), measure(path, True)
    print(json.dumps({"recording": info, "imports_only": base, "eager": eager, "streamed": streamed,
                      "ratio_peak_streamed_over_eager": streamed["peak_rss_MB"] / eager["peak_rss_MB"]},
                     indent=1))
    print("(machine shared by 8 engineers: loaded)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
