"""Scenario figures: position vs reference with the disturbances and failures marked (paper Figs. 12, 14), Euler
angles and their references (Figs. 13, 15), rotor speeds and the cable.

Marks, on every panel: force and torque disturbances shaded grey, payload kicks dashed black, failures dash-dotted black; the
legend lists only the marks the scenario has. Yaw is unwrapped; when the vehicle spins (more than a turn away from its
reference, e.g. on five rotors, where yaw torque goes first) the yaw panel shows the yaw rate instead."""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ..model.layout import P_PAY_ON

__all__ = ["plot_scenario"]


FAILURE_STYLE = dict(color="k", lw=1.6, ls="-.")      # apart from the rotors' colours and the kicks' dashes


def describe_failure(f) -> str:
    """``rotor 3 off``, ``position stuck``: one scenario failure in words."""
    what = f"rotor {f.instance}" if f.unit == "motor" else f"{f.unit} measurement"
    return f"{what} {'back' if f.mode == 'ok' else f.mode}"


def _mark(ax, scn, t_end):
    for d in scn.disturbances:
        t1 = d.t_start + (d.duration if d.duration is not None else 0.0)
        if d.duration is None and d.kind != "payload_kick":
            t1 = t_end
        if d.kind == "payload_kick":
            ax.axvline(d.t_start, color="k", lw=0.8, ls="--", alpha=0.6)
        else:
            ax.axvspan(d.t_start, t1, color="k", alpha=0.08)
    for f in scn.failures:
        ax.axvline(f.t, **FAILURE_STYLE)


def _mark_handles(scn) -> list:
    """Legend entries for the marks this scenario has (none for those it has not)."""
    out = []
    if any(d.kind != "payload_kick" for d in scn.disturbances):
        out.append(Patch(color="k", alpha=0.15, label="force / torque disturbance"))
    if any(d.kind == "payload_kick" for d in scn.disturbances):
        out.append(Line2D([], [], color="k", lw=0.8, ls="--", alpha=0.6, label="payload kick"))
    for f in scn.failures:
        out.append(Line2D([], [], **FAILURE_STYLE, label=f"{describe_failure(f)} at {f.t:g} s"))
    return out


def _tracking(scn, t, actual, refs, labels, title: str, path: Path) -> Path:
    """Three stacked panels of a vehicle signal against its reference (a reference of None: none drawn)."""
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for ax, a, r, lab in zip(axes, actual, refs, labels):
        ax.plot(t, a, "b-", lw=1.2, label="vehicle")
        if r is not None:
            ax.plot(t, r, color="tab:green", ls="--", lw=1.0, label="reference")
        _mark(ax, scn, t[-1])
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
    handles, _ = axes[0].get_legend_handles_labels()
    axes[0].legend(handles=handles + _mark_handles(scn), fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    axes[0].set_title(title, fontsize=10)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")        # the legend sits right of the panels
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
    yaw = np.degrees(np.unwrap(loop.logged("euler")[:, 2]))     # no jumps at ±180°
    about = "\n" + textwrap.fill(scn.description, 100) if scn.description else ""
    if np.max(np.abs(yaw - yaw_ref)) > 360.0:                   # it spins: a heading in 1e5 degrees says nothing
        third, third_ref, third_label = loop.logged("omega_b")[:, 2], None, "yaw rate r (rad/s, body z)"
        spin = ", heading lost (yaw rate shown)"
    else:
        third, third_ref, third_label, spin = yaw, yaw_ref, "yaw ψ (deg)", ""
    paths = [
        _tracking(scn, t, pos.T, ref.T, ("x north (m)", "y east (m)", "z down (m)"),
                  f"{scn.name}: position against its reference, run {result.status.value}{about}",
                  out / f"{scn.name}_position.png"),
        _tracking(scn, t, (eul[:, 0], eul[:, 1], third), (att_ref[:, 0], att_ref[:, 1], third_ref),
                  ("roll φ (deg)", "pitch θ (deg)", third_label),
                  f"{scn.name}: attitude against its reference{spin}", out / f"{scn.name}_attitude.png"),
    ]

    fig, axes = plt.subplots(3, 1, figsize=(11, 9), sharex=True)
    speeds = loop.logged("rotor_speed")
    for i in range(speeds.shape[1]):
        axes[0].plot(t, speeds[:, i], lw=0.8, label=f"rotor {i + 1}")
    axes[0].axhline(loop.vehicle.rotors.omega_max, color="k", ls=":", label="ω_max")
    axes[0].set_ylabel("rotor speed (rad/s)")
    axes[0].legend(handles=axes[0].get_legend_handles_labels()[0] + _mark_handles(scn), fontsize=8,
                   loc="upper left", bbox_to_anchor=(1.01, 1.0))
    w, dist = loop.logged("wrench"), loop.logged("dist_force")
    axes[1].plot(t, w[:, 0], label="achieved F_x (body)")
    axes[1].plot(t, w[:, 1], label="achieved F_y (body)")
    pushed = bool(np.any(dist[:, :2] != 0.0))
    if pushed:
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
        what = "cable"
    else:
        n_sat = loop.logged("n_sat")[:, 0]
        axes[2].plot(t, n_sat, color="tab:red", drawstyle="steps-post")
        axes[2].set_ylabel("rotors at a bound (count)")
        axes[2].yaxis.get_major_locator().set_params(integer=True)
        what = "rotors at a bound"
    for ax in axes:
        _mark(ax, scn, t[-1])
        ax.grid(True, alpha=0.3)
    force = " against the disturbance force" if pushed else ""
    axes[0].set_title(f"{scn.name}: rotor speeds, lateral force{force}, {what}", fontsize=10)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    p = out / f"{scn.name}_actuators.png"
    fig.savefig(p, dpi=110, bbox_inches="tight")        # legends sit right of the panels
    plt.close(fig)
    paths.append(p)
    return paths
