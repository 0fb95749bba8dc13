"""Flight recordings for the Rerun viewer (``.rrd`` files, rerun-sdk 0.41).

Two entry points share one set of drawing helpers:

- :func:`write_recording` turns the per-tick log of a finished :class:`~fahex_sitl.sim.ClosedLoop` run into
  an ``.rrd`` file, sending whole columns at once (``send_columns``), so a 60 s flight at 500 Hz is written in a
  fraction of a second;
- :class:`LiveRecorder` logs one state at a time (row API), for the SITL daemon, to a spawned viewer and/or a file.

Frames and conventions (docs/vehicle.md §1)
-------------------------------------
The world entity ``world`` is NED (x north, y east, z down) and is declared to the viewer as
``ViewCoordinates.FRD``: Rerun's view coordinates name the directions the axes point in a viewer's eye, and "x
forward, y right, z down" is NED seen by an observer facing north; it is right-handed and tells the viewer that up
is −z. (``RIGHT_HAND_Z_DOWN`` is also right-handed and z-down but is ``RBD``, which would put north to the right.)
The vehicle entity ``world/vehicle`` carries a ``Transform3D`` (translation ``pos_ned``, rotation ``q_nb``), so
everything logged below it is in the FRD body frame. Rerun quaternions are scalar-LAST ``[x, y, z, w]``; the
project's are scalar-first ``[w, x, y, z]`` (body → NED): the conversion happens in :func:`rerun_quaternion` and
nowhere else.

Entity tree
-----------
``world``                         view coordinates (static)
``world/vehicle``                 Transform3D over time (body FRD → NED)
``world/vehicle/arms``            arms as line strips (static)
``world/vehicle/hub``             central box (static)
``world/vehicle/rotors``          rotor discs (Cylinders3D, static) and ``.../rotors/hubs`` labelled points (static)
``world/vehicle/axes``            body axes (TransformAxes3D, static)
``world/vehicle/thrust``          six rotor thrust arrows, ``f_i u_i`` × :data:`THRUST_SCALE` (m/N), body frame
``world/path``                    flown path, whole flight (static); ``world/path/trail`` the last seconds
``world/reference``               reference path (static); ``world/reference/current`` the current reference
``world/setpoints``               optional setpoints / waypoints (static), ``.../legs`` the line joining them
``world/payload``                 payload point; ``world/payload/cable`` the cable line (only with a payload)
``world/disturbance/force``       external force arrow at the vehicle (NED, × :data:`FORCE_SCALE` m/N)
``world/wind``                    wind arrow (only when the wind is not zero throughout)
``plots/...``                     time series (``Scalars``) named with frame and unit, see :func:`write_recording`

All data sit on one timeline, ``sim_time`` (a duration, simulated seconds).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..model import layout as L
from ..model.dynamics import winch
from ..model.geometry import rotor_geometry
from ..model.vehicle import VehicleConfig

if TYPE_CHECKING:
    from ..sim.closed_loop import ClosedLoop

__all__ = [
    "TIMELINE", "THRUST_SCALE", "FORCE_SCALE", "WIND_SCALE", "TRAIL_SECONDS", "DEFAULT_RATE_HZ",
    "BodyModel", "body_model", "quat_nb_from_euler", "rerun_quaternion", "rotor_thrust_vectors",
    "default_stride", "sim_time_ns", "make_blueprint", "write_recording", "LiveRecorder", "render_preview",
]

#: Name of the (duration) timeline every sample is logged on, in simulated seconds.
TIMELINE = "sim_time"
#: Length of a rotor thrust arrow per newton of thrust (m/N); hover thrust 1.16 N draws a 0.23 m arrow.
THRUST_SCALE = 0.2
#: Length of the external-force arrow per newton (m/N).
FORCE_SCALE = 0.5
#: Length of the wind arrow per m/s of wind (m per m/s).
WIND_SCALE = 0.2
#: Length of the recent-path trail drawn behind the vehicle (s); at most 100 points per sample.
TRAIL_SECONDS = 2.0
#: Default rate of a recording (Hz); :func:`default_stride` picks the log stride that comes closest.
DEFAULT_RATE_HZ = 50.0

# colours (RGBA)
_FRONT = (230, 60, 50, 255)
_ARM = (70, 70, 80, 255)
_CCW = (60, 160, 90, 200)
_CW = (40, 110, 200, 200)
_THRUST = (250, 170, 20, 255)
_PATH = (150, 150, 160, 255)
_TRAIL = (20, 120, 230, 255)
_REF = (220, 40, 160, 255)
_SETPOINT = (240, 200, 0, 255)
_PAYLOAD = (120, 60, 20, 255)
_CABLE = (40, 40, 40, 255)
_DIST = (220, 30, 30, 255)
_WIND = (90, 190, 230, 255)
_AXES3 = [(220, 50, 50, 255), (50, 170, 60, 255), (50, 90, 220, 255)]
_ROTOR6 = [(228, 26, 28, 255), (55, 126, 184, 255), (77, 175, 74, 255),
           (152, 78, 163, 255), (255, 127, 0, 255), (166, 86, 40, 255)]


# ---- pure helpers ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BodyModel:
    """What is drawn of the airframe, in the FRD body frame.

    Attributes
    ----------
    rotor_pos_b : (6, 3) rotor hub positions ``p_i`` (m)
    thrust_dir_b : (6, 3) unit thrust directions ``u_i``
    spin : (6,) ``c_i`` (+1 counter-clockwise seen from above)
    arm_strips : (6, 2, 3) one segment per arm, centre → hub (m)
    disc_radius : rotor disc radius (m), 0.4 arm length (discs of neighbouring arms do not overlap)
    disc_quat_xyzw : (6, 4) Rerun quaternions turning a cylinder's +z axis onto ``−u_i`` (scalar last)
    hub_half_size : (3,) half extents of the central box (m)
    """

    rotor_pos_b: np.ndarray
    thrust_dir_b: np.ndarray
    spin: np.ndarray
    arm_strips: np.ndarray
    disc_radius: float
    disc_quat_xyzw: np.ndarray
    hub_half_size: np.ndarray


def _quat_from_z(v: np.ndarray) -> np.ndarray:
    """Scalar-first unit quaternions (n, 4) of the shortest rotations taking ``e_z`` onto the unit vectors ``v``."""
    v = np.asarray(v, dtype=float)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, v)
    w = 1.0 + v @ z
    q = np.concatenate([w[:, None], axis], axis=1)
    anti = w < 1e-9                      # v = −e_z: any half turn about a horizontal axis
    q[anti] = [0.0, 1.0, 0.0, 0.0]
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def body_model(vehicle: VehicleConfig) -> BodyModel:
    """The airframe drawing of ``vehicle`` (rotor geometry of docs/vehicle.md §2, body frame FRD).

    Parameters
    ----------
    vehicle : vehicle configuration (arm length, cant, spins)

    Returns
    -------
    BodyModel
    """
    rg = rotor_geometry(vehicle)
    pos = np.asarray(rg.position, dtype=float)
    u = np.asarray(rg.direction, dtype=float)
    arms = np.stack([np.zeros_like(pos), pos], axis=1)
    length = float(vehicle.geometry.arm_length)
    return BodyModel(
        rotor_pos_b=pos, thrust_dir_b=u, spin=np.asarray(rg.spin, dtype=float), arm_strips=arms,
        disc_radius=0.4 * length, disc_quat_xyzw=rerun_quaternion(_quat_from_z(-u)),
        hub_half_size=np.array([0.25, 0.25, 0.08]) * length)


def quat_nb_from_euler(euler: np.ndarray) -> np.ndarray:
    """Quaternions ``q_nb = [w, x, y, z]`` (body FRD → NED) of ZYX Euler angles, ``R = Rz(ψ) Ry(θ) Rx(φ)`` (Eq. 1).

    Vectorised twin of :func:`fahex_sitl.model.rotation.euler_to_quat`.

    Parameters
    ----------
    euler : (n, 3) or (3,) roll φ, pitch θ, yaw ψ (rad)

    Returns
    -------
    (n, 4) or (4,) unit quaternions, scalar first
    """
    e = np.asarray(euler, dtype=float)
    h = 0.5 * e
    cr, sr = np.cos(h[..., 0]), np.sin(h[..., 0])
    cp, sp = np.cos(h[..., 1]), np.sin(h[..., 1])
    cy, sy = np.cos(h[..., 2]), np.sin(h[..., 2])
    return np.stack([cr * cp * cy + sr * sp * sy,
                     sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy], axis=-1)


def rerun_quaternion(q_wxyz: np.ndarray) -> np.ndarray:
    """Reorder scalar-first quaternions ``[w, x, y, z]`` (this project) into Rerun's scalar-last ``[x, y, z, w]``.

    Parameters
    ----------
    q_wxyz : (..., 4) quaternions, scalar first

    Returns
    -------
    (..., 4) the same quaternions, scalar last
    """
    q = np.asarray(q_wxyz, dtype=float)
    return np.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)


def rotor_thrust_vectors(rotor_speed: np.ndarray, k_t: float, thrust_dir_b: np.ndarray,
                         scale: float = THRUST_SCALE) -> np.ndarray:
    """Thrust arrows ``scale · k_t ω_i² u_i`` in the body frame.

    Parameters
    ----------
    rotor_speed : (n, 6) or (6,) rotor speeds ω_i (rad/s)
    k_t : thrust coefficient (N s²)
    thrust_dir_b : (6, 3) unit thrust directions ``u_i`` (FRD)
    scale : arrow length per newton (m/N)

    Returns
    -------
    (n, 6, 3) or (6, 3) arrow vectors (m, body FRD)
    """
    w = np.asarray(rotor_speed, dtype=float)
    return (scale * k_t * w * w)[..., None] * np.asarray(thrust_dir_b, dtype=float)


def default_stride(dt: float, rate_hz: float = DEFAULT_RATE_HZ) -> int:
    """Stride through a log sampled every ``dt`` seconds that gives about ``rate_hz`` (10 for a 500 Hz log)."""
    return max(1, int(round(1.0 / (rate_hz * dt))))


def sim_time_ns(t_s: np.ndarray) -> np.ndarray:
    """Simulated times (s) as ``timedelta64[ns]``, rounded to the nanosecond.

    The engine's clock is a sum of physics steps, so ``t`` is 1.0219999999998 where 1.022 is meant; Rerun would
    truncate that to 1.021999999 s. Rounding keeps the timeline on the control ticks.
    """
    return np.round(np.asarray(t_s, dtype=float) * 1e9).astype(np.int64).astype("timedelta64[ns]")


def _trail(points: np.ndarray, n: int, max_points: int = 100) -> np.ndarray:
    """Per row ``i``, a strip through the ``n`` points ending at ``points[i]``, thinned to ``max_points``.

    Returns an (rows, m, 3) array, ``m = min(n, max_points)``; rows near the start repeat ``points[0]`` (a zero-length
    first segment), which keeps the strips one fixed-size array (fast to send) and costs nothing to draw.
    """
    m = max(2, min(int(n), int(max_points)))
    offsets = np.round(np.linspace(-(n - 1), 0, m)).astype(np.int64)
    idx = np.clip(np.arange(points.shape[0])[:, None] + offsets[None, :], 0, None)
    return points[idx]


# ---- blueprint ---------------------------------------------------------------------------------------------------
def make_blueprint(*, payload: bool = True, look_target: Sequence[float] | None = None,
                   eye_position: Sequence[float] | None = None) -> rrb.Blueprint:
    """Layout shown when a recording opens: the 3D scene on the left, time series on the right.

    Parameters
    ----------
    payload : add the cable view (tension and length)
    look_target, eye_position : initial orbit camera target and position (NED, m); the viewer's default otherwise

    Returns
    -------
    rerun.blueprint.Blueprint
    """
    eye = None
    if look_target is not None and eye_position is not None:
        eye = rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, look_target=list(look_target),
                                position=list(eye_position), eye_up=[0.0, 0.0, -1.0])
    scene = rrb.Spatial3DView(origin="world", name="Flight (NED)", eye_controls=eye,
                              line_grid=rrb.LineGrid3D(visible=True, spacing=1.0))
    tabs = [rrb.TimeSeriesView(origin="plots/wrench/force_body_N", name="Body force: achieved vs command (N)"),
            rrb.TimeSeriesView(origin="plots/wrench/torque_body_Nm", name="Body torque: achieved vs command (N m)"),
            rrb.TimeSeriesView(origin="plots/disturbance", name="Disturbances and wind"),
            rrb.TimeSeriesView(origin="plots/saturated_rotors", name="Saturated rotors")]
    if payload:
        tabs.insert(2, rrb.TimeSeriesView(origin="plots/cable", name="Cable"))
    plots = rrb.Vertical(
        rrb.TimeSeriesView(origin="plots/position_ned_m", name="Position vs reference (NED, m)"),
        rrb.TimeSeriesView(origin="plots/attitude_deg", name="Attitude vs reference (deg)"),
        rrb.TimeSeriesView(origin="plots/rotor_speed_rad_s", name="Rotor speeds (rad/s)"),
        rrb.Tabs(*tabs),
    )
    return rrb.Blueprint(rrb.Horizontal(scene, plots, column_shares=[3, 2]),
                         rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"))


def _camera(points: np.ndarray) -> tuple[list[float], list[float]]:
    """An orbit camera looking at the middle of ``points`` (NED) from the south-west, above."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    mid = 0.5 * (lo + hi)
    d = max(3.0, float(np.max(hi - lo))) * 1.3
    return mid.tolist(), (mid + np.array([-d, -0.7 * d, -0.6 * d])).tolist()


# ---- static scene --------------------------------------------------------------------------------------------------
def _log_static_scene(rec: rr.RecordingStream, model: BodyModel) -> None:
    """World view coordinates and the airframe drawing (body frame), all static."""
    rec.log("world", rr.ViewCoordinates.FRD, static=True)
    arm_colors = [_FRONT] + [_ARM] * 5
    rec.log("world/vehicle/arms", rr.LineStrips3D(model.arm_strips, radii=0.006, colors=arm_colors), static=True)
    rec.log("world/vehicle/hub", rr.Boxes3D(half_sizes=[model.hub_half_size], colors=[_ARM],
                                            fill_mode="solid"), static=True)
    disc_colors = [_CCW if s > 0 else _CW for s in model.spin]
    rec.log("world/vehicle/rotors", rr.Cylinders3D(
        lengths=np.full(6, 0.004), radii=np.full(6, model.disc_radius), centers=model.rotor_pos_b,
        quaternions=model.disc_quat_xyzw, colors=disc_colors, fill_mode="solid"), static=True)
    rec.log("world/vehicle/rotors/hubs", rr.Points3D(
        model.rotor_pos_b, radii=0.01, colors=_ROTOR6,
        labels=[f"{i + 1} {'CCW' if s > 0 else 'CW'}" for i, s in enumerate(model.spin)]), static=True)
    rec.log("world/vehicle/axes", rr.TransformAxes3D(axis_length=0.25), static=True)
    rec.log("world/vehicle/thrust", rr.Arrows3D.from_fields(colors=[_THRUST], radii=0.008), static=True)


def _series_style(rec: rr.RecordingStream, path: str, names: Sequence[str],
                  colors: Sequence[tuple[int, int, int, int]] | None = None) -> None:
    rec.log(path, rr.SeriesLines(names=list(names), colors=None if colors is None else list(colors)), static=True)


# ---- whole-flight recording ------------------------------------------------------------------------------------
def write_recording(loop: ClosedLoop, path: str | Path, *, name: str = "fahex_sitl", stride: int | None = None,
                    setpoints: np.ndarray | Sequence[Sequence[float]] | None = None) -> Path:
    """Write the logged flight of ``loop`` to a Rerun ``.rrd`` file (with a default blueprint).

    Parameters
    ----------
    loop : :class:`fahex_sitl.sim.ClosedLoop` after a run with ``log_capacity > 0``; read are its
        ``logged(...)`` columns, ``vehicle`` (geometry, ``rotors.k_t``) and ``p`` (payload flag, winch profile)
    path : output file (``.rrd``); parent folders are created
    name : Rerun application id (the recording's name in the viewer)
    stride : keep every ``stride``-th log row (default :func:`default_stride`: about 50 Hz, 10 for a 500 Hz log);
        the recording has ``len(range(0, log_rows, stride))`` time points
    setpoints : optional (k, 3) setpoints / waypoints (NED, m) drawn as labelled points joined by a line

    Returns
    -------
    Path of the written file

    Raises
    ------
    ValueError
        if the loop has no log rows or ``stride < 1``

    Notes
    -----
    Time series, on timeline ``sim_time`` (s), each entity a group of series named in the legend:
    ``plots/position_ned_m/{north,east,down}`` [actual, reference];
    ``plots/attitude_deg/{roll,pitch,yaw}`` [actual, reference] (ZYX Euler, the roll/pitch reference is the
    guidance output, the yaw one the heading reference); ``plots/rotor_speed_rad_s`` (6);
    ``plots/wrench/force_body_N/{x,y,z}`` and ``plots/wrench/torque_body_Nm/{x,y,z}`` [achieved, commanded] (FRD);
    ``plots/disturbance/force_ned_N`` (3), ``plots/disturbance/torque_body_Nm`` (3), ``plots/disturbance/wind_ned_m_s``
    (3); ``plots/cable/tension_N`` and ``plots/cable/length_m`` (payload only; a negative tension is a slack cable);
    ``plots/saturated_rotors``.

    Rotor thrust arrows are ``k_t ω_i²`` of a healthy rotor: the log does not record rotor health over time.
    """
    rows = int(loop.log_rows)
    if rows <= 0:
        raise ValueError("loop has no log rows: construct the ClosedLoop with log_capacity > 0 and run it")
    k = default_stride(float(loop.dt)) if stride is None else int(stride)
    if k < 1:
        raise ValueError(f"stride: must be >= 1, got {stride}")
    sel = slice(0, rows, k)

    def col(name: str) -> np.ndarray:
        return np.ascontiguousarray(loop.logged(name)[sel], dtype=float)

    t = col("t")[:, 0]
    n = t.shape[0]
    pos = col("pos")
    euler = col("euler")
    ref_pos = col("ref_pos")
    ref_yaw = col("ref_yaw")[:, 0]
    att_ref = col("att_ref")
    wrench_cmd = col("wrench_cmd")
    wrench = col("wrench")
    omega = col("rotor_speed")
    n_sat = col("n_sat")[:, 0]
    tension = col("tension")[:, 0]
    dist_force = col("dist_force")
    dist_torque = col("dist_torque")
    wind = col("wind")
    cable_q = col("cable_q")
    p = np.asarray(loop.p, dtype=float)
    has_payload = bool(p[L.P_PAY_ON] != 0.0)
    vehicle: VehicleConfig = loop.vehicle
    model = body_model(vehicle)

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    look, eye = _camera(np.vstack([pos, ref_pos]))
    rec = rr.RecordingStream(name)
    rec.save(out, default_blueprint=make_blueprint(payload=has_payload, look_target=look, eye_position=eye))
    try:
        rec.send_recording_name(f"{name} ({t[-1]:.1f} s)")
        times = rr.TimeColumn(TIMELINE, duration=sim_time_ns(t))

        def send(entity: str, columns: Any) -> None:
            rec.send_columns(entity, indexes=[times], columns=columns)

        # 3D scene
        _log_static_scene(rec, model)
        q = rerun_quaternion(quat_nb_from_euler(euler))
        send("world/vehicle", rr.Transform3D.columns(translation=pos, quaternion=q))
        thrust = rotor_thrust_vectors(omega, vehicle.rotors.k_t, model.thrust_dir_b).reshape(-1, 3)
        send("world/vehicle/thrust", rr.Arrows3D.columns(
            vectors=thrust, origins=np.tile(model.rotor_pos_b, (n, 1))).partition(np.full(n, 6)))
        rec.log("world/path", rr.LineStrips3D([pos], radii=0.01, colors=[_PATH]), static=True)
        n_trail = max(2, int(round(TRAIL_SECONDS / max(float(loop.dt) * k, 1e-9))))
        send("world/path/trail", rr.LineStrips3D.columns(strips=_trail(pos, n_trail)))
        rec.log("world/path/trail", rr.LineStrips3D.from_fields(radii=0.02, colors=[_TRAIL]), static=True)
        rec.log("world/reference", rr.LineStrips3D([ref_pos], radii=0.008, colors=[_REF]), static=True)
        send("world/reference/current", rr.Points3D.columns(positions=ref_pos))
        rec.log("world/reference/current", rr.Points3D.from_fields(radii=0.05, colors=[_REF]), static=True)
        if setpoints is not None:
            sp = np.asarray(setpoints, dtype=float).reshape(-1, 3)
            rec.log("world/setpoints", rr.Points3D(sp, radii=0.07, colors=[_SETPOINT],
                                                   labels=[f"SP{i}" for i in range(len(sp))]), static=True)
            if len(sp) > 1:
                rec.log("world/setpoints/legs", rr.LineStrips3D([sp], radii=0.005, colors=[_SETPOINT]),
                        static=True)
        if has_payload:
            length = np.array([winch(float(ti), p)[0] for ti in t])
            pay = pos + length[:, None] * cable_q
            send("world/payload", rr.Points3D.columns(positions=pay))
            rec.log("world/payload", rr.Points3D.from_fields(radii=0.04, colors=[_PAYLOAD]), static=True)
            send("world/payload/cable", rr.LineStrips3D.columns(strips=np.stack([pos, pay], axis=1)))
            rec.log("world/payload/cable", rr.LineStrips3D.from_fields(radii=0.004, colors=[_CABLE]), static=True)
        send("world/disturbance/force", rr.Arrows3D.columns(vectors=FORCE_SCALE * dist_force, origins=pos))
        rec.log("world/disturbance/force", rr.Arrows3D.from_fields(radii=0.015, colors=[_DIST]), static=True)
        if np.any(wind != 0.0):
            send("world/wind", rr.Arrows3D.columns(vectors=WIND_SCALE * wind, origins=pos))
            rec.log("world/wind", rr.Arrows3D.from_fields(radii=0.012, colors=[_WIND]), static=True)

        # time series
        def series(entity: str, values: np.ndarray, names: Sequence[str],
                   colors: Sequence[tuple[int, int, int, int]] | None = None) -> None:
            send(entity, rr.Scalars.columns(scalars=np.ascontiguousarray(values)))
            _series_style(rec, entity, names, colors)

        pair = [(20, 120, 230, 255), (220, 40, 160, 255)]
        for i, axis in enumerate(("north", "east", "down")):
            series(f"plots/position_ned_m/{axis}", np.stack([pos[:, i], ref_pos[:, i]], axis=1),
                   [axis, f"{axis} ref"], pair)
        deg = 180.0 / math.pi
        att_refs = (att_ref[:, 0], att_ref[:, 1], ref_yaw)
        for i, axis in enumerate(("roll", "pitch", "yaw")):
            series(f"plots/attitude_deg/{axis}", deg * np.stack([euler[:, i], att_refs[i]], axis=1),
                   [axis, f"{axis} ref"], pair)
        series("plots/rotor_speed_rad_s", omega, [f"ω{i + 1}" for i in range(6)], _ROTOR6)
        ach_cmd = [(40, 160, 70, 255), (120, 120, 120, 255)]
        for i, axis in enumerate(("x", "y", "z")):
            series(f"plots/wrench/force_body_N/{axis}", np.stack([wrench[:, i], wrench_cmd[:, i]], axis=1),
                   [f"F_{axis}", f"F_{axis} cmd"], ach_cmd)
            series(f"plots/wrench/torque_body_Nm/{axis}",
                   np.stack([wrench[:, 3 + i], wrench_cmd[:, 3 + i]], axis=1),
                   [f"τ_{axis}", f"τ_{axis} cmd"], ach_cmd)
        series("plots/disturbance/force_ned_N", dist_force, ["F_N", "F_E", "F_D"], _AXES3)
        series("plots/disturbance/torque_body_Nm", dist_torque, ["τ_x", "τ_y", "τ_z"], _AXES3)
        series("plots/disturbance/wind_ned_m_s", wind, ["wind N", "wind E", "wind D"], _AXES3)
        series("plots/saturated_rotors", n_sat[:, None], ["saturated rotors"])
        if has_payload:
            series("plots/cable/tension_N", tension[:, None], ["tension (N)"], [_CABLE])
            series("plots/cable/length_m", length[:, None], ["cable length (m)"], [_PAYLOAD])
        rec.flush()
    finally:
        rec.disconnect()
    return out


# ---- live logging ---------------------------------------------------------------------------------------------------
class LiveRecorder:
    """Log a running simulation one state at a time (for the SITL daemon), with the drawing of :func:`write_recording`.

    Parameters
    ----------
    name : Rerun application id
    spawn : start a Rerun viewer process and stream to it
    save_path : also (or only) stream to this ``.rrd`` file
    vehicle : airframe to draw and thrust coefficient (default: :func:`fahex_sitl.model.vehicle.default_vehicle`)
    connect : gRPC address of an already running viewer, e.g. ``"rerun+http://127.0.0.1:9876/proxy"``

    Raises
    ------
    ValueError
        if no sink is given (neither ``spawn``, ``save_path`` nor ``connect``)

    Examples
    --------
    >>> rec = LiveRecorder("sitl", save_path="live.rrd")       # doctest: +SKIP
    >>> rec.log_state(loop.t, loop.y, ref_pos=loop.cmd[:3])     # doctest: +SKIP
    >>> rec.close()                                             # doctest: +SKIP
    """

    def __init__(self, name: str = "fahex_sitl", spawn: bool = False, save_path: str | Path | None = None, *,
                 vehicle: VehicleConfig | None = None, connect: str | None = None):
        if not spawn and save_path is None and connect is None:
            raise ValueError("LiveRecorder needs a sink: spawn=True, save_path=... or connect=...")
        if vehicle is None:
            from ..model.vehicle import default_vehicle
            vehicle = default_vehicle()
        self.vehicle = vehicle
        self.model = body_model(vehicle)
        self.k_t = float(vehicle.rotors.k_t)
        self.rec = rr.RecordingStream(name)
        # one timeline, as in write_recording: no wall-clock log_time / log_tick beside sim_time
        self.rec.set_log_time_enabled(False)
        self.rec.set_log_tick_enabled(False)
        blueprint = make_blueprint(payload=True)
        sinks: list[Any] = []
        if spawn:
            self.rec.spawn(connect=False, default_blueprint=blueprint)
            sinks.append(rr.GrpcSink())
        if connect is not None:
            sinks.append(rr.GrpcSink(connect))
        if save_path is not None:
            self.save_path: Path | None = Path(save_path)
            self.save_path.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(self.save_path)))
        else:
            self.save_path = None
        self.rec.set_sinks(*sinks, default_blueprint=blueprint)
        _log_static_scene(self.rec, self.model)
        self.rec.log("world/reference/current", rr.Points3D.from_fields(radii=0.05, colors=[_REF]), static=True)
        self.rec.log("world/payload", rr.Points3D.from_fields(radii=0.04, colors=[_PAYLOAD]), static=True)
        self.rec.log("world/payload/cable", rr.LineStrips3D.from_fields(radii=0.004, colors=[_CABLE]), static=True)
        for axis in ("north", "east", "down"):
            _series_style(self.rec, f"plots/position_ned_m/{axis}", [axis])
        for axis in ("roll", "pitch", "yaw"):
            _series_style(self.rec, f"plots/attitude_deg/{axis}", [axis])
        _series_style(self.rec, "plots/rotor_speed_rad_s", [f"ω{i + 1}" for i in range(6)], _ROTOR6)
        self.samples = 0

    def log_state(self, t: float, y: np.ndarray, *, ref_pos: Sequence[float] | None = None,
                  cable_length: float | None = None, dist_force_ned: Sequence[float] | None = None) -> None:
        """Log one sample at simulated time ``t``.

        Parameters
        ----------
        t : simulated time (s), on timeline ``sim_time``
        y : state vector (layout :mod:`fahex_sitl.model.layout`: ``pos_ned``, ``vel_ned``, ``q_nb`` scalar first,
            ``omega_b``, rotor speeds, cable direction, ...)
        ref_pos : current position reference (NED, m)
        cable_length : current cable length (m); draws the payload at ``pos + L q_c``
        dist_force_ned : current external force (NED, N), drawn at the vehicle
        """
        y = np.asarray(y, dtype=float)
        rec = self.rec
        rec.set_time(TIMELINE, duration=sim_time_ns(np.array([t]))[0])
        pos = y[L.POS]
        q = y[L.QUAT]
        rec.log("world/vehicle", rr.Transform3D(translation=pos, quaternion=rr.Quaternion(xyzw=rerun_quaternion(q))))
        omega = y[L.ROTOR]
        rec.log("world/vehicle/thrust", rr.Arrows3D(
            vectors=rotor_thrust_vectors(omega, self.k_t, self.model.thrust_dir_b), origins=self.model.rotor_pos_b))
        w, x, yq, z = q
        roll = math.atan2(2.0 * (w * x + yq * z), 1.0 - 2.0 * (x * x + yq * yq))
        pitch = math.asin(min(1.0, max(-1.0, 2.0 * (w * yq - z * x))))
        yaw = math.atan2(2.0 * (w * z + x * yq), 1.0 - 2.0 * (yq * yq + z * z))
        for i, axis in enumerate(("north", "east", "down")):
            rec.log(f"plots/position_ned_m/{axis}", rr.Scalars(pos[i]))
        for axis, a in zip(("roll", "pitch", "yaw"), (roll, pitch, yaw)):
            rec.log(f"plots/attitude_deg/{axis}", rr.Scalars(math.degrees(a)))
        rec.log("plots/rotor_speed_rad_s", rr.Scalars(omega))
        if ref_pos is not None:
            rec.log("world/reference/current", rr.Points3D([np.asarray(ref_pos, dtype=float)]))
        if cable_length is not None and y.shape[0] >= L.N_STATE:
            pay = pos + float(cable_length) * y[L.CABLE_Q]
            rec.log("world/payload", rr.Points3D([pay]))
            rec.log("world/payload/cable", rr.LineStrips3D([np.stack([pos, pay])]))
        if dist_force_ned is not None:
            rec.log("world/disturbance/force", rr.Arrows3D(
                vectors=[FORCE_SCALE * np.asarray(dist_force_ned, dtype=float)], origins=[pos]))
        self.samples += 1

    def flush(self) -> None:
        """Push buffered data to the sinks."""
        self.rec.flush()

    def close(self) -> None:
        """Flush and close the sinks (the file is complete afterwards)."""
        self.rec.flush()
        self.rec.disconnect()

    def __enter__(self) -> LiveRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---- still picture (no viewer needed) ---------------------------------------------------------------------------
def _enu(p_ned: np.ndarray) -> np.ndarray:
    """NED → (east, north, up) for a right-handed matplotlib 3-D axes (a drawing convenience only)."""
    p = np.asarray(p_ned, dtype=float)
    return np.stack([p[..., 1], p[..., 0], -p[..., 2]], axis=-1)


def render_preview(loop: ClosedLoop, path: str | Path, *, instants: Sequence[float] | None = None,
                   close_up: float | None = None, body_scale: float = 2.5, dpi: int = 120) -> Path:
    """A matplotlib still of the scene :func:`write_recording` draws, for documents and machines without a viewer.

    Left: the flown path, the reference path, and the vehicle (arms, rotor thrust arrows, payload and cable,
    external-force arrow) at a few instants, the airframe and its arrows enlarged ``body_scale`` times about the
    vehicle's centre so that they read at the scale of the path. Right: one instant at true scale (the cable is cut
    at the panel's edge).
    The axes are east, north, up (= −down): matplotlib draws right-handed axes, NED is mapped for the picture only.

    Parameters
    ----------
    loop : :class:`fahex_sitl.sim.ClosedLoop` after a logged run
    path : output image (PNG)
    instants : times (s) at which the vehicle is drawn (default: six spread over the run)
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
    t = loop.logged("t")[:, 0]
    pos, euler, ref = loop.logged("pos"), loop.logged("euler"), loop.logged("ref_pos")
    omega, cable_q, dist = loop.logged("rotor_speed"), loop.logged("cable_q"), loop.logged("dist_force")
    p = np.asarray(loop.p, dtype=float)
    has_payload = bool(p[L.P_PAY_ON] != 0.0)
    model = body_model(loop.vehicle)
    k_t = loop.vehicle.rotors.k_t
    if instants is None:
        instants = np.linspace(t[0], t[-1], 6)
    idx = [int(np.clip(np.searchsorted(t, ti), 0, rows - 1)) for ti in instants]
    ic = idx[len(idx) // 2] if close_up is None else int(np.clip(np.searchsorted(t, close_up), 0, rows - 1))
    rot = [(220 / 255, 40 / 255, 50 / 255)] + [(0.27, 0.27, 0.31)] * 5

    def draw_vehicle(ax, i: int, scale: float, labels: bool, cable_max: float = np.inf) -> None:
        from ..model.rotation import quat_to_dcm

        r_nb = quat_to_dcm(quat_nb_from_euler(euler[i]))
        c = pos[i]
        hubs = c + scale * model.rotor_pos_b @ r_nb.T
        for j in range(6):
            seg = _enu(np.stack([c, hubs[j]]))
            ax.plot(*seg.T, color=rot[j], lw=2.0 if j == 0 else 1.4)
            # rotor disc: circle normal to the thrust direction
            u = r_nb @ model.thrust_dir_b[j]
            a = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
            a /= np.linalg.norm(a)
            b = np.cross(u, a)
            th = np.linspace(0, 2 * np.pi, 25)[:, None]
            ring = hubs[j] + scale * model.disc_radius * (np.cos(th) * a + np.sin(th) * b)
            ax.plot(*_enu(ring).T, color=("tab:green" if model.spin[j] > 0 else "tab:blue"), lw=0.7)
        arrows = scale * rotor_thrust_vectors(omega[i], k_t, model.thrust_dir_b) @ r_nb.T
        e0, ev = _enu(hubs), _enu(arrows)
        ax.quiver(*e0.T, *ev.T, color="orange", lw=1.3, arrow_length_ratio=0.25)
        if labels:
            for j in range(6):
                ax.text(*_enu(hubs[j] + 0.35 * scale * model.rotor_pos_b[j] @ r_nb.T), str(j + 1), fontsize=8)
        if has_payload:
            length = winch(float(t[i]), p)[0]
            pay = c + min(length, cable_max) * cable_q[i]
            ax.plot(*_enu(np.stack([c, pay])).T, color="k", lw=0.8)
            if length <= cable_max:
                ax.scatter(*_enu(pay), color=(0.47, 0.24, 0.08), s=25 if labels else 12, depthshade=False)
            else:
                ax.text(*_enu(pay), f"  cable: payload {length:.1f} m below", fontsize=8)
        if np.any(dist[i] != 0.0):
            ax.quiver(*_enu(c), *_enu(FORCE_SCALE * dist[i]), color="red", lw=2.0, arrow_length_ratio=0.2)

    fig = Figure(figsize=(13, 6.2))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.plot(*_enu(pos).T, color="tab:blue", lw=1.2, label="flown path")
    ax.plot(*_enu(ref).T, color=(0.86, 0.16, 0.63), lw=1.0, ls="--", label="reference")
    for i in idx:
        draw_vehicle(ax, i, body_scale, labels=False)
        ax.text(*_enu(pos[i] + [0.0, 0.0, -0.45]), f"{t[i]:.1f} s", fontsize=8)
    pts = [pos, ref]
    if has_payload:
        pts.append(pos + np.array([winch(float(ti), p)[0] for ti in t])[:, None] * cable_q)
    allp = _enu(np.vstack(pts))
    lo, hi = allp.min(axis=0) - 0.5, allp.max(axis=0) + 0.5
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(hi - lo)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_zlabel("up = −down (m)")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(f"Flight, {t[-1]:.0f} s (airframe and arrows ×{body_scale:g})", fontsize=10)
    run = _enu(pos[-1] - pos[0])
    azim = math.degrees(math.atan2(run[1], run[0])) - 70.0 if math.hypot(run[0], run[1]) > 0.5 else -125.0
    ax.view_init(elev=26, azim=azim)     # looking across the main direction of flight

    bx = fig.add_subplot(1, 2, 2, projection="3d")
    span = 2.2 * float(loop.vehicle.geometry.arm_length)
    draw_vehicle(bx, ic, 1.0, labels=True, cable_max=span)
    c = _enu(pos[ic])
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
    extra = ", external force (red)" if np.any(dist[ic] != 0.0) else ""
    bx.set_title(f"t = {t[ic]:.1f} s at true scale: arm 1 red, discs green CCW / blue CW,\n"
                 f"thrust arrows {THRUST_SCALE:g} m/N{extra}", fontsize=10)
    bx.view_init(elev=20, azim=-125)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    return out
