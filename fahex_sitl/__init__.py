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
    hash of the package sources removes that hazard. ``NUMBA_CACHE_DIR`` set by the user moves the cache: the keyed
    folder is made inside it (a value that already ends in the key, as a child process inherits it, is kept).
    """
    h = hashlib.sha1()
    root = Path(__file__).resolve().parent
    for sub in ("model", "control", "allocation", "sim", "sitl"):  # the compiled tick path and what it reads
        for p in sorted((root / sub).rglob("*.py")):
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
    key = h.hexdigest()[:16]
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user and Path(user).name == key:
        return
    if user:
        path = str(Path(user) / key)
    else:
        path = str(Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "fahex_sitl" / "numba" / key)
    os.environ["NUMBA_CACHE_DIR"] = path
    if "numba" in sys.modules:  # numba already imported: its config was read, set it directly
        sys.modules["numba"].config.CACHE_DIR = path


def _one_blas_thread() -> None:
    """One BLAS thread per process, unless the user says otherwise.

    Every matrix here is small (at most about 20 x 20: the design plants, the μ-analysis' N(jω), the allocation),
    where OpenBLAS's worker threads only spin, and the design, analysis and campaign pools already run one process
    per core: measured on 2 cores, ``fahex-sitl design`` took 17.1 s of wall time and 30.5 s of CPU with the default
    threads, 7.0 s and 9.9 s with one (the γ's agree to 1e-9). Read by OpenBLAS (numpy's and SciPy's) and MKL when
    they load, so it takes effect if numpy is imported after ``fahex_sitl`` (always so in the ``fahex-sitl``
    processes and their workers); a value already set wins.
    """
    for var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


_numba_cache_dir()
_one_blas_thread()
