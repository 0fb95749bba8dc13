"""A matplotlib still of the scene the Rerun recordings draw (:func:`render_preview`), for documents and machines
without a viewer. The axes are east, north, up (= −down): matplotlib draws right-handed axes, and NED is mapped for
the picture only (docs/vehicle.md §1)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from ..model import layout as L
from ..model.dynamics import winch
from ..model.rotation import quat_to_dcm
from .rerun_scene import FORCE_SCALE, THRUST_SCALE, BodyModel, body_model, quat_nb_from_euler, rotor_thrust_vectors

if TYPE_CHECKING:
    from ..sim.closed_loop import ClosedLoop

__all__ = ["render_preview"]

_ROTOR_ARMS = [(220 / 255, 40 / 255, 50 / 255)] + [(0.27, 0.27, 0.31)] * 5   # arm 1 red, the others grey


def _enu(p_ned: np.ndarray) -> np.ndarray:
    """NED → (east, north, up) for a right-handed matplotlib 3-D axes (a drawing convenience only)."""
    p = np.asarray(p_ned, dtype=float)
    return np.stack([p[..., 1], p[..., 0], -p[..., 2]], axis=-1)


@dataclass(frozen=True)
class _Scene:
    """The logged run as the preview draws it (every log row)."""

    t: np.ndarray
    pos: np.ndarray
    euler: np.ndarray
    ref: np.ndarray
    omega: np.ndarray
    cable_q: np.ndarray
    dist: np.ndarray
    p: np.ndarray
    has_payload: bool
    model: BodyModel
    k_t: float

    @classmethod
    def read(cls, loop: ClosedLoop) -> "_Scene":
        p = np.asarray(loop.p, dtype=float)
        return cls(t=loop.logged("t")[:, 0], pos=loop.logged("pos"), euler=loop.logged("euler"),
                   ref=loop.logged("ref_pos"), omega=loop.logged("rotor_speed"), cable_q=loop.logged("cable_q"),
                   dist=loop.logged("dist_force"), p=p, has_payload=bool(p[L.P_PAY_ON] != 0.0),
                   model=body_model(loop.vehicle), k_t=loop.vehicle.rotors.k_t)

    def cable_length(self, i: int) -> float:
        return winch(float(self.t[i]), self.p)[0]


def _draw_airframe(ax: Any, s: _Scene, i: int, scale: float, labels: bool) -> None:
    """Arms, rotor discs (normal to the thrust direction) and thrust arrows at row ``i``."""
    m = s.model
    r_nb = quat_to_dcm(quat_nb_from_euler(s.euler[i]))
    c = s.pos[i]
    hubs = c + scale * m.rotor_pos_b @ r_nb.T
    for j in range(6):
        ax.plot(*_enu(np.stack([c, hubs[j]])).T, color=_ROTOR_ARMS[j], lw=2.0 if j == 0 else 1.4)
        u = r_nb @ m.thrust_dir_b[j]
        a = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(u, a)
        th = np.linspace(0, 2 * np.pi, 25)[:, None]
        ring = hubs[j] + scale * m.disc_radius * (np.cos(th) * a + np.sin(th) * b)
        ax.plot(*_enu(ring).T, color=("tab:green" if m.spin[j] > 0 else "tab:blue"), lw=0.7)
    arrows = scale * rotor_thrust_vectors(s.omega[i], s.k_t, m.thrust_dir_b) @ r_nb.T
    ax.quiver(*_enu(hubs).T, *_enu(arrows).T, color="orange", lw=1.3, arrow_length_ratio=0.25)
    if labels:
        for j in range(6):
            ax.text(*_enu(hubs[j] + 0.35 * scale * m.rotor_pos_b[j] @ r_nb.T), str(j + 1), fontsize=8)


def _draw_vehicle(ax: Any, s: _Scene, i: int, scale: float, labels: bool, cable_max: float = np.inf) -> None:
    """The airframe, the payload and its cable (cut at ``cable_max``), and the external-force arrow at row ``i``."""
    _draw_airframe(ax, s, i, scale, labels)
    c = s.pos[i]
    if s.has_payload:
        length = s.cable_length(i)
        pay = c + min(length, cable_max) * s.cable_q[i]
        ax.plot(*_enu(np.stack([c, pay])).T, color="k", lw=0.8)
        if length <= cable_max:
            ax.scatter(*_enu(pay), color=(0.47, 0.24, 0.08), s=25 if labels else 12, depthshade=False)
        else:
            ax.text(*_enu(pay), f"  cable: payload {length:.1f} m below", fontsize=8)
    if np.any(s.dist[i] != 0.0):
        ax.quiver(*_enu(c), *_enu(FORCE_SCALE * s.dist[i]), color="red", lw=2.0, arrow_length_ratio=0.2)


def _overview(ax: Any, s: _Scene, idx: list[int], body_scale: float) -> None:
    """The flown and reference paths, the vehicle at the rows ``idx`` enlarged ``body_scale`` times."""
    ax.plot(*_enu(s.pos).T, color="tab:blue", lw=1.2, label="flown path")
    ax.plot(*_enu(s.ref).T, color=(0.86, 0.16, 0.63), lw=1.0, ls="--", label="reference")
    for i in idx:
        _draw_vehicle(ax, s, i, body_scale, labels=False)
        ax.text(*_enu(s.pos[i] + [0.0, 0.0, -0.45]), f"{s.t[i]:.1f} s", fontsize=8)
    pts = [s.pos, s.ref]
    if s.has_payload:
        pts.append(s.pos + np.array([s.cable_length(i) for i in range(len(s.t))])[:, None] * s.cable_q)
    allp = _enu(np.vstack(pts))
    lo, hi = allp.min(axis=0) - 0.5, allp.max(axis=0) + 0.5
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(hi - lo)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_zlabel("up = −down (m)")
    from matplotlib.lines import Line2D

    handles = ax.get_legend_handles_labels()[0] + [Line2D([], [], color="orange", lw=1.5, label="rotor thrust"),
                                                   Line2D([], [], color="red", lw=2.0, label="external force")]
    ax.legend(handles=handles, loc="upper left", fontsize=8)
    ax.set_title(f"Flight, {s.t[-1]:.0f} s (airframe and arrows ×{body_scale:g})", fontsize=10)
    run = _enu(s.pos[-1] - s.pos[0])
    azim = math.degrees(math.atan2(run[1], run[0])) - 70.0 if math.hypot(run[0], run[1]) > 0.5 else -125.0
    ax.view_init(elev=26, azim=azim)     # looking across the main direction of flight


def _close_up(bx: Any, s: _Scene, ic: int, arm_length: float) -> None:
    """Row ``ic`` at true scale, rotors numbered (the cable cut at the panel's edge)."""
    span = 2.2 * arm_length
    _draw_vehicle(bx, s, ic, 1.0, labels=True, cable_max=span)
    c = _enu(s.pos[ic])
    bx.set_xlim(c[0] - span, c[0] + span)
    bx.set_ylim(c[1] - span, c[1] + span)
    bx.set_zlim(c[2] - span, c[2] + span)
    bx.set_box_aspect((1.0, 1.0, 1.0))
    bx.set_xticks(np.round(c[0] + np.array([-0.2, 0.0, 0.2]), 2))
    bx.set_yticks(np.round(c[1] + np.array([-0.2, 0.0, 0.2]), 2))
    bx.set_zticks(np.round(c[2] + np.array([-0.2, 0.0, 0.2]), 2))
    bx.set_xlabel("east (m)")
    bx.set_ylabel("north (m)")
    bx.set_zlabel("up (m)")
    extra = ", external force (red)" if np.any(s.dist[ic] != 0.0) else ""
    bx.set_title(f"t = {s.t[ic]:.1f} s at true scale: arm 1 red, discs green CCW / blue CW,\n"
                 f"thrust arrows {THRUST_SCALE:g} m/N{extra}", fontsize=10)
    bx.view_init(elev=20, azim=-125)


def render_preview(loop: ClosedLoop, path: str | Path, *, instants: Sequence[float] | None = None,
                   close_up: float | None = None, body_scale: float = 2.5, dpi: int = 120) -> Path:
    """A matplotlib still of the scene :func:`~fahex_sitl.logging.rerun_log.write_recording` draws.

    Left: the flown path, the reference path, and the vehicle (arms, rotor thrust arrows, payload and cable,
    external-force arrow) at a few instants, the airframe and its arrows enlarged ``body_scale`` times about the
    vehicle's centre so that they read at the scale of the path. Right: one instant at true scale (the cable is cut
    at the panel's edge).

    Parameters
    ----------
    loop : :class:`fahex_sitl.sim.ClosedLoop` after a logged run
    path : output image (PNG)
    instants : times (s) at which the vehicle is drawn (default: up to six spread over the run, one per place)
    close_up : time (s) of the true-scale panel (default: the middle instant)
    body_scale : enlargement of the airframe and its arrows in the overview
    dpi : resolution

    Returns
    -------
    Path of the written image
    """
    from matplotlib.figure import Figure  # no pyplot: no global figure state, no GUI backend

    rows = int(loop.log_rows)
    if rows <= 0:
        raise ValueError("loop has no log rows")
    s = _Scene.read(loop)
    if instants is None:
        idx = []
        for ti in np.linspace(s.t[0], s.t[-1], 12):   # one drawing per place: a vehicle back at a spot it was
            i = int(np.clip(np.searchsorted(s.t, ti), 0, rows - 1))   # drawn at adds only clutter
            if len(idx) < 6 and all(np.linalg.norm(s.pos[i] - s.pos[j]) > 1.0 for j in idx):
                idx.append(i)
    else:
        idx = [int(np.clip(np.searchsorted(s.t, ti), 0, rows - 1)) for ti in instants]
    ic = idx[len(idx) // 2] if close_up is None else int(np.clip(np.searchsorted(s.t, close_up), 0, rows - 1))
    fig = Figure(figsize=(13, 6.2))
    _overview(fig.add_subplot(1, 2, 1, projection="3d"), s, idx, body_scale)
    _close_up(fig.add_subplot(1, 2, 2, projection="3d"), s, ic, float(loop.vehicle.geometry.arm_length))
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    return out
