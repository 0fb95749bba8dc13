"""How the commands start their worker processes (the Monte Carlo and campaign pools, the design and the analysis).

Forking is fast, since the workers inherit the loaded flight code and numba's compiled functions, but it is safe only
from a process with a single thread: a lock that another thread held at the moment of the fork stays held in the
child for ever, and the pool then waits for ever. So the pools fork when the process has one thread (the usual
case: no progress thread is running) and spawn fresh interpreters otherwise.
"""

from __future__ import annotations

import multiprocessing
import threading

__all__ = ["pool_context"]


def pool_context():
    """The ``multiprocessing`` context to make a pool with: ``fork`` from a single-threaded process, else ``spawn``."""
    if threading.active_count() == 1 and "fork" in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("fork")
    return multiprocessing.get_context("spawn")
