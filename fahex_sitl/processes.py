"""How the commands start their worker processes (the Monte Carlo and campaign pools, the design and the analysis).

Forking is fast, since the workers inherit the loaded flight code and numba's compiled functions, but it is safe only
from a process with a single thread: a lock that another thread held at the moment of the fork stays held in the
child for ever, and the pool then waits for ever. So the pools fork when the process has one thread (the usual
case: no progress thread is running) and spawn fresh interpreters otherwise. :class:`WorkerPool` is the pool they
all use.
"""

from __future__ import annotations

import multiprocessing
import threading
import traceback
from multiprocessing.connection import wait
from typing import Any, Callable, Iterable, Iterator

__all__ = ["WorkerPool", "pool_context"]


def pool_context():
    """The ``multiprocessing`` context to make a pool with: ``fork`` from a single-threaded process, else ``spawn``."""
    if threading.active_count() == 1 and "fork" in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("fork")
    return multiprocessing.get_context("spawn")


class WorkerPool:
    """``fn`` over jobs in worker processes, each fed one job at a time through its own pipe.

    :class:`multiprocessing.pool.Pool` shares one result queue, guarded by one lock, between all its workers, and
    its ``terminate()`` kills the workers at any moment: a worker killed while writing a result keeps that lock held
    for ever, and the pool's own shutdown then waits on it for ever (seen here as a rare hang of a Monte Carlo whose
    workers all failed). Here no lock is shared: on an error, a dead worker or Ctrl-C the workers are killed and
    nothing can be left waiting. A job that raises raises the same exception in the caller (it is pickled back).

    ``with WorkerPool(fn, n) as pool: for result in pool.imap_unordered(jobs): ...``; ``imap`` keeps job order.
    """

    def __init__(self, fn: Callable, workers: int, initializer: Callable[[], None] | None = None):
        ctx = pool_context()
        self._workers = []
        for _ in range(max(1, int(workers))):
            ours, theirs = ctx.Pipe(duplex=True)
            p = ctx.Process(target=_serve_jobs, args=(theirs, fn, initializer), daemon=True)
            p.start()
            theirs.close()
            self._workers.append((p, ours))

    def imap_unordered(self, jobs: Iterable) -> Iterator:
        """Each job's result as it comes."""
        for _, result in self._run(jobs):
            yield result

    def imap(self, jobs: Iterable) -> Iterator:
        """Each job's result, in job order."""
        waiting: dict[int, Any] = {}
        turn = 0
        for i, result in self._run(jobs):
            waiting[i] = result
            while turn in waiting:
                yield waiting.pop(turn)
                turn += 1

    def _run(self, jobs: Iterable) -> Iterator[tuple[int, Any]]:
        todo = enumerate(jobs)
        busy: dict[Any, tuple[Any, int]] = {}      # connection -> (process, job index)
        for p, conn in self._workers:
            if self._give(conn, todo, busy, p):
                continue
            break
        while busy:
            for ready in wait([*busy, *(p.sentinel for p, _ in busy.values())]):
                if ready not in busy:
                    continue            # a sentinel: handled below if its pipe is empty
                p, index = busy.pop(ready)
                try:
                    status, value = ready.recv()
                except EOFError:
                    raise RuntimeError(f"a worker process died (exit code {p.exitcode})") from None
                if status == "error":
                    raise value
                self._give(ready, todo, busy, p)
                yield index, value
            for conn, (p, _) in list(busy.items()):
                if not p.is_alive() and not conn.poll():
                    raise RuntimeError(f"a worker process died (exit code {p.exitcode})")

    @staticmethod
    def _give(conn, todo, busy: dict, p) -> bool:
        job = next(todo, None)
        if job is None:
            return False
        conn.send(job)
        busy[conn] = (p, job[0])
        return True

    def close(self) -> None:
        """Stop the workers: idle ones are told to leave, busy ones are killed (their jobs are dropped)."""
        for p, conn in self._workers:
            try:
                conn.send(None)
            except OSError:
                pass
        for p, conn in self._workers:
            p.join(1.0)
            if p.is_alive():
                p.kill()
                p.join()
            conn.close()
        self._workers = []

    def __enter__(self) -> "WorkerPool":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _serve_jobs(conn, fn: Callable, initializer: Callable[[], None] | None) -> None:
    """A worker: run ``fn`` on each (index, job) received, send back ("ok", result) or ("error", exception)."""
    if initializer is not None:
        initializer()
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        if msg is None:
            return
        try:
            reply = ("ok", fn(msg[1]))
        except Exception as exc:    # noqa: BLE001 - handed to the caller, raised there
            reply = ("error", exc)
        try:
            conn.send(reply)
        except Exception as exc:    # noqa: BLE001 - a result or an exception that does not pickle
            conn.send(("error", RuntimeError(f"{type(exc).__name__} sending a worker's result: {exc}\n"
                                             f"{''.join(traceback.format_exception(reply[1]))[-4000:]}"
                                             if reply[0] == "error" else f"{exc}")))
