"""``fahex-sitl campaign CAMPAIGN.yaml``: every flight of the campaign through the engine, rows stored as they
complete, the flights already in the results directory skipped, then the table, the report and the figures."""

from __future__ import annotations

import json
import time
from pathlib import Path

from .engine import Engine
from .flight import fly_many
from .report import box_scale, format_summary, mu_margins, plot_campaign, summarize
from .spec import campaign_hash, flights, load_campaign
from .store import ResultStore

__all__ = ["run_campaign", "format_campaign"]


def _margins(store: ResultStore, c, vehicle_path: str | None, progress: bool) -> dict:
    """The μ margins of the campaign's first vehicle, computed once per results directory (about a minute)."""
    from ..progress import phase

    path = store.dir / "mu_margins.json"
    if path.exists():
        return json.loads(path.read_text())
    with phase("mu margins (modal, robust stability)", 60.0, enabled=progress):
        m = mu_margins(vehicle_path, c.sector.sigma, c.sector.zeta_min)
    path.write_text(json.dumps(m) + "\n")
    return m


def run_campaign(path: str | Path, out: str | Path | None = None, *, scheduler: str | None = None,
                 workers: int | None = None, progress: bool = False, restart: bool = False,
                 plots: bool = True) -> dict:
    """Run (or resume) the campaign at ``path``; results in ``out`` (default ``out/campaign_NAME``).

    Returns the report as a JSON-able dict; ``interrupted`` is True if Ctrl-C stopped it (the finished flights
    are stored and the tables written; the same command resumes).
    """
    from ..progress import bar

    t0 = time.perf_counter()
    c = load_campaign(path)
    out = Path(out) if out is not None else Path("out") / f"campaign_{c.name}"
    store = ResultStore(out, c.name, campaign_hash(path, c), restart=restart)
    todo_all = flights(path, c)
    done = store.done()
    todo = [f for f in todo_all if f.key not in done]
    skipped = len(todo_all) - len(todo)
    margins = None
    if c.mu_margins and c.linear_check:
        margins = _margins(store, c, todo_all[0].vehicle_path, progress)
    ran, interrupted = 0, False
    engine = Engine(scheduler, workers)
    t_fly = time.perf_counter()
    results = None
    try:
        where = engine.describe()
        results = engine.run(fly_many, todo)
        with bar(total=len(todo), desc=f"campaign {c.name}", unit="flight", enabled=progress) as b:
            for key, row in results:
                ran += store.add(key, row)
                b.update()
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if results is not None and hasattr(results, "close"):
            results.close()  # stops the pool / cancels what is queued on the cluster
        engine.close()
        store.close()
    fly_seconds = time.perf_counter() - t_fly
    valid = {f.key for f in todo_all}
    rows = [store.rows[k] for k in sorted(store.rows) if k in valid]
    tables = [str(p) for p in store.write_tables()]
    scales = {b.name: box_scale(b.ranges()) for b in c.boxes}
    report = {"name": c.name, "flights": len(todo_all), "done": len(rows), "skipped": skipped, "ran": ran,
              "interrupted": interrupted, "engine": where, "out": str(out), "tables": tables,
              "seconds": time.perf_counter() - t0, "flight_seconds": fly_seconds,
              "flights_per_second": ran / fly_seconds if ran and fly_seconds > 0 else None,
              "mu_margins": margins, "combinations": summarize(rows, margins, scales) if rows else {},
              "figures": []}
    if plots and rows and not interrupted:
        report["figures"] = [str(p) for p in plot_campaign(rows, out, c.name, c.sector.sigma, c.sector.zeta_min)]
    (Path(out) / "report.json").write_text(json.dumps(report, indent=1, sort_keys=True, default=float) + "\n")
    return report


def format_campaign(r: dict) -> str:
    head = (f"campaign {r['name']}: {r['done']} of {r['flights']} flights done ({r['ran']} run now, "
            f"{r['skipped']} already done, skipped) on {r['engine']} in {r['seconds']:.1f} s")
    if r["flights_per_second"]:
        head += f", {r['flights_per_second']:.1f} flights/s"
    lines = [head]
    if r["interrupted"]:
        lines.append("interrupted: the finished flights are stored; run the same command again to resume")
    m = r.get("mu_margins")
    if m:
        lines.append(f"  mu margins (units of the +-20 % box): modal {m['modal_margin']:.3f} (sector Re < "
                     f"-{m['sigma']}, zeta > {m['zeta_min']}), robust stability {m['rs_margin']:.3f}")
    lines += format_summary(r["combinations"])
    lines += [f"  table: {p}" for p in r["tables"]] + [f"  figure: {p}" for p in r["figures"]]
    return "\n".join(lines)
