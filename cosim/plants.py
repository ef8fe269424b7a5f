"""The plant of a run: :func:`load_plant` (the one loader, for ``tether simulate``, the
bridge and the optimiser's workers) and the one pool of loaded plants that lets a process re-use
an FMU instance for hundreds of runs.

:data:`POOL` (a :class:`PlantPool`) keeps idle plants per FMU file and plant parameter set, each
with its t = 0 FMU state; :meth:`PlantPool.borrow` checks one out for a run (thread-safe: every
concurrently running evaluation, e.g. Dask's worker threads, gets its own instance), rewound by
``set_state`` instead of re-instantiated, and takes it back afterwards (a plant whose run raised
is closed instead). :func:`cosim.loop.simulate`, the mission and the optimiser's workers all use
it. A caller may also pass its own plant (a :class:`fmu_tether.host.PlantFMU` at t = 0 or
previously used here): :func:`plant_for` rewinds it.
"""
from __future__ import annotations

import atexit
import json
import threading
import weakref
from collections import OrderedDict
from contextlib import contextmanager
from pathlib import Path

from cosim.config import RunConfig
from fmu_tether.host import PlantError, PlantFMU, ensure_fmu
from fmu_tether.inprocess import ModelPlant
from fmu_tether.params import ParameterError

#: at most this many idle plants (distinct parameter sets or concurrent runs) stay loaded
POOL_SIZE = 16


def resolved_parameters(cfg: RunConfig) -> dict:
    """The FMU's resolved parameters of ``cfg`` (scenario preset + :meth:`RunConfig.fmu_overrides`;
    resolved once per plant part, :attr:`cosim.config.PlantConfig.fmu_values`): a copy."""
    return dict(cfg.plant.fmu_values)


class PlantLoadError(ValueError):
    """The FMU of a run cannot be loaded (missing file, not an FMU, wrong bead count); the
    message is one line naming the file and the cause."""


#: plant -> (parameter key, t = 0 state): rewind instead of re-instantiating
_T0: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def param_key(cfg: RunConfig) -> str:
    """The plant parameters of ``cfg`` as a string (plants with equal keys are interchangeable)."""
    return json.dumps({"scenario": cfg.scenario, "values": cfg.plant_values(), "fmu": cfg.fmu_overrides(), "n": cfg.n,
                       "engine": cfg.plant.engine_used}, sort_keys=True)


#: one thread at a time finds (or builds) the FMU: its source hash parses the model's sources,
#: and ast.parse in two threads at once can fail in CPython 3.11 ("SystemError: AST constructor
#: recursion depth mismatch", python/cpython#106905), e.g. two runs borrowing their plants at once
_FIND_FMU = threading.Lock()


def fmu_path(cfg: RunConfig) -> Path:
    """The FMU for ``cfg``: ``cfg.fmu`` or the cached build for ``cfg.n`` beads."""
    if cfg.fmu:
        p = Path(cfg.fmu)
        if not p.is_file():
            raise PlantLoadError(f"FMU not found: {p}")
        return p
    with _FIND_FMU:
        return Path(ensure_fmu(n=cfg.n))


def load_plant(cfg: RunConfig, instance_name: str = "plant", engine: str | None = None):
    """The plant of ``cfg``'s scenario and overrides, at t = 0: a
    :class:`fmu_tether.inprocess.ModelPlant` (engine "model", the FMU's model in this process)
    or a :class:`fmu_tether.host.PlantFMU` (engine "fmu"), as ``engine`` or else
    :attr:`cosim.config.PlantConfig.engine_used` says (the bridge passes "fmu").

    Raises ``ParameterError`` (a bad plant parameter, named) or :class:`PlantLoadError`
    (missing/invalid FMU file, bead count other than ``cfg.n``)."""
    if (engine or cfg.plant.engine_used) == "model":
        # the controller decides the release: the plant's own rule is off (RunConfig.fmu_overrides)
        plant = ModelPlant(cfg.scenario, cfg.fmu_overrides(), cfg.n, instance_name=instance_name)
        _T0[plant] = (param_key(cfg), plant.get_state())
        return plant
    path = fmu_path(cfg)
    try:
        # the controller decides the release: the FMU's own rule is off (RunConfig.fmu_overrides)
        plant = PlantFMU(str(path), cfg.scenario, cfg.fmu_overrides(), instance_name=instance_name)
    except ParameterError:
        raise
    except PlantError as e:
        raise PlantLoadError(f"cannot load the FMU {path}: {e}") from None
    except (OSError, ValueError) as e:  # e.g. not a zip file: one clear message
        raise PlantLoadError(f"cannot load the FMU {path}: {type(e).__name__}: {e}") from None
    if plant.n != cfg.n:
        plant_n = plant.n
        plant.close()
        raise PlantLoadError(f"{path} was built for n = {plant_n} beads, the run asks for n = {cfg.n}")
    _T0[plant] = (param_key(cfg), plant.get_state())
    return plant


#: FMU instances of this process are loaded and closed one at a time: pythonfmu 0.7.0's runtime
#: keeps process-global Python state per loaded library copy, and instantiating or freeing two
#: at once from two threads is not something it was written for (a checked-out plant still
#: steps in its own thread)
_LIFECYCLE = threading.RLock()


def _close_quietly(plant) -> None:
    try:
        with _LIFECYCLE:
            plant.close()
    except Exception:  # noqa: BLE001 - closing a stale instance must not fail a run
        pass


class PlantPool:
    """Idle loaded plants of this process, keyed by FMU file and plant parameters (at most
    ``size`` of them, the least recently used closed first); thread-safe checkout."""

    def __init__(self, size: int = POOL_SIZE):
        self.size = size
        self.lock = threading.Lock()
        self.free: OrderedDict[tuple, list] = OrderedDict()  # key -> idle plants
        self.busy = 0

    @staticmethod
    def key(cfg: RunConfig) -> tuple:
        if cfg.plant.engine_used == "model":
            return ("model", cfg.n, param_key(cfg))
        return (str(fmu_path(cfg)), cfg.n, param_key(cfg))

    def count(self) -> int:
        """Plants loaded through the pool: idle and checked out."""
        with self.lock:
            return sum(len(v) for v in self.free.values()) + self.busy

    def take(self, cfg: RunConfig) -> PlantFMU:
        """An idle plant for ``cfg`` (rewound to t = 0) or a new one; the caller owns it."""
        key = self.key(cfg)
        with self.lock:
            idle = self.free.get(key)
            plant = idle.pop() if idle else None
            if idle is not None and not idle:
                del self.free[key]
        with _LIFECYCLE:
            return plant_for(cfg, plant) if plant is not None else load_plant(cfg)

    def give_back(self, cfg: RunConfig, plant: PlantFMU) -> None:
        """Keep ``plant`` (loaded for ``cfg``) for later runs; closes the oldest beyond ``size``."""
        stale = []
        with self.lock:
            key = self.key(cfg)
            self.free.setdefault(key, []).append(plant)
            self.free.move_to_end(key)
            while sum(len(v) for v in self.free.values()) > self.size:
                k, lst = next(iter(self.free.items()))
                stale.append(lst.pop(0))
                if not lst:
                    del self.free[k]
        for p in stale:
            _close_quietly(p)

    @contextmanager
    def borrow(self, cfg: RunConfig):
        """A plant at t = 0 for ``cfg`` for the duration of the ``with`` block, then kept (or
        closed, if the block raised: the plant may be in any state)."""
        with self.lock:
            self.busy += 1
        plant = None
        try:
            plant = self.take(cfg)
            yield plant
        except BaseException:
            if plant is not None:
                _close_quietly(plant)
            plant = None
            raise
        finally:
            with self.lock:
                self.busy -= 1
            if plant is not None:
                self.give_back(cfg, plant)

    def clear(self) -> None:
        """Close every idle plant."""
        with self.lock:
            plants = [p for lst in self.free.values() for p in lst]
            self.free.clear()
        for p in plants:
            _close_quietly(p)


#: the process's one pool of loaded plants
POOL = PlantPool()


@contextmanager
def checkout(cfg: RunConfig, plant: PlantFMU | None = None):
    """The plant of a run: the given one rewound (:func:`plant_for`), else one borrowed from
    :data:`POOL` for the duration of the ``with`` block."""
    if plant is not None:
        yield plant_for(cfg, plant)
        return
    with POOL.borrow(cfg) as p:
        yield p


def clear_cache() -> None:
    """Release the plants kept for re-use (also run at interpreter exit, so no FMU instance is
    left to be freed during interpreter finalisation)."""
    POOL.clear()


atexit.register(clear_cache)


def plant_for(cfg: RunConfig, plant: PlantFMU | None = None) -> PlantFMU:
    """A plant at t = 0 for ``cfg``: the given one rewound, or (none given) one taken from
    :data:`POOL`, which the caller then owns. ValueError if the given plant has other plant
    parameters."""
    key = param_key(cfg)
    if plant is None:
        return POOL.take(cfg)
    saved = _T0.get(plant)
    if saved is None:
        if plant.time_ns != 0:
            raise ValueError("the plant given to simulate() is not at t = 0 and has no saved initial state")
        if getattr(plant, "params", None) is not None and dict(plant.params) != resolved_parameters(cfg):
            raise ValueError("the plant given to simulate() was instantiated with other plant parameters "
                             "than the run's; load a new one")
        _T0[plant] = (key, plant.get_state())
        return plant
    if saved[0] != key:
        raise ValueError("the plant given to simulate() was instantiated with other plant parameters; "
                         "load a new one (plant parameters are fixed after FMU initialisation)")
    plant.set_state(saved[1])
    return plant
