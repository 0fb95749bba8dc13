"""End to end with MAVSDK-Python 4.x on one vehicle of the ``fahex_sitl`` fixture, with the cable payload: fly (arm,
takeoff, land, auto-disarm), then the ``log_files`` plugin lists and downloads the flight's ULog (read by pyulog: the
flight's duration, topics and the payload), the ``ftp`` plugin lists the log directory and downloads the same file (burst and plain
reads, CRC32 compare) and the parameter file, a path out of the served root is refused, and ``erase_all_log_files``
empties the log directory."""

from __future__ import annotations

import asyncio
import re
import time

import pytest

from sitl_helpers import mavsdk_autopilot, warm_numba_cache

pytestmark = pytest.mark.slow

mavsdk = pytest.importorskip("mavsdk")
pyulog = pytest.importorskip("pyulog")


@pytest.fixture(scope="module", autouse=True)
def _warm():
    warm_numba_cache()


async def _fly_and_fetch(url: str, out_dir) -> dict:
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.ftp import FtpAsync
    from mavsdk.asyncio.plugins.log_files import LogFilesAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.ftp import FtpError
    from mavsdk.plugins.log_files import LogFilesError

    res: dict = {}
    async with mavsdk_autopilot(url) as system:
        action, telemetry = ActionAsync(system), TelemetryAsync(system)
        logs, ftp = LogFilesAsync(system), FtpAsync(system)

        async def healthy():
            async for h in telemetry.subscribe_health():
                if h.is_global_position_ok and h.is_home_position_ok and h.is_armable:
                    return
        await asyncio.wait_for(healthy(), 30.0)
        await action.arm()
        await action.takeoff()

        async def above(h_m):
            async for p in telemetry.subscribe_position():
                if p.relative_altitude_m > h_m:
                    return
        await asyncio.wait_for(above(2.0), 60.0)
        await action.land()

        async def disarmed():
            async for armed in telemetry.subscribe_armed():
                if not armed:
                    return
        await asyncio.wait_for(disarmed(), 90.0)

        entries = await logs.get_entries()
        res["entries"] = [(e.id, e.size_bytes, e.date) for e in entries]
        res["log_files_path"] = out_dir / "log_files.ulg"
        progress = [p.progress async for _r, p in logs.download_log_file(entries[0], str(res["log_files_path"]))]
        res["progress_last"] = progress[-1]

        res["root"] = sorted((e.name, int(e.entry_type)) for e in (await ftp.list_directory("/")).entries)
        days = (await ftp.list_directory("/log")).entries
        res["days"] = [e.name for e in days]
        files = (await ftp.list_directory(f"/log/{days[0].name}")).entries
        res["files"] = [(e.name, e.size_bytes) for e in files]
        res["mtime"] = files[0].modification_time_s
        remote = f"/log/{days[0].name}/{files[0].name}"
        for burst in (True, False):
            d = out_dir / ("burst" if burst else "plain")
            d.mkdir()         # MAVSDK's burst download does not create it
            async for _r, _p in ftp.download(remote, str(d), burst):
                pass
            res[f"ftp_{'burst' if burst else 'plain'}"] = d / files[0].name
        res["identical"] = await ftp.are_files_identical(str(res["log_files_path"]), remote)
        async for _r, _p in ftp.download("/parameters.params", str(out_dir / "params"), False):
            pass
        res["params_file"] = (out_dir / "params" / "parameters.params").read_text()
        for bad in ("/log/../../etc", "/etc"):
            try:
                await ftp.list_directory(bad)
                res[bad] = "listed"
            except FtpError as err:
                res[bad] = err.result.name
        await logs.erase_all_log_files()
        await asyncio.sleep(0.5)
        try:
            res["after_erase"] = len(await logs.get_entries())
        except LogFilesError as err:
            res["after_erase"] = err.result.name
    return res


def test_logs_and_ftp_with_mavsdk(fahex_sitl, tmp_path):
    sitl = fahex_sitl(speedup=10, extra_args=("--payload",))       # with the paper's cable payload on its winch
    res = asyncio.run(asyncio.wait_for(_fly_and_fetch(sitl.mavsdk_url, tmp_path), 240.0))
    assert sitl.stop() == 0
    [(log_id, size, date)] = res["entries"]
    assert log_id == 0 and size > 10_000 and re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", date)
    assert res["progress_last"] == pytest.approx(1.0)
    data = res["log_files_path"].read_bytes()
    assert len(data) == size
    assert res["ftp_burst"].read_bytes() == data and res["ftp_plain"].read_bytes() == data
    assert res["identical"] is True
    assert ("log", 2) in res["root"] and ("parameters.params", 1) in res["root"]
    assert len(res["days"]) == 1 and res["files"] == [(res["files"][0][0], size)]
    assert abs(res["mtime"] - time.time()) < 300          # ListDirectoryWithTime: written during this test
    assert re.search(r"^1\t1\tMIS_TAKEOFF_ALT\t2\.5", res["params_file"], re.M)
    assert res["/log/../../etc"] == "FILE_PROTECTED" and res["/etc"] == "FILE_DOES_NOT_EXIST"
    assert list(sitl.log_dir.rglob("*.ulg")) == []          # erased
    assert res["after_erase"] == "NO_LOGFILES"              # the one "num_logs 0" entry

    # the log: the armed period, as the daemon's console reports it in simulated time
    ulog = pyulog.ULog(str(res["log_files_path"]))
    times = {m.group(2): float(m.group(1)) for m in re.finditer(r"\[\s*([\d.]+) s\] (Armed|Disarmed)", sitl.log)}
    duration = (ulog.last_timestamp - ulog.start_timestamp) * 1e-6
    # the log starts at the first autopilot update after the arming command (the console's time is that of the
    # command) and ends at the update that disarmed: within one 25 Hz update (40 ms), plus one margin of 40 ms
    assert duration == pytest.approx(times["Disarmed"] - times["Armed"], abs=0.08)
    topics = {d.name for d in ulog.data_list}
    assert {"vehicle_local_position", "vehicle_attitude", "vehicle_local_position_setpoint", "actuator_motors",
            "vehicle_status", "battery_status", "rotor_status", "payload_status"} <= topics
    z = ulog.get_dataset("vehicle_local_position").data["z"]
    assert -z.min() > 2.0
    pay = ulog.get_dataset("payload_status").data
    assert pay["attached"].min() == 1 and pay["cable_length_m"].min() > 0.0
    assert pay["tension_n"].max() > 0.0       # the cable pulled while the payload hung
    texts = [m.message for m in ulog.logged_messages]
    assert any(t.startswith("Armed") for t in texts) and any("Disarmed" in t for t in texts)
    assert sitl.stats.get("handler_errors", 0) == 0 and sitl.stats.get("loop_errors", 0) == 0
