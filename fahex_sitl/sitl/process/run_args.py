"""``fahex-sitl run``'s command line: the options, their checks and the port layout, into a :class:`DaemonConfig`.

Links (PX4 SITL conventions, ``px4-rc.mavlink``; instance N shifts the local ports and the API remote by N and uses
sysid N + 1):

- **GCS link**: local port 18570+N, sends to 127.0.0.1:14550 for every N, as PX4 (QGroundControl, MAVProxy,
  pymavlink ``udpin``).
- **API link**: local port 14580+N, sends to 127.0.0.1:14540+N (MAVSDK, MAVROS).
- ``--listen [HOST:]PORT``: server mode: bind PORT and answer whoever talks (clients use ``udpout:``/``udpout://``).
- ``--out HOST:PORT``: an extra link from an ephemeral local port to HOST:PORT.

Every mistake is a :class:`~fahex_sitl.config.ConfigError` of one line, found before the flight code is compiled.
"""

from __future__ import annotations

import argparse
import math
import socket
from dataclasses import dataclass, replace
from pathlib import Path

from ...argtypes import seed_int
from ...config import ConfigError
from ...mavlink.signing import signing_key
from .addresses import parse_hostport
from ..autopilot.geo import DEFAULT_HOME, GeoPoint, parse_home
from .links import LinkConfig

__all__ = ["DaemonConfig", "add_run_parser", "config_from_args", "GCS_LOCAL_BASE",
           "GCS_REMOTE", "API_LOCAL_BASE", "API_REMOTE_BASE"]

GCS_LOCAL_BASE, GCS_REMOTE = 18570, 14550
API_LOCAL_BASE, API_REMOTE_BASE = 14580, 14540


@dataclass(frozen=True)
class DaemonConfig:
    """Everything ``fahex-sitl run`` needs (built by :func:`config_from_args`)."""

    links: tuple[LinkConfig, ...]
    instance: int = 0
    speedup: float = 1.0
    home: GeoPoint = DEFAULT_HOME
    vehicle: Path | None = None
    controllers: Path | None = None
    mission: Path | None = None
    tlog: Path | None = None
    tlog_per_link: bool = False
    duration_s: float | None = None
    sim_duration_s: float | None = None
    params: tuple[tuple[str, float], ...] = ()
    seed: int = 0
    stats_json: Path | None = None
    quiet: bool = False
    rerun: str | None = None
    signing: bytes | None = None
    payload: bool = False
    log_dir: Path = Path("log")

    @property
    def sysid(self) -> int:
        return self.instance + 1


def _signing_from_args(args) -> bytes | None:
    if args.signing_key is not None and args.signing_key_file is not None:
        raise ConfigError("--signing-key", "", "give --signing-key or --signing-key-file, not both")
    if args.signing_key_file is not None:
        try:
            text = Path(args.signing_key_file).read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(str(args.signing_key_file), "", f"cannot read the signing key ({exc.strerror})") from None
        if not text.strip():
            raise ConfigError(str(args.signing_key_file), "", "the signing key file is empty")
        return signing_key(text)
    if args.signing_key is not None:
        if not args.signing_key.strip():
            raise ConfigError("--signing-key", "", "empty key")
        return signing_key(args.signing_key)
    return None


def add_run_parser(sub) -> argparse.ArgumentParser:
    """Register ``fahex-sitl run``'s options on an argparse sub-parser collection; returns its parser (the caller
    sets what runs it)."""
    p = sub.add_parser("run", help="run the SITL: a MAVLink vehicle on UDP (PX4 hexarotor)",
                       description="Run the simulated vehicle and serve MAVLink on UDP (PX4 ports by default).")
    p.add_argument("--vehicle", type=Path, default=None, help="vehicle YAML (default: the shipped one)")
    p.add_argument("--controllers", type=Path, default=None,
                   help="directory of controller artifacts (default: the shipped fahex_sitl/data/controllers)")
    p.add_argument("--speedup", type=float, default=1.0,
                   help="simulated seconds per wall second (default 1; 0 = as fast as possible)")
    p.add_argument("--instance", type=int, default=0,
                   help="instance N (0..253): sysid N+1, GCS link on local port 18570+N and API link 14580+N -> "
                        "14540+N; the GCS link still sends to 14550 for every N, as PX4 does (default 0)")
    p.add_argument("--home", type=str, default=None, metavar="LAT,LON,ALT[,YAW]",
                   help="start position and heading (default PX4's 47.397742,8.545594,488,0); write "
                        "--home=LAT,... when LAT is negative")
    p.add_argument("--mission", type=Path, default=None, help="preload a mission (QGC WPL 110 or .plan)")
    p.add_argument("--tlog", type=Path, default=None,
                   help="write a MAVProxy-format .tlog: every packet once per direction")
    p.add_argument("--log-dir", type=Path, default=Path("log"), metavar="DIR",
                   help="where the PX4 ULog flight logs go, one per arm -> disarm (default: ./log, as PX4 SITL)")
    p.add_argument("--tlog-per-link", action="store_true",
                   help="with --tlog: one file per link instead (sitl.tlog -> sitl.gcs.tlog, sitl.api.tlog, ...)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S wall-clock seconds")
    p.add_argument("--sim-duration", type=float, default=None, metavar="S",
                   help="stop after S simulated seconds (soak runs)")
    p.add_argument("--listen", action="append", default=[], metavar="[HOST:]PORT",
                   help="server link: bind PORT and answer whoever talks (repeatable)")
    p.add_argument("--out", action="append", default=[], metavar="HOST:PORT",
                   help="extra link sending to HOST:PORT (repeatable)")
    p.add_argument("--no-gcs", action="store_true", help="no GCS link (18570+N -> 14550)")
    p.add_argument("--no-api", action="store_true", help="no API link (14580+N -> 14540+N)")
    p.add_argument("--gcs-remote", type=str, default=None, metavar="HOST:PORT",
                   help="where the GCS link sends (default 127.0.0.1:14550)")
    p.add_argument("--api-remote", type=str, default=None, metavar="HOST:PORT",
                   help="where the API link sends (default 127.0.0.1:14540+N)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="set a parameter at start-up (repeatable), e.g. RTL_RETURN_ALT=15")
    p.add_argument("--seed", type=seed_int, default=0, help="seed of sensor noise and turbulence (>= 0)")
    p.add_argument("--stats-json", type=Path, default=None, help="write the run summary as JSON at exit")
    p.add_argument("--quiet", action="store_true",
                   help="nothing on stderr but errors: no start-up, flight-event and summary lines")
    p.add_argument("--signing-key", type=str, default=None, metavar="KEY",
                   help="MAVLink 2 signing: 64 hex digits, or a passphrase (key = SHA-256, as MAVProxy's 'signing "
                        "setup'); unsigned, wrongly signed and replayed packets are then rejected and counted")
    p.add_argument("--signing-key-file", type=Path, default=None, metavar="FILE",
                   help="the same, read from a file (keeps the key off the command line)")
    p.add_argument("--signing-setup-link", action="append", default=[], metavar="LINK",
                   help="a link trusted with SETUP_SIGNING (gcs, api, listenN, outN; repeatable): an unsigned "
                        "SETUP_SIGNING sets the key there. Elsewhere only one signed with the current key does")
    p.add_argument("--payload", action="store_true",
                   help="fly the cable-suspended payload (paper Sect. 5.1) on its winch, MAVLink component 169 "
                        "(MAV_CMD_DO_WINCH, WINCH_STATUS)")
    p.add_argument("--rerun", type=str, default=None, metavar="SINK",
                   help="live rerun view: 'spawn' (start a viewer), a rerun+http:// address, or FILE.rrd")
    return p


#: What a correct value of each parsed option looks like, said after the mistake.
_EXAMPLES = {"--home": "e.g. --home 47.397742,8.545594,488 (--home=-35.36,... for a south latitude)",
             "--gcs-remote": "e.g. --gcs-remote 127.0.0.1:14550", "--api-remote": "e.g. --api-remote 127.0.0.1:14540",
             "--listen": "e.g. --listen 14600 or --listen 127.0.0.1:14600", "--out": "e.g. --out 127.0.0.1:14551"}


def _option(option: str, parse, text: str, *extra):
    """``parse(text, *extra)``, its ValueError turned into a one-line ConfigError naming ``option`` and showing a
    correct value."""
    try:
        return parse(text, *extra)
    except ValueError as err:
        raise ConfigError(option, "", f"{err}; {_EXAMPLES[option]}") from None


def config_from_args(args: argparse.Namespace) -> DaemonConfig:
    """Validate the command line into a :class:`DaemonConfig` (ConfigError with one line on mistakes)."""
    n = int(args.instance)
    if not 0 <= n <= 253:
        raise ConfigError("--instance", "", f"must be 0..253, got {n}")
    if not (math.isfinite(args.speedup) and 0 <= args.speedup <= 1000):
        raise ConfigError("--speedup", "", f"must be 0..1000 (0: as fast as possible), got {args.speedup}")
    home = _option("--home", parse_home, args.home) if args.home else DEFAULT_HOME
    links = []
    if not args.no_gcs:
        remote = _option("--gcs-remote", parse_hostport, args.gcs_remote) if args.gcs_remote \
            else ("127.0.0.1", GCS_REMOTE)
        links.append(LinkConfig("gcs", ("0.0.0.0", GCS_LOCAL_BASE + n), remote))
    if not args.no_api:
        remote = _option("--api-remote", parse_hostport, args.api_remote) if args.api_remote \
            else ("127.0.0.1", API_REMOTE_BASE + n)
        links.append(LinkConfig("api", ("0.0.0.0", API_LOCAL_BASE + n), remote))
    for i, spec in enumerate(args.listen):
        links.append(LinkConfig(f"listen{i}", _option("--listen", parse_hostport, spec, "0.0.0.0"), None))
    for i, spec in enumerate(args.out):
        links.append(LinkConfig(f"out{i}", ("0.0.0.0", 0), _option("--out", parse_hostport, spec)))
    if not links:
        raise ConfigError("--no-gcs --no-api", "", "no link left: add --listen PORT or --out HOST:PORT")
    trusted = set(getattr(args, "signing_setup_link", None) or ())
    unknown = sorted(trusted - {lc.name for lc in links})
    if unknown:
        raise ConfigError("--signing-setup-link", unknown[0],
                          f"no such link (the links: {', '.join(lc.name for lc in links)})")
    links = [replace(lc, trusted=lc.name in trusted) for lc in links]
    for lc in links:                     # before the compile, not after it
        if lc.remote is not None:
            try:
                socket.gethostbyname(lc.remote[0])
            except OSError as err:
                raise ConfigError(f"link {lc.name}", "remote", f"cannot resolve host {lc.remote[0]!r}: "
                                                               f"{err.strerror or err}") from None
    params = []
    for spec in args.param:
        name, eq, value = spec.partition("=")
        try:
            if not eq:
                raise ValueError
            params.append((name.strip(), float(value)))
        except ValueError:
            raise ConfigError("--param", spec, "expected NAME=VALUE with a number") from None
    if Path(args.log_dir).exists() and not Path(args.log_dir).is_dir():
        raise ConfigError("--log-dir", str(args.log_dir), "not a directory")
    if args.tlog_per_link and args.tlog is None:
        raise ConfigError("--tlog-per-link", "", "needs --tlog PATH (the per-link files are named after it)")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigError("--duration", "", f"must be > 0 seconds, got {args.duration}")
    if args.sim_duration is not None and not (math.isfinite(args.sim_duration) and args.sim_duration > 0):
        raise ConfigError("--sim-duration", "", f"must be > 0 seconds, got {args.sim_duration}")
    return DaemonConfig(links=tuple(links), instance=n, speedup=float(args.speedup), home=home,
                        vehicle=args.vehicle, controllers=args.controllers,
                        mission=args.mission, tlog=args.tlog, tlog_per_link=bool(args.tlog_per_link),
                        duration_s=args.duration, sim_duration_s=args.sim_duration, params=tuple(params),
                        seed=int(args.seed),
                        stats_json=args.stats_json, quiet=bool(args.quiet), rerun=args.rerun,
                        signing=_signing_from_args(args), payload=bool(getattr(args, "payload", False)),
                        log_dir=Path(args.log_dir))


def _instance_free(n: int) -> bool:
    """True if instance ``n``'s two local ports (GCS 18570+n, API 14580+n) can be bound now."""
    socks = []
    try:
        for port in (GCS_LOCAL_BASE + n, API_LOCAL_BASE + n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            s.bind(("0.0.0.0", port))
        return True
    except OSError:
        return False
    finally:
        for s in socks:
            s.close()


def port_clash_advice(err: ConfigError, cfg: DaemonConfig) -> ConfigError:
    """``err`` with the way out added when a link could not bind its port: for the GCS and API links (whose ports
    follow ``--instance``), the next instance whose ports are free; for ``--listen``, another port."""
    if err.key != "bind" or "in use" not in err.detail:
        return err
    link = next((lc for lc in cfg.links if f"link {lc.name}" == err.source), None)
    if link is None:
        return err
    port = link.bind[1]
    if link.name in ("gcs", "api"):
        free = next((n for n in range(cfg.instance + 1, 254) if _instance_free(n)), None)
        way_out = (f"run this one with --instance {free} (ports {GCS_LOCAL_BASE + free} and "
                   f"{API_LOCAL_BASE + free} are free)" if free is not None else "stop the other one")
        return ConfigError(f"--instance {cfg.instance}", "",
                           f"the {link.name.upper()} link's port {port} is in use (another fahex-sitl or PX4 SITL?): "
                           f"{way_out}, or --no-{link.name}")
    if link.name.startswith("listen"):
        return ConfigError("--listen", "", f"port {port} is in use: pick another port")
    return err
