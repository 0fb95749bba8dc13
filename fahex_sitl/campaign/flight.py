"""One flight of a campaign, run on whichever worker gets it: the nonlinear closed loop of the scenario with the
drawn plant (and the failure schedule), and, if asked, the linearised sector check of the same draw.

A row (:func:`fly`) holds the flight's parameters, its metrics and its exit status; nothing in it depends on the
worker, the order or the time it ran (no wall time), so a campaign's table is the same on any cluster.

The linear check is the model of the μ-analysis (docs/design.md): the cascade at hover with the continuous
controllers and first-order rotor lags, as the upper LFT ``F_u(N, Δ)`` of the ten parameters with ``Y = (1 + k δ) Y⁰``,
``k = 0.2``; a draw's factors ``f`` are ``δ = (f − 1) / k``. It is exact for every δ with all parameters positive.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np

from .spec import PARAMETERS, FlightSpec

__all__ = ["fly", "fly_many", "linear_check", "METRICS", "LFT_K"]

#: The scenario metrics kept in a row (the Monte Carlo's, and the end time).
METRICS = ("rms_pos_error", "max_pos_error", "max_tilt_deg", "saturated_time", "max_recovery_time", "t_end")
#: The box half-width of the μ-analysis model (Eq. 17: ±20 %).
LFT_K = 0.2


@functools.lru_cache(maxsize=16)
def _scenario(path: str):
    from ..scenarios.spec import load_scenario

    return load_scenario(path)


@functools.lru_cache(maxsize=8)
def _vehicle(path: str | None):
    from ..model.vehicle import default_vehicle, load_vehicle

    return default_vehicle() if path is None else load_vehicle(path)


@functools.lru_cache(maxsize=4)
def _lft(path: str | None):
    """The cascade's LFT for the vehicle (built once per worker process: about a second)."""
    from ..control.artifact import load_cascade
    from ..robust.lft import cascade_lft

    v = _vehicle(path)
    return cascade_lft(v, load_cascade(vehicle_hash=v.hash(), dt=0.002), k=LFT_K)


def linear_check(vehicle_path: str | None, factors, sigma: float, zeta_min: float) -> dict:
    """Poles of the linearised cascade for the factors: slowest real part, least damping, in the sector
    {Re s < −σ, ζ > ζ_min}, stable."""
    from ..robust.modal import in_sector

    unc = _lft(vehicle_path)
    names = [p.name for p in unc.params]
    f = dict(zip(PARAMETERS, factors))
    delta = np.array([(f[n] - 1.0) / LFT_K for n in names])
    p = unc.close(delta).poles()
    return {"lin_max_real": float(p.real.max()), "lin_min_damping": float(np.min(-p.real / np.abs(p))),
            "lin_in_sector": bool(in_sector(p, sigma, zeta_min)), "lin_stable": bool(np.all(p.real < 0.0))}


def fly(f: FlightSpec) -> dict:
    """The row of one flight (see the module docstring)."""
    from ..scenarios.runner import Perturbation, run_scenario

    scn = _scenario(f.scenario_path)
    # the draw's own noise seed, from the scenario's, the campaign seed and the draw index
    noise_seed = int(np.random.SeedSequence([scn.seed, f.seed, f.draw]).generate_state(1)[0])
    scn = dataclasses.replace(scn, seed=noise_seed, failures=tuple(scn.failures) + tuple(f.failures))
    fac = f.factors
    pert = Perturbation(mass_scale=fac[0], inertia_scale=tuple(fac[1:4]), time_constant_scale=tuple(fac[4:10]))
    res = run_scenario(scn, Path(f.scenario_path).parent, vehicle=_vehicle(f.vehicle_path), perturbation=pert)
    row = {"key": f.key, "scenario": f.scenario, "vehicle": f.vehicle, "box": f.box, "failure": f.failure,
           "seed": f.seed, "draw": f.draw, **{f"f_{p}": x for p, x in zip(PARAMETERS, fac)},
           "status": res.status.value, "passed": bool(res.passed), "failures": "; ".join(res.failures)}
    for k in METRICS:
        v = res.metrics.get(k)
        row[k] = None if v is None else float(v)
    if f.linear is not None:
        row.update(linear_check(f.vehicle_path, fac, *f.linear))
    return row


def fly_many(flights: list[FlightSpec]) -> list[tuple[str, dict]]:
    """A chunk of flights, ``(key, row)`` each (the unit of work an engine hands to a worker)."""
    return [(f.key, fly(f)) for f in flights]
