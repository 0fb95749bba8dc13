"""MISSION_CURRENT as the MAVLink spec defines it (docs/mavlink.md, "MISSION_CURRENT"): ``total`` 65535 without a
mission, ``mission_state`` and ``mission_mode`` (1 in mission mode, 2 in any other) filled, in process."""

from __future__ import annotations

from test_sitl_protocol import Bench, M, _hop, of_type, wp


def _current(b) -> tuple[int, int, int, int]:
    m = b._out([(None, b.mv.mission_server.mission_current())])[0]
    return m.seq, m.total, m.mission_state, m.mission_mode


def test_mission_current_fields_through_a_mission():
    b = Bench()
    msgs = b.tick()
    assert _current(b) == (0, 65535, M.MISSION_STATE_NO_MISSION, 2)
    assert any(m.total == 65535 for m in of_type(msgs, "MISSION_CURRENT"))          # what is broadcast
    assert b.upload([wp(*_hop(3, 0), 3.0), wp(*_hop(3, 3), 3.0)]) == M.MAV_MISSION_ACCEPTED
    b.tick()
    assert _current(b) == (0, 2, M.MISSION_STATE_NOT_STARTED, 2)
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == 0
    assert b.command(M.MAV_CMD_MISSION_START, 0, 0)[0] == 0
    msgs = b.fly(2.0)
    assert _current(b)[1:] == (2, M.MISSION_STATE_ACTIVE, 1)
    assert of_type(msgs, "MISSION_CURRENT")[-1].mission_mode == 1
    r, _ = b.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3)     # Hold: suspended
    assert r == 0
    msgs = b.fly(0.5)
    mc = of_type(msgs, "MISSION_CURRENT")[-1]
    assert (mc.total, mc.mission_mode) == (2, 2)
    assert b.upload([]) == M.MAV_MISSION_ACCEPTED                                       # cleared: none again
    b.tick()
    assert _current(b)[:3] == (0, 65535, M.MISSION_STATE_NO_MISSION)
