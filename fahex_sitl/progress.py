"""Progress output for the long commands, with tqdm, on stderr: shown only when stderr is a terminal and the command
was not asked for ``--json`` (then stdout carries one JSON object and nothing else is written).

API
---
``bar(iterable=None, *, total=None, desc="", unit="it", enabled=True)``
    A ``tqdm`` bar over ``iterable`` (or updated by hand: ``with bar(total=n) as b: b.update()``). With
    ``enabled=False`` or stderr not a terminal, a disabled bar: it iterates and counts, prints nothing. Every
    update is drawn (no ``mininterval`` throttling): the commands that use it take seconds per step, and tqdm's
    default 0.1 s throttle could otherwise skip the last count when two steps finish together.
``phase(desc, estimate_s, *, enabled=True)``
    Context manager for one long blocking step (a compile, a solver): on a terminal, a bar that fills over
    ``estimate_s`` seconds of elapsed time, closed when the step ends; nothing otherwise.
``interactive(enabled=True)``
    True if progress would be shown.
"""

from __future__ import annotations

import contextlib
import sys
import threading
from typing import Iterable, Iterator

from tqdm import tqdm

__all__ = ["bar", "phase", "interactive"]

# tqdm starts a monitor thread with its first bar, even a disabled one. The commands fork worker processes after
# making their bar (the Monte Carlo and campaign pools), and forking a process that has another thread can hand
# the children a lock that thread held: they wait on it forever. Every update is drawn (miniters=1), so the
# monitor, which only retunes miniters, has nothing to do.
tqdm.monitor_interval = 0


def interactive(enabled: bool = True) -> bool:
    """Progress is shown: enabled, and stderr is a terminal."""
    try:
        return bool(enabled) and sys.stderr.isatty()
    except (AttributeError, ValueError):  # replaced or closed stderr
        return False


def bar(iterable: Iterable | None = None, *, total: int | None = None, desc: str = "", unit: str = "it",
        enabled: bool = True) -> tqdm:
    """A tqdm progress bar on stderr, disabled unless :func:`interactive`."""
    return tqdm(iterable, total=total, desc=desc, unit=unit, file=sys.stderr, disable=not interactive(enabled),
                dynamic_ncols=True, leave=False, mininterval=0, miniters=1)


@contextlib.contextmanager
def phase(desc: str, estimate_s: float, *, enabled: bool = True) -> Iterator[None]:
    """Show ``desc`` and the elapsed time against ``estimate_s`` while the body runs (on a terminal only)."""
    if not interactive(enabled):
        yield
        return
    total = max(1, int(round(estimate_s)))
    done = threading.Event()
    with tqdm(total=total, desc=desc, unit="s", file=sys.stderr, leave=False, dynamic_ncols=True,
              bar_format="{desc} {bar} {elapsed} (~{total} s)") as b:
        def tick() -> None:
            while not done.wait(1.0):
                if b.n < total - 1:
                    b.update(1)
                else:
                    b.refresh()
        t = threading.Thread(target=tick, daemon=True)
        t.start()
        try:
            yield
        finally:
            done.set()
            t.join(2.0)
