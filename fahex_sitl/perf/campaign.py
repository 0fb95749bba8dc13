"""``fahex-sitl bench --campaign``: the campaign engine's speed (figures printed, never asserted in tests).

* ``campaign_flights_per_s_1`` / ``_2``: flights per second of the local pool with one and two worker processes,
  the whole run timed (pool start included) over ``flights`` flights of the shipped ``hover_pulse`` scenario
  (4 s simulated, the μ campaign's flight) with the ±20 % box; ``campaign_scaling_efficiency``: rate₂ / (2 rate₁),
  of each pair of runs (1 and 2 workers run back to back, so both see the same load on the machine).
* ``campaign_cpu_ms_per_flight_1`` / ``_2``: CPU time of the pool's worker processes per flight, with one and two
  workers: the work the engine does per flight, which other jobs on the machine do not change (the wall-clock
  figures above they do).
* ``campaign_ms_per_flight_in_process``: the same flights called in a loop in this process.
* ``campaign_overhead_ms_per_flight_dask``: per flight on a Dask ``LocalCluster`` of one worker process, one flight
  per task (the worst case), minus in-process (the client connected before the clock starts: once per campaign);
  ``_dask_chunked``: with the engine's chunks; ``_local_pool``: the local pool of one process (its start included),
  minus in-process.

Each figure: median of ``runs`` runs (at least 5), with the min and max beside it
(:func:`fahex_sitl.perf.bench.spread`).
"""

from __future__ import annotations

import time
from importlib.resources import files
from pathlib import Path

__all__ = ["bench_campaign", "bench_flights"]


def bench_flights(n: int) -> list:
    """``n`` flights of the shipped hover_pulse campaign scenario, ±20 % on the ten parameters."""
    from ..campaign.spec import Box, Campaign, flights

    scn = Path(str(files("fahex_sitl") / "data" / "campaigns" / "hover_pulse.yaml"))
    c = Campaign(name="bench", scenarios=(scn.name,), draws=n, boxes=(Box(name="p20", spread=0.2),))
    return flights(scn.parent / "bench.yaml", c)


def _cpu_children() -> float:
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _timed_run(engine, items) -> float:
    from ..campaign.flight import fly_many

    t0 = time.perf_counter()
    n = sum(1 for _ in engine.run(fly_many, items))
    assert n == len(items)
    return time.perf_counter() - t0


def _pool_run(workers: int, items) -> tuple[float, float]:
    """Wall seconds and the pool processes' CPU seconds (reaped children) of one run on a local pool."""
    from ..campaign.engine import Engine

    c0 = _cpu_children()
    wall = _timed_run(Engine(workers=workers, pool=True), items)
    return wall, _cpu_children() - c0


def bench_campaign(flights: int = 96, runs: int = 5, bar=None) -> dict:
    """The figures of the module docstring; ``bar``: a progress bar (tqdm) advanced once per run and once for the
    Dask runs."""
    from ..campaign.engine import Engine
    from ..campaign.flight import fly_many
    from .bench import spread

    items = bench_flights(flights)
    fly_many(items[:2])  # compile / load the numba cache, build the caches of this process
    r1, r2, eff, inproc, pool1, cpu1, cpu2 = [], [], [], [], [], [], []
    if bar is not None:
        bar.total = runs + 1
        bar.set_description("bench --campaign: local pool, 1 and 2 workers")
    for i in range(runs):
        t_in = _timed_run(Engine(workers=1), items)
        if i % 2:  # alternate which of the pair goes first: neither always meets the other jobs' start or end
            t2, c2 = _pool_run(2, items)
            t1, c1 = _pool_run(1, items)
        else:
            t1, c1 = _pool_run(1, items)
            t2, c2 = _pool_run(2, items)
        inproc.append(1e3 * t_in / flights)
        pool1.append(1e3 * (t1 - t_in) / flights)
        r1.append(flights / t1)
        r2.append(flights / t2)
        eff.append(r2[-1] / (2.0 * r1[-1]))
        cpu1.append(1e3 * c1 / flights)
        cpu2.append(1e3 * c2 / flights)
        if bar is not None:
            bar.update()
    if bar is not None:
        bar.set_description("bench --campaign: Dask")
    out = {"campaign_flights": flights, **spread("campaign_flights_per_s_1", r1),
           **spread("campaign_flights_per_s_2", r2), **spread("campaign_scaling_efficiency", eff),
           **spread("campaign_ms_per_flight_in_process", inproc),
           **spread("campaign_overhead_ms_per_flight_local_pool", pool1),
           **spread("campaign_cpu_ms_per_flight_1", cpu1), **spread("campaign_cpu_ms_per_flight_2", cpu2)}
    out.update(_dask_overhead(items, runs, inproc))
    if bar is not None:
        bar.update()
    return out


def _dask_overhead(items: list, runs: int, inproc: list[float]) -> dict:
    import statistics

    from distributed import Client, LocalCluster

    from ..campaign.engine import Engine
    from .bench import spread

    base = statistics.median(inproc)
    one, chunked = [], []
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster, \
            Client(cluster) as client:
        client.run(_warm)
        for _ in range(runs):
            for chunk, sink in ((1, one), (None, chunked)):
                with Engine(cluster.scheduler_address, chunk=chunk) as e:
                    e.slots()  # connected before the clock starts: the connection is per campaign, not per flight
                    sink.append(1e3 * _timed_run(e, items) / len(items) - base)
    return {**spread("campaign_overhead_ms_per_flight_dask", one),
            **spread("campaign_overhead_ms_per_flight_dask_chunked", chunked)}


def _warm() -> None:
    """On the Dask worker: load the numba cache and the scenario once, as a long campaign would have."""
    from ..campaign.flight import fly_many

    fly_many(bench_flights(1))
