"""``fahex-sitl``: the one command-line entry point.

Subcommands: ``openloop`` (Sect. 4.1 linear vs nonlinear step), ``attainable`` (Figs. 7–8), ``bench``.
Commands that produce figures also take ``--json`` and then print one JSON object on stdout.
A user's mistake (bad YAML, missing file) prints one line ``error: …`` on stderr and exits with status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .config import ConfigError

__all__ = ["main"]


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
    inner = float(np.min(np.abs(np.cross(seg, -edges[:-1])) / np.linalg.norm(seg, axis=1)))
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


def cmd_bench(args: argparse.Namespace) -> int:
    """Speed figures (DESIGN.md §6)."""
    from .bench import run_benchmarks

    data = run_benchmarks(quick=args.quick)
    lines = [f"{k:32s} {v:10.3f}" for k, v in data.items()]
    _emit(args, data, "\n".join(lines))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fahex-sitl", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    def common(p: argparse.ArgumentParser, figures: bool = True) -> None:
        p.add_argument("--vehicle", type=Path, default=None, help="vehicle YAML (default: the shipped one)")
        p.add_argument("--json", action="store_true", help="print one JSON object")
        if figures:
            p.add_argument("--out", type=Path, default=Path("out"), help="directory for figures (default: out/)")
            p.add_argument("--no-plots", action="store_true", help="skip the figures")

    p = sub.add_parser("openloop", help="Sect. 4.1: linear vs nonlinear open-loop step (Figs. 5-6)")
    common(p)
    p.add_argument("--duration", type=float, default=3.0, help="seconds (default 3)")
    p.add_argument("--wrench", type=float, nargs=6, metavar=("FX", "FY", "FZ", "TX", "TY", "TZ"),
                   help="total body wrench, N and N m (default: the paper's)")
    p.set_defaults(func=cmd_openloop)

    p = sub.add_parser("attainable", help="attainable force and moment sets (Figs. 7-8)")
    common(p)
    p.set_defaults(func=cmd_attainable)

    p = sub.add_parser("bench", help="speed benchmarks")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quick", action="store_true", help="fewer repetitions")
    p.set_defaults(func=cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
