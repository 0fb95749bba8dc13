"""The one engine behind ``fahex-sitl montecarlo`` and ``fahex-sitl campaign``: a function mapped over chunks of
work items, results handed back as they complete, either in an embedded local process pool (the default, no setup)
or on a Dask distributed cluster (``--scheduler tcp://HOST:PORT`` or ``DASK_SCHEDULER_ADDRESS``).

API
---
``Engine(scheduler=None, workers=None, chunk=None, pool=False)``
    ``scheduler``: a Dask scheduler address; None reads ``DASK_SCHEDULER_ADDRESS`` and, if that is unset too, runs
    a local pool of ``workers`` processes (default: one per core, at most 2 here). ``workers=1`` runs in-process
    unless ``pool`` (a pool of one worker process: the benchmark's baseline). ``chunk``: items per task (default
    :func:`chunk_size`).
``Engine.run(fn, items, keys)``
    Iterator of ``(key, result)`` in completion order; ``fn(list_of_items) -> list of (key, result)`` is called on
    chunks of ``items``. An exception in ``fn`` (a ConfigError in a scenario) stops the run and reaches the caller
    as it is. On Dask a worker that dies mid-chunk has its chunk rerun on another worker by the scheduler; the
    caller still sees each key once. Stopping the iterator (Ctrl-C) cancels what is queued.
``Engine.describe()``
    ``"local pool, N processes"`` or ``"dask tcp://...: N workers, M threads"``.

Results do not depend on where they ran: ``fn`` must be a pure function of its items (the callers make sure of it)
and the engine never reorders or merges results inside a chunk.
"""

from __future__ import annotations

import math
import os
import signal
import uuid
from typing import Callable, Iterator, Sequence

__all__ = ["Engine", "SCHEDULER_ENV", "chunk_size"]

SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"
#: Largest number of items per chunk: a chunk is what a killed worker loses and what is redone elsewhere.
MAX_CHUNK = 16


def chunk_size(n: int, slots: int) -> int:
    """Items per chunk: about 8 chunks per worker slot (balance at the end of the run), at most :data:`MAX_CHUNK`."""
    return max(1, min(MAX_CHUNK, math.ceil(n / (8 * max(1, slots)))))


def _ignore_sigint() -> None:  # local workers: Ctrl-C is the driver's to handle (it stops the pool)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class Engine:
    def __init__(self, scheduler: str | None = None, workers: int | None = None, chunk: int | None = None,
                 pool: bool = False):
        from ..config import ConfigError

        self.address = scheduler or os.environ.get(SCHEDULER_ENV) or None
        if workers is not None and workers < 1:
            raise ConfigError("--workers", "", f"must be >= 1, got {workers}")
        self.workers = workers or min(2, os.cpu_count() or 1)
        self.chunk = chunk
        self.pool = pool
        self._client = None

    # -- Dask ----------------------------------------------------------------------------------------------------
    def _connect(self):
        from ..config import ConfigError

        if self._client is None:
            try:
                from distributed import Client
            except ImportError as exc:  # pragma: no cover - a dependency
                raise ConfigError("--scheduler", "", f"dask distributed is not installed ({exc})") from None
            try:
                # connect timeout: dask config distributed.comm.timeouts.connect (default 30 s)
                self._client = Client(self.address, set_as_default=False)
            except (OSError, TimeoutError, ValueError, TypeError) as exc:
                raise ConfigError("--scheduler", "", f"cannot reach the Dask scheduler at {self.address} "
                                                     f"({type(exc).__name__}: {exc})") from None
        return self._client

    def slots(self) -> int:
        """Worker processes (local) or worker threads (Dask) that run chunks at once."""
        if self.address is None:
            return self.workers
        info = self._connect().scheduler_info()
        return max(1, sum(w.get("nthreads", 1) for w in info.get("workers", {}).values()))

    def describe(self) -> str:
        if self.address is None:
            return "in-process" if self.workers == 1 and not self.pool else f"local pool, {self.workers} processes"
        info = self._connect().scheduler_info()
        ws = info.get("workers", {})
        return f"dask {self.address}: {len(ws)} workers, {sum(w.get('nthreads', 1) for w in ws.values())} threads"

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    def __enter__(self) -> "Engine":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- running -------------------------------------------------------------------------------------------------
    def run(self, fn: Callable, items: Sequence) -> Iterator[tuple[str, object]]:
        if not items:
            return iter(())
        size = self.chunk or chunk_size(len(items), self.slots())
        chunks = [list(items[i:i + size]) for i in range(0, len(items), size)]
        if self.address is not None:
            return self._run_dask(fn, chunks)
        if self.workers == 1 and not self.pool:
            return (kr for c in chunks for kr in fn(c))
        return self._run_local(fn, chunks)

    def _run_local(self, fn: Callable, chunks: list) -> Iterator[tuple[str, object]]:
        from ..processes import WorkerPool

        # Ctrl-C or an error: the pool's close() drops the running chunks (never half-written)
        with WorkerPool(fn, min(self.workers, len(chunks)), initializer=_ignore_sigint) as pool:
            for res in pool.imap_unordered(chunks):
                yield from res

    def _run_dask(self, fn: Callable, chunks: list) -> Iterator[tuple[str, object]]:
        from distributed import as_completed

        client = self._connect()
        token = uuid.uuid4().hex[:8]
        keys = [f"fahex-{token}-{i}" for i in range(len(chunks))]
        futures = client.map(fn, chunks, key=keys, pure=False)
        try:
            for _fut, res in as_completed(futures, loop=client.loop, with_results=True):
                yield from res
        finally:
            client.cancel(futures)
