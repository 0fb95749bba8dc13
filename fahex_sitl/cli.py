"""``fahex-sitl``: the one command-line entry point.

Subcommands: ``run`` (the SITL), ``design`` (H∞ designs and artifacts), ``scenario``, ``montecarlo`` and
``campaign`` (closed-loop runs, on a local pool or a Dask cluster), ``openloop`` (Sect. 4.1 linear vs nonlinear step), ``attainable`` (Figs. 7–8), ``bench``.
Commands that produce figures also take ``--json`` and then print one JSON object on stdout.
A user's mistake (a bad option, bad YAML, a missing or unreadable file, a bad mission file) prints one line
``error: …`` on stderr and exits with status 2, never a traceback — also when it happens in a worker process.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .argtypes import (  # noqa: F401 - the argparse types, public here too
    OneLineParser, finite_float, positive_float, positive_int, seed_int, spread_fraction,
)
from .config import ConfigError

__all__ = ["main", "OneLineParser", "finite_float", "positive_float", "positive_int", "seed_int", "spread_fraction", "version"]

DESCRIPTION = ("fahex-sitl: MAVLink SITL autopilot of a fully actuated hexacopter, and the tools of its "
               "H-infinity design (paper figures, scenarios, Monte Carlo, mu-analysis).")


def version() -> str:
    """The installed distribution's version (package metadata)."""
    from importlib.metadata import PackageNotFoundError, version as dist_version

    try:
        return dist_version("fahex-sitl")
    except PackageNotFoundError:   # run from a source tree that was never installed
        from . import __version__

        return __version__


def _user_error(exc: BaseException) -> str | None:
    """The one line for a user's mistake, or None for a bug (which keeps its traceback)."""
    from .mission.files import MissionFileError

    if isinstance(exc, (ConfigError, MissionFileError)):
        return str(exc)
    if isinstance(exc, OSError) and exc.strerror:
        where = exc.filename if exc.filename is not None else ""
        return f"{where}: {exc.strerror}" if where else exc.strerror
    return None


def _emit(args: argparse.Namespace, data: dict, text: str) -> None:
    if getattr(args, "json", False):
        print(json.dumps(data, indent=None, sort_keys=True, default=float))
    else:
        print(text)


def _vehicle(args: argparse.Namespace):
    from .model.vehicle import load_vehicle

    return load_vehicle(args.vehicle)


def cmd_openloop(args: argparse.Namespace) -> int:
    """Sect. 4.1: the paper's open-loop step applied to the nonlinear and the linearised model (Figs. 5–6)."""
    import numpy as np

    from .model.openloop import PAPER_STEP_WRENCH, open_loop_step

    v = _vehicle(args)
    wrench = np.array(args.wrench if args.wrench else PAPER_STEP_WRENCH, dtype=float)
    res = open_loop_step(v, wrench, duration=args.duration)
    names = ("x", "y", "z", "phi", "theta", "psi")
    idx = (0, 1, 2, 6, 7, 8)
    horizons = (0.5, 1.0, 2.0)
    rel = {f"{h:g}s": dict(zip(names, map(float, res.relative_deviation(h)[list(idx)]))) for h in horizons}
    first = {k: max(v_, key=v_.get) for k, v_ in rel.items()}
    figs = []
    if not args.no_plots:
        from .plots.openloop import plot_open_loop

        figs = [str(p) for p in plot_open_loop(res, args.out)]
    data = {"wrench": wrench.tolist(), "relative_deviation": rel, "largest_deviation": first, "figures": figs}
    lines = [f"open-loop step {wrench.tolist()} from hover ({v.name}); |nonlinear - linear| / peak |linear|:"]
    lines.append("  horizon " + "".join(f"{n:>9}" for n in names))
    for k, d in rel.items():
        lines.append(f"  {k:>7} " + "".join(f"{d[n]:9.4f}" for n in names) + f"   largest: {first[k]}")
    lines += [f"  figure: {f}" for f in figs]
    _emit(args, data, "\n".join(lines))
    return 0


def cmd_attainable(args: argparse.Namespace) -> int:
    """Figs. 7–8: attainable force and moment sets from the rotor bounds, with their extent."""
    import numpy as np

    from .model.geometry import (attainable_polytope, axis_range, effectiveness_matrix, hover_thrusts,
                                 lateral_force_polygon)

    v = _vehicle(args)
    m = effectiveness_matrix(v)
    poly = lateral_force_polygon(v)
    radii = np.hypot(poly[:, 0], poly[:, 1])
    edges = np.vstack([poly, poly[:1]])
    seg = edges[1:] - edges[:-1]
    cross = seg[:, 0] * -edges[:-1, 1] - seg[:, 1] * -edges[:-1, 0]     # 2-D cross product (distance to origin)
    inner = float(np.min(np.abs(cross) / np.linalg.norm(seg, axis=1)))
    names = ("Fx", "Fy", "Fz", "tau_x", "tau_y", "tau_z")
    ranges = {n: list(axis_range(v, i)) for i, n in enumerate(names)}
    afs = attainable_polytope(v, "force")
    ams = attainable_polytope(v, "moment")
    figs = []
    if not args.no_plots:
        from .plots.attainable import plot_attainable_sets

        figs = [str(p) for p in plot_attainable_sets(v, args.out)]
    data = {
        "tilt_deg": v.geometry.tilt_deg, "cond_M": float(np.linalg.cond(m)),
        "hover_rotor_thrust_n": hover_thrusts(v).tolist(),
        "hover_lateral_polygon_n": poly.tolist(), "hover_lateral_min_n": inner,
        "hover_lateral_max_n": float(radii.max()),
        "hover_axis_ranges": ranges,
        "afs_zero_torque_extent": {"min": afs.min(axis=0).tolist(), "max": afs.max(axis=0).tolist()},
        "ams_hover_extent": {"min": ams.min(axis=0).tolist(), "max": ams.max(axis=0).tolist()},
        "figures": figs,
    }
    lines = [f"{v.name}: tilt {v.geometry.tilt_deg:g} deg, cond(M) = {data['cond_M']:.2f}, "
             f"hover rotor thrust {hover_thrusts(v).mean():.4f} N",
             f"hover lateral force set: {len(poly)}-gon, {inner:.3f} N (edges) to {radii.max():.3f} N (vertices)"]
    for n, (lo, hi) in ranges.items():
        unit = "N" if n.startswith("F") else "N m"
        lines.append(f"  {n:>6} at hover: [{lo:+.3f}, {hi:+.3f}] {unit}")
    lines.append("AFS (zero torque) extent: " + ", ".join(
        f"{a} [{lo:+.2f}, {hi:+.2f}]" for a, lo, hi in zip("xyz", afs.min(0), afs.max(0))) + " N")
    lines.append("AMS (hover force) extent: " + ", ".join(
        f"{a} [{lo:+.3f}, {hi:+.3f}]" for a, lo, hi in zip("xyz", ams.min(0), ams.max(0))) + " N m")
    lines += [f"  figure: {f}" for f in figs]
    _emit(args, data, "\n".join(lines))
    return 0


def cmd_design(args: argparse.Namespace) -> int:
    """Sect. 3–4.2: the four loops, full vs reduced order, analysed; artifacts written (docs/design.md)."""
    import time

    from .design.analysis import cascade_modes
    from .design.cascade_design import design_cascade, write_artifacts
    from .design.loops import LOOP_ORDER, load_loop
    from .control.artifact import CONTROLLERS_DIR, load_cascade

    v = _vehicle(args)
    loops = None
    if args.loops is not None:
        loops = {n: load_loop(args.loops / f"{n}.yaml") for n in LOOP_ORDER}
    log = None if args.json else print  # under --json stdout is the JSON object and stderr stays quiet
    from .progress import bar

    t0 = time.perf_counter()
    with bar(total=1, desc="design", unit="step", enabled=not args.json) as b:
        designs = design_cascade(v, loops, progress=log, bar=b)
    seconds = time.perf_counter() - t0
    out_dir = CONTROLLERS_DIR if args.install else args.output
    paths = write_artifacts(v, designs, out_dir, control_hz=args.control_hz)
    arts = load_cascade(out_dir, vehicle_hash=v.hash(), dt=1.0 / args.control_hz)
    modes = {m: cascade_modes(v, arts, lateral_mode=m) for m in ("force_first", "paper")}
    figs = []
    if not args.no_plots:
        from .plots.design import plot_design

        figs = plot_design(designs, modes, args.out)
    loops_out = {}
    for name, d in designs.items():
        r = d.record()
        loops_out[name] = {
            "order": r["order"], "full_order": r["full_order"], "gamma": r["gamma"], "gamma_full": r["gamma_full"],
            "gamma_ratio": r["gamma"] / r["gamma_full"], "bandwidth_rad_s": r["bandwidth_rad_s"],
            "bandwidth_full_rad_s": r["bandwidth_full_rad_s"], "channel_norms": r["channel_norms"],
            "channel_norms_full": r["channel_norms_full"], "min_damping": r["min_damping"],
            "slowest_pole_real": r["slowest_pole_real"], "margins": r["margins"], "seconds": r["seconds"],
            # the local optima over the seeded starts (per axis for a decoupled loop; the loop's gamma is the
            # max over its axes): gamma_best before the secondary objective, spread = (worst - best) / best
            "starts": r["starts"], "gamma_best": max(a["gamma_best"] for a in r["axes"].values()),
            "gamma_spread": max(a["gamma_spread"] for a in r["axes"].values()),
            "starts_at_best": min(a["starts_at_best"] for a in r["axes"].values()), "axes": r["axes"]}
    cascade = {m: {"stable": c.stable, "spectral_radius": c.spectral_radius, "slowest_pole_real": c.slowest_real,
                   "min_damping": c.min_damping} for m, c in modes.items()}
    data = {"loops": loops_out, "cascade": cascade, "seconds": seconds, "artifacts": [str(p) for p in paths],
            "figures": figs, "paper": {"thrust_bandwidth_rad_s": 1.25, "thrust_Sd_norm": 0.0180,
                                       "pole_real_below": -0.65, "damping_above": 0.7}}
    lines = [f"{'loop':10s} {'order':>5s} {'full':>4s} {'gamma':>8s} {'gamma_full':>10s} {'ratio':>6s} "
             f"{'bw rad/s':>8s} {'min zeta':>8s} {'seconds':>7s}"]
    for n, d in loops_out.items():
        lines.append(f"{n:10s} {d['order']:5d} {d['full_order']:4d} {d['gamma']:8.4f} {d['gamma_full']:10.4f} "
                     f"{d['gamma_ratio']:6.3f} {d['bandwidth_rad_s']:8.3f} {d['min_damping']:8.3f} "
                     f"{d['seconds']:7.1f}")
    lines.append("criterion: max of the Eq. (12) channel norms on P(s) of Eq. (11), for both designs")
    th = loops_out["thrust"]
    lines.append(f"thrust: bandwidth {th['bandwidth_rad_s']:.3f} rad/s (paper 1.25), weighted ||W_e S_d W_d|| = "
                 f"{th['channel_norms']['d->z1']:.4f} (the paper's 0.0180 is the unweighted d -> e: fahex-sitl "
                 f"analyze)")
    for m, c in cascade.items():
        lines.append(f"cascade ({m}): {'stable' if c['stable'] else 'UNSTABLE'}, slowest pole Re = "
                     f"{c['slowest_pole_real']:.3f} (paper < -0.65), min damping {c['min_damping']:.3f} "
                     f"(paper > 0.7)")
    lines.append(f"total design time {seconds:.1f} s; artifacts in {out_dir}")
    lines += [f"  figure: {f}" for f in figs]
    _emit(args, data, "\n".join(lines))
    return 0


#: Units of the printed scenario metrics.
METRIC_UNITS = {"rms_pos_error": "m", "max_pos_error": "m", "max_tilt_deg": "deg", "saturated_time": "s",
                "max_recovery_time": "s", "waypoints_reached": ""}


def describe_disturbance(d) -> str:
    """``force y +0.80 N for 3.0 s``: one scenario disturbance in words."""
    if d.kind == "payload_kick":
        return f"payload kick {d.axis} {d.value:+.2f} rad/s"
    unit = "N" if d.kind == "force" else "N m"
    length = f"for {d.duration:g} s" if d.duration is not None else "from then on"
    return f"{d.kind} {d.axis} {d.value:+.2f} {unit} {length}"


def cmd_scenario(args: argparse.Namespace) -> int:
    """Run a scenario file in closed loop with the nonlinear model and print its metrics."""
    from .scenarios.runner import run_scenario
    from .scenarios.spec import load_scenario

    scn = load_scenario(args.file)
    for out in [args.rrd] if args.rrd else []:      # fail now, not after the flight
        out.parent.mkdir(parents=True, exist_ok=True)
        with open(out, "ab"):
            pass
    res = run_scenario(scn, Path(args.file).parent)     # paths inside the file are relative to it
    figs = []
    if args.plots:
        from .plots.scenario import plot_scenario

        figs = [str(p) for p in plot_scenario(res, scn, args.out)]
    if args.rrd:
        from .logging.rerun_log import write_recording

        write_recording(res.loop, args.rrd, name=scn.name)
        figs.append(str(args.rrd))
    data = res.to_dict()
    data["outputs"] = figs
    m = res.metrics
    lines = [f"{scn.name}: {res.status.value}, {'PASS' if res.passed else 'FAIL'} "
             f"({m['t_end']:.1f} s simulated in {res.wall_seconds:.2f} s)"]
    for k, unit in METRIC_UNITS.items():
        if k in m:
            val = m[k]
            lines.append(f"  {k:20s} {val:.4f} {unit}" if isinstance(val, float) else f"  {k:20s} {val}")
    for d in m.get("disturbances", []):
        rt = "not recovered" if d["recovery_time"] is None else f"recovered in {d['recovery_time']:.2f} s"
        what = "; ".join(describe_disturbance(x) for x in scn.disturbances if x.t_start == d["t"]) or "disturbance"
        lines.append(f"  at {d['t']:6.1f} s, {what}: peak error {d['peak_error']:.3f} m, {rt}")
    lines += [f"  failure: {f}" for f in res.failures]
    lines += [f"  output: {f}" for f in figs]
    _emit(args, data, "\n".join(lines))
    return 0 if res.passed else 1


def cmd_montecarlo(args: argparse.Namespace) -> int:
    """Monte Carlo over m, I and the six motor time constants (uniform within ±spread)."""
    from .campaign.montecarlo import monte_carlo

    mc = monte_carlo(args.file, draws=args.draws, spread=args.spread, seed=args.seed, workers=args.workers,
                     scheduler=args.scheduler, progress=not args.json)
    figs = []
    if not args.no_plots:
        from .campaign.montecarlo import plot_monte_carlo

        figs = [str(plot_monte_carlo(mc, args.out))]
    data = mc.summary()
    data["figures"] = figs
    lines = [f"{mc.name}: {data['n_draws']} draws (±{100 * args.spread:.0f} % on m, I_xx, I_yy, I_zz, 6 motor tau): "
             f"{data['stable']} stable, {data['passed']} passed, {data['seconds']:.1f} s on {data['engine']}"]
    for k, st in data["metrics"].items():
        unit = METRIC_UNITS.get(k, "")
        lines.append(f"  {k:18s} min {st['min']:.4f}  median {st['median']:.4f}  p95 {st['p95']:.4f}  "
                     f"max {st['max']:.4f} {unit}")
    lines += [f"  figure: {f}" for f in figs]
    _emit(args, data, "\n".join(lines))
    return 0 if data["stable"] == data["n_draws"] else 1


def cmd_campaign(args: argparse.Namespace) -> int:
    """Campaigns: the cross product of a campaign file, resumable, on the local pool or a Dask cluster."""
    from .campaign.run import format_campaign, run_campaign

    r = run_campaign(args.file, args.out, scheduler=args.scheduler, workers=args.workers, progress=not args.json,
                     restart=args.restart, plots=not args.no_plots)
    _emit(args, r, format_campaign(r))
    if r["interrupted"]:
        return 130
    return 0 if all(d["unstable_flights"] == 0 for d in r["combinations"].values()) else 1


def _engine_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run on this Dask scheduler (default: $DASK_SCHEDULER_ADDRESS, else a local process pool)")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="processes of the local pool (default: one per core, at most 2; 1: in-process)")


def cmd_bench(args: argparse.Namespace) -> int:
    """Speed figures as a table with units and targets (docs/speed.md); ``--soak``: memory growth and clock drift
    over hours of flight."""
    if args.soak is not None:
        from .perf.soak import report_failures, run_soak

        data = run_soak(args.soak)
        data.pop("daemon", None)
        _emit(args, data, "\n".join(f"{k:32s} {v}" for k, v in data.items()))
        return report_failures(data)
    from .perf.table import format_table
    from .progress import bar

    with bar(total=1, desc="bench", unit="step", enabled=not args.json) as b:
        if args.campaign:
            from .perf.campaign import bench_campaign

            data = bench_campaign(flights=48 if args.quick else 96, bar=b)
        else:
            from .perf.suite import run_benchmarks

            data = run_benchmarks(quick=args.quick, design=args.design, sitl=not args.no_sitl, bar=b)
    _emit(args, data, format_table(data))
    return 0


def cmd_analyze(args: argparse.Namespace) -> int:
    """Sect. 4.3: μ-analysis (robust stability, modal margin, worst-case ||d->z1||) with cross-checks."""
    from .robust.report import format_report, plot_analysis, run_analysis

    from .progress import bar

    v = _vehicle(args)
    with bar(total=1, desc="analyze", unit="step", enabled=not args.json) as b:
        r = run_analysis(v, draws=args.draws, fly=not args.no_flight, bar=b)
    r["figures"] = [] if args.no_plots else [str(p) for p in plot_analysis(r, args.out)]
    r.pop("_curves")
    _emit(args, r, format_report(r) + "".join(f"\n  figure: {f}" for f in r["figures"]))
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    """``fahex-sitl run``: the options into a daemon configuration (a mistake is one line, before anything is
    compiled), then the daemon until it is stopped."""
    from .sitl.process.daemon import run_daemon
    from .sitl.process.run_args import config_from_args

    return run_daemon(config_from_args(args))


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="fahex-sitl", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"fahex-sitl {version()}")
    sub = parser.add_subparsers(dest="command", required=True)

    def common(p: argparse.ArgumentParser, figures: bool = True) -> None:
        p.add_argument("--vehicle", type=Path, default=None, help="vehicle YAML (default: the shipped one)")
        p.add_argument("--json", action="store_true", help="print one JSON object")
        if figures:
            p.add_argument("--out", type=Path, default=Path("out"), help="directory for figures (default: out/)")
            p.add_argument("--no-plots", action="store_true", help="skip the figures")

    p = sub.add_parser("openloop", help="Sect. 4.1: linear vs nonlinear open-loop step (Figs. 5-6)")
    common(p)
    p.add_argument("--duration", type=positive_float, default=3.0, help="seconds (default 3)")
    p.add_argument("--wrench", type=finite_float, nargs=6, metavar=("FX", "FY", "FZ", "TX", "TY", "TZ"),
                   help="total body wrench, N and N m (default: the paper's)")
    p.set_defaults(func=cmd_openloop)

    p = sub.add_parser("attainable", help="attainable force and moment sets (Figs. 7-8)")
    common(p)
    p.set_defaults(func=cmd_attainable)

    p = sub.add_parser("design", help="H-infinity designs of the four loops; writes controller artifacts")
    common(p)
    p.add_argument("--loops", type=Path, default=None, help="directory of loop YAMLs (default: the shipped ones)")
    p.add_argument("--output", type=Path, default=Path("out/controllers"), help="artifact directory")
    p.add_argument("--install", action="store_true", help="write the artifacts into the package (shipped defaults)")
    p.add_argument("--control-hz", type=positive_float, default=500.0, help="control rate for the discretisation")
    p.set_defaults(func=cmd_design)

    p = sub.add_parser("analyze", help="Sect. 4.3: mu-analysis of the cascade (margins, worst-case gain)")
    common(p)
    p.add_argument("--draws", type=positive_int, default=2000, help="random parameter draws for the cross-check")
    p.add_argument("--no-flight", action="store_true", help="skip the nonlinear flights of the worst case")
    p.set_defaults(func=cmd_analyze)

    p = sub.add_parser("scenario", help="run a scenario file in closed loop and print its metrics")
    p.add_argument("file", type=Path)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plots", action="store_true", help="save figures")
    p.add_argument("--out", type=Path, default=Path("out"), help="directory for figures (default: out/)")
    p.add_argument("--rrd", type=Path, default=None, help="write a rerun recording")
    p.set_defaults(func=cmd_scenario)

    p = sub.add_parser("montecarlo", help="Monte Carlo of a scenario over mass, inertia and motor lags")
    p.add_argument("file", type=Path)
    p.add_argument("--draws", type=positive_int, default=200, help="number of random draws, >= 1 (default 200)")
    p.add_argument("--spread", type=spread_fraction, default=0.2,
                   help="relative half-width of the uniform draws, 0 <= spread < 1 (default 0.2: ±20 %%)")
    p.add_argument("--seed", type=seed_int, default=0, help="seed of the draws (default 0)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", type=Path, default=Path("out"))
    p.add_argument("--no-plots", action="store_true")
    _engine_options(p)
    p.set_defaults(func=cmd_montecarlo)

    p = sub.add_parser("campaign", help="a campaign file: scenarios x vehicles x boxes x failures x seeds, resumable")
    p.add_argument("file", type=Path)
    p.add_argument("--out", type=Path, default=None, help="results directory (default: out/campaign_NAME)")
    p.add_argument("--restart", action="store_true", help="discard the results already in --out")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-plots", action="store_true")
    _engine_options(p)
    p.set_defaults(func=cmd_campaign)

    p = sub.add_parser("bench", help="speed benchmarks")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quick", action="store_true", help="fewer repetitions")
    p.add_argument("--design", action="store_true", help="also time the whole cascade design")
    p.add_argument("--no-sitl", action="store_true", help="skip the MAVLink/UDP benchmarks of the SITL daemon")
    p.add_argument("--campaign", action="store_true", help="the campaign engine instead: flights/s with 1 and 2 "
                   "local workers (scaling efficiency), overhead per flight on Dask against in-process")
    p.add_argument("--soak", type=positive_float, nargs="?", const=1.0, default=None, metavar="HOURS",
                   help="soak run instead: HOURS simulated hours of looping missions as fast as possible (default 1)")
    p.set_defaults(func=cmd_bench)
    from .sitl.process.run_args import add_run_parser

    add_run_parser(sub).set_defaults(func=cmd_run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130
    except Exception as exc:  # noqa: BLE001 - a user's mistake is one line; anything else is a bug: re-raised
        line = _user_error(exc)
        if line is None:
            raise
        print(f"error: {line}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
