"""fahex_sitl: a MAVLink SITL autopilot for a fully actuated hexacopter with reduced-order structured H∞ control.

Method: Hachem, Roos & Miquel, "Application of Reduced-Order Robust Control to Multi-Rotor Stabilization and
Guidance". Conventions: NED world frame, FRD body frame, scalar-first quaternions rotating body to NED.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

__version__ = "0.1.0"


def _numba_cache_dir() -> None:
    """Compiled hot-path code is cached per version of the sources.

    numba's own cache invalidates a function only when *its* file changes, not when a function it calls from
    another module does, so an edited model could silently run stale machine code. Keying the cache directory on a
    hash of the package sources removes that hazard. ``NUMBA_CACHE_DIR`` set by the user wins.
    """
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    h = hashlib.sha1()
    root = Path(__file__).resolve().parent
    for sub in ("model", "control", "allocation", "sim", "sitl"):  # the compiled tick path and what it reads
        for p in sorted((root / sub).glob("*.py")):
            h.update(p.name.encode())
            h.update(p.read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "fahex_sitl" / "numba"
    path = str(base / h.hexdigest()[:16])
    os.environ["NUMBA_CACHE_DIR"] = path
    if "numba" in sys.modules:  # numba already imported: its config was read, set it directly
        sys.modules["numba"].config.CACHE_DIR = path


_numba_cache_dir()
