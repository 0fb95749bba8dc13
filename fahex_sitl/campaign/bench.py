"""Old path of :mod:`fahex_sitl.perf.campaign` (kept while the other parts of the restructure move to it)."""

from ..perf.campaign import bench_campaign, bench_flights  # noqa: F401
