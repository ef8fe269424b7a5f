"""The plant of a run: :func:`load_plant` (the one loader, for ``tether simulate``, the
bridge and the optimiser's workers) and the cache/rewind that lets the optimiser re-use one
FMU instance for hundreds of runs.

A plant loaded by :func:`plant_for` is kept (one per FMU file and parameter set) with its
t = 0 FMU state; the next run with the same plant parameters rewinds it by ``set_state``
instead of re-instantiating. A caller may also pass its own plant (a
:class:`fmu_tether.host.PlantFMU` at t = 0 or previously used here).
"""
from __future__ import annotations

import atexit
import json
import weakref
from pathlib import Path

from cosim.config import RunConfig
from fmu_tether.host import PlantError, PlantFMU, ensure_fmu
from fmu_tether.params import ParameterError, resolve


def P_resolve(cfg: RunConfig) -> dict:
    """The FMU's resolved parameters of ``cfg`` (scenario preset + :meth:`RunConfig.fmu_overrides`)."""
    return resolve(cfg.scenario, cfg.fmu_overrides(), cfg.n)


class PlantLoadError(ValueError):
    """The FMU of a run cannot be loaded (missing file, not an FMU, wrong bead count); the
    message is one line naming the file and the cause."""


#: plant -> (parameter key, t = 0 state): rewind instead of re-instantiating
_T0: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
#: (fmu path, n, parameter key) -> plant, kept for later calls without an explicit plant
_CACHE: dict = {}
_CACHE_MAX = 2


def param_key(cfg: RunConfig) -> str:
    """The plant parameters of ``cfg`` as a string (plants with equal keys are interchangeable)."""
    return json.dumps({"scenario": cfg.scenario, "values": cfg.plant_values(), "fmu": cfg.fmu_overrides(), "n": cfg.n},
                      sort_keys=True)


def fmu_path(cfg: RunConfig) -> Path:
    """The FMU for ``cfg``: ``cfg.fmu`` or the cached build for ``cfg.n`` beads."""
    if cfg.fmu:
        p = Path(cfg.fmu)
        if not p.is_file():
            raise PlantLoadError(f"FMU not found: {p}")
        return p
    return Path(ensure_fmu(n=cfg.n))


def load_plant(cfg: RunConfig, instance_name: str = "plant") -> PlantFMU:
    """A :class:`fmu_tether.host.PlantFMU` for ``cfg``'s scenario and overrides, at t = 0.

    Raises ``ParameterError`` (a bad plant parameter, named by the FMU) or
    :class:`PlantLoadError` (missing/invalid FMU file, bead count other than ``cfg.n``)."""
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


def clear_cache() -> None:
    """Release the plants kept for re-use (also run at interpreter exit, so no FMU instance is
    left to be freed during interpreter finalisation)."""
    while _CACHE:
        _CACHE.pop(next(iter(_CACHE))).close()


atexit.register(clear_cache)


def plant_for(cfg: RunConfig, plant: PlantFMU | None = None) -> PlantFMU:
    """A plant at t = 0 for ``cfg``: the given one rewound, a cached one rewound, or a new one
    (then cached). ValueError if the given plant has other plant parameters."""
    key = param_key(cfg)
    if plant is None:
        ck = (str(fmu_path(cfg)), cfg.n, key)
        plant = _CACHE.get(ck)
        if plant is None:
            plant = load_plant(cfg)
            while len(_CACHE) >= _CACHE_MAX:
                _CACHE.pop(next(iter(_CACHE))).close()
            _CACHE[ck] = plant
            return plant
    saved = _T0.get(plant)
    if saved is None:
        if plant.time_ns != 0:
            raise ValueError("the plant given to simulate() is not at t = 0 and has no saved initial state")
        if getattr(plant, "params", None) is not None and dict(plant.params) != P_resolve(cfg):
            raise ValueError("the plant given to simulate() was instantiated with other plant parameters "
                             "than the run's; load a new one")
        _T0[plant] = (key, plant.get_state())
        return plant
    if saved[0] != key:
        raise ValueError("the plant given to simulate() was instantiated with other plant parameters; "
                         "load a new one (plant parameters are fixed after FMU initialisation)")
    plant.set_state(saved[1])
    return plant
