"""Campaign files (YAML): the cross product of scenarios, vehicles, uncertainty boxes, failure schedules and seeds,
``draws`` flights in each combination (docs/design.md, "Campaigns").

Example (``fahex_sitl/data/campaigns/mu_paper_box.yaml`` is the shipped μ comparison)::

    name: demo
    draws: 100                       # flights per combination
    scenarios: [hover_pulse.yaml]    # relative to this file, or a shipped scenario by name
    vehicles: [shipped]              # 'shipped' or a vehicle YAML
    boxes:
      - {name: paper, spread: 0.2}                    # every parameter within +-20 %
      - {name: heavy, m: [1.0, 1.3], tau1: [1.0, 2.0], draws: 20}  # factor ranges, the rest nominal
    failures:
      - {name: none}
      - {name: rotor_out, each_rotor_out_at: 2.0}     # six schedules: rotor 1 ... rotor 6 off at t = 2 s
    seeds: [0, 1]
    linear_check: true               # the linearised sector check of each draw

A flight is a pure function of (campaign, its combination, draw index, seed): its parameter factors come from a
generator seeded by ``(seed, draw)`` alone, so the same draw sits at the same relative place in every box.
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import ConfigError, spec
from ..scenarios.spec import Failure

__all__ = ["PARAMETERS", "SHIPPED_SCENARIOS", "Box", "FailureSchedule", "Campaign", "FlightSpec", "load_campaign",
           "flights", "draw_unit", "campaign_hash", "scenario_path"]

#: The uncertain parameters of the μ-analysis (docs/design.md), as factors on their nominal values.
PARAMETERS = ("m", "Ixx", "Iyy", "Izz", "tau1", "tau2", "tau3", "tau4", "tau5", "tau6")

#: The scenarios shipped with the package (a campaign may name them without a path): ``hover_pulse.yaml``.
SHIPPED_SCENARIOS = Path(__file__).resolve().parent.parent / "data" / "campaigns"

_RANGE = dict(length=2, min=0.0, min_exclusive=True)


@dataclass(frozen=True)
class Box:
    """Per-parameter factor ranges ``[low, high]`` (uniform draws); ``spread`` sets every range not given to
    ``[1 - spread, 1 + spread]``; a parameter with neither stays nominal."""

    name: str = spec()
    spread: float | None = spec(None, min=0.0, max=1.0, max_exclusive=True)
    draws: int | None = spec(None, min=1, max=10_000_000, doc="flights per combination in this box (default: "
                                                                  "the campaign's draws)")
    m: tuple[float, ...] | None = spec(None, **_RANGE)
    Ixx: tuple[float, ...] | None = spec(None, **_RANGE)
    Iyy: tuple[float, ...] | None = spec(None, **_RANGE)
    Izz: tuple[float, ...] | None = spec(None, **_RANGE)
    tau1: tuple[float, ...] | None = spec(None, **_RANGE)
    tau2: tuple[float, ...] | None = spec(None, **_RANGE)
    tau3: tuple[float, ...] | None = spec(None, **_RANGE)
    tau4: tuple[float, ...] | None = spec(None, **_RANGE)
    tau5: tuple[float, ...] | None = spec(None, **_RANGE)
    tau6: tuple[float, ...] | None = spec(None, **_RANGE)

    def validate(self) -> None:
        for p in PARAMETERS:
            r = getattr(self, p)
            if r is not None and r[0] > r[1]:
                raise ValueError(f"{p}: the range [low, high] has low > high, got {list(r)}")

    def ranges(self) -> np.ndarray:
        """(10, 2) factor ranges, in :data:`PARAMETERS` order."""
        s = self.spread
        out = []
        for p in PARAMETERS:
            r = getattr(self, p)
            out.append(r if r is not None else ((1.0 - s, 1.0 + s) if s is not None else (1.0, 1.0)))
        return np.asarray(out, dtype=float)


@dataclass(frozen=True)
class FailureSchedule:
    """Failures injected during each flight (as in a scenario file), or ``each_rotor_out_at``: six schedules,
    one rotor off at that time each."""

    name: str = spec()
    failures: tuple[Failure, ...] = spec(())
    each_rotor_out_at: float | None = spec(None, unit="s", min=0.0)

    def validate(self) -> None:
        if self.failures and self.each_rotor_out_at is not None:
            raise ValueError("each_rotor_out_at: give either failures or each_rotor_out_at, not both")

    def expand(self) -> list[tuple[str, tuple[Failure, ...]]]:
        if self.each_rotor_out_at is None:
            return [(self.name, self.failures)]
        t = self.each_rotor_out_at
        return [(f"{self.name}{i}", (Failure(t=t, unit="motor", mode="off", instance=i),)) for i in range(1, 7)]


@dataclass(frozen=True)
class Sector:
    sigma: float = spec(0.6, unit="1/s", min=0.0, min_exclusive=True, doc="poles must have Re s < -sigma")
    zeta_min: float = spec(0.55, min=0.0, max=1.0, max_exclusive=True, doc="and damping > zeta_min")


@dataclass(frozen=True)
class Campaign:
    name: str = spec()
    scenarios: tuple[str, ...] = spec(doc="scenario files, relative to the campaign file, or shipped ones by name")
    description: str = spec("")
    draws: int = spec(1, min=1, max=10_000_000, doc="flights per combination")
    vehicles: tuple[str, ...] = spec(("shipped",), doc="'shipped' or vehicle YAMLs, relative to the campaign file")
    boxes: tuple[Box, ...] = spec((Box(name="nominal"),))
    failures: tuple[FailureSchedule, ...] = spec((FailureSchedule(name="none"),))
    seeds: tuple[int, ...] = spec((0,), min=0)
    linear_check: bool = spec(False, doc="linearised sector check of each draw (the μ-analysis model at hover)")
    mu_margins: bool = spec(False, doc="compute the μ margins (as fahex-sitl analyze does) for the report")
    sector: Sector = dataclasses.field(default_factory=Sector)

    def validate(self) -> None:
        for key, items in (("scenarios", self.scenarios), ("vehicles", self.vehicles), ("seeds", self.seeds)):
            if not items:
                raise ValueError(f"{key}: must list at least one")
            if len(set(items)) != len(items):
                raise ValueError(f"{key}: listed twice: {sorted({x for x in items if list(items).count(x) > 1})}")
        for key, items in (("boxes", self.boxes), ("failures", self.failures)):
            names = [x.name for x in items]
            if not names:
                raise ValueError(f"{key}: must list at least one")
            if len(set(names)) != len(names):
                raise ValueError(f"{key}: two entries have the same name")


@dataclass(frozen=True)
class FlightSpec:
    """One flight of a campaign, everything a worker needs (picklable; paths absolute)."""

    key: str
    scenario: str
    scenario_path: str
    vehicle: str
    vehicle_path: str | None
    box: str
    failure: str
    failures: tuple[Failure, ...]
    seed: int
    draw: int
    factors: tuple[float, ...]
    linear: tuple[float, float] | None  # (sigma, zeta_min) of the sector check, or None


def scenario_path(campaign_file: str | Path, name: str) -> Path:
    """Where a campaign's scenario ``name`` is: relative to the campaign file, else among the shipped scenarios
    (:data:`SHIPPED_SCENARIOS`); a ConfigError saying where it looked if in neither."""
    base = Path(campaign_file).resolve().parent
    for where in (base, SHIPPED_SCENARIOS):
        if (where / name).is_file():
            return where / name
    shipped = sorted(p.name for p in SHIPPED_SCENARIOS.glob("*.yaml")   # the scenarios, not the campaigns
                     if "\nscenarios:" not in p.read_text(encoding="utf-8"))
    raise ConfigError(str(campaign_file), "scenarios", f"{name}: file not found (looked in {base}/ and among the "
                      f"shipped scenarios: {', '.join(shipped)})")


def load_campaign(path: str | Path) -> Campaign:
    """Read a campaign YAML; every file it names must exist (one ConfigError before any flight)."""
    from ..config import from_mapping, parse_yaml, read_text
    from ..scenarios.spec import load_scenario

    source = str(path)
    data = parse_yaml(read_text(path), source)
    if not isinstance(data, dict):
        raise ConfigError(source, "", "expected a mapping")
    c = from_mapping(Campaign, data, source)
    base = Path(path).parent
    for i, s in enumerate(c.scenarios):
        scn = load_scenario(scenario_path(path, s))
        for f in c.failures:
            for name, fs in f.expand():
                late = [x.t for x in fs if x.t >= scn.duration]
                if late:
                    raise ConfigError(source, f"failures.{f.name}", f"a failure at t = {late[0]} s is not before "
                                      f"the end of scenario {s} ({scn.duration} s)")
    for v in c.vehicles:
        if v != "shipped" and not (base / v).is_file():
            raise ConfigError(source, "vehicles", f"{v}: not found (relative to {base})")
    return c


def draw_unit(seed: int, draw: int) -> np.ndarray:
    """The draw's 10 uniform numbers in [0, 1): a pure function of (seed, draw), whatever else runs."""
    return np.random.default_rng([int(seed), int(draw)]).random(len(PARAMETERS))


def campaign_hash(path: str | Path, c: Campaign) -> str:
    """Hash of the campaign file and every scenario and vehicle file it names: results of another version of the
    campaign are never mixed with these."""
    base = Path(path).parent
    h = hashlib.sha256(Path(path).read_bytes())
    for s in c.scenarios:
        h.update(scenario_path(path, s).read_bytes())
    for v in c.vehicles:
        if v != "shipped":
            h.update((base / v).read_bytes())
    return h.hexdigest()[:16]


def flights(path: str | Path, c: Campaign) -> list[FlightSpec]:
    """Every flight of the campaign, in a fixed order (scenario, vehicle, box, failure, seed, draw)."""
    base = Path(path).parent.resolve()
    out = []
    for s in c.scenarios:
        sname = Path(s).stem
        spath = scenario_path(path, s)
        for v in c.vehicles:
            vname = "shipped" if v == "shipped" else Path(v).stem
            vpath = None if v == "shipped" else str(base / v)
            for b in c.boxes:
                lo, hi = b.ranges().T
                for f in c.failures:
                    for fname, fs in f.expand():
                        for seed in c.seeds:
                            for d in range(b.draws or c.draws):
                                fac = tuple(float(x) for x in lo + draw_unit(seed, d) * (hi - lo))
                                key = f"{sname}|{vname}|{b.name}|{fname}|s{seed}|d{d}"
                                lin = (c.sector.sigma, c.sector.zeta_min) if c.linear_check else None
                                out.append(FlightSpec(key, sname, str(spath), vname, vpath, b.name, fname, fs,
                                                      int(seed), d, fac, lin))
    return out
