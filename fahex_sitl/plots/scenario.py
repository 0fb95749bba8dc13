"""Scenario figures: position vs reference with the disturbances marked (paper Figs. 12, 14), Euler angles and
their references (Figs. 13, 15), rotor speeds and the cable."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from ..model.layout import P_PAY_ON

__all__ = ["plot_scenario"]


def _mark(ax, scn, t_end):
    for d in scn.disturbances:
        t1 = d.t_start + (d.duration if d.duration is not None else 0.0)
        if d.duration is None and d.kind != "payload_kick":
            t1 = t_end
        if d.kind == "payload_kick":
            ax.axvline(d.t_start, color="k", lw=0.8, ls="--", alpha=0.6)
        else:
            ax.axvspan(d.t_start, t1, color="k", alpha=0.08)


def _tracking(scn, t, actual, refs, labels, title: str, path: Path) -> Path:
    """Three stacked panels of a vehicle signal against its reference."""
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for ax, a, r, lab in zip(axes, actual, refs, labels):
        ax.plot(t, a, "b-", lw=1.2, label="vehicle")
        ax.plot(t, r, "r--", lw=1.0, label="reference")
        _mark(ax, scn, t[-1])
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, loc="best")
    axes[0].set_title(title, fontsize=10)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_scenario(result, scn, out_dir: str | Path) -> list[Path]:
    """Save ``<name>_position.png``, ``<name>_attitude.png`` and ``<name>_actuators.png``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    loop = result.loop
    t = loop.logged("t")[:, 0]
    pos, ref = loop.logged("pos"), loop.logged("ref_pos")
    eul, att_ref = np.degrees(loop.logged("euler")), np.degrees(loop.logged("att_ref"))
    yaw_ref = np.degrees(np.unwrap(loop.logged("ref_yaw")[:, 0]))
    eul[:, 2] = np.degrees(np.unwrap(loop.logged("euler")[:, 2]))  # no jumps at ±180°
    paths = [
        _tracking(scn, t, pos.T, ref.T, ("x north (m)", "y east (m)", "z down (m)"),
                  f"{scn.name}: position (disturbances shaded, payload kicks dashed) — {result.status.value}",
                  out / f"{scn.name}_position.png"),
        _tracking(scn, t, eul.T, (att_ref[:, 0], att_ref[:, 1], yaw_ref), ("roll φ (deg)", "pitch θ (deg)", "yaw ψ (deg)"),
                  f"{scn.name}: attitude — the vehicle banks only when the lateral force is not enough",
                  out / f"{scn.name}_attitude.png"),
    ]

    fig, axes = plt.subplots(3, 1, figsize=(11, 9), sharex=True)
    speeds = loop.logged("rotor_speed")
    for i in range(speeds.shape[1]):
        axes[0].plot(t, speeds[:, i], lw=0.8, label=f"rotor {i + 1}")
    axes[0].axhline(loop.vehicle.rotors.omega_max, color="k", ls=":", label="ω_max")
    axes[0].set_ylabel("rotor speed (rad/s)")
    axes[0].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    w, dist = loop.logged("wrench"), loop.logged("dist_force")
    axes[1].plot(t, w[:, 0], label="achieved F_x (body)")
    axes[1].plot(t, w[:, 1], label="achieved F_y (body)")
    axes[1].plot(t, dist[:, 0], "k:", label="disturbance, north")
    axes[1].plot(t, dist[:, 1], "k--", label="disturbance, east")
    axes[1].set_ylabel("lateral force (N)")
    axes[1].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    if loop.p[P_PAY_ON]:
        axes[2].plot(t, loop.logged("tension")[:, 0], color="tab:blue")
        axes[2].set_ylabel("cable tension (N)", color="tab:blue")
        q = loop.logged("cable_q")
        right = axes[2].twinx()
        right.plot(t, np.degrees(np.arccos(np.clip(q[:, 2], -1, 1))), color="tab:orange", lw=0.8)
        right.set_ylabel("cable angle from vertical (deg)", color="tab:orange")
        axes[2].tick_params(axis="y", colors="tab:blue")
        right.tick_params(axis="y", colors="tab:orange")
        what = "rotor speeds, lateral force against the disturbance, cable"
    else:
        n_sat = loop.logged("n_sat")[:, 0]
        axes[2].plot(t, n_sat, color="tab:red", drawstyle="steps-post")
        axes[2].set_ylabel("rotors at a bound (count)")
        axes[2].yaxis.get_major_locator().set_params(integer=True)
        what = "rotor speeds, lateral force against the disturbance, saturation"
    for ax in axes:
        _mark(ax, scn, t[-1])
        ax.grid(True, alpha=0.3)
    axes[0].set_title(f"{scn.name}: actuators — {what}\n(disturbances shaded, payload kicks dashed)", fontsize=10)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    p = out / f"{scn.name}_actuators.png"
    fig.savefig(p, dpi=110, bbox_inches="tight")        # legends sit right of the panels
    plt.close(fig)
    paths.append(p)
    return paths
