"""Independent design and analysis computations run in order, one per core (a process pool) or serially."""

from __future__ import annotations

import os
from typing import Any, Callable, Sequence

__all__ = ["n_workers", "map_in_order"]


def n_workers(workers: int | None, n_jobs: int) -> int:
    """``workers`` (at least 1), or by default one per core but no more than there are jobs."""
    return min(os.cpu_count() or 1, n_jobs) if workers is None else max(1, int(workers))


def map_in_order(fn: Callable[[Any], Any], jobs: Sequence, workers: int,
                 step: Callable[[Any, Any], None] | None = None) -> list:
    """``[fn(job) for job in jobs]``, in job order whatever finishes first; ``step(job, result)`` after each.

    With more than one worker the jobs run in a process pool (:class:`~fahex_sitl.processes.WorkerPool`; ``fn`` must
    be a module-level function); the results do
    not depend on where they ran.
    """
    out: list = []
    if workers > 1:
        from ..processes import WorkerPool

        with WorkerPool(fn, min(workers, len(jobs))) as pool:
            for job, r in zip(jobs, pool.imap(jobs)):
                out.append(r)
                if step is not None:
                    step(job, r)
        return out
    for job in jobs:
        out.append(fn(job))
        if step is not None:
            step(job, out[-1])
    return out
