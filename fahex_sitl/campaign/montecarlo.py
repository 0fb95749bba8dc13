"""Monte Carlo of a scenario over the parameters the μ-analysis treats as uncertain (paper Sect. 4.3): m, I_xx,
I_yy, I_zz and the six motor time constants, each drawn uniformly within ±spread of its nominal value. The
controllers and the allocation keep their nominal model; only the simulated vehicle changes."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..scenarios.runner import ExitStatus, Perturbation, load_models, run_scenario
from ..scenarios.spec import load_scenario

__all__ = ["MonteCarloResult", "draw_perturbations", "monte_carlo", "plot_monte_carlo"]

METRICS = ("rms_pos_error", "max_pos_error", "max_tilt_deg", "saturated_time", "max_recovery_time")
#: What each metric is, with its unit (figure axes and printed summaries).
METRIC_LABELS = {"rms_pos_error": ("RMS position error", "m"), "max_pos_error": ("max position error", "m"),
                 "max_tilt_deg": ("max tilt", "deg"), "saturated_time": ("time with a rotor at a bound", "s"),
                 "max_recovery_time": ("longest recovery after a disturbance", "s")}


def draw_perturbations(n: int, spread: float, seed: int) -> list[Perturbation]:
    """``n`` reproducible draws: 10 independent uniform factors in [1 − spread, 1 + spread]."""
    check_draws(n, spread)
    rng = np.random.default_rng(seed)
    f = rng.uniform(1.0 - spread, 1.0 + spread, size=(n, 10))
    return [Perturbation(mass_scale=float(r[0]), inertia_scale=tuple(map(float, r[1:4])),
                         time_constant_scale=tuple(map(float, r[4:10]))) for r in f]


def check_draws(draws: int, spread: float) -> None:
    """ConfigError unless ``draws >= 1`` and ``0 <= spread < 1`` (a spread >= 1 draws zero or negative masses)."""
    from ..config import ConfigError

    if not (isinstance(draws, (int, np.integer)) and draws >= 1):
        raise ConfigError("--draws", "", f"must be an integer >= 1, got {draws}")
    if not (np.isfinite(spread) and 0.0 <= spread < 1.0):
        raise ConfigError("--spread", "", f"must be in [0, 1) (a spread >= 1 draws zero or negative masses), "
                                          f"got {spread}")


def _one(args, models=None) -> dict:
    """One draw's record: a pure function of (scenario, draw index, its factors), wherever it runs. The scenario
    travels parsed; the files it names (vehicle, controllers) are read on the worker, relative to ``base``
    (``models``: already read, :func:`~fahex_sitl.scenarios.runner.load_models`)."""
    index, scn, base, pert = args
    res = run_scenario(scn, base, perturbation=pert, models=models)
    m = {k: res.metrics.get(k) for k in METRICS}
    return {"draw": index, "status": res.status.value, "passed": res.passed, "failures": res.failures, **m,
            "factors": [pert.mass_scale, *pert.inertia_scale, *pert.time_constant_scale]}


def _chunk(jobs: list) -> list[tuple[int, dict]]:
    """The engine's unit of work: ``(draw index, record)`` for each job. The jobs of a chunk fly one scenario, whose
    vehicle and controllers are read once for all of them (a draw perturbs only the simulated plant)."""
    if not jobs:
        return []
    _, scn, base, _ = jobs[0]
    models = load_models(scn, base)
    return [(j[0], _one(j, models)) for j in jobs]


@dataclass
class MonteCarloResult:
    name: str
    runs: list[dict]
    spread: float
    seconds: float
    seed: int = 0
    engine: str = ""

    def summary(self) -> dict:
        """Counts and metric statistics; ``draws``: the per-draw records in draw order (the same on any engine)."""
        stable = [r for r in self.runs if r["status"] not in (ExitStatus.DIVERGED.value, ExitStatus.CRASHED.value)]
        out = {"name": self.name, "n_draws": len(self.runs), "stable": len(stable),
               "passed": sum(r["passed"] for r in self.runs), "spread": self.spread, "seed": self.seed,
               "seconds": self.seconds, "engine": self.engine, "draws": self.runs, "metrics": {}}
        for k in METRICS:
            vals = np.array([r[k] for r in self.runs if r[k] is not None], dtype=float)
            if vals.size:
                out["metrics"][k] = {"min": float(vals.min()), "median": float(np.median(vals)),
                                     "p95": float(np.percentile(vals, 95)), "max": float(vals.max())}
        worst = max(self.runs, key=lambda r: r["max_pos_error"] if r["max_pos_error"] is not None else np.inf)
        out["worst_draw"] = {"factors": worst["factors"], "max_pos_error": worst["max_pos_error"],
                             "status": worst["status"]}
        return out


def monte_carlo(path: str | Path, draws: int = 200, spread: float = 0.2, seed: int = 0,
                workers: int | None = None, progress: bool = False, scheduler: str | None = None) -> MonteCarloResult:
    """Run ``draws`` perturbed copies of the scenario at ``path`` on the campaign engine: a local process pool of
    ``workers``, or the Dask cluster at ``scheduler`` (or ``DASK_SCHEDULER_ADDRESS``).

    The scenario is read here first, so that a mistake in it is one ConfigError before any worker starts (errors
    in a worker come back as they are: ConfigError pickles). The records come back in draw order whatever order
    they completed in. ``progress``: a bar on stderr if it is a terminal.
    """
    from .engine import Engine
    from ..progress import bar

    t0 = time.perf_counter()
    check_draws(draws, spread)
    scn = load_scenario(path)
    name = scn.name
    perts = draw_perturbations(draws, spread, seed)
    base = str(Path(path).resolve().parent)
    jobs = [(i, scn, base, p) for i, p in enumerate(perts)]
    by_draw: dict[int, dict] = {}
    with Engine(scheduler, workers) as engine, \
            bar(total=draws, desc=f"Monte Carlo {name}", unit="draw", enabled=progress) as b:
        where = engine.describe()
        results = engine.run(_chunk, jobs)
        try:
            for i, rec in results:
                by_draw.setdefault(i, rec)
                b.update()
        finally:
            if hasattr(results, "close"):
                results.close()
    runs = [by_draw[i] for i in range(draws)]
    return MonteCarloResult(name, runs, spread, time.perf_counter() - t0, seed, where)


def plot_monte_carlo(mc: MonteCarloResult, out_dir: str | Path) -> Path:
    """Histograms of the metrics and the worst position error against the mass and yaw-inertia factors."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    from matplotlib.ticker import MaxNLocator

    fig, axes = plt.subplots(2, 3, figsize=(13, 7))
    for ax, k in zip(axes.ravel(), METRICS):
        vals = np.array([r[k] for r in mc.runs if r[k] is not None], dtype=float)
        ax.hist(vals, bins=min(30, max(5, len(vals) // 3)), color="tab:blue", alpha=0.8)
        what, unit = METRIC_LABELS[k]
        ax.set_xlabel(f"{what} ({unit})")
        ax.set_ylabel("draws")
        ax.xaxis.set_major_locator(MaxNLocator(nbins=5))          # tick labels apart, whatever the range
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(True, alpha=0.3)
    ax = axes.ravel()[-1]
    f = np.array([r["factors"] for r in mc.runs])
    e = np.array([r["max_pos_error"] or 0.0 for r in mc.runs])
    sc = ax.scatter(f[:, 0], f[:, 3], c=e, cmap="viridis", s=12)
    fig.colorbar(sc, ax=ax, label="max position error (m)")
    ax.set_xlabel("mass factor m / m_nominal")
    ax.set_ylabel("yaw inertia factor I_zz / I_zz,nominal")
    ax.set_title("each draw, coloured by its max position error", fontsize=9)
    s = mc.summary()
    fig.suptitle(f"Monte Carlo {mc.name}: {s['n_draws']} draws, ±{100 * mc.spread:.0f} % on m, I, motor τ — "
                 f"{s['stable']} stable, {s['passed']} passed", fontsize=11)
    fig.tight_layout()
    p = out / f"montecarlo_{mc.name}.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p
