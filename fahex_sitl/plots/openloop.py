"""Linear vs nonlinear open-loop responses (paper Figs. 5–6)."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from ..model.openloop import OpenLoopResult

__all__ = ["plot_open_loop"]


def plot_open_loop(result: OpenLoopResult, out_dir: str | Path) -> list[Path]:
    """Save ``openloop_euler.png`` (Fig. 5) and ``openloop_position.png`` (Fig. 6)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, idx, labels, scale, unit in (
        ("openloop_euler.png", (6, 7, 8), ("φ roll", "θ pitch", "ψ yaw"), 180 / np.pi, "deg"),
        ("openloop_position.png", (0, 1, 2), ("x north", "y east", "z down"), 1.0, "m"),
    ):
        fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
        for ax, i, lab in zip(axes, idx, labels):
            ax.plot(result.t, result.nonlinear[:, i] * scale, "b-", label="nonlinear (quaternion RK4)")
            ax.plot(result.t, result.linear[:, i] * scale, "r--", label="linearised, Eq. (8)")
            ax.set_ylabel(f"{lab} ({unit})")
            ax.grid(True, alpha=0.3)
        axes[0].legend(fontsize=8)
        axes[0].set_title("Open-loop step [" + ", ".join(f"{w:g}" for w in result.wrench)
                          + "] (N, N m) from hover", fontsize=9)
        axes[-1].set_xlabel("time (s)")
        fig.tight_layout()
        p = out / name
        fig.savefig(p, dpi=120)
        plt.close(fig)
        paths.append(p)
    return paths
