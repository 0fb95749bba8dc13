"""``fahex-sitl run``: the SITL daemon — serves one vehicle's stack on its UDP links, at the pace of its clock.

One process = one vehicle: the stack of :func:`~.stack.build_stack` (the closed loop — physics 1 kHz, cascade
500 Hz —, the :class:`~fahex_sitl.sitl.autopilot.Autopilot` and the
:class:`~fahex_sitl.sitl.vehicle.mavlink_vehicle.MavlinkVehicle` protocol state machine) on the UDP links of
:mod:`.links`, laid out from the command line by :mod:`.run_args` (PX4 SITL ports).
Every link sends to its fixed remote (if any) and to the peers heard on it, from one socket; each link has its own
telemetry schedule and parameter stream.

The loop
    Handle what arrived on the sockets, advance the closed loop by one compiled call of up to 4–40 ms of simulated
    time when the :class:`~.pacer.Pacer` says it is due (``--speedup N``: N × wall clock, ArduPilot's sleep-debt
    pacing; ``--speedup 0``: as fast as possible), run the autopilot's Python logic at :data:`AUTOPILOT_HZ` of
    simulated time (and at least every 20 ms of wall time), run the protocol timers and encode the telemetry that
    is due, then sleep in ``select`` until the next chunk or telemetry message is due or a datagram arrives. While
    the loop has no time to sleep (as fast as possible, or behind), the sockets are checked with one ``select``
    every 0.5 ms of wall time and the protocol timers run every 1 ms, rather than at every call. All MAVLink timing
    is on the wall clock (:class:`~fahex_sitl.sitl.vehicle.clock.BootClock`); physics rates never change.
Robustness
    A datagram is parsed on its own (:meth:`.links.UdpLink.parse`); bad CRCs, garbage and unknown message ids are
    counted and dropped; an exception while handling one message is printed and counted, never fatal.
Logs
    ``--tlog PATH`` (and ``--tlog-per-link``): every packet sent and received, MAVProxy's format (:mod:`.tlog`),
    flushed after every loop iteration so that a killed process leaves a readable file.
    ``--log-dir DIR`` (default ``log``, as PX4 SITL's ``rootfs/log``): a PX4 ULog flight log per arm → disarm
    (:mod:`fahex_sitl.logging.flight_log`), listed and downloaded with LOG_REQUEST_LIST / LOG_REQUEST_DATA and
    served over MAVFTP (:mod:`fahex_sitl.sitl.vehicle.file_services`; ``SDLOG_MODE`` -1 turns the logs off). The
    flight log takes the texts the vehicle announced (typed events, not the packets) before each batch goes out.
Console
    Every text the vehicle broadcasts (arming, modes, takeoff, landing, failsafes, failures, refusals), every
    mission item reached and the lift-off are printed on stderr with the simulated time, as PX4's console does
    (:mod:`.console`, from the announced events); ``--quiet`` silences these lines with the start-up and summary
    ones. On a cold numba cache, "compiling the flight code, once: ~N s".
Stopping
    SIGINT/SIGTERM, ``--duration S`` (wall seconds) or ``--sim-duration S`` (simulated seconds) end the loop
    cleanly: logs closed, a summary line on stderr (``--stats-json PATH`` writes it as JSON). A numerically
    diverged simulation ends the run too (reason "diverged", exit status 1).
"""

from __future__ import annotations

import json
import math
import signal
import sys
import time
import traceback
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ...control.layout import O_REF_POS
from ..vehicle.clock import BootClock
from .console import Console
from .links import open_links, ready as ready_sockets
from .pacer import Pacer, chunk_ticks
from ...config import ConfigError
from .run_args import DaemonConfig, port_clash_advice
from .tlog import Tlogs

# numpy, pymavlink, numba and the engine are imported when a daemon is built, so that registering the ``run``
# sub-command costs the other commands nothing.

__all__ = ["SitlDaemon", "RunSummary", "AUTOPILOT_HZ", "run_daemon"]

_MAX_SLEEP_S = 0.02
#: Simulated-time rate of the autopilot's Python logic (modes, mission, failsafes, land detector, battery). PX4 runs
#: its navigator (missions, RTL, geofence) at 20 Hz; the setpoint shaping (speed and acceleration limits) that PX4's
#: flight tasks do at 50 Hz runs here inside the compiled cascade at the control rate (500 Hz), so this rate only
#: decides how soon a waypoint is seen reached or a failsafe acts (within 40 ms of simulated time).
AUTOPILOT_HZ = 25.0
_AP_WALL_S = 0.02       # ... and at least this often on the wall clock (speed-ups below 1)
_POLL_S = 0.0005        # wall seconds between two socket polls while the loop runs without sleeping
_TIMERS_S = 0.001       # wall seconds between two runs of the protocol timers when nothing else is due
_RERUN_PERIOD_S = 0.04  # wall seconds between live rerun frames (25 Hz)


@dataclass
class RunSummary:
    """How a run ended and what it did."""

    reason: str
    sim_time_s: float
    wall_time_s: float
    counters: dict = field(default_factory=dict)

    @property
    def rtf(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf

    def to_dict(self) -> dict:
        return {"reason": self.reason, "sim_time_s": self.sim_time_s, "wall_time_s": self.wall_time_s,
                "real_time_factor": self.rtf, **self.counters}


@dataclass
class _Schedule:
    """The run loop's timers: wall times of the next socket poll and protocol-timer run, the autopilot's next update
    (simulated time) and last one (wall), and where the wall time went (summary ``time_*_s``)."""

    deadline: float
    next_ap: float
    ready: list | None
    last_ap_wall: float = -math.inf
    next_poll: float = -math.inf
    next_mav: float = -math.inf
    last_frame: float = -math.inf
    spent: dict = field(default_factory=lambda: dict.fromkeys(
        ("physics", "autopilot", "mavlink_in", "mavlink_out", "sleep"), 0.0))


class SitlDaemon:
    """The vehicle process: build with a :class:`DaemonConfig`, then :meth:`run` until stopped."""

    def __init__(self, cfg: DaemonConfig, clock: BootClock | None = None):
        from .stack import build_stack

        self._created = time.perf_counter()
        self._startup_s = math.nan   # construction to "ready" (wall s), set by run()
        self.cfg = cfg
        self.clock = clock or BootClock()
        self.log = (lambda *a: None) if cfg.quiet else (lambda *a: print("fahex-sitl:", *a, file=sys.stderr,
                                                                          flush=True))
        self.console = Console(cfg.quiet)
        self.links: list = []

        def bind() -> None:     # after every input was checked, before the (long) first compile
            self.links = open_links(cfg.links, cfg.sysid)

        try:
            stack = build_stack(vehicle=cfg.vehicle, controllers=cfg.controllers, home=cfg.home, sysid=cfg.sysid,
                                speedup=cfg.speedup, seed=cfg.seed, params=cfg.params, mission=cfg.mission,
                                payload=cfg.payload, n_links=len(cfg.links), clock=self.clock,
                                log_dir=cfg.log_dir, announce=self._log_line, before_compile=bind, warm_up=True,
                                log=None if cfg.quiet else self.log)
        except BaseException:
            for ln in self.links:
                ln.close()
            raise
        self.stack = stack
        self.loop, self.params, self.frame = stack.loop, stack.params, stack.frame
        self.autopilot, self.mav, self.flight_log = stack.autopilot, stack.mav, stack.flight_log
        self.controller_source = stack.controller_source
        if cfg.signing is not None:
            for ln in self.links:
                ln.set_signing(cfg.signing)
        self.pacer = Pacer(float(self.params["SIM_SPEEDUP"]))
        self.chunk = chunk_ticks(self.pacer.speedup, self.loop.dt)
        self.tlogs = Tlogs(cfg.tlog, cfg.tlog_per_link, [ln.cfg.name for ln in self.links], self.clock.unix_usec)
        self.counters: Counter = Counter()
        self._stop: str | None = None
        self._errors_shown = 0

    # ------------------------------------------------------------------------------------------------------------------
    def request_stop(self, reason: str) -> None:
        """Ask the loop to end after the current iteration (signal-safe)."""
        if self._stop is None:
            self._stop = reason

    def _log_line(self, text: str) -> None:
        """A flight-log line on the console (PX4: ``INFO [logger] ...``), with the simulated time."""
        self.console.line(self.loop.t, text)

    def _announced(self, outs: list) -> None:
        """What the vehicle announced since the last call (its texts, items reached, the lift-off) on the console,
        and into the flight log before ``outs`` go out (also while the MAVLink signal is lost and nothing goes)."""
        said = self.mav.take_announcements()
        if said:
            self.console.show(said, self.loop.t)
        if said or outs:
            self.flight_log.before_send(said, self.loop.t)

    def _dispatch(self, outs: list, now: float) -> None:
        logged: dict[bytes, int] = {}   # packets of this batch in the tlog (without seq, checksum) -> their link
        for link_index, msg in outs:
            targets = self.links if link_index is None else (self.links[link_index],)
            for ln in targets:
                tg = ln.targets(now)
                if not tg:
                    continue
                try:
                    buf = ln.pack(msg)
                except Exception as err:  # noqa: BLE001 - a bad field value must not stop the vehicle
                    self.counters["pack_errors"] += 1
                    self._show_error(f"cannot pack {msg.get_type()}: {err}")
                    continue
                ln.send(buf, tg)
                self.counters["tx_msgs"] += 1
                if self.tlogs.active:
                    self.tlogs.sent(buf, ln.index, logged)

    def _show_error(self, text: str) -> None:
        if self._errors_shown < 20:
            self._errors_shown += 1
            print(f"fahex-sitl: error: {text}", file=sys.stderr, flush=True)

    def _poll(self, now: float, links: list | None = None) -> None:
        """Receive and handle what is waiting on ``links`` (default: every link)."""
        for ln in self.links if links is None else links:
            for addr, data in ln.receive(now):
                self.counters["rx_datagrams"] += 1
                for msg in ln.parse(data):
                    kind = msg.get_type()
                    if kind == "BAD_DATA":
                        self.counters["rx_bad"] += 1
                        self.mav.counters["rx_bad"] += 1
                        continue
                    ln.note_peer(addr, now)
                    if kind.startswith("UNKNOWN_"):
                        self.counters["rx_unknown"] += 1
                        continue
                    self.counters["rx_msgs"] += 1
                    if self.tlogs.active:
                        self.tlogs.received(msg.get_msgbuf(), ln.index)
                    if kind == "SETUP_SIGNING" and msg.target_system in (self.cfg.sysid, 0):
                        self._setup_signing(msg, ln, now)
                        continue
                    try:
                        outs = self.mav.handle(msg, now, ln.index)
                    except Exception:  # noqa: BLE001 - never crash on one message; say what happened
                        self.counters["handler_errors"] += 1
                        self._show_error(f"while handling {kind}:\n{traceback.format_exc()}")
                        continue
                    self._announced(outs)
                    self._dispatch(outs, now)

    def _setup_signing(self, msg: Any, link, now: float) -> None:
        """SETUP_SIGNING: a new key for every link (an all-zero key turns signing off), if the policy of
        :func:`~fahex_sitl.mavlink.signing.setup_signing_refusal` takes it (signed with the current key, or on a
        trusted link); else a STATUSTEXT says it was refused."""
        from ...mavlink.messages import Announcements
        from ...mavlink.signing import setup_signing_refusal

        refusal = setup_signing_refusal(link.signing.on, link.cfg.trusted, link.cfg.name)
        if refusal is not None:
            self.counters["setup_signing_refused"] += 1
            said = Announcements()                  # the daemon's own text: on the console and in the log too
            outs = [(None, said.say(refusal))]
            taken = said.take()
            self.console.show(taken, self.loop.t)
            self.flight_log.before_send(taken, self.loop.t)
            self._dispatch(outs, now)
            return
        key = bytes(msg.secret_key)
        if not any(key):
            for ln in self.links:
                ln.clear_signing()
            self.log("signing off (SETUP_SIGNING with a zero key)")
            return
        for ln in self.links:
            ln.set_signing(key, int(msg.initial_timestamp) or None)
        self.counters["setup_signing"] += 1
        self.log("signing on (SETUP_SIGNING)")

    def describe_links(self) -> str:
        parts = []
        for ln in self.links:
            rem = f" -> {ln.remote[0]}:{ln.remote[1]}" if ln.remote else " (answers whoever talks)"
            parts.append(f"{ln.cfg.name} udp {ln.local[0]}:{ln.local[1]}{rem}")
        return "; ".join(parts)

    def _recorder(self):
        """The live rerun view asked for by ``--rerun`` (None without it)."""
        sink = self.cfg.rerun
        if not sink:
            return None
        from ...logging.rerun_log import LiveRecorder

        if sink == "spawn":
            return LiveRecorder(f"fahex_sitl_{self.cfg.sysid}", spawn=True, vehicle=self.loop.vehicle)
        if sink.startswith("rerun"):
            return LiveRecorder(f"fahex_sitl_{self.cfg.sysid}", connect=sink, vehicle=self.loop.vehicle)
        return LiveRecorder(f"fahex_sitl_{self.cfg.sysid}", save_path=sink, vehicle=self.loop.vehicle)

    def run(self) -> RunSummary:
        """Run until stopped; returns the summary (also printed on stderr)."""
        cfg, clock, loop = self.cfg, self.clock, self.loop
        recorder = self._recorder()     # before "ready": importing rerun takes seconds
        start_wall = clock.now()
        self._startup_s = time.perf_counter() - self._created
        speed = "as fast as possible" if self.pacer.as_fast_as_possible else f"{self.pacer.speedup:g}x"
        self.log(f"sysid {cfg.sysid}, {speed}, controllers: {self.controller_source}; {self.describe_links()}")
        self.log("ready")
        socks = [ln.sock for ln in self.links]
        by_sock = {ln.sock: ln for ln in self.links}
        st = _Schedule(deadline=start_wall + cfg.duration_s if cfg.duration_s is not None else math.inf,
                       next_ap=loop.t, ready=socks)
        try:
            while self._stop is None and not self._over(clock.now(), st.deadline):
                self._receive(st, socks, by_sock)
                self._follow_speedup()
                self._step(st, recorder)
                self.tlogs.flush()      # only after new packets (no syscall per loop turn)
                self._sleep(st, socks)
        finally:
            summary = self._finish(clock.now() - start_wall, st.spent, recorder)
        return summary

    def _over(self, now: float, deadline: float) -> bool:
        """The run's duration (wall) or simulated duration is over (and the stop reason set)."""
        if now >= deadline:
            self._stop = "duration"
            return True
        if self.cfg.sim_duration_s is not None and self.loop.t >= self.cfg.sim_duration_s - 0.5 * self.loop.dt:
            self._stop = "sim_duration"
            return True
        return False

    def _receive(self, st: _Schedule, socks: list, by_sock: dict) -> None:
        """Handle what the last ``select`` found, or poll the sockets when :data:`_POLL_S` has passed."""
        now = self.clock.now()
        t0 = time.perf_counter()
        if st.ready is None and now >= st.next_poll:
            st.ready = ready_sockets(socks, 0.0)
        if st.ready is not None:
            if st.ready:
                self._poll(now, [by_sock[s] for s in st.ready])
                st.next_mav = -math.inf   # answers and their consequences go out in this iteration
            st.ready, st.next_poll = None, now + _POLL_S
            st.spent["mavlink_in"] += time.perf_counter() - t0

    def _follow_speedup(self) -> None:
        """A new ``SIM_SPEEDUP`` takes effect at once (pacer and chunk)."""
        sp = float(self.params["SIM_SPEEDUP"])
        if sp != self.pacer.speedup:
            self.pacer.speedup = sp
            self.chunk = chunk_ticks(sp, self.loop.dt)
            self.log(f"speed-up now {'as fast as possible' if sp <= 0 else f'{sp:g}x'}")

    def _step(self, st: _Schedule, recorder) -> None:
        """Fly the chunk that is due (and the autopilot's update), run the protocol timers, send what they made."""
        now = self.clock.now()
        pc = time.perf_counter
        t0 = pc()
        try:
            events = self._fly(st, now, recorder) if self.pacer.wait(self.loop.t, now) <= 0.0 else []
            t0 = pc()
            if events or now >= st.next_mav:
                outs = self.mav.tick(now, events)
                st.next_mav = min(now + _TIMERS_S, self.mav.next_due())
            else:
                outs = []
        except Exception:  # noqa: BLE001 - a bug in one update must not take the vehicle down
            self.counters["loop_errors"] += 1
            self._show_error(f"in the vehicle loop:\n{traceback.format_exc()}")
            outs = []
        self._announced(outs)
        if outs:
            self._dispatch(outs, now)
        st.spent["mavlink_out"] += pc() - t0

    def _fly(self, st: _Schedule, now: float, recorder) -> list:
        """One compiled call up to the chunk's end or the autopilot's next update, whichever is first; then the
        autopilot's update when it is due (simulated time, or :data:`_AP_WALL_S` of wall time). Its events."""
        loop, pc = self.loop, time.perf_counter
        n = min(self.chunk, max(1, int(round((st.next_ap - loop.t) / loop.dt))))
        t0 = pc()
        loop.advance_ticks(n)
        t1 = pc()
        st.spent["physics"] += t1 - t0
        if loop.diverged:
            self._stop = "diverged"
        if not (loop.t >= st.next_ap - 0.5 * loop.dt or now - st.last_ap_wall >= _AP_WALL_S):
            return []
        events = self.autopilot.update(loop.t, now)
        self.flight_log.update(loop.t)
        st.spent["autopilot"] += pc() - t1
        st.next_ap = max(st.next_ap + 1.0 / AUTOPILOT_HZ, loop.t + 0.5 * loop.dt)
        st.last_ap_wall = now
        if recorder is not None and now - st.last_frame >= _RERUN_PERIOD_S:
            recorder.log_state(loop.t, loop.y, ref_pos=loop.out[O_REF_POS:O_REF_POS + 3])
            st.last_frame = now
        return events

    def _sleep(self, st: _Schedule, socks: list) -> None:
        """Sleep in ``select`` until the next chunk or protocol timer is due or a datagram arrives."""
        now = self.clock.now()
        wait = self.pacer.wait(self.loop.t, now)
        if wait > 0.0:
            wait = min(wait, self.mav.next_due() - now, _MAX_SLEEP_S)
        if wait > 0.0:
            t0 = time.perf_counter()
            st.ready = ready_sockets(socks, wait)   # sleeps until a datagram arrives or the wait is over
            st.spent["sleep"] += time.perf_counter() - t0

    def _finish(self, wall: float, spent: dict, recorder) -> RunSummary:
        """Close everything, print the summary line (and write ``--stats-json``)."""
        reason = self._stop or "error"
        counters = self._counters(wall, spent)
        summary = RunSummary(reason, float(self.loop.t), wall, counters)
        self.flight_log.close()
        self.tlogs.close()
        if recorder is not None:
            recorder.close()
        for ln in self.links:
            ln.close()
        self.log(f"stopped ({reason}): {self.loop.t:.1f} s simulated in {wall:.1f} s "
                 f"(real-time factor {summary.rtf:.1f}), received {counters.get('rx_msgs', 0)} messages "
                 f"({counters.get('rx_bad', 0)} bad, {counters.get('rx_unknown', 0)} unknown), "
                 f"sent {counters.get('tx_msgs', 0)}")
        if self.cfg.stats_json is not None:
            Path(self.cfg.stats_json).write_text(json.dumps(summary.to_dict(), indent=1, sort_keys=True))
        return summary

    def _counters(self, wall: float, spent: dict) -> dict:
        """The summary's counters: the daemon's, each link's (prefixed by its name), signing, the MAVLink vehicle's
        (``mav_``), the pacer's overruns, where the wall time went and the start-up time."""
        counters = dict(self.counters)
        for ln in self.links:
            for k, v in ln.counters.items():
                counters[f"{ln.cfg.name}_{k}"] = counters.get(f"{ln.cfg.name}_{k}", 0) + v
            if ln.rx.signing.secret_key is not None:
                for k, v in ln.signing_counters().items():
                    counters[k] = counters.get(k, 0) + v
        counters.update({f"mav_{k}": v for k, v in self.mav.counters.items()})
        counters["pacer_overruns"] = self.pacer.overruns
        counters.update({f"time_{k}_s": v for k, v in spent.items()})
        counters["time_other_s"] = max(0.0, wall - sum(spent.values()))
        counters["startup_s"] = self._startup_s
        counters["flight_log_errors"] = self.flight_log.errors
        return counters


def run_daemon(cfg: DaemonConfig) -> int:
    """``fahex-sitl run``: build the daemon, run it until SIGINT/SIGTERM, ``--duration`` or ``--sim-duration``;
    the exit status (1 when the simulation diverged, else 0)."""
    try:
        daemon = SitlDaemon(cfg)
    except ConfigError as err:
        raise port_clash_advice(err, cfg) from None

    def on_signal(signum, _frame):
        daemon.request_stop(signal.Signals(signum).name)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        summary = daemon.run()
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    return 1 if summary.reason == "diverged" else 0
