#!/usr/bin/env python3
"""Paper Sect. 5, Figs. 12-15: fly both paper scenarios and save their figures and rerun recordings.

Usage: python tools/paper_scenarios.py [--out DIR]
"""
import sys
from pathlib import Path

from fahex_sitl.cli import OneLineParser, main

HERE = Path(__file__).resolve().parent.parent / "missions"

if __name__ == "__main__":
    ap = OneLineParser(prog="paper_scenarios.py", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out", help="directory for figures and recordings (default: out/)")
    a = ap.parse_args()
    rc = 0
    for name in ("paper_5_1_hover_payload", "paper_5_2_waypoints"):
        rc |= main(["scenario", str(HERE / f"{name}.yaml"), "--plots", "--out", a.out,
                    "--rrd", str(Path(a.out) / f"{name}.rrd")])
    sys.exit(rc)
