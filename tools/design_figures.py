#!/usr/bin/env python3
"""Paper Sect. 4.2, Fig. 9: redesign the four loops and save the sensitivity, pole and cascade figures
(thin wrapper over ``fahex-sitl design``; artifacts go to out/controllers unless --install is given).

Usage: python tools/design_figures.py [--out DIR] [--json] [--install]
"""
import sys

from fahex_sitl.cli import main

if __name__ == "__main__":
    sys.exit(main(["design", *sys.argv[1:]]))
