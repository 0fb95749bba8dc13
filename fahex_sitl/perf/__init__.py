"""Speed and endurance figures, measured as a user would see them (printed, never asserted on in tests).

- :mod:`.suite`: :func:`~.suite.run_benchmarks`, behind ``fahex-sitl bench`` (every figure a median of several
  runs with its min and max, :func:`~.bench.spread`);
- :mod:`.bench`: the physics and the closed loop in this process;
- :mod:`.bench_sitl`: the SITL daemon from a ground station over loopback UDP (upload, command round trips,
  telemetry rates, real-time factor, vehicles at 1×);
- :mod:`.campaign`: the campaign engine (``fahex-sitl bench --campaign``);
- :mod:`.soak`: hours of looping missions as fast as possible, memory and clocks recorded
  (``fahex-sitl bench --soak``), with its pass criterion;
- :mod:`.sitl_process`: the SITL subprocess they measure, and their missions.

Their ground station is :class:`fahex_sitl.testing.gcs.Gcs`, the same client the tests use.
"""
