"""A campaign's report: per combination (scenario, vehicle, box, failure schedule) the flights' exit statuses and
metrics; with the linear check, the fraction of draws that leave the sector {Re s < −σ, ζ > ζ_min} or destabilise,
beside what the μ margins predict (docs/design.md, "Monte Carlo against μ"), and where in the box the violations are.
Figures: histograms of the metrics, and the worst cases against each parameter.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .flight import LFT_K
from .spec import PARAMETERS

__all__ = ["summarize", "box_scale", "format_summary", "plot_campaign", "mu_margins"]

UNSTABLE = ("diverged", "crashed")


def box_scale(ranges: np.ndarray) -> float:
    """A box's size in units of the μ-analysis box (±20 % on every parameter): the smallest α with the box inside
    α times it, max |f − 1| / k over its factor ranges. The μ margin certifies every box with α at most the margin."""
    return float(np.max(np.abs(np.asarray(ranges, float) - 1.0)) / LFT_K)


def _where(rows: list[dict], bad: list[dict]) -> dict:
    """Where the violations are: per parameter, the violators' mean factor against all draws' (the shift in standard
    deviations of the draws) and the share of violators with the parameter above nominal; the parameters sorted
    by how far apart the means are."""
    f = np.array([[r[f"f_{p}"] for p in PARAMETERS] for r in rows])
    g = np.array([[r[f"f_{p}"] for p in PARAMETERS] for r in bad])
    sd = np.where(f.std(axis=0) > 0, f.std(axis=0), 1.0)
    shift = (g.mean(axis=0) - f.mean(axis=0)) / sd
    order = np.argsort(-np.abs(shift))
    return {"order": [PARAMETERS[i] for i in order],  # an explicit list: JSON readers may sort the mappings' keys
            "shift_sd": {PARAMETERS[i]: float(shift[i]) for i in order},
            "violator_mean": {PARAMETERS[i]: float(g[:, i].mean()) for i in order},
            "all_mean": {PARAMETERS[i]: float(f[:, i].mean()) for i in order},
            "violators_above_nominal": {PARAMETERS[i]: float(np.mean(g[:, i] > 1.0)) for i in order}}


def _group(rows: list[dict], margins: dict | None, scale: float | None) -> dict:
    out: dict = {"flights": len(rows), "status": {}, "passed": sum(bool(r["passed"]) for r in rows)}
    for r in rows:
        out["status"][r["status"]] = out["status"].get(r["status"], 0) + 1
    out["unstable_flights"] = sum(r["status"] in UNSTABLE for r in rows)
    for k in ("max_pos_error", "rms_pos_error", "max_tilt_deg"):
        v = np.array([r[k] for r in rows if r.get(k) is not None], dtype=float)
        if v.size:
            out[k] = {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)), "max": float(v.max())}
    worst = max(rows, key=lambda r: r["max_pos_error"] if r.get("max_pos_error") is not None else np.inf)
    out["worst_flight"] = {"key": worst["key"], "max_pos_error": worst.get("max_pos_error"),
                           "status": worst["status"], "factors": {p: worst[f"f_{p}"] for p in PARAMETERS}}
    if "lin_in_sector" in rows[0]:
        out_sector = [r for r in rows if not r["lin_in_sector"]]
        unstable = [r for r in rows if not r["lin_stable"]]
        out.update({"box_scale": scale, "leave_sector": len(out_sector),
                    "leave_sector_fraction": len(out_sector) / len(rows), "destabilised": len(unstable),
                    "destabilised_fraction": len(unstable) / len(rows),
                    "worst_lin_max_real": max(r["lin_max_real"] for r in rows),
                    "worst_lin_min_damping": min(r["lin_min_damping"] for r in rows)})
        if margins is not None and scale is not None:
            out["mu_prediction"] = {
                "modal_margin": margins["modal_margin"], "rs_margin": margins["rs_margin"],
                "sector_certified": scale <= margins["modal_margin"],
                "stability_certified": scale <= margins["rs_margin"],
                "expected_leave_sector": 0 if scale <= margins["modal_margin"] else None,
                "expected_destabilised": 0 if scale <= margins["rs_margin"] else None}
        if out_sector:
            out["where"] = _where(rows, out_sector)
    return out


def summarize(rows: list[dict], margins: dict | None = None, scales: dict | None = None) -> dict:
    """One summary per combination ``scenario|vehicle|box|failure`` (seeds pooled); ``scales``: each box's
    :func:`box_scale` by name (for the μ prediction)."""
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(f"{r['scenario']}|{r['vehicle']}|{r['box']}|{r['failure']}", []).append(r)
    scales = scales or {}
    return {g: _group(rs, margins, scales.get(rs[0]["box"])) for g, rs in sorted(groups.items())}


def mu_margins(vehicle_path: str | None, sigma: float, zeta_min: float) -> dict:
    """The modal and robust-stability margins of the μ-analysis (as ``fahex-sitl analyze`` computes them), in units
    of the ±20 % box."""
    from ..robust.modal import modal_margin, stability_margin
    from .flight import _lft

    unc = _lft(vehicle_path)
    md = modal_margin(unc, sigma, zeta_min)
    rs = stability_margin(unc)
    return {"modal_margin": float(md.margin), "rs_margin": float(rs.margin), "mu_upper_modal": float(md.mu_upper),
            "sigma": sigma, "zeta_min": zeta_min, "k": LFT_K}


def format_summary(s: dict) -> list[str]:
    lines = []
    for g, d in s.items():
        st = ", ".join(f"{n} {k}" for k, n in sorted(d["status"].items()))
        line = f"  {g}: {d['flights']} flights ({st}), {d['passed']} passed"
        if "max_pos_error" in d:
            e = d["max_pos_error"]
            line += f"; max position error median {e['median']:.4f} p95 {e['p95']:.4f} max {e['max']:.4f} m"
        lines.append(line)
        if "leave_sector" in d:
            mu = d.get("mu_prediction")
            pred = ""
            if mu is not None:
                pred = (f"; mu predicts {'none' if mu['sector_certified'] else 'some possible'} "
                        f"(box {d['box_scale']:.3f} x the +-20 % box, modal margin {mu['modal_margin']:.3f}), "
                        f"{'no' if mu['stability_certified'] else 'possible'} destabilisation "
                        f"(stability margin {mu['rs_margin']:.3f})")
            lines.append(f"    linearised: {d['leave_sector']} of {d['flights']} leave the sector "
                         f"({100 * d['leave_sector_fraction']:.2f} %), {d['destabilised']} destabilise; slowest "
                         f"Re {d['worst_lin_max_real']:.3f}, least zeta {d['worst_lin_min_damping']:.3f}{pred}")
            if "where" in d:
                w = d["where"]
                lines.append("    violations where: " + ", ".join(
                    f"{p} mean factor {w['violator_mean'][p]:.2f} (all draws {w['all_mean'][p]:.2f}, {sh:+.2f} sd; "
                    f"{100 * w['violators_above_nominal'][p]:.0f} % above nominal)"
                    for p, sh in ((p, w["shift_sd"][p]) for p in w["order"][:3])))
    return lines


#: What each column of the table plotted is, with its unit.
COLUMN_LABELS = {"max_pos_error": ("max position error", "m"), "rms_pos_error": ("RMS position error", "m"),
                 "max_tilt_deg": ("max tilt", "deg"), "lin_max_real": ("slowest pole Re s, linearised", "1/s"),
                 "lin_min_damping": ("least damping ζ, linearised", "")}
PARAMETER_LABELS = {"m": "mass m", "Ixx": "I_xx", "Iyy": "I_yy", "Izz": "I_zz",
                    **{f"tau{i}": f"motor {i} τ" for i in range(1, 7)}}


def _axis_label(column: str) -> str:
    what, unit = COLUMN_LABELS[column]
    return f"{what} ({unit})" if unit else what


def plot_campaign(rows: list[dict], out: str | Path, name: str, sigma: float = 0.6,
                  zeta_min: float = 0.55) -> list[Path]:
    """``campaign_NAME_hist.png`` (metric histograms per box) and ``campaign_NAME_worst.png`` (each parameter's
    factor against the worst-case measure: with the linear check the least damping, or the slowest Re s if a
    violation is a slow pole, with the sector edge; else the max position error)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    from matplotlib.ticker import MaxNLocator

    boxes = sorted({r["box"] for r in rows})
    lin = "lin_max_real" in rows[0]
    metrics = ["max_pos_error", "rms_pos_error", "max_tilt_deg"] + (["lin_max_real", "lin_min_damping"] if lin else [])
    fig, axes = plt.subplots(2, 3, figsize=(14, 7.5))
    edges = {"lin_max_real": -sigma, "lin_min_damping": zeta_min}
    for ax, k in zip(axes.ravel(), metrics):
        for b in boxes:
            v = np.array([r[k] for r in rows if r["box"] == b and r.get(k) is not None], dtype=float)
            if v.size:   # each box as a fraction of its own flights, so that a small box shows beside a large one
                ax.hist(v, bins=40, alpha=0.6, weights=np.full(v.size, 1.0 / v.size), label=f"{b} ({v.size} flights)")
        if k in edges:
            ax.axvline(edges[k], color="r", lw=0.8, ls="--", label=f"sector edge ({edges[k]:g})")
        ax.set(xlabel=_axis_label(k), ylabel="fraction of the box's flights")
        ax.xaxis.set_major_locator(MaxNLocator(nbins=6))
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes.ravel()[len(metrics):]:
        ax.set_visible(False)
    fig.suptitle(f"campaign {name}: {len(rows)} flights, the distribution of each measure per uncertainty box"
                 + (" (linearised: the poles of the drawn plant at hover)" if lin else ""), fontsize=10)
    fig.tight_layout()
    paths = [out / f"campaign_{name}_hist.png"]
    fig.savefig(paths[0], dpi=100)
    plt.close(fig)
    y, edge = "max_pos_error", None
    if lin:  # the measure the violations cross: damping unless a pole is too slow
        slow = any(not r["lin_in_sector"] and r["lin_max_real"] >= -sigma for r in rows)
        y, edge = ("lin_max_real", -sigma) if slow else ("lin_min_damping", zeta_min)
    fig, axes = plt.subplots(2, 5, figsize=(17, 6.5), sharey=True)
    for ax, p in zip(axes.ravel(), PARAMETERS):
        for b in sorted(boxes, key=lambda b: -sum(r["box"] == b for r in rows)):  # the largest set first
            rs = [r for r in rows if r["box"] == b and r.get(y) is not None]
            bad = [r for r in rs if (not r["lin_in_sector"] if lin else r["status"] in UNSTABLE)]
            ax.scatter([r[f"f_{p}"] for r in rs], [r[y] for r in rs], s=2, alpha=0.35, label=b)
            if bad:
                ax.scatter([r[f"f_{p}"] for r in bad], [r[y] for r in bad], s=6, c="r", marker="x")
        if edge is not None:
            ax.axhline(edge, color="r", lw=0.6, ls="--")
        ax.set(xlabel=f"{PARAMETER_LABELS[p]}, factor on nominal")
        ax.grid(True, alpha=0.3)
    axes[0, 0].set_ylabel(_axis_label(y))
    axes[1, 0].set_ylabel(_axis_label(y))
    axes[0, 0].legend(fontsize=7, markerscale=4)
    fig.suptitle(f"campaign {name}: {_axis_label(y)}, each flight against each uncertain parameter (red x: "
                 f"{'outside the sector' if lin else 'diverged or crashed'})", fontsize=10)
    fig.tight_layout()
    paths.append(out / f"campaign_{name}_worst.png")
    fig.savefig(paths[1], dpi=100)
    plt.close(fig)
    return paths
