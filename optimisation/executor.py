"""One interface for running many closed-loop evaluations: local processes or a Dask cluster.

    ex = make_executor(workers=2)                 # local process pool (default: all cores)
    ex = make_executor(scheduler="tcp://host:8786")   # a running dask.distributed scheduler
    results = ex.map(evaluate_config, [cfg.to_item() ...])   # order preserved
    ex.close()

Work items and results are plain data (dicts of str/float/bool/None built from
:class:`cosim.config.RunConfig`), so nothing read from a file is ever unpickled and a
worker on another machine needs only this package installed.

Each worker process keeps its loaded plants (``PlantFMU`` instances, one per distinct plant
parameter set and concurrently running evaluation) in the process's plant pool,
:data:`cosim.plants.POOL`: the FMU is extracted, instantiated and its numba kernel compiled once
per worker, and every later evaluation is a rewind to t = 0 plus a run
(:func:`cosim.loop.simulate` with ``plant=``). The local pool warms it in its initializer; on
Dask it fills on a worker's first task (or through ``warm``).
"""
from __future__ import annotations

import asyncio

import concurrent.futures as cf
import ctypes
import math
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Iterable

from cosim.config import RunConfig

# cosim.loop and cosim.plants (numba, the plant) are imported where a plant is used: a command
# that refuses its options, or a parent that only hands work to its workers, does not load them


# ----------------------------------------------------------------------------- work items
def config_to_item(cfg: RunConfig) -> dict:
    """A RunConfig as a plain dict (the work item sent to a worker)."""
    return cfg.to_dict()


def item_to_config(item: dict) -> RunConfig:
    """Rebuild (and validate) a RunConfig from a work item; unknown keys are an error."""
    if isinstance(item, RunConfig):
        return item
    if not isinstance(item, dict):
        raise TypeError(f"work item must be a dict, not {type(item).__name__}")
    return RunConfig(**item).validate()


def loaded_plants() -> int:
    """Number of plants loaded in this worker process (for tests and diagnostics)."""
    from cosim.plants import POOL

    return POOL.count()


def worker_info(_: Any = None) -> dict:
    """pid and number of loaded plants of the worker that runs this (tests, diagnostics)."""
    return {"pid": os.getpid(), "plants": loaded_plants()}


# ----------------------------------------------------------------------------- the evaluation
def evaluate_config(item: dict) -> dict:
    """Run one closed-loop case and return its criteria as plain data.

    ``item`` is a :func:`config_to_item` dict. Returns ``{"J_E", "J_L", "diverged",
    "diverged_at", "message", "steps", "wall", "pid"}``; criteria of a diverged run are NaN
    (the optimiser turns them into a penalty). Bad input raises ValueError in the caller.
    """
    from cosim.loop import simulate
    from cosim.plants import POOL

    cfg = item_to_config(item)
    t0 = time.perf_counter()
    with POOL.borrow(cfg) as plant:
        res = simulate(cfg, plant=plant)
    diverged = bool(res.diverged)
    J_E, J_L = float(res.J_E), float(res.J_L)
    if not (math.isfinite(J_E) and math.isfinite(J_L)):
        diverged = True
    at = getattr(res, "diverged_at", None)
    return {
        "J_E": J_E if not diverged else math.nan,
        "J_L": J_L if not diverged else math.nan,
        "diverged": diverged,
        "diverged_at": (float(at) if at is not None else None),
        "message": str(getattr(res, "message", "") or ""),
        "steps": int(getattr(res, "steps", 0) or 0),
        "wall": time.perf_counter() - t0,
        "pid": os.getpid(),
    }


def preflight(cfg: RunConfig) -> None:
    """Load and close ``cfg``'s plant in this process, so that a missing or invalid FMU or a bad
    plant parameter is one clear error here rather than a dead worker pool.
    Raises ``PlantError``/``ParameterError``/``FileNotFoundError``/``ValueError``."""
    from cosim.plants import POOL

    with POOL.borrow(cfg):  # kept loaded (closing and re-loading FMUs is what we avoid)
        pass


def _init_worker(warm_items: list[dict]) -> None:
    """Pool initializer: load (and JIT) the plants of ``warm_items`` once in this worker."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops the pool
    _die_with_parent()
    _warm(warm_items)


def _die_with_parent() -> None:
    """Linux: SIGTERM this worker when the process that started it dies (even by SIGKILL), so a
    killed optimiser leaves no idle workers behind. Elsewhere a no-op."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
        if os.getppid() == 1:  # the parent died before prctl
            os._exit(1)
    except (OSError, AttributeError):  # pragma: no cover - no prctl: rely on the pool's shutdown
        pass


def _warm(warm_items: list[dict]) -> None:
    from cosim.plants import POOL

    for item in warm_items:
        with POOL.borrow(item_to_config(item)):
            pass


def _started(delay: float) -> int:
    time.sleep(delay)
    return os.getpid()


def warm(item: dict) -> dict:
    """Load the plant of ``item`` in the worker that runs this; returns :func:`worker_info`."""
    from cosim.plants import POOL

    with POOL.borrow(item_to_config(item)):
        pass
    return worker_info()


# ----------------------------------------------------------------------------- executors
class Executor:
    """``map(fn, items) -> list`` (order preserved) and ``close()``; a context manager."""

    kind = "abstract"
    workers = 1

    def map(self, fn: Callable, items: Iterable) -> list:  # pragma: no cover - interface
        raise NotImplementedError

    def close(self) -> None:  # pragma: no cover - interface
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def describe(self) -> str:
        return f"{self.kind} ({self.workers} worker{'s' if self.workers != 1 else ''})"


class SerialExecutor(Executor):
    """In this process, one item after the other (``workers=0``): debugging and baselines."""

    kind = "serial"

    def __init__(self, warm_items: list[dict] | None = None):
        self.workers = 1
        _warm(list(warm_items or []))

    def map(self, fn, items):
        """Ctrl-C is deferred to the end of the running evaluation: raised inside the FMU's
        own Python code it would look like a failed step, not an interrupt."""
        if threading.current_thread() is not threading.main_thread():
            return [fn(it) for it in items]
        hit = []
        old = signal.signal(signal.SIGINT, lambda *a: hit.append(1))
        try:
            out = []
            for it in items:
                out.append(fn(it))
                if hit:
                    raise KeyboardInterrupt
            return out
        finally:
            signal.signal(signal.SIGINT, old)

    def close(self):
        pass


class LocalExecutor(Executor):
    """A pool of local worker processes (spawned: a clean interpreter with no inherited FMU,
    DDS or thread state); each keeps its loaded plants between evaluations."""

    kind = "local"

    def __init__(self, workers: int | None = None, warm_items: list[dict] | None = None):
        n = workers if workers else (os.cpu_count() or 1)
        if n < 1:
            raise ValueError(f"workers must be >= 1, not {n}")
        self.workers = n
        self._pool = cf.ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn"),
                                            initializer=_init_worker, initargs=(list(warm_items or []),))
        # start the workers now with SIGINT ignored (inherited through spawn/exec): Ctrl-C is
        # the parent's business -- it stops the pool -- and never lands inside an FMU call
        main = threading.current_thread() is threading.main_thread()
        old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:
            self.start()
        except BaseException:
            self.terminate()
            raise
        finally:
            if main:
                signal.signal(signal.SIGINT, old)

    def start(self, timeout: float = 120.0) -> int:
        """Start every worker process now (each runs the initializer: FMU load + JIT), so that
        timings of later maps exclude start-up. Returns the number of distinct workers seen."""
        t_end = time.monotonic() + timeout
        pids: set[int] = set()
        while len(pids) < self.workers and time.monotonic() < t_end:
            futs = [self._pool.submit(_started, 0.2) for _ in range(self.workers)]
            pids.update(f.result() for f in futs)
        return len(pids)

    def map(self, fn, items):
        items = list(items)
        if not items:
            return []
        futures = [self._pool.submit(fn, it) for it in items]
        try:
            return [f.result() for f in futures]
        except Exception:
            for f in futures:
                f.cancel()
            raise
        except BaseException:  # KeyboardInterrupt / SystemExit: stop the workers at once
            self.terminate()
            raise

    def terminate(self) -> None:
        """Kill the worker processes now (running evaluations are lost) and drop the pool."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        procs = list((getattr(pool, "_processes", None) or {}).values())
        for pr in procs:
            if pr.is_alive():
                pr.terminate()
        for pr in procs:
            pr.join(timeout=5.0)
        pool.shutdown(wait=False, cancel_futures=True)

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


#: seconds a --scheduler address gets to accept a connection and send Dask's handshake
PROBE_TIMEOUT = 5.0
#: a Dask handshake message is a few hundred bytes; a first frame-length field beyond this is
#: not Dask's (an HTTP reply read as a length made Dask try to allocate 3 EiB)
_MAX_HANDSHAKE = 1 << 20


def probe_scheduler(address: str, timeout: float = PROBE_TIMEOUT) -> None:
    """RuntimeError (one line) unless ``address`` (``tcp://host:port`` or ``host:port``) accepts
    a TCP connection and sends what a Dask scheduler sends first -- its handshake, unasked: the
    message's byte count (u64) then its frame count (u64), then the frames -- within ``timeout``
    seconds. A refused port
    fails at once, an address that accepts and never answers (or waits for a request, as an
    HTTP server does) after ``timeout``, a server whose first bytes are no plausible Dask
    frame header at once. Other schemes (tls://, ws://, inproc://) are left to Dask."""
    import socket
    import struct as _struct
    from urllib.parse import urlsplit

    text = str(address)
    if "://" in text and not text.startswith("tcp://"):
        return
    u = urlsplit(text if "://" in text else "tcp://" + text)
    try:
        host, port = u.hostname, u.port
    except ValueError:
        host = port = None
    if not host or port is None:
        raise RuntimeError(f"--scheduler {address!r} is not host:port or tcp://host:port")
    try:
        sock = socket.create_connection((host, port), timeout=timeout)
    except socket.timeout:
        raise RuntimeError(f"the Dask scheduler at {address} did not accept a connection within {timeout:g} s") from None
    except OSError as e:
        raise RuntimeError(f"cannot connect to the Dask scheduler at {address}: {e.strerror or e}") from None
    try:
        sock.settimeout(timeout)
        head = b""
        while len(head) < 16:
            try:
                b = sock.recv(16 - len(head))
            except socket.timeout:
                raise RuntimeError(f"{address} accepted the connection but sent no Dask handshake within "
                                   f"{timeout:g} s: not a Dask scheduler (or a hung one)") from None
            except OSError as e:
                raise RuntimeError(f"{address} closed the connection: {e.strerror or e}") from None
            if not b:
                raise RuntimeError(f"{address} closed the connection without a Dask handshake: "
                                   "not a Dask scheduler")
            head += b
    finally:
        sock.close()
    total, n_frames = _struct.unpack("<QQ", head)
    if not (16 <= total <= _MAX_HANDSHAKE and 1 <= n_frames <= 64):
        raise RuntimeError(f"{address} answered {head[:12]!r}..., not a Dask handshake: not a Dask scheduler")


class DaskExecutor(Executor):
    """Evaluations on a dask.distributed cluster given by its scheduler address (or a Client).

    Tasks are submitted with ``pure=False`` (every evaluation runs) and gathered in order. Each
    Dask worker process keeps its plants in this module's cache, like a local worker.
    """

    kind = "dask"

    def __init__(self, scheduler: Any, warm_items: list[dict] | None = None, timeout: float = 30.0):
        try:
            from distributed import Client
        except ImportError as e:  # pragma: no cover - dask is an optional extra
            raise RuntimeError("--scheduler needs dask.distributed: pip install 'tether-sim[dask]'") from e
        if isinstance(scheduler, Client):
            self.client, self._own = scheduler, False
        else:
            probe_scheduler(scheduler, min(timeout, PROBE_TIMEOUT))
            try:
                self.client, self._own = Client(scheduler, timeout=timeout), True
            except (OSError, asyncio.TimeoutError) as e:
                raise RuntimeError(f"cannot connect to the Dask scheduler at {scheduler}: "
                                   f"{' '.join(str(e).split()) or type(e).__name__}") from None
            except MemoryError:  # a length field of a stranger's reply taken for a frame size
                raise RuntimeError(f"{scheduler} answered, but not as a Dask scheduler") from None
        info = self.client.scheduler_info()
        self.workers = max(1, sum(w.get("nthreads", 1) for w in info.get("workers", {}).values()))
        self.address = self.client.scheduler.address
        for item in warm_items or []:
            self.client.run(warm, item)

    def describe(self) -> str:
        return f"dask {self.address} ({self.workers} worker threads)"

    def map(self, fn, items):
        items = list(items)
        if not items:
            return []
        futures = [self.client.submit(fn, it, pure=False) for it in items]
        try:
            return self.client.gather(futures)
        finally:
            for f in futures:
                f.release()

    def close(self):
        if self._own and self.client is not None:
            self.client.close()
        self.client = None


def make_executor(workers: int | None = None, scheduler: Any = None,
                  warm: RunConfig | list | None = None, connect_timeout: float = 20.0) -> Executor:
    """The executor for ``--workers N`` (local processes; 0 = in this process, None = all
    cores) or ``--scheduler ADDRESS`` (a Dask scheduler, e.g. ``tcp://10.0.0.5:8786``, or a
    ``distributed.Client``). ``warm``: RunConfig(s) whose plants every worker loads up front.
    ``connect_timeout`` [s]: how long to try to reach the scheduler."""
    if scheduler is not None and workers is not None:
        raise ValueError("give --workers or --scheduler, not both")
    if isinstance(warm, RunConfig):
        warm = [warm]
    items = [config_to_item(c) if isinstance(c, RunConfig) else c for c in (warm or [])]
    if scheduler is not None:
        return DaskExecutor(scheduler, warm_items=items, timeout=connect_timeout)
    if workers == 0:
        return SerialExecutor(warm_items=items)
    if workers is not None and workers < 0:
        raise ValueError(f"--workers must be >= 0, not {workers}")
    return LocalExecutor(workers, warm_items=items)
