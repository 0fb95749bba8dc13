"""A lossy UDP loopback relay: puts random loss, loss bursts, duplication, reordering and delay between a MAVLink
client and the vehicle, for tests and for users who want to see what a bad radio link does.

::

    python -m fahex_sitl.testing.lossy_relay --listen 127.0.0.1:14560 --target 127.0.0.1:14550 \\
        --loss 0.2 --burst 3 --dup 0.05 --reorder 0.05 --delay-ms 20 --jitter-ms 10 --seed 1 --duration 600

Clients talk to ``--listen``; every client address gets its own upstream socket to ``--target`` (a small NAT), so the
vehicle (in ``--listen`` server mode) answers each client separately and the answers go back to the right client.
Each direction (``up``: client → vehicle, ``down``: vehicle → client) is impaired independently:

Loss
    ``burst <= 1``: independent (Bernoulli) loss with probability ``loss``. ``burst > 1``: a two-state Gilbert
    channel (every datagram lost in the Bad state, none in the Good one) whose stationary loss rate is ``loss`` and
    whose mean burst length is ``burst`` datagrams: P(Bad→Good) = 1/burst, P(Good→Bad) = loss/(burst·(1−loss)).
Duplication
    with probability ``dup`` a delivered datagram is delivered twice (the copy gets its own delay).
Reordering
    with probability ``reorder`` a datagram is held back by ``reorder_ms`` (default: delay + jitter + 30 ms) so that
    later ones overtake it; other datagrams keep their order (jitter alone never reorders).
Delay
    ``delay_ms`` plus a uniform ``[0, jitter_ms]``.

All randomness comes from one ``random.Random(seed)`` per direction. The relay binds loopback addresses only and
stops after ``duration`` s. Its counters (:class:`RelayStats`) are printed as JSON at the end of the command.
In-process use: :class:`LossyRelay` (``start()`` / ``stop()``, or a context manager) runs in a thread.
"""

from __future__ import annotations

import argparse
import heapq
import ipaddress
import json
import random
import selectors
import signal
import socket
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from typing import Callable, Optional

from ..sitl.process.addresses import parse_hostport

__all__ = ["Impairment", "DirectionStats", "RelayStats", "GilbertLoss", "LossyRelay", "main", "parse_hostport"]

Address = tuple[str, int]
#: ``tap(direction, wall_time, datagram)`` is called for every datagram actually sent on ("up" or "down").
Tap = Callable[[str, float, bytes], None]


@dataclass(frozen=True)
class Impairment:
    """What one direction of the relay does to the datagrams.

    Parameters
    ----------
    loss : float
        Mean fraction of datagrams dropped, in [0, 1).
    burst : float
        Mean length of a loss burst in datagrams; ``<= 1`` means independent loss.
    dup : float
        Probability that a delivered datagram is delivered twice.
    reorder : float
        Probability that a datagram is held back so that later ones overtake it.
    delay_ms : float
        Fixed one-way delay.
    jitter_ms : float
        Extra uniform random delay in ``[0, jitter_ms]`` (order-preserving).
    reorder_ms : float or None
        Extra hold-back of a reordered datagram; ``None``: ``delay_ms + jitter_ms + 30``.
    """

    loss: float = 0.0
    burst: float = 1.0
    dup: float = 0.0
    reorder: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    reorder_ms: Optional[float] = None

    def __post_init__(self) -> None:
        for name in ("loss", "dup", "reorder"):
            v = getattr(self, name)
            if not 0.0 <= v < 1.0:
                raise ValueError(f"{name} must be in [0, 1), got {v}")
        for name in ("burst", "delay_ms", "jitter_ms"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name} must be >= 0")
        if self.reorder_ms is not None and not self.reorder_ms >= 0.0:
            raise ValueError("reorder_ms must be >= 0")

    @property
    def hold_ms(self) -> float:
        """The hold-back of a reordered datagram."""
        return self.reorder_ms if self.reorder_ms is not None else self.delay_ms + self.jitter_ms + 30.0


@dataclass
class DirectionStats:
    """Counters of one direction."""

    received: int = 0
    dropped: int = 0
    delivered: int = 0
    duplicated: int = 0
    reordered: int = 0
    send_errors: int = 0
    bytes_delivered: int = 0

    @property
    def loss_rate(self) -> float:
        """Fraction of the received datagrams that were dropped."""
        return self.dropped / self.received if self.received else 0.0


@dataclass
class RelayStats:
    """Counters of the relay: both directions and the number of client addresses seen."""

    up: DirectionStats = field(default_factory=DirectionStats)
    down: DirectionStats = field(default_factory=DirectionStats)
    clients: int = 0

    def to_dict(self) -> dict:
        """JSON-ready counters, with the measured loss rate of each direction."""
        d = asdict(self)
        d["up"]["loss_rate"] = round(self.up.loss_rate, 4)
        d["down"]["loss_rate"] = round(self.down.loss_rate, 4)
        return d


class GilbertLoss:
    """Two-state (Gilbert) loss process with a given mean loss rate and mean burst length.

    Parameters
    ----------
    loss : float
        Stationary loss probability.
    burst : float
        Mean burst length (datagrams); ``<= 1`` gives independent loss.
    rng : random.Random
        The source of randomness.
    """

    def __init__(self, loss: float, burst: float, rng: random.Random):
        self.loss = loss
        self.rng = rng
        self.bursty = burst > 1.0 and loss > 0.0
        self.p_bg = 1.0 / burst if self.bursty else 1.0
        self.p_gb = loss * self.p_bg / (1.0 - loss) if self.bursty else loss
        self.bad = False

    def lost(self) -> bool:
        """Draw the fate of the next datagram: ``True`` when it is lost."""
        if not self.bursty:
            return self.loss > 0.0 and self.rng.random() < self.loss
        if self.bad:
            self.bad = self.rng.random() >= self.p_bg
        else:
            self.bad = self.rng.random() < self.p_gb
        return self.bad


class _Direction:
    """Impairment state of one direction (randomness, loss process, order-keeping)."""

    def __init__(self, name: str, imp: Impairment, seed: int, stats: DirectionStats):
        self.name = name
        self.imp = imp
        self.rng = random.Random(seed)
        self.loss = GilbertLoss(imp.loss, imp.burst, self.rng)
        self.stats = stats
        self.last_due = 0.0

    def schedule(self, now: float) -> list[float]:
        """Delivery times for one received datagram (empty when dropped, two when duplicated)."""
        self.stats.received += 1
        if self.loss.lost():
            self.stats.dropped += 1
            return []
        imp = self.imp
        copies = 2 if imp.dup > 0 and self.rng.random() < imp.dup else 1
        if copies == 2:
            self.stats.duplicated += 1
        out = []
        for _ in range(copies):
            due = now + (imp.delay_ms + imp.jitter_ms * self.rng.random()) / 1000.0
            if imp.reorder > 0 and self.rng.random() < imp.reorder:
                self.stats.reordered += 1
                due += imp.hold_ms / 1000.0            # held back: does not move ``last_due``
            else:
                due = max(due, self.last_due)          # jitter keeps the order
                self.last_due = due
            out.append(due)
        return out


def _check_loopback(addr: Address, what: str) -> None:
    try:
        ip = ipaddress.ip_address(socket.gethostbyname(addr[0]))
    except (OSError, ValueError) as err:
        raise ValueError(f"{what} {addr[0]!r}: {err}") from None
    if not ip.is_loopback:
        raise ValueError(f"{what} {addr[0]} is not a loopback address (the relay is for local tests only)")
    if not 0 <= addr[1] <= 65535:
        raise ValueError(f"{what} port {addr[1]} out of range")


class LossyRelay:
    """The relay, run in a background thread.

    Parameters
    ----------
    listen : (host, port)
        Where clients send to (port 0: any free port, see :attr:`listen_addr`).
    target : (host, port)
        The vehicle's UDP server address.
    up, down : Impairment
        What happens to client → vehicle and vehicle → client datagrams.
    seed : int
        Seed of the randomness (the up direction uses ``seed``, the down one ``seed + 1``).
    duration : float or None
        Stop by itself after this many seconds (``None``: only on :meth:`stop`).
    tap : callable or None
        ``tap(direction, wall_time, datagram)`` for every datagram sent on (after the impairments), called from the
        relay thread; for tests that want to know what actually got through, and when.
    """

    def __init__(self, listen: Address, target: Address, up: Impairment = Impairment(),
                 down: Impairment | None = None, *, seed: int = 0, duration: float | None = None,
                 tap: Tap | None = None):
        _check_loopback(listen, "listen address")
        _check_loopback(target, "target address")
        if duration is not None and not duration > 0:
            raise ValueError("duration must be > 0")
        self.target = (socket.gethostbyname(target[0]), target[1])
        self.stats = RelayStats()
        self._dirs = {"up": _Direction("up", up, seed, self.stats.up),
                      "down": _Direction("down", down if down is not None else up, seed + 1, self.stats.down)}
        self.duration = duration
        self.tap = tap
        self._front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._front.bind((socket.gethostbyname(listen[0]), listen[1]))
        self._front.setblocking(False)
        self.listen_addr: Address = self._front.getsockname()
        self._upstream: dict[Address, socket.socket] = {}
        self._client_of: dict[socket.socket, Address] = {}
        self._sel = selectors.DefaultSelector()
        self._sel.register(self._front, selectors.EVENT_READ, None)
        self._queue: list[tuple[float, int, str, socket.socket, Address, bytes]] = []
        self._n = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    # ---- life cycle ------------------------------------------------------------------------------------------
    def start(self) -> "LossyRelay":
        """Start the relay thread; returns self."""
        self._thread = threading.Thread(target=self.run, name="lossy-relay", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> RelayStats:
        """Stop the thread, close the sockets; returns the counters."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        return self.stats

    def __enter__(self) -> "LossyRelay":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def snapshot(self) -> dict:
        """A consistent copy of the counters (safe to call from another thread)."""
        with self._lock:
            return self.stats.to_dict()

    # ---- the loop ------------------------------------------------------------------------------------------------
    def run(self) -> RelayStats:
        """Relay until :meth:`stop` or ``duration``; closes the sockets at the end."""
        t_end = time.monotonic() + self.duration if self.duration is not None else None
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                if t_end is not None and now >= t_end:
                    break
                wait = 0.05
                if self._queue:
                    wait = min(wait, max(0.0, self._queue[0][0] - now))
                for key, _ in self._sel.select(wait):
                    self._receive(key.fileobj)
                self._flush(time.monotonic())
        finally:
            self._close()
        return self.stats

    def _receive(self, sock) -> None:
        for _ in range(64):
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:     # ICMP port unreachable from a peer that is gone: ignore
                return
            now = time.monotonic()
            with self._lock:
                if sock is self._front:
                    out, dest, name = self._upstream_for(addr), self.target, "up"
                else:
                    out, dest, name = self._front, self._client_of[sock], "down"
                for due in self._dirs[name].schedule(now):
                    self._n += 1
                    heapq.heappush(self._queue, (due, self._n, name, out, dest, data))

    def _upstream_for(self, client: Address) -> socket.socket:
        s = self._upstream.get(client)
        if s is None:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((self.listen_addr[0], 0))
            s.setblocking(False)
            self._upstream[client] = s
            self._client_of[s] = client
            self._sel.register(s, selectors.EVENT_READ, None)
            self.stats.clients += 1
        return s

    def _flush(self, now: float) -> None:
        while self._queue and self._queue[0][0] <= now:
            _, _, name, sock, dest, data = heapq.heappop(self._queue)
            st = self._dirs[name].stats
            try:
                sock.sendto(data, dest)
            except OSError:
                with self._lock:
                    st.send_errors += 1
                continue
            with self._lock:
                st.delivered += 1
                st.bytes_delivered += len(data)
            if self.tap is not None:
                self.tap(name, time.time(), data)

    def _close(self) -> None:
        for s in [self._front, *self._upstream.values()]:
            try:
                self._sel.unregister(s)
            except (KeyError, ValueError):
                pass
            s.close()
        self._sel.close()


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m fahex_sitl.testing.lossy_relay``."""
    p = argparse.ArgumentParser(prog="python -m fahex_sitl.testing.lossy_relay", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--listen", required=True, help="HOST:PORT the clients send to (loopback)")
    p.add_argument("--target", required=True, help="HOST:PORT of the vehicle (loopback), e.g. its --listen port")
    p.add_argument("--loss", type=float, default=0.0, help="mean loss rate per direction, [0, 1)")
    p.add_argument("--burst", type=float, default=1.0, help="mean loss burst length in datagrams (1: independent)")
    p.add_argument("--dup", type=float, default=0.0, help="duplication probability")
    p.add_argument("--reorder", type=float, default=0.0, help="reordering probability")
    p.add_argument("--delay-ms", type=float, default=0.0, help="one-way delay")
    p.add_argument("--jitter-ms", type=float, default=0.0, help="extra uniform delay [0, J] (order-preserving)")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--duration", type=float, default=3600.0, help="stop after this many seconds (default 3600)")
    p.add_argument("--up-only", action="store_true", help="impair only client → vehicle (the other way is clean)")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the relay until ``--duration`` or Ctrl-C; print its counters as JSON on stdout.

    Returns
    -------
    The exit status (0, or 2 for bad arguments).
    """
    args = build_parser().parse_args(argv)
    try:
        imp = Impairment(loss=args.loss, burst=args.burst, dup=args.dup, reorder=args.reorder,
                         delay_ms=args.delay_ms, jitter_ms=args.jitter_ms)
        relay = LossyRelay(parse_hostport(args.listen), parse_hostport(args.target), imp,
                           Impairment() if args.up_only else imp, seed=args.seed, duration=args.duration)
    except (ValueError, OSError) as err:
        print(f"lossy_relay: {err}", file=sys.stderr)
        return 2
    print(f"lossy_relay: {relay.listen_addr[0]}:{relay.listen_addr[1]} -> {relay.target[0]}:{relay.target[1]}",
          file=sys.stderr, flush=True)
    signal.signal(signal.SIGTERM, lambda *_: relay._stop.set())
    try:
        relay.run()
    except KeyboardInterrupt:
        pass
    print(json.dumps(relay.stats.to_dict(), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
