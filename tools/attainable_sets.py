#!/usr/bin/env python3
"""Paper Figs. 7-8: attainable force and moment sets of the FA-Hex (thin wrapper over ``fahex-sitl attainable``).

Usage: python tools/attainable_sets.py [--vehicle FILE] [--out DIR] [--json]
"""
import sys

from fahex_sitl.cli import main

if __name__ == "__main__":
    sys.exit(main(["attainable", *sys.argv[1:]]))
