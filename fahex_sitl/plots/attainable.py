"""Attainable force and moment sets (paper Figs. 7–8)."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from mpl_toolkits.mplot3d.art3d import Poly3DCollection
from scipy.spatial import ConvexHull

from ..model.geometry import attainable_polytope, lateral_force_polygon
from ..model.vehicle import VehicleConfig

__all__ = ["plot_attainable_sets"]


def _hull_faces(vertices: np.ndarray) -> list[np.ndarray]:
    hull = ConvexHull(vertices)
    return [vertices[s] for s in hull.simplices]


def _draw_polytope(ax, vertices: np.ndarray, color: str, labels: tuple[str, str, str], title: str) -> None:
    faces = _hull_faces(vertices)
    ax.add_collection3d(Poly3DCollection(faces, facecolor=color, edgecolor="k", linewidths=0.2, alpha=0.35))
    ax.scatter(*vertices.T, s=4, c="k")
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.set_zlabel(labels[2])
    ax.set_title(title, fontsize=10)


def plot_attainable_sets(vehicle: VehicleConfig, out_dir: str | Path) -> list[Path]:
    """Save ``attainable_force_set.png`` (3-D AFS at zero torque, and its hover slice in the F_x–F_y plane) and
    ``attainable_moment_set.png`` (3-D AMS at the hover force). Returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    beta = vehicle.geometry.tilt_deg
    paths = []

    afs = attainable_polytope(vehicle, "force")
    poly = lateral_force_polygon(vehicle)
    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    _draw_polytope(ax, afs, "tab:blue", ("F_x (N)", "F_y (N)", "F_z (N), FRD"),
                   f"Attainable force set, zero torque (β = {beta:g}°)")
    ax.invert_zaxis()
    ax2 = fig.add_subplot(1, 2, 2)
    closed = np.vstack([poly, poly[:1]])
    ax2.fill(closed[:, 0], closed[:, 1], color="tab:blue", alpha=0.3, label="attainable (vertices: |F| there)")
    ax2.plot(closed[:, 0], closed[:, 1], "k-", lw=1)
    seg = closed[1:] - closed[:-1]
    cross = seg[:, 0] * -closed[:-1, 1] - seg[:, 1] * -closed[:-1, 0]     # 2-D cross product: distance to origin
    r_in = float(np.min(np.abs(cross) / np.linalg.norm(seg, axis=1)))
    th = np.linspace(0, 2 * np.pi, 200)
    ax2.plot(r_in * np.cos(th), r_in * np.sin(th), "r--", lw=1, label=f"any direction: {r_in:.2f} N")
    for v in poly:
        ax2.annotate(f"{np.hypot(*v):.2f} N", v, textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax2.set_aspect("equal")
    ax2.margins(0.15)
    ax2.grid(True, alpha=0.3)
    ax2.set_xlabel("F_x (N)")
    ax2.set_ylabel("F_y (N)")
    ax2.set_title("Lateral force at hover (F_z = −m g, τ = 0)", fontsize=10)
    ax2.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    p = out / "attainable_force_set.png"
    fig.savefig(p, dpi=120, bbox_inches="tight", pad_inches=0.15)   # the 3-D panel fools tight_layout
    plt.close(fig)
    paths.append(p)

    ams = attainable_polytope(vehicle, "moment")
    fig = plt.figure(figsize=(6.5, 5.5))
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    _draw_polytope(ax, ams, "tab:orange", ("τ_x (N m)", "τ_y (N m)", "τ_z (N m)"),
                   f"Attainable moment set at hover force (β = {beta:g}°)")
    fig.tight_layout()
    p = out / "attainable_moment_set.png"
    fig.savefig(p, dpi=120, bbox_inches="tight", pad_inches=0.15)
    plt.close(fig)
    paths.append(p)
    return paths
