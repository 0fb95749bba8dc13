"""The winch component in process (docs/mavlink.md, "Winch"): MAV_CMD_DO_WINCH drives the model's cable length
L(t) within the payload's limits, WINCH_STATUS reports it, DELIVER runs its whole sequence in the air."""

from __future__ import annotations

import math

import pytest

from fahex_sitl.model import layout as L
from fahex_sitl.sitl.vehicle.winch import FLAG, RATE_MAX_M_S
from test_sitl_protocol import Bench, M, of_type


#: the checks share one vehicle, in file order: one xdist worker for the whole module
pytestmark = pytest.mark.xdist_group("test_winch.shared")


@pytest.fixture(scope="module")
def bench():
    """One payload vehicle in the air at 10 m, shared by the checks below (in order)."""
    b = Bench(payload=True)
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == M.MAV_RESULT_ACCEPTED
    assert b.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 10)[0] == 0
    b.fly(8.0)
    return b


def winch_cmd(b, action, length=0.0, rate=0.0, instance=1):
    out = b.send(M.MAVLink_command_long_message(1, 169, M.MAV_CMD_DO_WINCH, 0, instance, action, length, rate,
                                                0, 0, 0))
    acks = of_type(out, "COMMAND_ACK")
    assert len(acks) == 1 and acks[0].command == M.MAV_CMD_DO_WINCH
    return acks[0].result, out


def test_length_control_moves_the_model_cable_within_limits(bench):
    b, w = bench, bench.winch
    l0 = w.length()[0]
    assert winch_cmd(b, M.WINCH_RELATIVE_LENGTH_CONTROL, 1.0, 0.5)[0] == M.MAV_RESULT_ACCEPTED
    peak = 0.0
    for _ in range(30):
        b.fly(0.2)
        peak = max(peak, w.length()[1])
    assert w.length()[0] == pytest.approx(l0 + 1.0, abs=1e-6) and w.phase == "hold"
    assert 0.45 < peak <= 0.5 + 1e-9                      # the asked rate is the quintic's peak speed
    ws = b._out([(None, w.status(b.now))])[0]
    assert ws.line_length == pytest.approx(l0 + 1.0, abs=1e-5)
    # the 0.05 kg payload hangs in hover: the tension is its weight (within the hover's residual motion, 10 %)
    assert ws.tension == pytest.approx(0.05, rel=0.1)
    r, out = winch_cmd(b, M.WINCH_RELATIVE_LENGTH_CONTROL, 50.0, 9.0)    # beyond the end: clamped, said so
    assert r == M.MAV_RESULT_ACCEPTED and of_type(out, "STATUSTEXT")
    assert b.loop.p[L.P_LDUR] == pytest.approx(1.875 * (w.l_max - w.length()[0]) / RATE_MAX_M_S)   # rate clamped


def test_deliver_drops_touches_down_reels_up_and_locks(bench):
    b, w = bench, bench.winch
    assert winch_cmd(b, M.WINCH_DELIVER)[0] == M.MAV_RESULT_ACCEPTED
    seen, flags = [], 0
    for _ in range(200):
        b.fly(0.1)
        if not seen or seen[-1] != w.phase:
            seen.append(w.phase)
        flags |= w.status_flags()
        if w.phase == "locked":
            break
    # at 10 m the 3 m line never reaches the ground: touchdown is the end of the line
    assert seen[-4:] == ["touchdown", "retract", "locking", "locked"] and seen[0] in ("drop", "arrest")
    assert flags & FLAG["dropping"] and flags & FLAG["ground_sense"] and flags & FLAG["retracting"]
    assert w.length()[0] == pytest.approx(w.l_min) and w.status_flags() & FLAG["locked"]
    assert abs(b.ap.state.pos_ned[2] + 10.0) < 0.5          # the vehicle kept its height through it


def test_bad_requests_get_result_codes_and_leave_the_cable(bench):
    b, w = bench, bench.winch
    before = (w.length(), w.phase)
    assert winch_cmd(b, M.WINCH_HOLD, instance=3)[0] == M.MAV_RESULT_DENIED
    assert winch_cmd(b, 99)[0] == M.MAV_RESULT_UNSUPPORTED
    assert winch_cmd(b, M.WINCH_RELATIVE_LENGTH_CONTROL, math.nan)[0] == M.MAV_RESULT_DENIED
    assert (w.length(), w.phase) == before
    assert winch_cmd(b, M.WINCH_LOAD_PAYLOAD)[0] == M.MAV_RESULT_ACCEPTED
    b.fly(2.0)
    assert w.length()[0] == pytest.approx(w.l_min + 0.5) and w.status_flags() & FLAG["load_payload"]
    assert winch_cmd(b, M.WINCH_LOCK)[0] == M.MAV_RESULT_DENIED           # not fully retracted
    assert winch_cmd(b, M.WINCH_RELAXED)[0] == M.MAV_RESULT_ACCEPTED
    b.fly(0.5)
    assert not w.status_flags() & FLAG["clutch_engaged"] and w.length()[1] > 0.0


def test_a_resent_command_is_answered_not_executed_twice(bench):
    b, w = bench, bench.winch
    # pay out first, so that 0.2 m in is not clipped at the shortest line (0.1 m), whichever tests ran before
    # on this worker
    assert winch_cmd(b, M.WINCH_RELATIVE_LENGTH_CONTROL, 0.5, 1.0)[0] == M.MAV_RESULT_ACCEPTED
    b.fly(2.0)
    assert winch_cmd(b, M.WINCH_HOLD)[0] == M.MAV_RESULT_ACCEPTED
    l0 = w.length()[0]
    assert l0 >= 0.1 + 0.2 + 0.1
    first = M.MAVLink_command_long_message(1, 169, M.MAV_CMD_DO_WINCH, 0, 1, M.WINCH_RELATIVE_LENGTH_CONTROL,
                                           -0.2, 1.0, 0, 0, 0)
    retry = M.MAVLink_command_long_message(1, 169, M.MAV_CMD_DO_WINCH, 1, 1, M.WINCH_RELATIVE_LENGTH_CONTROL,
                                           -0.2, 1.0, 0, 0, 0)
    assert of_type(b.send(first), "COMMAND_ACK")[0].result == M.MAV_RESULT_ACCEPTED
    assert of_type(b.send(retry), "COMMAND_ACK")[0].result == M.MAV_RESULT_ACCEPTED
    b.fly(2.0)
    assert w.length()[0] == pytest.approx(l0 - 0.2)          # once, not twice
