"""Campaigns: many flights (Monte Carlo draws, scenario sweeps) on one engine, a local process pool or a Dask
cluster (docs/design.md, "Campaigns").

``engine``  the engine (local pool or Dask), results as they complete
``montecarlo``  ``fahex-sitl montecarlo``: one scenario over random draws of the uncertain parameters
``spec``    campaign files: the cross product of scenarios, vehicles, boxes, failure schedules and seeds
``flight``  one flight's row (nonlinear closed loop, optional linearised sector check)
``store``   rows appended as they complete, reruns skip them; Parquet and CSV tables
``report``  per-combination summary, the μ comparison, figures
``run``     ``fahex-sitl campaign``

Its speed figures (``fahex-sitl bench --campaign``) are in :mod:`fahex_sitl.perf.campaign`.
"""
