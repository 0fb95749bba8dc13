"""Controller artifacts: the one boundary between offline design and the runtime (docs/vehicle.md §4).

An artifact is a YAML file holding one loop's controller, continuous and discretised at the control rate, with the
signal names it expects and produces, its output limits, the hash of the vehicle it was designed for and the design
record (γ, orders, margins, …). ``fahex-sitl design`` writes them; the runtime loads and validates them with
:func:`load_controller` and never imports the design toolkit.

Discrete form (sample time ``dt``)::

    x[k+1] = A x[k] + B e[k] + L (u_sat[k] − u[k])      (L: observer-form anti-windup gain)
    u[k]   = C x[k] + D e[k]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..config import ConfigError, safe_load

__all__ = ["CASCADE_SIGNALS", "ControllerArtifact", "load_controller", "load_cascade", "dump_controller",
           "CONTROLLERS_DIR", "FORMAT", "VERSION"]

FORMAT = "fahex-sitl-controller"
VERSION = 1
CONTROLLERS_DIR = Path(__file__).resolve().parent.parent / "data" / "controllers"

#: What the runtime cascade wires to each loop: (controller inputs, controller outputs).
CASCADE_SIGNALS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "thrust": (("e_z", "vz"), ("Fz",)),
    "guidance": (("e_x", "e_y", "vx", "vy"), ("Fx", "Fy", "phi", "theta")),
    "rollpitch": (("e_phi", "e_theta", "p", "q"), ("tau_phi", "tau_theta")),
    "yaw": (("e_psi", "r"), ("tau_psi",)),
}


@dataclass(frozen=True, eq=False)
class ControllerArtifact:
    """One loop's controller as the runtime uses it (arrays are read-only)."""

    loop: str
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    vehicle_hash: str
    dt: float
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    L: np.ndarray
    low: np.ndarray
    high: np.ndarray
    Ac: np.ndarray
    Bc: np.ndarray
    Cc: np.ndarray
    Dc: np.ndarray
    method: str = "tustin"
    design: dict = field(default_factory=dict)
    source: str = ""

    @property
    def order(self) -> int:
        return self.A.shape[0]


def _matrix(data: Any, source: str, key: str, shape: tuple[int | None, int | None]) -> np.ndarray:
    if data is None:
        data = []
    try:
        a = np.array(data, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(source, key, "expected a matrix (list of lists of numbers)") from None
    rows, cols = shape
    if a.size == 0:
        a = a.reshape(rows or 0, cols or 0)
    if a.ndim == 1 and cols is not None and rows == 1:
        a = a.reshape(1, -1)
    if a.ndim != 2:
        raise ConfigError(source, key, f"expected a matrix, got an array of {a.ndim} dimensions")
    if (rows is not None and a.shape[0] != rows) or (cols is not None and a.shape[1] != cols):
        raise ConfigError(source, key, f"expected shape ({rows}, {cols}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(source, key, "contains NaN or infinite values")
    a.setflags(write=False)
    return a


def _ss(block: Any, source: str, prefix: str, nu: int, ny: int) -> tuple[np.ndarray, ...]:
    if not isinstance(block, dict):
        raise ConfigError(source, prefix, "expected a mapping with A, B, C, D")
    a = _matrix(block.get("A"), source, f"{prefix}.A", (None, None))
    n = a.shape[0]
    if a.shape[1] != n:
        raise ConfigError(source, f"{prefix}.A", f"must be square, got {a.shape}")
    b = _matrix(block.get("B"), source, f"{prefix}.B", (n, nu))
    c = _matrix(block.get("C"), source, f"{prefix}.C", (ny, n))
    d = _matrix(block.get("D"), source, f"{prefix}.D", (ny, nu))
    return a, b, c, d


def load_controller(path: str | Path, *, loop: str | None = None, vehicle_hash: str | None = None,
                    dt: float | None = None) -> ControllerArtifact:
    """Read and validate an artifact.

    Parameters
    ----------
    path : the YAML file
    loop : expected loop name (its signals must be those of :data:`CASCADE_SIGNALS`)
    vehicle_hash : expected :meth:`VehicleConfig.hash` (refuses controllers for another vehicle)
    dt : expected control period (s)

    Raises
    ------
    ConfigError
        one line naming the file and the key.
    """
    source = str(path)
    try:
        raw = safe_load(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(source, "", "file not found") from None
    except yaml.YAMLError as exc:
        raise ConfigError(source, "", f"YAML syntax error: {str(exc).splitlines()[0]}") from None
    if not isinstance(raw, dict):
        raise ConfigError(source, "", "expected a mapping")
    if raw.get("format") != FORMAT:
        raise ConfigError(source, "format", f"expected '{FORMAT}', got {raw.get('format')!r} (not a controller file)")
    if raw.get("version") != VERSION:
        raise ConfigError(source, "version", f"expected {VERSION}, got {raw.get('version')!r}")
    name = raw.get("loop")
    if name not in CASCADE_SIGNALS:
        raise ConfigError(source, "loop", f"expected one of {', '.join(CASCADE_SIGNALS)}, got {name!r}")
    if loop is not None and name != loop:
        raise ConfigError(source, "loop", f"this is a '{name}' controller, expected '{loop}'")
    signals = raw.get("signals") or {}
    want_in, want_out = CASCADE_SIGNALS[name]
    got_in, got_out = tuple(signals.get("inputs") or ()), tuple(signals.get("outputs") or ())
    if got_in != want_in:
        raise ConfigError(source, "signals.inputs", f"expected {list(want_in)}, got {list(got_in)}")
    if got_out != want_out:
        raise ConfigError(source, "signals.outputs", f"expected {list(want_out)}, got {list(got_out)}")
    veh = raw.get("vehicle") or {}
    vh = veh.get("hash")
    if not isinstance(vh, str):
        raise ConfigError(source, "vehicle.hash", "missing")
    if vehicle_hash is not None and vh != vehicle_hash:
        raise ConfigError(source, "vehicle.hash",
                          f"designed for another vehicle ({veh.get('name', '?')}, hash {vh}); this vehicle's hash is "
                          f"{vehicle_hash}: run 'fahex-sitl design' for it")
    nu, ny = len(want_in), len(want_out)
    ac, bc, cc, dc = _ss(raw.get("continuous"), source, "continuous", nu, ny)
    disc = raw.get("discrete")
    a, b, c, d = _ss(disc, source, "discrete", nu, ny)
    if a.shape[0] != ac.shape[0]:
        raise ConfigError(source, "discrete.A", f"order {a.shape[0]} differs from the continuous {ac.shape[0]}")
    sample = disc.get("dt")
    if not isinstance(sample, (int, float)) or isinstance(sample, bool) or not sample > 0:
        raise ConfigError(source, "discrete.dt", f"expected a positive number of seconds, got {sample!r}")
    if dt is not None and not math.isclose(sample, dt, rel_tol=1e-9):
        raise ConfigError(source, "discrete.dt", f"discretised at {sample} s, the control period is {dt} s")
    aw = _matrix(disc.get("antiwindup", np.zeros((a.shape[0], ny)).tolist()), source, "discrete.antiwindup",
                 (a.shape[0], ny))
    # an open-loop unstable controller pole can be legitimate (a near-integrator); a wildly unstable one is not
    rho = max(abs(np.linalg.eigvals(a))) if a.size else 0.0
    if rho > 1.0 + 10.0 * sample:
        raise ConfigError(source, "discrete.A", f"controller has a pole far outside the unit circle (|z| = {rho:.4f})")
    if aw.size and max(abs(np.linalg.eigvals(a - aw @ c))) >= 1.0:
        raise ConfigError(source, "discrete.antiwindup", "A - L C must be stable (|z| < 1)")
    lim = raw.get("limits") or {}
    low = _matrix([lim.get("low")], source, "limits.low", (1, ny))[0]
    high = _matrix([lim.get("high")], source, "limits.high", (1, ny))[0]
    if np.any(low >= high):
        raise ConfigError(source, "limits", "each low limit must be below its high limit")
    return ControllerArtifact(name, want_in, want_out, vh, float(sample), a, b, c, d, aw, low, high, ac, bc, cc, dc,
                              str(disc.get("method", "tustin")), dict(raw.get("design") or {}), source)


def load_cascade(directory: str | Path | None = None, *, vehicle_hash: str | None = None,
                 dt: float | None = None) -> dict[str, ControllerArtifact]:
    """The four loops' artifacts from ``directory`` (default: the shipped ones), validated."""
    folder = CONTROLLERS_DIR if directory is None else Path(directory)
    return {n: load_controller(folder / f"{n}.yaml", loop=n, vehicle_hash=vehicle_hash, dt=dt)
            for n in CASCADE_SIGNALS}


def _fmt(a: np.ndarray) -> list:
    return [[float(f"{v:.17g}") for v in row] for row in np.atleast_2d(a)]


def dump_controller(path: str | Path, *, loop: str, vehicle_name: str, vehicle_hash: str,
                    continuous: tuple[np.ndarray, ...], discrete: tuple[np.ndarray, ...], dt: float,
                    antiwindup: np.ndarray, low, high, design: dict, method: str = "tustin") -> None:
    """Write an artifact (the inverse of :func:`load_controller`)."""
    ins, outs = CASCADE_SIGNALS[loop]
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "loop": loop,
        "vehicle": {"name": vehicle_name, "hash": vehicle_hash},
        "signals": {"inputs": list(ins), "outputs": list(outs)},
        "limits": {"low": [float(v) for v in low], "high": [float(v) for v in high]},
        "continuous": dict(zip("ABCD", map(_fmt, continuous))),
        "discrete": {"dt": float(dt), "method": method, **dict(zip("ABCD", map(_fmt, discrete))),
                     "antiwindup": _fmt(antiwindup)},
        "design": design,
    }
    text = f"# {loop} controller written by 'fahex-sitl design'; do not edit by hand\n"
    text += yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=120)
    Path(path).write_text(text, encoding="utf-8")
