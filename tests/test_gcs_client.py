"""The public ground station (``fahex_sitl.testing.gcs.Gcs``) that the tests, the bench and the soak share, against
one real SITL: command results as the vehicle gives them, message intervals on and off, parameters (REAL32 and PX4's
bytewise INT32), and a mission round trip, accepted and refused, with the plain and the retrying client; and two of
the bench's SITL figures, measured through it."""

from __future__ import annotations

import pytest

from fahex_sitl.perf.sitl_process import grid_mission
from fahex_sitl.testing import Sitl
from fahex_sitl.testing.gcs import Gcs, mavlink as C
from sitl_helpers import warm_numba_cache

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def gcs(tmp_path_factory):
    warm_numba_cache()
    with Sitl(speedup=10.0, sysid=1, workdir=tmp_path_factory.mktemp("gcs")) as v:   # not the next of this process
        g = Gcs(v.connect(), keepalive_s=1.0)
        yield g
        g.close()


def test_command_results_come_from_the_vehicle(gcs):
    assert gcs.target == 1 and gcs.wait_heartbeat(10.0).get_srcSystem() == 1
    assert gcs.command(31999) == C.MAV_RESULT_UNSUPPORTED                     # a command it does not know
    assert gcs.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 2) == C.MAV_RESULT_DENIED   # param1 must be 0 or 1


def test_message_interval_off_and_back_to_default(gcs):
    assert gcs.set_message_interval("ATTITUDE", 0) == C.MAV_RESULT_ACCEPTED      # 0 Hz: −1 on the wire, off
    gcs.drain()
    with pytest.raises(TimeoutError):
        gcs.wait("ATTITUDE", timeout=1.0)                # 10 simulated seconds without one
    assert gcs.set_message_interval("ATTITUDE", None) == C.MAV_RESULT_ACCEPTED   # None: 0 on the wire, default
    assert gcs.wait("ATTITUDE", timeout=5.0).get_srcSystem() == 1
    assert gcs.set_message_interval(C.MAVLINK_MSG_ID_ATTITUDE, 20.0) == C.MAV_RESULT_ACCEPTED   # by id


def test_parameters_real32_and_int32(gcs):
    assert gcs.set_param("MIS_TAKEOFF_ALT", 7.5) == 7.5
    assert gcs.set_param("COM_DL_LOSS_T", 7, C.MAV_PARAM_TYPE_INT32) == 7         # bytewise in the float
    params = gcs.read_params()
    assert params["MIS_TAKEOFF_ALT"] == 7.5
    with pytest.raises(TimeoutError):
        gcs.set_param("NO_SUCH_PARAM", 1.0, timeout=1.0)


@pytest.mark.parametrize("retry_s", [None, 0.25])
def test_mission_round_trip_and_refusal(gcs, retry_s):
    client = Gcs(gcs.conn, retry_s=retry_s, keepalive_s=0.5)
    plan = grid_mission(6)
    assert client.upload_mission(plan) == C.MAV_MISSION_ACCEPTED
    down = client.download_mission()
    assert [(i.command, i.frame, i.x, i.y, i.z) for i in down] == [(i.command, i.frame, i.x, i.y, i.z) for i in plan]
    bad = list(plan)
    bad[3] = bad[3].replace(command=31000)                          # not a flight-plan command
    assert client.upload_mission(bad) == C.MAV_MISSION_UNSUPPORTED  # the vehicle's code, not a retry loop
    assert [i.command for i in client.download_mission()] == [i.command for i in plan]   # the old plan kept


def test_sitl_bench_figures_through_the_same_client():
    """Two of ``fahex-sitl bench``'s SITL figures, cut short: each a median with its min and max beside it, named
    as docs/speed.md names them (their values are the machine's, never asserted on)."""
    from fahex_sitl.perf.bench_sitl import bench_command_latency, bench_mission_upload

    up = bench_mission_upload(n_items=20, runs=2)
    ack = bench_command_latency(n=6, runs=2)
    assert set(up) == {"sitl_upload_200_items_s", "sitl_upload_200_items_s_min", "sitl_upload_200_items_s_max"}
    assert set(ack) == {"sitl_command_ack_median_ms", "sitl_command_ack_median_ms_min",
                        "sitl_command_ack_median_ms_max", "sitl_command_ack_p95_ms"}
    for fig, name in ((up, "sitl_upload_200_items_s"), (ack, "sitl_command_ack_median_ms")):
        assert 0.0 < fig[f"{name}_min"] <= fig[name] <= fig[f"{name}_max"]
    assert ack["sitl_command_ack_p95_ms"] > 0.0
