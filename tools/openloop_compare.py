#!/usr/bin/env python3
"""Paper Sect. 4.1, Figs. 5-6: linearised vs nonlinear open-loop step (thin wrapper over ``fahex-sitl openloop``).

Usage: python tools/openloop_compare.py [--duration S] [--wrench FX FY FZ TX TY TZ] [--out DIR] [--json]
"""
import sys

from fahex_sitl.cli import main

if __name__ == "__main__":
    sys.exit(main(["openloop", *sys.argv[1:]]))
