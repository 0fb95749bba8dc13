"""Flight recordings for the Rerun viewer (``.rrd`` files, rerun-sdk 0.41).

Two entry points share one set of drawing helpers:

- :func:`write_recording` turns the per-tick log of a finished :class:`~fahex_sitl.sitl.engine.ClosedLoop` run into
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
from ..model.rotation import quat_to_euler
from ..model.vehicle import VehicleConfig
from .rerun_preview import render_preview
from .rerun_scene import (
    DEFAULT_RATE_HZ, FORCE_SCALE, THRUST_SCALE, TRAIL_SECONDS, WIND_SCALE, BodyModel, body_model, default_stride,
    quat_nb_from_euler, rerun_quaternion, rotor_thrust_vectors, sim_time_ns, trail,
)

if TYPE_CHECKING:
    from ..sitl.engine import ClosedLoop

__all__ = [
    "TIMELINE", "THRUST_SCALE", "FORCE_SCALE", "WIND_SCALE", "TRAIL_SECONDS", "DEFAULT_RATE_HZ",
    "BodyModel", "body_model", "quat_nb_from_euler", "rerun_quaternion", "rotor_thrust_vectors",
    "default_stride", "sim_time_ns", "make_blueprint", "write_recording", "LiveRecorder", "render_preview",
]

#: Name of the (duration) timeline every sample is logged on, in simulated seconds.
TIMELINE = "sim_time"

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
@dataclass(frozen=True)
class _Flight:
    """The logged columns of a finished run, every ``stride``-th row, as float arrays (names as ``loop.logged``)."""

    t: np.ndarray
    pos: np.ndarray
    euler: np.ndarray
    ref_pos: np.ndarray
    ref_yaw: np.ndarray
    att_ref: np.ndarray
    wrench_cmd: np.ndarray
    wrench: np.ndarray
    omega: np.ndarray
    n_sat: np.ndarray
    tension: np.ndarray
    dist_force: np.ndarray
    dist_torque: np.ndarray
    wind: np.ndarray
    cable_q: np.ndarray
    cable_length: np.ndarray | None     # (n,) winch length at each row, None without a payload
    sample_dt: float                    # simulated seconds between two rows

    @classmethod
    def read(cls, loop: ClosedLoop, stride: int) -> "_Flight":
        sel = slice(0, int(loop.log_rows), stride)

        def col(name: str) -> np.ndarray:
            return np.ascontiguousarray(loop.logged(name)[sel], dtype=float)

        p = np.asarray(loop.p, dtype=float)
        t = col("t")[:, 0]
        length = np.array([winch(float(ti), p)[0] for ti in t]) if p[L.P_PAY_ON] != 0.0 else None
        return cls(t=t, pos=col("pos"), euler=col("euler"), ref_pos=col("ref_pos"), ref_yaw=col("ref_yaw")[:, 0],
                   att_ref=col("att_ref"), wrench_cmd=col("wrench_cmd"), wrench=col("wrench"),
                   omega=col("rotor_speed"), n_sat=col("n_sat")[:, 0], tension=col("tension")[:, 0],
                   dist_force=col("dist_force"), dist_torque=col("dist_torque"), wind=col("wind"),
                   cable_q=col("cable_q"), cable_length=length, sample_dt=float(loop.dt) * stride)


class _ColumnSender:
    """Sends whole columns on the ``sim_time`` timeline of one recording, and their static styles."""

    def __init__(self, rec: rr.RecordingStream, t: np.ndarray):
        self.rec = rec
        self.times = rr.TimeColumn(TIMELINE, duration=sim_time_ns(t))

    def send(self, entity: str, columns: Any) -> None:
        self.rec.send_columns(entity, indexes=[self.times], columns=columns)

    def static(self, entity: str, archetype: Any) -> None:
        self.rec.log(entity, archetype, static=True)

    def series(self, entity: str, values: np.ndarray, names: Sequence[str],
               colors: Sequence[tuple[int, int, int, int]] | None = None) -> None:
        self.send(entity, rr.Scalars.columns(scalars=np.ascontiguousarray(values)))
        _series_style(self.rec, entity, names, colors)


def _send_vehicle(s: _ColumnSender, f: _Flight, vehicle: VehicleConfig, model: BodyModel) -> None:
    """The airframe, its pose and its rotor thrust arrows."""
    _log_static_scene(s.rec, model)
    n = f.t.shape[0]
    q = rerun_quaternion(quat_nb_from_euler(f.euler))
    s.send("world/vehicle", rr.Transform3D.columns(translation=f.pos, quaternion=q))
    thrust = rotor_thrust_vectors(f.omega, vehicle.rotors.k_t, model.thrust_dir_b).reshape(-1, 3)
    s.send("world/vehicle/thrust", rr.Arrows3D.columns(
        vectors=thrust, origins=np.tile(model.rotor_pos_b, (n, 1))).partition(np.full(n, 6)))


def _send_paths(s: _ColumnSender, f: _Flight, setpoints: Any) -> None:
    """The flown path and its trail, the reference path and the current reference, the optional setpoints."""
    s.static("world/path", rr.LineStrips3D([f.pos], radii=0.01, colors=[_PATH]))
    n_trail = max(2, int(round(TRAIL_SECONDS / max(f.sample_dt, 1e-9))))
    s.send("world/path/trail", rr.LineStrips3D.columns(strips=trail(f.pos, n_trail)))
    s.static("world/path/trail", rr.LineStrips3D.from_fields(radii=0.02, colors=[_TRAIL]))
    s.static("world/reference", rr.LineStrips3D([f.ref_pos], radii=0.008, colors=[_REF]))
    s.send("world/reference/current", rr.Points3D.columns(positions=f.ref_pos))
    s.static("world/reference/current", rr.Points3D.from_fields(radii=0.05, colors=[_REF]))
    if setpoints is not None:
        sp = np.asarray(setpoints, dtype=float).reshape(-1, 3)
        s.static("world/setpoints", rr.Points3D(sp, radii=0.07, colors=[_SETPOINT],
                                                labels=[f"SP{i}" for i in range(len(sp))]))
        if len(sp) > 1:
            s.static("world/setpoints/legs", rr.LineStrips3D([sp], radii=0.005, colors=[_SETPOINT]))


def _send_payload_and_forces(s: _ColumnSender, f: _Flight) -> None:
    """The payload and its cable (with a payload), the external force and the wind (when not zero throughout)."""
    if f.cable_length is not None:
        pay = f.pos + f.cable_length[:, None] * f.cable_q
        s.send("world/payload", rr.Points3D.columns(positions=pay))
        s.static("world/payload", rr.Points3D.from_fields(radii=0.04, colors=[_PAYLOAD]))
        s.send("world/payload/cable", rr.LineStrips3D.columns(strips=np.stack([f.pos, pay], axis=1)))
        s.static("world/payload/cable", rr.LineStrips3D.from_fields(radii=0.004, colors=[_CABLE]))
    s.send("world/disturbance/force", rr.Arrows3D.columns(vectors=FORCE_SCALE * f.dist_force, origins=f.pos))
    s.static("world/disturbance/force", rr.Arrows3D.from_fields(radii=0.015, colors=[_DIST]))
    if np.any(f.wind != 0.0):
        s.send("world/wind", rr.Arrows3D.columns(vectors=WIND_SCALE * f.wind, origins=f.pos))
        s.static("world/wind", rr.Arrows3D.from_fields(radii=0.012, colors=[_WIND]))


def _send_series(s: _ColumnSender, f: _Flight) -> None:
    """The time series of :func:`write_recording`'s Notes."""
    pair = [(20, 120, 230, 255), (220, 40, 160, 255)]
    for i, axis in enumerate(("north", "east", "down")):
        s.series(f"plots/position_ned_m/{axis}", np.stack([f.pos[:, i], f.ref_pos[:, i]], axis=1),
                 [axis, f"{axis} ref"], pair)
    deg = 180.0 / math.pi
    att_refs = (f.att_ref[:, 0], f.att_ref[:, 1], f.ref_yaw)
    for i, axis in enumerate(("roll", "pitch", "yaw")):
        s.series(f"plots/attitude_deg/{axis}", deg * np.stack([f.euler[:, i], att_refs[i]], axis=1),
                 [axis, f"{axis} ref"], pair)
    s.series("plots/rotor_speed_rad_s", f.omega, [f"ω{i + 1}" for i in range(6)], _ROTOR6)
    ach_cmd = [(40, 160, 70, 255), (120, 120, 120, 255)]
    for i, axis in enumerate(("x", "y", "z")):
        s.series(f"plots/wrench/force_body_N/{axis}", np.stack([f.wrench[:, i], f.wrench_cmd[:, i]], axis=1),
                 [f"F_{axis}", f"F_{axis} cmd"], ach_cmd)
        s.series(f"plots/wrench/torque_body_Nm/{axis}",
                 np.stack([f.wrench[:, 3 + i], f.wrench_cmd[:, 3 + i]], axis=1),
                 [f"τ_{axis}", f"τ_{axis} cmd"], ach_cmd)
    s.series("plots/disturbance/force_ned_N", f.dist_force, ["F_N", "F_E", "F_D"], _AXES3)
    s.series("plots/disturbance/torque_body_Nm", f.dist_torque, ["τ_x", "τ_y", "τ_z"], _AXES3)
    s.series("plots/disturbance/wind_ned_m_s", f.wind, ["wind N", "wind E", "wind D"], _AXES3)
    s.series("plots/saturated_rotors", f.n_sat[:, None], ["saturated rotors"])
    if f.cable_length is not None:
        s.series("plots/cable/tension_N", f.tension[:, None], ["tension (N)"], [_CABLE])
        s.series("plots/cable/length_m", f.cable_length[:, None], ["cable length (m)"], [_PAYLOAD])


def write_recording(loop: ClosedLoop, path: str | Path, *, name: str = "fahex_sitl", stride: int | None = None,
                    setpoints: np.ndarray | Sequence[Sequence[float]] | None = None) -> Path:
    """Write the logged flight of ``loop`` to a Rerun ``.rrd`` file (with a default blueprint).

    Parameters
    ----------
    loop : :class:`fahex_sitl.sitl.engine.ClosedLoop` after a run with ``log_capacity > 0``; read are its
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
    f = _Flight.read(loop, k)
    vehicle: VehicleConfig = loop.vehicle
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    look, eye = _camera(np.vstack([f.pos, f.ref_pos]))
    rec = rr.RecordingStream(name)
    rec.save(out, default_blueprint=make_blueprint(payload=f.cable_length is not None, look_target=look,
                                                   eye_position=eye))
    try:
        rec.send_recording_name(f"{name} ({f.t[-1]:.1f} s)")
        s = _ColumnSender(rec, f.t)
        _send_vehicle(s, f, vehicle, body_model(vehicle))       # 3-D scene
        _send_paths(s, f, setpoints)
        _send_payload_and_forces(s, f)
        _send_series(s, f)                                      # time series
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
        roll, pitch, yaw = quat_to_euler(float(q[0]), float(q[1]), float(q[2]), float(q[3]))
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
