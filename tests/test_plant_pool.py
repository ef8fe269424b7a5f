"""The one pool of loaded plants (cosim.plants.POOL), used by tether simulate, the mission and the
optimiser's workers: re-use by rewinding, one instance per concurrent run, a plant whose run
raised is dropped, the size bound, and the same results as a fresh plant."""
import threading

import pytest

from cosim import loop as cosim_loop
from cosim import plants
from cosim.config import RunConfig


def cfg(t_end=2.0, engine=None, **over) -> RunConfig:
    return RunConfig(scenario="backswing", n=20, t_end=t_end, overrides=over, engine=engine).validate()


ENGINES = pytest.mark.parametrize("engine", ["model", "fmu"])


@pytest.fixture()
def pool():
    p = plants.PlantPool(size=2)
    try:
        yield p
    finally:
        p.clear()


@ENGINES
def test_a_returned_plant_is_reused_rewound(pool, engine):
    with pool.borrow(cfg(engine=engine)) as a:
        assert a.engine == engine
        r1 = cosim_loop.simulate(cfg(engine=engine), plant=a)
    assert pool.count() == 1
    with pool.borrow(cfg(engine=engine)) as b:
        assert b is a and b.time_ns == 0  # rewound on checkout
        r2 = cosim_loop.simulate(cfg(engine=engine), plant=b)
    assert (r1.J_E, r1.J_L) == (r2.J_E, r2.J_L)
    with pool.borrow(cfg(engine=engine, D_T=100.0)) as c:  # other plant parameters: another instance
        assert c is not a
    with pool.borrow(cfg(engine="fmu" if engine == "model" else "model")) as d:  # the other engine: another
        assert d is not a and d.engine != engine


def test_concurrent_borrowers_get_their_own_instances(pool):
    got, barrier = [], threading.Barrier(2)

    def run():
        with pool.borrow(cfg()) as p:
            got.append(p)
            barrier.wait(timeout=120)  # both checked out at once

    threads = [threading.Thread(target=run) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert len(got) == 2 and got[0] is not got[1]
    assert pool.count() == 2 and pool.busy == 0


@ENGINES
def test_a_plant_whose_run_raised_is_closed_and_the_size_is_bounded(pool, engine):
    with pytest.raises(RuntimeError):
        with pool.borrow(cfg(engine=engine)) as p:
            raise RuntimeError("the run failed")
    assert pool.count() == 0 and p.closed
    kept = []
    for d in (10.0, 20.0, 30.0):  # three parameter sets, size 2: the oldest is closed
        with pool.borrow(cfg(engine=engine, D_T=d)) as q:
            kept.append(q)
    assert pool.count() == 2 and kept[0].closed and not kept[2].closed


def test_simulate_borrows_from_the_process_pool_and_gives_back():
    plants.clear_cache()
    before = plants.POOL.count()
    r1 = cosim_loop.simulate(cfg())
    assert plants.POOL.count() == before + 1 and plants.POOL.busy == 0
    r2 = cosim_loop.simulate(cfg())  # the same instance, rewound
    assert plants.POOL.count() == before + 1
    fresh = plants.load_plant(cfg())
    try:
        r3 = cosim_loop.simulate(cfg(), plant=fresh)
    finally:
        fresh.close()
    assert (r1.J_E, r1.J_L) == (r2.J_E, r2.J_L) == (r3.J_E, r3.J_L)
    plants.clear_cache()
    assert plants.POOL.count() == 0
