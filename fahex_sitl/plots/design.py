"""Design figures: the four sensitivity functions full vs reduced order (paper Fig. 9), pole maps, step responses."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from ..design.analysis import close_loop, damping, sensitivities

__all__ = ["plot_design", "plot_sensitivities", "plot_poles", "plot_cascade_poles"]

_TITLES = {"S": "S: r → r − y (tracking)", "KS": "KS: r → u (control effort)",
           "Sd": "S_d: d → r − y (input disturbance)", "Sn": "S_n: n → r − y (measurement noise)"}
_WEIGHT = {"S": "r->z1", "KS": "r->z2", "Sd": "d->z1", "Sn": "n->z1"}


def _unit(name: str) -> str:
    if name.startswith("F"):
        return "N"
    if name.startswith("tau"):
        return "N m"
    return "rad" if name in ("phi", "theta", "psi") else "m"


_UNITS = {"S": lambda lp: "—", "Sn": lambda lp: "—",
          "KS": lambda lp: f"{_unit(lp.inputs[0])} per {_unit(lp.outputs[0])}",
          "Sd": lambda lp: f"{_unit(lp.outputs[0])} per {_unit(lp.inputs[0])}"}


def plot_sensitivities(design, out_dir: str | Path) -> Path:
    """Fig. 9 for one loop: |S|, |KS|, |S_d|, |S_n| of the reduced- and full-order designs, with the bounds
    γ/|W| implied by the templates (dashed)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    w = np.logspace(-3, 3, 600)
    red = sensitivities(close_loop(design.gp, design.K), w)
    full = sensitivities(close_loop(design.gp, design.K_full), w)
    loop = design.loop
    we = np.abs(loop.We[0](1j * w))
    bounds = {"S": design.gamma / we, "KS": design.gamma / loop.Wu[0] * np.ones_like(w),
              "Sd": design.gamma / (we * loop.Wd[0]), "Sn": design.gamma / (we * loop.Wn)}
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    for ax, key in zip(axes.ravel(), ("S", "KS", "Sd", "Sn")):
        ax.loglog(w, red[key], "b-", lw=1.8, label=f"reduced order {design.K.nx}")
        ax.loglog(w, full[key], "r--", lw=1.3, label=f"full order {design.K_full.nx}")
        ax.loglog(w, bounds[key], "k:", lw=1.0, label="γ / |template|")
        ch = _WEIGHT[key]
        ax.set_title(f"{_TITLES[key]}\nweighted channel {ch}: ‖W·T‖∞ = {design.norms[ch]:.4g} "
                     f"(full order {design.norms_full[ch]:.3g})", fontsize=9)
        ax.grid(True, which="both", alpha=0.25)
        ax.set_xlabel("ω (rad/s)")
        ax.set_ylabel(f"|{key}(jω)|, unweighted ({_UNITS[key](loop)})", fontsize=9)
        if key == "S":
            ax.axhline(1 / np.sqrt(2), color="g", lw=0.8)
            ax.axvline(design.bandwidth_rad_s, color="g", lw=0.8)
            ax.annotate(f"−3 dB at {design.bandwidth_rad_s:.3f} rad/s", (design.bandwidth_rad_s, 1 / np.sqrt(2)),
                        textcoords="offset points", xytext=(5, -15), fontsize=8, color="g")
    axes[0, 0].legend(fontsize=8, loc="lower right")
    fig.suptitle(f"{loop.name} loop: γ = {design.gamma:.4f} (order {design.K.nx}) vs {design.gamma_full:.4f} "
                 f"(order {design.K_full.nx}), max of Eq. (12) channels", fontsize=11)
    fig.tight_layout()
    p = out / f"sensitivity_{loop.name}.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def plot_poles(designs: dict, out_dir: str | Path) -> Path:
    """Closed-loop poles of each loop on its design plant, reduced vs full order, with ζ = 0.7 lines."""
    out = Path(out_dir)
    fig, axes = plt.subplots(1, len(designs), figsize=(4 * len(designs), 4))
    for ax, (name, d) in zip(np.atleast_1d(axes), designs.items()):
        for p, style, lab in ((d.poles, "bx", "reduced"), (d.poles_full, "r+", "full")):
            ax.plot(p.real, p.imag, style, ms=8, label=lab)
        lim = max(5.0, 1.2 * max(np.abs(d.poles).max(), 1.0))
        lim = min(lim, 40.0)
        r = np.linspace(0, lim, 2)
        ax.plot(-0.7 * r, np.sqrt(1 - 0.49) * r, "k:", lw=0.8, label="ζ = 0.7 (paper Sect. 4.3)")
        ax.plot(-0.7 * r, -np.sqrt(1 - 0.49) * r, "k:", lw=0.8)
        ax.axvline(-0.65, color="g", lw=0.8, label="Re = −0.65")
        ax.fill_betweenx([-lim, lim], -0.65, 0.5, color="r", alpha=0.06, lw=0)
        ax.set_xlim(-lim, 0.5)
        im = max(lim / 2, 1.15 * float(np.abs(np.r_[d.poles.imag, d.poles_full.imag]).max(initial=0.0)))
        ax.set_ylim(-im, im)        # every pole inside the frame, none on its edge
        ax.set_title(f"{name}: min ζ = {damping(d.poles).min():.2f}", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.set_xlabel("Re (1/s)")
        ax.set_ylabel("Im (rad/s)")
    handles, labels = np.atleast_1d(axes)[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, loc="lower center", ncol=len(labels))    # below the plots: no pole hidden
    fig.suptitle("closed-loop poles on the design plants (no motors); spec: left of Re = −0.65 and inside the "
                 "ζ = 0.7 lines (shaded: Re > −0.65)", fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    p = out / "loop_poles.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def plot_cascade_poles(modes: dict, out_dir: str | Path) -> Path:
    """Poles of the linearised, discretised cascade with motors (``{label: CascadeModes}``)."""
    out = Path(out_dir)
    fig, ax = plt.subplots(figsize=(7, 5.5))
    names = {"force_first": "force-first lateral split (runtime)", "paper": "literal Fig. 2 scheme (tilt references)"}
    off = 0
    for (label, m), style in zip(modes.items(), ("bx", "r+", "g.")):
        ax.plot(m.poles.real, m.poles.imag, style, ms=8,
                label=f"{names.get(label, label)}: slowest Re {m.slowest_real:.2f}, min ζ {m.min_damping:.2f}")
        off = max(off, int(np.sum(m.poles.real < -30)))
    r = np.linspace(0, 30, 2)
    ax.plot(-0.7 * r, 0.714 * r, "k:", lw=0.8, label="ζ = 0.7")
    ax.plot(-0.7 * r, -0.714 * r, "k:", lw=0.8)
    ax.axvline(-0.65, color="g", lw=0.8, label="Re = −0.65 (paper Sect. 4.3)")
    ax.set_xlim(-30, 1)
    ax.set_ylim(-20, 20)
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("Re (1/s)")
    ax.set_ylabel("Im (rad/s)")
    ax.set_title("Whole cascade at hover: guidance around the inner loops, motors, 500 Hz controllers"
                 + (f"\n({off} faster poles, Re < −30 1/s, off the plot)" if off else ""), fontsize=9)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    p = out / "cascade_poles.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


#: what the forked figure workers draw from (set by :func:`plot_design`; a forked child inherits it)
_FIGURE_INPUT: tuple | None = None


def _figure(job: tuple[str, str | None]) -> str:
    designs, modes, out = _FIGURE_INPUT
    kind, name = job
    if kind == "sensitivities":
        return str(plot_sensitivities(designs[name], out))
    return str(plot_poles(designs, out) if kind == "poles" else plot_cascade_poles(modes, out))


def plot_design(designs: dict, modes: dict, out_dir: str | Path) -> list[str]:
    """Every design figure (the sensitivities of each loop, the loops' poles, the cascade's poles), drawn in
    parallel by forked workers where the process can fork (each figure is seconds of matplotlib), else in turn."""
    global _FIGURE_INPUT
    from ..design.pool import map_in_order, n_workers
    from ..processes import pool_context

    jobs = [("sensitivities", name) for name in designs] + [("poles", None), ("cascade_poles", None)]
    _FIGURE_INPUT = (designs, modes, Path(out_dir))
    try:
        workers = n_workers(None, len(jobs)) if pool_context().get_start_method() == "fork" else 1
        return map_in_order(_figure, jobs, workers)
    finally:
        _FIGURE_INPUT = None
