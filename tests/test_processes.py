"""The worker pool every command uses (:class:`fahex_sitl.processes.WorkerPool`): results as a serial map gives them,
a job's exception raised in the caller, a dead worker reported, and no hang when jobs fail while others are
sending their results (what ``multiprocessing.Pool.terminate()`` could deadlock on)."""

from __future__ import annotations

import os
import signal

import pytest

from fahex_sitl.processes import WorkerPool


def square(x):
    return x * x


def fail_on_odd(x):
    if x % 2:
        raise ValueError(f"job {x} failed")
    return [x] * 2000         # a result of several pipe buffers: the error lands while others are being sent


def die(x):
    if x == 3:
        os.kill(os.getpid(), signal.SIGKILL)
    return x


def test_results_match_a_serial_map():
    jobs = list(range(40))
    with WorkerPool(square, 2) as pool:
        assert list(pool.imap(jobs)) == [square(j) for j in jobs]
    with WorkerPool(square, 3) as pool:
        assert sorted(pool.imap_unordered(jobs)) == sorted(square(j) for j in jobs)


def test_a_failing_job_raises_in_the_caller_and_the_pool_stops():
    for _ in range(8):        # the failures race the other workers' results every time
        with pytest.raises(ValueError, match="failed"):
            with WorkerPool(fail_on_odd, 2) as pool:
                for _ in pool.imap_unordered(range(20)):
                    pass
        assert not pool._workers      # closed: every worker joined


def test_a_dead_worker_is_an_error_not_a_hang():
    with pytest.raises(RuntimeError, match="died"):
        with WorkerPool(die, 2) as pool:
            list(pool.imap_unordered(range(8)))
