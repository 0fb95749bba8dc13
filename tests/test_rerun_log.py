"""Flight recordings for Rerun: a real short flight with a payload is written to an .rrd file and read back with
Rerun's own reader (``rerun.chunk.RrdReader``, rerun-sdk 0.41; ``rerun.dataframe`` no longer exists there and the
DataFusion query layer is an optional extra, so the test reads the chunks and the schema directly)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

from fahex_sitl.control.artifact import load_cascade  # noqa: E402
from fahex_sitl.logging.rerun_log import (  # noqa: E402
    THRUST_SCALE, TIMELINE, LiveRecorder, body_model, default_stride, quat_nb_from_euler, rerun_quaternion,
    write_recording,
)
from fahex_sitl.model.params import WinchProfile, hover_state  # noqa: E402
from fahex_sitl.model.rotation import euler_to_quat  # noqa: E402
from fahex_sitl.model.vehicle import default_vehicle  # noqa: E402
from fahex_sitl.sim import DIST_FORCE, ClosedLoop, EngineOptions  # noqa: E402

FLIGHT_S = 4.0


def _fly(seconds: float, *, payload: bool) -> ClosedLoop:
    v = default_vehicle()
    cl = ClosedLoop(v, load_cascade(vehicle_hash=v.hash(), dt=0.002), EngineOptions(), log_capacity=int(seconds * 500) + 10,
                    state=hover_state(v, (0, 0, -5)), payload=payload,
                    winch=WinchProfile(0.1, 2.0, 1.0, 2.0) if payload else None)
    cl.arm()
    cl.goto((4, 2, -6), 0.5)
    cl.add_disturbance(2.5, 3.0, DIST_FORCE, 1, 0.5)
    cl.advance(seconds)
    return cl


@pytest.fixture(scope="module")
def flight() -> ClosedLoop:
    cl = _fly(FLIGHT_S, payload=True)
    assert not cl.diverged
    return cl


def _temporal(path: Path) -> dict[str, dict[str, list]]:
    """Temporal chunks of the first recording, per entity: column name → values (times as integer ns)."""
    out: dict[str, dict[str, list]] = {}
    for chunk in RrdReader(path).stream():
        if chunk.is_static:
            continue
        rb = chunk.to_record_batch()
        cols = out.setdefault(chunk.entity_path, {})
        for name in rb.schema.names:
            c = rb.column(name)
            if name == TIMELINE:
                values = c.cast(pa.int64()).to_pylist()
            elif pa.types.is_temporal(c.type):
                continue                                   # other timelines, if any
            else:
                values = c.to_pylist()
            cols.setdefault(name, []).extend(values)
    return out


def _expected_ns(cl: ClosedLoop, stride: int) -> list[int]:
    return [int(round(t * 1e9)) for t in cl.logged("t")[::stride, 0]]


ENTITIES_3D = [
    "/world", "/world/vehicle", "/world/vehicle/arms", "/world/vehicle/rotors", "/world/vehicle/thrust",
    "/world/path", "/world/path/trail", "/world/reference", "/world/reference/current", "/world/setpoints",
    "/world/payload", "/world/payload/cable", "/world/disturbance/force",
]
SERIES = [
    "/plots/position_ned_m/north", "/plots/position_ned_m/east", "/plots/position_ned_m/down",
    "/plots/attitude_deg/roll", "/plots/attitude_deg/pitch", "/plots/attitude_deg/yaw",
    "/plots/rotor_speed_rad_s", "/plots/wrench/force_body_N/z", "/plots/wrench/torque_body_Nm/x",
    "/plots/disturbance/force_ned_N", "/plots/cable/tension_N", "/plots/cable/length_m",
]
TEMPORAL = ["/world/vehicle", "/world/vehicle/thrust", "/world/path/trail", "/world/payload",
            "/world/payload/cable", "/world/reference/current"] + SERIES


def test_recording_round_trip(flight: ClosedLoop, tmp_path: Path) -> None:
    # GIVEN a 4 s flight with the payload attached, WHEN it is written with the default stride
    path = write_recording(flight, tmp_path / "flight.rrd", setpoints=[(0, 0, -5), (4, 2, -6)])
    # THEN Rerun reads one recording and one blueprint back
    reader = RrdReader(path)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    schema = reader.store().schema()
    entities = set(schema.entity_paths())
    missing = [e for e in ENTITIES_3D + SERIES if e not in entities]
    assert not missing, f"entities missing from the recording: {missing}"
    assert [str(c) for c in schema.index_columns()] == [f"Index(timeline:{TIMELINE})"]
    # AND every temporal entity holds exactly the strided log rows, at the logged times
    stride = default_stride(flight.dt)
    assert stride == 10                                  # 500 Hz log → 50 Hz recording
    expected = _expected_ns(flight, stride)
    assert len(expected) == math.ceil(flight.log_rows / stride)
    data = _temporal(path)
    for entity in TEMPORAL:
        assert data[entity][TIMELINE] == expected, entity


def test_recording_values(flight: ClosedLoop, tmp_path: Path) -> None:
    path = write_recording(flight, tmp_path / "flight.rrd", stride=25)
    data = _temporal(path)
    rows = np.arange(0, flight.log_rows, 25)
    assert data["/world/vehicle"][TIMELINE] == _expected_ns(flight, 25)
    # vehicle transform: position NED and q_nb in Rerun's scalar-last order (float32 storage)
    tr = np.array(data["/world/vehicle"]["Transform3D:translation"]).reshape(-1, 3)
    np.testing.assert_allclose(tr, flight.logged("pos")[rows], atol=1e-5)
    q = np.array(data["/world/vehicle"]["Transform3D:quaternion"]).reshape(-1, 4)
    q_ref = np.array([euler_to_quat(*e) for e in flight.logged("euler")[rows]])
    np.testing.assert_allclose(q, q_ref[:, [1, 2, 3, 0]], atol=1e-6)
    # six thrust arrows per sample, length scale * k_t * omega^2
    vec = np.array(data["/world/vehicle/thrust"]["Arrows3D:vectors"])
    assert vec.shape == (len(rows), 6, 3)
    kt = flight.vehicle.rotors.k_t
    np.testing.assert_allclose(np.linalg.norm(vec, axis=2),
                               THRUST_SCALE * kt * flight.logged("rotor_speed")[rows] ** 2, rtol=1e-5)
    # the payload hangs below the vehicle on a cable as long as the winch says
    cable = np.array(data["/world/payload/cable"]["LineStrips3D:strips"]).reshape(len(rows), 2, 3)
    length = np.linalg.norm(cable[:, 1] - cable[:, 0], axis=1)
    assert length[0] == pytest.approx(0.1, abs=1e-4) and length[-1] == pytest.approx(2.0, abs=1e-4)
    assert np.all(cable[:, 1, 2] > cable[:, 0, 2])     # NED: payload z larger = lower
    # time series: [actual, reference] pairs
    north = np.array(data["/plots/position_ned_m/north"]["Scalars:scalars"])
    np.testing.assert_allclose(north[:, 0], flight.logged("pos")[rows, 0], atol=1e-9)
    np.testing.assert_allclose(north[:, 1], flight.logged("ref_pos")[rows, 0], atol=1e-9)
    tension = np.array(data["/plots/cable/tension_N"]["Scalars:scalars"])[:, 0]
    assert np.all(tension > 0.0)                          # taut throughout this gentle flight


def test_no_payload_no_payload_entities(tmp_path: Path) -> None:
    cl = _fly(0.5, payload=False)
    path = write_recording(cl, tmp_path / "bare.rrd", stride=1)
    entities = set(RrdReader(path).store().schema().entity_paths())
    assert "/world/vehicle/thrust" in entities
    assert not any(e.startswith("/world/payload") or e.startswith("/plots/cable") for e in entities)
    assert len(_temporal(path)["/world/vehicle"][TIMELINE]) == cl.log_rows


def test_empty_log_and_bad_stride_rejected(flight: ClosedLoop, tmp_path: Path) -> None:
    v = default_vehicle()
    empty = ClosedLoop(v, load_cascade(vehicle_hash=v.hash(), dt=0.002), log_capacity=10)
    with pytest.raises(ValueError, match="no log rows"):
        write_recording(empty, tmp_path / "x.rrd")
    with pytest.raises(ValueError, match="stride"):
        write_recording(flight, tmp_path / "x.rrd", stride=0)


def test_live_recorder_writes_samples(flight: ClosedLoop, tmp_path: Path) -> None:
    path = tmp_path / "live.rrd"
    with LiveRecorder("fahex_live", save_path=path, vehicle=flight.vehicle) as live:
        for k in range(5):
            live.log_state(0.1 * k, flight.y, ref_pos=(4, 2, -6), cable_length=2.0, dist_force_ned=(0, 0.5, 0))
    data = _temporal(path)
    assert data["/world/vehicle"][TIMELINE] == [int(round(0.1 * k * 1e9)) for k in range(5)]
    assert np.array(data["/world/vehicle/thrust"]["Arrows3D:vectors"]).shape == (5, 6, 3)
    q = np.array(data["/world/vehicle"]["Transform3D:quaternion"]).reshape(-1, 4)
    np.testing.assert_allclose(q[0], flight.y[[7, 8, 9, 6]], atol=1e-6)
    assert "/world/payload/cable" in data and "/plots/rotor_speed_rad_s" in data
    with pytest.raises(ValueError, match="sink"):
        LiveRecorder("nowhere")


def test_quaternion_helpers() -> None:
    rng = np.random.default_rng(3)
    e = rng.uniform([-np.pi, -1.5, -np.pi], [np.pi, 1.5, np.pi], size=(200, 3))
    q = quat_nb_from_euler(e)
    np.testing.assert_allclose(q, np.array([euler_to_quat(*x) for x in e]), atol=1e-12)
    np.testing.assert_allclose(rerun_quaternion(q)[:, 3], q[:, 0])
    # rotor discs: the cylinder axis (+z) turned onto -u_i
    m = body_model(default_vehicle())
    for qi, u in zip(m.disc_quat_xyzw, m.thrust_dir_b):
        x, y, z, w = qi
        r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        np.testing.assert_allclose(r @ [0, 0, 1], -u, atol=1e-12)


def test_sitl_daemon_live_view_to_file(tmp_path: Path) -> None:
    # fahex-sitl run --rerun FILE.rrd streams the live view; read it back with rerun's own loader
    import subprocess
    import sys

    rrd = tmp_path / "live.rrd"
    r = subprocess.run([sys.executable, "-m", "fahex_sitl.cli", "run", "--speedup", "5", "--duration", "2",
                        "--no-gcs", "--no-api", "--listen", "127.0.0.1:0", "--quiet", "--rerun", str(rrd)],
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr
    entities = set(RrdReader(str(rrd)).store().schema().entity_paths())
    assert {"/world/vehicle", "/world/vehicle/thrust", "/plots/rotor_speed_rad_s"} <= entities
