"""Headless Chromium (Debian's ``chromium``) opening the project's viewer page
``docs/live_viewer.html`` against a live view, driven over the DevTools protocol (a websockets
client): navigate, wait until the page has drawn a sample, read its title, take a screenshot.

``python tests/chromium_page.py [OUT.png]`` makes the figure of docs/visualisation.md
(default ``docs/live_viewer.png``): a paused ``tether simulate backswing --live`` held at
t = 250 s, and the page connected to it.
"""
from __future__ import annotations

import base64
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "live_viewer.html"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--hide-scrollbars", "--window-size=900,560"]


def chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        p = shutil.which(name)
        if p:
            return p
    return None


class Browser:
    """One headless Chromium with a fresh profile; :meth:`page` gives a DevTools session."""

    def __init__(self, exe: str, timeout: float = 60.0):
        self.profile = tempfile.mkdtemp(prefix="tether_chromium_")
        self.proc = subprocess.Popen([exe, *FLAGS, f"--user-data-dir={self.profile}",
                                      "--remote-debugging-port=0", "about:blank"],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        end = time.monotonic() + timeout
        self.port = None
        while time.monotonic() < end:
            line = self.proc.stderr.readline()
            m = re.search(r"DevTools listening on ws://[^:]+:(\d+)/", line)
            if m:
                self.port = int(m.group(1))
                break
            if not line and self.proc.poll() is not None:
                break
        if self.port is None:
            self.close()
            raise RuntimeError("chromium did not start its DevTools server")

    def page(self):
        with urllib.request.urlopen(f"http://127.0.0.1:{self.port}/json/list", timeout=10) as r:
            targets = json.load(r)
        ws = next(t["webSocketDebuggerUrl"] for t in targets if t["type"] == "page")
        return Page(ws)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        shutil.rmtree(self.profile, ignore_errors=True)


class Page:
    def __init__(self, ws_url: str):
        from websockets.sync.client import connect

        self._conn = connect(ws_url, max_size=None, open_timeout=30)
        self.ws = self._conn.__enter__()
        self.n = 0

    def send(self, method: str, **params):
        self.n += 1
        cid = self.n
        self.ws.send(json.dumps({"id": cid, "method": method, "params": params}))
        while True:
            m = json.loads(self.ws.recv(timeout=60))
            if m.get("id") == cid:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m.get("result", {})

    def navigate(self, url: str) -> None:
        self.send("Page.enable")
        self.send("Emulation.setDeviceMetricsOverride", width=900, height=540, deviceScaleFactor=1, mobile=False)
        self.send("Page.navigate", url=url)

    def evaluate(self, expr: str):
        return self.send("Runtime.evaluate", expression=expr, returnByValue=True)["result"].get("value")

    def wait_for(self, expr: str, timeout: float = 30.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            v = self.evaluate(expr)
            if v:
                return v
            time.sleep(0.1)
        raise TimeoutError(f"the page never satisfied {expr}; title {self.evaluate('document.title')!r}")

    def screenshot(self, path) -> bytes:
        data = base64.b64decode(self.send("Page.captureScreenshot", format="png")["data"])
        Path(path).write_bytes(data)
        return data

    def close(self) -> None:
        self._conn.__exit__(None, None, None)


def view(ws_url: str, out_png, *, exe: str | None = None, t_min: float = 0.0) -> dict:
    """Open the viewer page on ``ws_url`` until it drew a sample at t >= t_min; screenshot to
    ``out_png``; returns the page's title fields {t, points, frames} and its status text."""
    exe = exe or chromium()
    if exe is None:
        raise RuntimeError("no chromium")
    b = Browser(exe)
    try:
        p = b.page()
        try:
            p.navigate(PAGE.as_uri() + "?ws=" + ws_url)
            title = p.wait_for(f"(() => {{ const m = document.title.match(/t=([0-9.e+-]+) points=(\\d+) "
                               f"frames=(\\d+)/); return m && +m[1] >= {t_min} ? document.title : null; }})()")
            time.sleep(0.3)  # let the canvas settle
            p.screenshot(out_png)
            status = p.evaluate("document.getElementById('status').textContent")
            points = json.loads(p.evaluate("JSON.stringify(state.points)"))
        finally:
            p.close()
    finally:
        b.close()
    m = re.search(r"t=([0-9.e+-]+) points=(\d+) frames=(\d+)", title)
    return {"t": float(m.group(1)), "points": int(m.group(2)), "frames": int(m.group(3)), "status": status,
            "xyz": [(q.get("x", 0.0), q.get("y", 0.0), q.get("z", 0.0)) for q in points]}


def main(argv: list[str]) -> int:
    sys.path.insert(0, str(ROOT / "tests"))
    from foxglove_client import FoxgloveClient, live_url

    out = Path(argv[0]) if argv else ROOT / "docs" / "live_viewer.png"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-m", "tether_cli.main", "simulate", "backswing", "--k1n", "-0.275",
                          "--k2n", "101.08", "--t-end", "800", "--pace", "50", "--live", "127.0.0.1:0", "--no-progress"],
                         stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    try:
        url = live_url(p)
        c = FoxgloveClient(url)
        c.wait_advertised(["/tether/live/outputs"], ["pause"])
        c.subscribe(["/tether/live/outputs"])
        c.pump(lambda: any(m.data["t"] >= 250.0 for m in c.messages), timeout=120)
        held = c.call("pause")
        info = view(url, out)
        c.call("resume")
        c.close()
    finally:
        p.terminate()
        p.wait(30)
    info.pop("xyz")
    print(f"{out}: {held['message']}; page: {info}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
