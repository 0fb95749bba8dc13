"""Property-based (hypothesis): every command and every message handler of the vehicle, with generated parameters,
against a flying in-process vehicle (docs/mavlink.md, "Commands").

The vehicle is the daemon's stack (:func:`~fahex_sitl.sitl.process.stack.build_stack`: closed loop, autopilot, MAVLink side)
on a fake wall clock (``test_sitl_protocol.Bench``), hovering at 10 m in Hold with a mission and file services
(logs, MAVFTP) attached. Each hypothesis example flies a deep copy of that one vehicle and sends it 20-30 inputs,
real MAVLink 2 frames packed and parsed, with 20 ms of simulated flight after each: every example starts from the
same state, so a failure replays and shrinks to its smallest input. Parameters mix NaN, ±inf, ±0, small integers
(mode numbers, message ids, enum values), float32 extremes, PX4's INT32 sentinels, positions near home and just out
of range, and arbitrary float32s; COMMAND_INT frames run over every ``MAV_FRAME`` and beyond; targets over us, the
broadcast address and another system. Messages come with the entries into the modes they act in (a setpoint then
Offboard; centred sticks then Position, Altitude or Stabilized; DO_ORBIT; Follow target), and each test asserts
that those modes were reached.

After every input:

- a command addressed to us got exactly one COMMAND_ACK, with its id, to its sender, on its link (none if it was
  addressed elsewhere); a refusal has a STATUSTEXT saying why (except UNSUPPORTED of a command or message the
  vehicle does not have, which ground stations probe with, and the ACK repeated for a retry);
- no handler raised (an exception fails the example; ``commands_errors`` stays 0) and everything sent packs;
- every altitude the vehicle steers to, and home, lies in the envelope (:mod:`fahex_sitl.sitl.autopilot.envelope`:
  the ground ... ``ALT_CEILING_M`` above it), every target is finite, and every parameter is in its range;
- the vehicle is armed, in the air (above half its hover height: no input can bring it lower within one example,
  0.6 s of free fall being 1.8 m) and level (tilted no more than its tilt limits allow, plus the attitude loop's
  overshoot).

Left out by design: a forced disarm (param1 0, param2 21196: it stops the motors in the air) and PARAM_SET of the
parameters whose purpose is to end a flight or change the vehicle (failsafes and their thresholds, simulated
failures and wind, the FA-Hex's physical parameters); their own tests are in test_failure_injection.py,
test_battery_failsafe.py, test_geofence.py and test_param_server.py. MAVLink signal loss (INJECT_FAILURE) is run in
its own test on the ground, where the other inputs are then dropped by design.
"""

from __future__ import annotations

import contextlib
import copy
import copyreg
import math
import struct
import time
import types
from collections import Counter

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as M

from fahex_sitl.control import layout as CL
from fahex_sitl.mavlink.command_server import GLOBAL_FRAMES, REQUEST_COMMANDS
from fahex_sitl.mission.files import load_mission
from fahex_sitl.sitl.autopilot import FlightMode
from fahex_sitl.sitl.autopilot.envelope import ALT_CEILING_M
from fahex_sitl.sitl.vehicle.file_services import FileServices, params_file
from fahex_sitl.sitl.vehicle.offboard_messages import decode_position_target
from sitl_helpers import MISSIONS
from test_sitl_protocol import GCS, Bench

#: hypothesis warns that the reprs of these large strategies are long (only shown with a failure)
pytestmark = pytest.mark.filterwarnings("ignore::hypothesis.errors.HypothesisWarning")

HOVER_M = 10.0
INPUTS_PER_EXAMPLE = (20, 30)
COMMAND_EXAMPLES = 240            # x 25 commands: >= 5,000 commands a run (asserted), whatever the seed
MESSAGE_EXAMPLES = 120
#: How far roll or pitch may pass the tilt limit (deg): the attitude loop's overshoot of a commanded tilt. The
#: largest roll or pitch over every example of this module is under 3 degrees (the runs are deterministic: the
#: same on every machine), far inside the limits; 10 degrees above them is a vehicle tumbling, not overshooting.
TILT_OVERSHOOT_DEG = 10.0
FORCE_DISARM = 21196.0
INT32_MAX, INT32_MIN = 2**31 - 1, -(2**31)
F32_MAX = 3.4028234663852886e38
#: Parameters whose purpose is to end the flight or to change the simulated vehicle (module docstring).
FLIGHT_ENDING_PARAMS = ("GF_", "BAT", "COM_", "NAV_DLL", "NAV_RCL", "SIM_", "SYS_FAILURE", "FAH_", "MPC_THR",
                        "MPC_MANTHR")

# ---- one flying vehicle, copied for each example ---------------------------------------------------------------


def _copy_function(f, memo):
    """deepcopy of a function: a closure gets its cells copied (a handler bound by a lambda to the vehicle then
    belongs to the copy of the vehicle); a plain function is shared, as ``copy`` shares it."""
    if not f.__closure__:
        return f
    cells = []
    for c in f.__closure__:
        try:
            cells.append(types.CellType(copy.deepcopy(c.cell_contents, memo)))
        except ValueError:                      # an empty cell
            cells.append(types.CellType())
    g = types.FunctionType(f.__code__, f.__globals__, f.__name__, f.__defaults__, tuple(cells))
    g.__kwdefaults__ = f.__kwdefaults__
    return g


@contextlib.contextmanager
def _deep_copyable():
    """Let ``copy.deepcopy`` copy the vehicle whole: closures copied, pymavlink's ``struct.Struct`` re-made."""
    old_fn = copy._deepcopy_dispatch.get(types.FunctionType)
    old_struct = copyreg.dispatch_table.get(struct.Struct)
    copy._deepcopy_dispatch[types.FunctionType] = _copy_function
    copyreg.dispatch_table[struct.Struct] = lambda s: (struct.Struct, (s.format,))
    try:
        yield
    finally:
        copy._deepcopy_dispatch[types.FunctionType] = old_fn
        if old_struct is None:
            copyreg.dispatch_table.pop(struct.Struct, None)
        else:
            copyreg.dispatch_table[struct.Struct] = old_struct


def _flying(tmp_path, **params) -> Bench:
    b = Bench(MIS_TAKEOFF_ALT=HOVER_M, **params)
    assert b.mv.preload(load_mission(MISSIONS / "square.waypoints"))[0]
    log_dir = tmp_path / "log"
    (log_dir / "2026-01-01").mkdir(parents=True)
    (log_dir / "2026-01-01" / "10_00_00.ulg").write_bytes(b"ULog" + bytes(600))
    with open(tmp_path.joinpath("log").as_posix().encode() + b"/caf\xe9.ulg", "wb") as f:   # not UTF-8
        f.write(b"x" * 300)
    b.mv.file_services = FileServices(log_dir, 1, files={"parameters.params": lambda: params_file(b.params, 1)})
    assert b.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)[0] == 0
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == 0
    b.fly(30.0, until=lambda: b.ap.mode == FlightMode.HOLD and abs(b.ap.agl - HOVER_M) < 0.05)
    assert b.ap.mode == FlightMode.HOLD and b.ap.airborne
    b.sent.clear()
    return b


@pytest.fixture(scope="module")
def template(tmp_path_factory) -> Bench:
    return _flying(tmp_path_factory.mktemp("properties"))


def _fingerprint(b: Bench) -> tuple:
    """What an example could change in the vehicle it was copied from (it must change none of it)."""
    return (b.loop.y.tobytes(), b.loop.cmd.tobytes(), b.ap.mode, b.time.t,
            tuple(b.params[n] for n in b.params.names), dict(b.mv.counters), b.mv.mission_server.mission_version)


# ---- strategies ------------------------------------------------------------------------------------------------
NAN, INF = math.nan, math.inf
_SPECIAL = [NAN, INF, -INF, 0.0, -0.0, 1.0, -1.0, 2.0, -2.0, 0.5, 1e9, -1e9, F32_MAX, -F32_MAX, 1.4e-45,
            2147483648.0, -2147483648.0, 3e9, FORCE_DISARM, 2989.0]
_GEO = [47.397742, 8.545594, 47.3980, 8.5460, 47.39, 8.54, 90.0, -90.0, 90.0001, 180.0, -180.0, 180.5, -214.7483648]
_ALT = [488.0, 498.0, 988.0, 988.5, 5.0, 10.0, 500.0, 500.5, -1.0, 600.0, 20000.0]
_IDS = [0.0, 24.0, 30.0, 31.0, 32.0, 33.0, 74.0, 147.0, 148.0, 230.0, 242.0, 245.0, 65535.0, 16777215.0, 16777216.0]
PARAM = st.one_of(st.sampled_from(_SPECIAL + _GEO + _ALT + _IDS), st.integers(-10, 20).map(float),
                  st.floats(width=32))
_XY = [INT32_MAX, INT32_MIN, 0, 0x7FF80000, 473977420, 85455940, 473980000, 85460000, 900000000, 900000001,
       -900000001, 1800000000, 1800000001, 100000, -1]
XY = st.one_of(st.sampled_from(_XY), st.integers(INT32_MIN, INT32_MAX))
FRAME = st.one_of(st.sampled_from(sorted(GLOBAL_FRAMES)), st.integers(0, 255))
TARGET = st.one_of(st.just((1, 1)), st.sampled_from([(1, 0), (0, 0), (0, 1), (2, 1), (1, 2)]))
UNKNOWN_COMMANDS = [0, 1, 31000, 42600, 65535]


def _forced_disarm(cmd: int, p) -> bool:
    return cmd == M.MAV_CMD_COMPONENT_ARM_DISARM and p[0] == 0.0 and p[1] == FORCE_DISARM


LAT0, LON0, GROUND = 47.397742, 8.545594, 488.0
MAYBE = st.sampled_from([NAN, NAN, 0.0])
LAT = st.one_of(MAYBE, st.floats(-0.002, 0.002).map(lambda d: LAT0 + d), st.sampled_from(_GEO))
LON = st.one_of(MAYBE, st.floats(-0.003, 0.003).map(lambda d: LON0 + d), st.sampled_from(_GEO))
AMSL = st.one_of(st.just(NAN), st.floats(GROUND - 10, GROUND + 520), st.sampled_from(_ALT + [1e9, -1e9]))
YAW = st.one_of(st.just(NAN), st.floats(-360, 360))
SMALL = st.integers(-2, 12).map(float)
_C = M
#: Plausible parameters of each command (valid ones, and the values next to their limits); each is then replaced
#: by an arbitrary PARAM with probability 1/5, so that both the accepting and the refusing paths are exercised.
PLAUSIBLE = {
    _C.MAV_CMD_COMPONENT_ARM_DISARM: [st.sampled_from([0.0, 1.0, 1.0, 2.0, 0.5]), st.sampled_from([0.0, 2989.0])],
    _C.MAV_CMD_NAV_TAKEOFF: [SMALL, SMALL, SMALL, YAW, LAT, LON,
                             st.one_of(AMSL, st.floats(-5, 600), st.sampled_from([0.4, 0.5, 500.0, 500.5]))],
    _C.MAV_CMD_NAV_LAND: [SMALL, SMALL, SMALL, YAW, LAT, LON, AMSL],
    _C.MAV_CMD_MISSION_START: [SMALL, SMALL],
    _C.MAV_CMD_DO_SET_MODE: [st.sampled_from([1.0, 129.0, 157.0, 0.0, 217.0]), st.integers(0, 9).map(float),
                             st.integers(0, 10).map(float)],
    _C.MAV_CMD_DO_REPOSITION: [st.sampled_from([-1.0, 0.0, 2.0, 10.0, 1e9]), st.sampled_from([1.0, 1.0, 0.0, 3.0]),
                               SMALL, YAW, LAT, LON, AMSL],
    _C.MAV_CMD_DO_CHANGE_SPEED: [st.integers(-1, 4).map(float), st.sampled_from([-2.0, -1.0, 0.0, 0.5, 3.0, 100.0])],
    _C.MAV_CMD_DO_SET_HOME: [st.sampled_from([0.0, 1.0, 0.7]), SMALL, SMALL, YAW, LAT, LON, AMSL],
    _C.MAV_CMD_DO_SET_MISSION_CURRENT: [st.integers(-2, 6).map(float), st.sampled_from([0.0, 1.0])],
    _C.MAV_CMD_DO_ORBIT: [st.sampled_from([NAN, 5.0, -5.0, 20.0, 0.0, 0.5, 2000.0]),
                          st.sampled_from([NAN, 1.0, -2.0, 3.0, 20.0]), st.integers(-1, 5).map(float), SMALL, LAT,
                          LON, AMSL],
    _C.MAV_CMD_SET_MESSAGE_INTERVAL: [st.sampled_from(_IDS), st.sampled_from([-1.0, 0.0, 1.0, 1e3, 1e5, 1e6,
                                                                               2147483648.0, 3e9, -5.0])],
    _C.MAV_CMD_GET_MESSAGE_INTERVAL: [st.sampled_from(_IDS)],
    _C.MAV_CMD_REQUEST_MESSAGE: [st.sampled_from(_IDS)],
    _C.MAV_CMD_INJECT_FAILURE: [st.integers(0, 106).map(float), st.integers(0, 8).map(float),
                                st.integers(-1, 7).map(float)],
}
GLOBAL_FRAME = st.sampled_from(sorted(GLOBAL_FRAMES))


def _e7(v: float) -> int:
    """COMMAND_INT x/y of a latitude/longitude parameter (NaN: INT32_MAX, "not given"), saturated to int32."""
    return INT32_MAX if not math.isfinite(v) else max(INT32_MIN, min(INT32_MAX, int(round(v * 1e7))))


@st.composite
def command_msg(draw, commands):
    """One COMMAND_LONG or COMMAND_INT: mostly a command the vehicle has, plausible parameters with some replaced by
    arbitrary ones, a global frame mostly (any frame else), addressed to us mostly."""
    cmd = draw(st.sampled_from(commands * 8 + UNKNOWN_COMMANDS))
    ts, tc = draw(TARGET)
    plausible = PLAUSIBLE.get(cmd, [])
    p = [draw(plausible[i]) if i < len(plausible) else 0.0 for i in range(7)]
    p = [draw(PARAM) if draw(st.integers(0, 4)) == 0 else v for v in p]
    if _forced_disarm(cmd, p):
        p[1] = 0.0
    if draw(st.booleans()):
        return M.MAVLink_command_long_message(ts, tc, cmd, draw(st.sampled_from([0, 0, 1, 2, 255])), *p)
    frame = draw(st.one_of(GLOBAL_FRAME, GLOBAL_FRAME, FRAME))
    x = draw(XY) if draw(st.integers(0, 4)) == 0 else _e7(p[4])
    y = draw(XY) if draw(st.integers(0, 4)) == 0 else _e7(p[5])
    z = p[6] - GROUND if frame in (3, 6, 10, 11) and draw(st.booleans()) else p[6]   # relative frames: relative
    if _forced_disarm(cmd, p):
        p[1] = 0.0
    return M.MAVLink_command_int_message(ts, tc, frame, cmd, 0, 0, *p[:4], x, y, z)


I16 = st.integers(-32768, 32767)
U16 = st.integers(0, 65535)
U8 = st.integers(0, 255)
F = PARAM
_MODES = [0x03040000, 0x02040000, 0x04040000, 0x05040000, 0x06040000, 0x00060000, 0x00010000, 0x00020000,
          0x00030000, 0x00070000, 0x08040000, 0x10030000, 0x0B0B0000]
_MASKS = [0, 0b110111111000, 0b110111000111, 0b110000111111, 0b100111111000, 0xFFFF, 0b111, 0b1000000,
          0b10000000, 0b1111]


def _mut(strategy, wild=None):
    """``strategy`` mostly, an arbitrary value (a PARAM, or ``wild``) one time in five."""
    return st.one_of(strategy, strategy, strategy, strategy, PARAM if wild is None else wild)


def _unit_quaternion(tilt_deg: float, yaw_deg: float, axis: float) -> list[float]:
    """A unit quaternion tilted by ``tilt_deg`` about a horizontal axis at ``axis`` rad, then yawed."""
    h, y = math.radians(tilt_deg) / 2, math.radians(yaw_deg) / 2
    qt = (math.cos(h), math.sin(h) * math.cos(axis), math.sin(h) * math.sin(axis), 0.0)
    qy = (math.cos(y), 0.0, 0.0, math.sin(y))
    w1, x1, y1, z1 = qy
    w2, x2, y2, z2 = qt
    return [w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2]


def _message_strategies(param_names: list[str]):
    """Lists of messages: one of every message the vehicle handles, plausible fields (a ground station flying it)
    with some replaced by arbitrary ones (module docstring), or the entry into a mode (a setpoint, then the mode)."""
    from fahex_sitl.mavlink.px4_modes import px4_custom_mode

    ids = st.sampled_from([b"", b"MIS_TAKEOFF_ALT", b"NOT_A_PARAM", b"\xff\xfe", b"A" * 16]) | \
        st.sampled_from([n.encode() for n in param_names])
    ftp_payload = st.builds(
        lambda seq, op, size, offset, path: list((struct.pack("<HBBBBBBI", seq, 0, op, size, 0, 0, 0, offset)
                                                 + path).ljust(251, b"\0")[:251]),
        U16, st.integers(0, 20) | U8, st.integers(0, 255), st.integers(0, 2**32 - 1) | st.integers(0, 3),
        st.sampled_from([b"/", b"/log", b"/log/2026-01-01", b"/log/2026-01-01/10_00_00.ulg", b"/log/caf\xe9.ulg",
                         b"/parameters.params", b"/../etc/passwd", b"\xff\xfe/\x00x", b""]) | st.binary(max_size=60))
    vec3 = st.lists(F, min_size=3, max_size=3)
    metres = _mut(st.floats(-30, 30))
    height = _mut(st.floats(-20, -2))
    speed = _mut(st.floats(-5, 5))
    mode = _mut(st.sampled_from([px4_custom_mode(m) for m in FlightMode]), st.sampled_from(_MODES)
                | st.integers(0, 2**32 - 1))
    stick = _mut(st.integers(-1000, 1000), I16)
    lat_e7 = _mut(st.integers(473977420 - 20000, 473977420 + 20000), XY)
    lon_e7 = _mut(st.integers(85455940 - 30000, 85455940 + 30000), XY)
    quaternion = _mut(st.builds(_unit_quaternion, st.floats(0, 60), st.floats(-180, 180), st.floats(0, 6.3)),
                      st.lists(F, min_size=4, max_size=4))
    set_mode = st.builds(M.MAVLink_set_mode_message, _mut(st.just(1), st.sampled_from([0, 2])),
                         _mut(st.just(1), U8), mode)
    do_set_mode = st.builds(lambda cm: M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1,
                                                                      (cm >> 16) & 0xFF, (cm >> 24) & 0xFF, 0, 0, 0, 0),
                            mode)
    local = st.builds(M.MAVLink_set_position_target_local_ned_message, st.just(0), _mut(st.just(1), st.just(2)),
                      st.just(1), _mut(st.sampled_from([1, 1, 7, 8, 9, 12]), st.integers(0, 25)),
                      _mut(st.sampled_from(_MASKS), U16), metres, metres, height, speed, speed, speed, speed, speed,
                      speed, _mut(st.floats(-3.2, 3.2)), _mut(st.floats(-1, 1)))
    global_int = st.builds(M.MAVLink_set_position_target_global_int_message, st.just(0), st.just(1), st.just(1),
                           _mut(st.sampled_from([5, 6, 11]), U8), _mut(st.sampled_from(_MASKS), U16), lat_e7, lon_e7,
                           _mut(st.floats(2, 20) | st.floats(490, 510)), speed, speed, speed, speed, speed, speed,
                           _mut(st.floats(-3.2, 3.2)), _mut(st.floats(-1, 1)))
    attitude = st.builds(M.MAVLink_set_attitude_target_message, st.just(0), st.just(1), st.just(1),
                         _mut(st.sampled_from([0, 7, 64, 128, 0b10000111, 0b100]), U8), quaternion,
                         _mut(st.floats(-2, 2)), _mut(st.floats(-2, 2)), _mut(st.floats(-2, 2)),
                         _mut(st.floats(0, 1)))
    manual = st.builds(M.MAVLink_manual_control_message, _mut(st.just(1), st.just(0)), stick, stick,
                       _mut(st.integers(0, 1000), I16), stick, _mut(st.just(0), U16))
    follow = st.builds(M.MAVLink_follow_target_message, st.integers(0, 2**40), U8, lat_e7, lon_e7,
                       _mut(st.floats(488, 520)), st.lists(speed, min_size=3, max_size=3), vec3,
                       st.lists(F, min_size=4, max_size=4), vec3, vec3, st.integers(0, 2**40))
    flying = [set_mode, do_set_mode, local, global_int, attitude, manual, follow]
    # a mode entered as a ground station enters it (a setpoint or the sticks first), for what follows to act in
    custom = {m: px4_custom_mode(m) for m in FlightMode}
    enter = st.one_of(
        st.tuples(st.builds(M.MAVLink_set_position_target_local_ned_message, st.just(0), st.just(1), st.just(1),
                            st.just(1), st.just(0b110111111000), st.floats(-10, 10), st.floats(-10, 10),
                            st.floats(-15, -5), *[st.just(0.0)] * 8),
                  st.builds(M.MAVLink_set_mode_message, st.just(1), st.just(1),
                            st.just(custom[FlightMode.OFFBOARD]))),
        st.tuples(st.builds(M.MAVLink_manual_control_message, st.just(1), st.just(0), st.just(0), st.just(500),
                            st.just(0), st.just(0)),
                  st.sampled_from([FlightMode.POSITION, FlightMode.ALTITUDE, FlightMode.STABILIZED]).map(
                      lambda m: M.MAVLink_set_mode_message(1, 1, custom[m]))),
        st.tuples(st.builds(M.MAVLink_command_long_message, st.just(1), st.just(1), st.just(M.MAV_CMD_DO_ORBIT),
                            st.just(0), st.just(8.0), st.just(1.0), *[st.just(NAN)] * 5)),
        st.tuples(st.builds(M.MAVLink_set_mode_message, st.just(1), st.just(1),
                            st.just(custom[FlightMode.FOLLOW_TARGET]))),
    ).map(list)
    singles = flying * 3 + [
        st.builds(M.MAVLink_request_data_stream_message, st.just(1), st.just(1), U8, U16, U8),
        st.builds(M.MAVLink_timesync_message, st.integers(-2**63, 2**63 - 1), st.integers(-2**63, 2**63 - 1)),
        st.builds(M.MAVLink_ping_message, st.integers(0, 2**64 - 1), st.integers(0, 2**32 - 1), U8, U8),
        st.builds(M.MAVLink_heartbeat_message, st.sampled_from([M.MAV_TYPE_GCS]) | U8, U8, U8,
                  st.integers(0, 2**32 - 1), U8, st.just(3)),
        st.builds(M.MAVLink_file_transfer_protocol_message, st.just(0), st.just(1), st.just(1), ftp_payload),
        st.builds(M.MAVLink_param_request_read_message, st.just(1), st.just(1), ids, I16),
        st.builds(M.MAVLink_param_request_list_message, st.just(1), st.just(1)),
        st.builds(M.MAVLink_param_set_message, st.just(1), st.just(1), ids, F, st.sampled_from([9, 6]) | U8),
        st.builds(M.MAVLink_mission_request_list_message, st.just(1), st.just(1), st.sampled_from([0, 1, 2, 255])),
        st.builds(M.MAVLink_mission_request_int_message, st.just(1), st.just(1), U16, st.sampled_from([0, 1, 2])),
        st.builds(M.MAVLink_mission_set_current_message, st.just(1), st.just(1), U16 | st.integers(0, 5)),
        st.builds(M.MAVLink_mission_ack_message, st.just(1), st.just(1), U8, U8),
        st.builds(M.MAVLink_log_request_list_message, st.just(1), st.just(1), U16, U16),
        st.builds(M.MAVLink_log_request_data_message, st.just(1), st.just(1), U16, st.integers(0, 2**32 - 1),
                  st.integers(0, 2**32 - 1) | st.integers(0, 500)),
        st.builds(M.MAVLink_log_request_end_message, st.just(1), st.just(1)),
        st.builds(M.MAVLink_system_time_message, st.integers(0, 2**64 - 1), st.integers(0, 2**32 - 1)),
    ]
    return st.one_of(st.sampled_from(singles).flatmap(lambda one: one.map(lambda m: [m])), enter)


# ---- one input and the invariants after it --------------------------------------------------------------------
def _deliver(b: Bench, parsed) -> list:
    """``parsed`` (a message from the ground station as the vehicle receives it) handled, its answer packed, then
    20 ms of flight with the vehicle's periodic work, everything it sends packed."""
    outs = b.mv.handle(parsed, b.now, 0)
    for _, o in outs:
        o.pack(b.vtx)
    b.loop.advance_ticks(10)
    b.time.t += 0.02 / b.speedup
    for _, o in b.mv.tick(b.now, b.ap.update(b.loop.t, b.now)):
        o.pack(b.vtx)
    return outs


def _check_ack(b: Bench, msg, outs: list, duplicates_before: int, admitted: bool, stats: Counter) -> None:
    acks = [(ln, o) for ln, o in outs if o.get_type() == "COMMAND_ACK"]
    if not (b.mv.for_us(msg) and admitted):
        assert acks == [], (msg, outs)
        return
    assert len(acks) == 1, (msg, outs)
    link, ack = acks[0]
    assert link == 0 and ack.command == msg.command and (ack.target_system, ack.target_component) == GCS, ack
    stats["accepted" if ack.result == M.MAV_RESULT_ACCEPTED else "refused"] += 1
    if ack.result == M.MAV_RESULT_ACCEPTED or b.mv.counters["commands_duplicate"] > duplicates_before:
        return
    known = msg.command in b.mv.commands
    probe = ack.result == M.MAV_RESULT_UNSUPPORTED and (not known or msg.command in REQUEST_COMMANDS)
    texts = [o for ln, o in outs if o.get_type() == "STATUSTEXT"]
    assert probe or texts, ("a refusal without a reason", msg, ack)


def _tilt_limit_deg(b: Bench) -> float:
    """The largest roll or pitch the vehicle may be asked for: its tilt limits (auto and offboard, sticks); each
    axis is limited on its own."""
    return max(float(b.params["MPC_TILTMAX_AIR"]), float(b.params["MPC_MAN_TILT_MAX"]))


def _check_vehicle(b: Bench, stats: Counter, on_ground: bool = False) -> None:
    ap, cmd = b.ap, b.loop.cmd
    ground = ap.frame.origin.alt_m
    assert b.mv.counters["commands_errors"] == 0 and b.mv.counters["telemetry_errors"] == 0
    assert np.all(np.isfinite(cmd[CL.C_POS:CL.C_POS + 3])) and np.all(np.isfinite(cmd[CL.C_VEL:CL.C_VEL + 3]))
    if cmd[CL.C_MODE_Z] == 0.0 and not on_ground:           # a height target: inside the envelope
        assert -ALT_CEILING_M <= cmd[CL.C_POS + 2] <= 0.0, cmd[CL.C_POS + 2]
    assert -ALT_CEILING_M <= ap.nav_takeoff.z <= 0.0
    orbit = ap.tasks[FlightMode.ORBIT]
    if orbit.center is not None:
        assert -ALT_CEILING_M <= orbit.z <= 0.0 and np.all(np.isfinite(orbit.center))
    assert 0.0 <= ap.home.alt_m - ground <= ALT_CEILING_M
    for name in b.params.names:
        assert b.params.check(name, b.params[name]).ok, name
    state = ap.state
    assert np.all(np.isfinite(state.pos_ned)) and not b.loop.diverged
    stats["modes"] = stats["modes"] | {ap.mode.value} if stats["modes"] else {ap.mode.value}
    if on_ground:
        return
    assert ap.armed and ap.airborne and ap.agl > HOVER_M / 2, (ap.armed, ap.airborne, ap.agl)
    tilt = max(abs(math.degrees(state.roll)), abs(math.degrees(state.pitch)))
    stats["max_tilt_deg"] = max(stats["max_tilt_deg"], tilt)
    assert tilt <= _tilt_limit_deg(b) + TILT_OVERSHOOT_DEG, tilt


def _run(template: Bench, inputs: list, stats: Counter, on_ground: bool = False) -> None:
    before = _fingerprint(template)
    with _deep_copyable():
        b = copy.deepcopy(template)
    for msg in inputs:
        (parsed,) = b.rx.parse_buffer(msg.pack(b.tx))     # as the vehicle receives it: float32, MAVLink 2 frame
        dup = b.mv.counters["commands_duplicate"]
        admitted = b.mv.failures.admits(parsed)
        outs = _deliver(b, parsed)
        if msg.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
            stats["commands"] += 1
            _check_ack(b, parsed, outs, dup, admitted, stats)
        else:
            stats["messages"] += 1
        _check_vehicle(b, stats, on_ground)
    assert _fingerprint(template) == before            # the example flew its own copy


def _commands(template: Bench) -> list[int]:
    return sorted(template.mv.commands)


def _summary(stats: Counter, cpu_s: float) -> str:
    return (f"{stats['commands']} commands ({stats['accepted']} accepted, {stats['refused']} refused), "
            f"{stats['messages']} messages, modes {sorted(stats['modes'])}, largest roll or pitch "
            f"{stats['max_tilt_deg']:.2f} deg, {cpu_s:.1f} s of CPU")


# ---- the properties --------------------------------------------------------------------------------------------
def _check_property(template: Bench, inputs, examples: int, on_ground: bool = False) -> Counter:
    """Run ``examples`` hypothesis examples of ``inputs`` (a strategy of message lists) on copies of ``template``;
    the counts of what was sent and seen."""
    stats: Counter = Counter()

    @settings(max_examples=examples, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(inputs)
    def run(sequence):
        _run(template, sequence, stats, on_ground)

    cpu = time.process_time()
    run()
    print("\n" + _summary(stats, time.process_time() - cpu))
    return stats


def test_every_command_with_generated_parameters(template):
    """>= 5,000 commands per run: every command the vehicle has (and unknown ones), generated parameters, every
    frame, against the flying vehicle (module docstring)."""
    inputs = st.lists(command_msg(_commands(template)), min_size=INPUTS_PER_EXAMPLE[0],
                      max_size=INPUTS_PER_EXAMPLE[1])
    stats = _check_property(template, inputs, COMMAND_EXAMPLES)
    assert stats["commands"] >= 5000 and stats["accepted"] >= 1000 and stats["refused"] >= 1000
    assert {"Orbit", "Return", "Land", "Mission", "Takeoff"} <= stats["modes"], stats["modes"]


def test_every_message_handler_with_generated_fields(template):
    """Every message the vehicle handles (setpoints, modes, sticks, follow target, streams, time, FTP, logs,
    parameters, mission requests), generated fields, mixed with commands, against the flying vehicle."""
    names = [n for n in template.params.names if not n.startswith(FLIGHT_ENDING_PARAMS)]
    item = st.one_of(_message_strategies(names), command_msg(_commands(template)).map(lambda m: [m]))
    inputs = st.lists(item, min_size=INPUTS_PER_EXAMPLE[0] * 2 // 3, max_size=INPUTS_PER_EXAMPLE[1] * 2 // 3).map(
        lambda items: [m for group in items for m in group][:INPUTS_PER_EXAMPLE[1]])
    stats = _check_property(template, inputs, MESSAGE_EXAMPLES)
    assert stats["messages"] >= 1500
    # the modes in which setpoints and sticks act were reached (else this would not test them)
    assert {"Offboard", "Position", "Altitude", "Orbit"} <= stats["modes"], stats["modes"]


def test_failure_injection_with_generated_parameters():
    """MAV_CMD_INJECT_FAILURE enabled (SYS_FAILURE_EN 1), on the ground: generated units, types and instances, among
    other commands. Each command gets one ACK unless the MAVLink signal was failed (then only the command that
    restores it gets through, as documented), and no handler raises."""
    b = Bench(SYS_FAILURE_EN=1)
    units = st.sampled_from([float(u) for u in (0, 1, 2, 3, 4, 5, 100, 101, 102, 103, 104, 105, 106)]) | PARAM
    kinds = st.sampled_from([float(k) for k in range(9)]) | PARAM
    inject = st.builds(lambda u, k, i: M.MAVLink_command_long_message(1, 1, M.MAV_CMD_INJECT_FAILURE, 0, u, k, i,
                                                                      0, 0, 0, 0),
                       units, kinds, st.sampled_from([0.0, 1.0, 6.0, 7.0, -1.0]) | PARAM)
    inputs = st.lists(inject | command_msg(_commands(b)), min_size=5, max_size=15)
    assert _check_property(b, inputs, 60, on_ground=True)["commands"] >= 300


def _position_target(b, pos) -> bool:
    """A SET_POSITION_TARGET_LOCAL_NED position (mask: position only), decoded as the MAVLink side decodes it and
    handed to the autopilot; False when it is dropped."""
    nan, state = math.nan, b.ap.state
    sp = decode_position_target(M.MAV_FRAME_LOCAL_NED, 0b110111111000, pos, (0, 0, 0), nan, nan,
                                here=state.pos_ned, heading=state.yaw)
    return sp is not None and b.ap.offboard_setpoint(b.now, sp)


# ---- the rules behind the properties, one by one ---------------------------------------------------------------
def test_envelope_nan_and_frame_rules_case_by_case(template):
    """The documented rules, each once (docs/mavlink.md, "Commands"): NaN keeps the current value; the envelope
    bounds every altitude target (take-off, reposition, orbit, home, Return's climb, offboard setpoints); PX4's
    reposition flag; local frames unsupported; each refusal with its reason."""
    with _deep_copyable():
        b = copy.deepcopy(template)
    nan, ground = math.nan, b.ap.frame.origin.alt_m

    def text(out) -> str:
        return " | ".join(m.text for m in out if m.get_type() == "STATUSTEXT")

    z0 = float(b.ap.setpoints.position_target[2])
    r, out = b.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, nan, nan, nan, nan)      # everything NaN: hold here
    assert r == M.MAV_RESULT_ACCEPTED and abs(b.ap.setpoints.position_target[2] - z0) < 0.5
    r, _ = b.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, nan, nan, nan, ground + 12.0)
    assert r == M.MAV_RESULT_ACCEPTED and b.ap.setpoints.position_target[2] == pytest.approx(-12.0)
    r, _ = b.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, nan, 47.3979, 8.5457, nan)  # NaN altitude: kept
    assert r == M.MAV_RESULT_ACCEPTED and b.ap.setpoints.position_target[2] == pytest.approx(-12.0)
    for p7, why in [(ground + ALT_CEILING_M + 0.5, "ceiling"), (ground - 1.0, "below the ground")]:
        r, out = b.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, nan, nan, nan, p7)
        assert r == M.MAV_RESULT_DENIED and why in text(out), text(out)
    r, out = b.command(M.MAV_CMD_DO_REPOSITION, -1, 0, 0, nan, nan, nan, ground + 12.0)   # no mode-change flag
    assert r == M.MAV_RESULT_UNSUPPORTED and "param2" in text(out)
    r, out = b.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, nan, 91.0, 8.5, nan)
    assert r == M.MAV_RESULT_DENIED and "latitude" in text(out)
    r, out = b.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_BODY_FRD, (-1, 1, 0, nan), 0, 0, 0.0)
    assert r == M.MAV_RESULT_UNSUPPORTED and "frame BODY_FRD" in text(out)
    r, _ = b.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, (-1, 1, 0, nan),
                         INT32_MAX, INT32_MAX, 15.0)                                  # x/y not given, relative
    assert r == M.MAV_RESULT_ACCEPTED and b.ap.setpoints.position_target[2] == pytest.approx(-15.0)
    r, out = b.command(M.MAV_CMD_DO_ORBIT, 5, 1, nan, nan, nan, nan, ground + ALT_CEILING_M + 1)
    assert r == M.MAV_RESULT_DENIED and "ceiling" in text(out)
    r, out = b.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, ground + ALT_CEILING_M + 1)
    assert r == M.MAV_RESULT_DENIED and "ceiling" in text(out)
    r, out = b.command(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, nan, 47.3979, 8.5457, ground + ALT_CEILING_M + 1)
    assert r == M.MAV_RESULT_DENIED and "ceiling" in text(out)
    r, _ = b.command(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, nan, 47.397742, 8.545594, ground + ALT_CEILING_M - 5)
    assert r == M.MAV_RESULT_ACCEPTED
    assert b.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)[0] == M.MAV_RESULT_ACCEPTED    # home + 30 m: above the ceiling
    assert b.ap.tasks[FlightMode.RTL].z == pytest.approx(-ALT_CEILING_M)
    assert not _position_target(b, (0, 0, -ALT_CEILING_M - 1))                       # offboard: dropped
    assert _position_target(b, (0, 0, -20))
    assert not _position_target(b, (0, 0, 486))                                      # below the ground: dropped
    r, out = b.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 3e9)
    assert r == M.MAV_RESULT_DENIED and "INT32_MAX" in text(out)
    r, out = b.command(M.MAV_CMD_REQUEST_MESSAGE, 12345)                 # a message the vehicle does not make
    assert r == M.MAV_RESULT_UNSUPPORTED and not text(out)
