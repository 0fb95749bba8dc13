"""The read-only MAVFTP server on its own: every opcode of the subset, the NAKs, bursts, PX4's CRC32, and the path
confinement (fuzzed with hypothesis: no request path reaches a file outside the served root)."""

from __future__ import annotations

import os
import struct
import zlib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fahex_sitl.mavlink.ftp_server import BURST_CHUNK, ERR, MAX_DATA, OP, FtpError, FtpServer, px4_crc32

_HDR = struct.Struct("<HBBBBBBI")


def req(opcode: str, data: bytes = b"", *, seq: int = 10, session: int = 0, offset: int = 0,
        size: int | None = None) -> bytes:
    n = len(data) if size is None else size
    return _HDR.pack(seq, session, OP[opcode], n, 0, 0, 0, offset) + data.ljust(MAX_DATA, b"\0")


def parse(reply: bytes) -> dict:
    seq, session, opcode, size, req_op, burst, _pad, offset = _HDR.unpack_from(reply, 0)
    return {"seq": seq, "session": session, "opcode": opcode, "size": size, "req": req_op, "burst": burst,
            "offset": offset, "data": reply[12:12 + size]}


def nak_code(reply: bytes) -> int | None:
    r = parse(reply)
    return r["data"][0] if r["opcode"] == OP["NAK"] else None


@pytest.fixture
def tree(tmp_path):
    """root/log with two days, one log of 1000 bytes, a symlink out of the tree, a hidden dir; a secret outside."""
    outside = tmp_path / "secret.txt"
    outside.write_text("secret")
    log = tmp_path / "root" / "log"
    (log / "2026-01-02").mkdir(parents=True)
    (log / "2026-01-03").mkdir()
    (log / ".hidden").mkdir()
    blob = bytes(range(256)) * 3 + b"x" * 232
    (log / "2026-01-02" / "10_00_00.ulg").write_bytes(blob)
    (log / "2026-01-03" / "11_00_00.ulg").write_bytes(b"short")
    (log / "escape").symlink_to(outside)
    (log / "2026-01-03" / "up").symlink_to(tmp_path)
    (log / "2026-01-03" / "inner").symlink_to(log / "2026-01-02" / "10_00_00.ulg")
    srv = FtpServer({"log": log}, {"parameters.params": lambda: b"MIS_TAKEOFF_ALT\t2.5\n"})
    return srv, log, blob, outside


def listing(srv, path: bytes) -> list[bytes]:
    out, offset = [], 0
    while True:
        r = srv.handle(req("ListDirectory", path, offset=offset), 0.0)
        if nak_code(r) == ERR["EOF"]:
            return out
        assert parse(r)["opcode"] == OP["ACK"], r[:16]
        entries = [e for e in parse(r)["data"].split(b"\0") if e]
        out += entries
        offset += len(entries)


def test_list_directories(tree):
    srv, *_ = tree
    assert listing(srv, b"/") == [b"Dlog", b"Fparameters.params\t20"]
    assert listing(srv, b"/fs/microsd/") == listing(srv, b"") == listing(srv, b"/")   # PX4's prefix, no path
    assert listing(srv, b"/log") == [b"S", b"D2026-01-02", b"D2026-01-03", b"S"]     # .hidden, the symlink
    assert listing(srv, b"log/2026-01-03/") == [b"F11_00_00.ulg\t5", b"S", b"S"]      # symlinks are skipped
    r = parse(srv.handle(req("ListDirectory", b"/log", seq=41), 0.0))
    assert (r["seq"], r["req"], r["opcode"]) == (42, OP["ListDirectory"], OP["ACK"])


def test_list_directories_with_time(tree):
    srv, log, *_ = tree
    day = log / "2026-01-03"
    os.utime(day / "11_00_00.ulg", (1_700_000_000, 1_700_000_123))
    os.utime(log / "2026-01-02", (1_700_000_000, 1_700_000_456))
    r = parse(srv.handle(req("ListDirectoryWithTime", b"/log/2026-01-03"), 0.0))
    assert (r["opcode"], r["req"]) == (OP["ACK"], OP["ListDirectoryWithTime"])
    assert [e for e in r["data"].split(b"\0") if e] == [b"F11_00_00.ulg\t5\t1700000123", b"S", b"S"]
    r = parse(srv.handle(req("ListDirectoryWithTime", b"/log"), 0.0))
    assert b"D2026-01-02\t0\t1700000456" in r["data"].split(b"\0")   # directories: size 0 and their time (PX4)
    root = [e for e in parse(srv.handle(req("ListDirectoryWithTime", b"/"), 0.0))["data"].split(b"\0") if e]
    assert root[1] == b"Fparameters.params\t20\t0"              # a generated file has no time of its own: 0
    assert nak_code(srv.handle(req("ListDirectoryWithTime", b"/log", offset=9), 0.0)) == ERR["EOF"]


def test_read_a_file_in_pieces_and_in_bursts(tree):
    srv, log, blob, _ = tree
    r = parse(srv.handle(req("OpenFileRO", b"/log/2026-01-02/10_00_00.ulg"), 0.0))
    assert r["opcode"] == OP["ACK"] and struct.unpack("<I", r["data"])[0] == len(blob) and r["session"] == 0
    assert nak_code(srv.handle(req("OpenFileRO", b"/log/2026-01-03/11_00_00.ulg"), 0.0)) == \
        ERR["NoSessionsAvailable"]                      # one session, as PX4
    got, off = b"", 0
    while True:
        r = srv.handle(req("ReadFile", offset=off, size=MAX_DATA), 0.0)
        if nak_code(r) == ERR["EOF"]:
            break
        d = parse(r)["data"]
        got, off = got + d, off + len(d)
    assert got == blob
    assert nak_code(srv.handle(req("ReadFile", session=3, size=10), 0.0)) == ERR["InvalidSession"]
    # a burst from offset 100 streams the rest; the last packet says burst_complete
    assert srv.handle(req("BurstReadFile", seq=50, offset=100, size=MAX_DATA), 0.0) is None
    packets, t = [], 0.0
    while srv.busy():
        t += 0.01
        packets += [parse(p) for p in srv.tick(t)]
    assert [p["seq"] for p in packets] == list(range(51, 51 + len(packets)))
    assert b"".join(p["data"] for p in packets) == blob[100:]
    assert [p["burst"] for p in packets] == [0] * (len(packets) - 1) + [1]
    assert all(p["req"] == OP["BurstReadFile"] for p in packets)
    # a burst at the end of the file is NAK EOF (streamed, as PX4)
    srv.handle(req("BurstReadFile", offset=len(blob)), 1.0)
    [p] = srv.tick(1.1)
    assert nak_code(p) == ERR["EOF"] and not srv.busy()
    assert parse(srv.handle(req("TerminateSession"), 2.0))["opcode"] == OP["ACK"]
    assert nak_code(srv.handle(req("TerminateSession"), 2.0)) == ERR["InvalidSession"]
    # reset closes whatever is open
    srv.handle(req("OpenFileRO", b"/parameters.params"), 3.0)
    assert parse(srv.handle(req("ResetSessions"), 3.0))["opcode"] == OP["ACK"]
    assert parse(srv.handle(req("OpenFileRO", b"/parameters.params"), 3.0))["opcode"] == OP["ACK"]
    assert parse(srv.handle(req("ReadFile", size=50), 3.0))["data"] == b"MIS_TAKEOFF_ALT\t2.5\n"


def test_a_long_burst_is_cut_in_px4_chunks(tmp_path):
    (tmp_path / "log").mkdir()
    big = os.urandom(BURST_CHUNK * 2 + 1000)
    (tmp_path / "log" / "big.ulg").write_bytes(big)
    srv = FtpServer({"log": tmp_path / "log"})
    srv.handle(req("OpenFileRO", b"log/big.ulg"), 0.0)
    got, bursts, t = b"", 0, 0.0
    while len(got) < len(big):
        assert srv.handle(req("BurstReadFile", offset=len(got)), t) is None
        while srv.busy():
            t += 0.01
            for p in srv.tick(t):
                got += parse(p)["data"]
                bursts += parse(p)["burst"]
    assert got == big and bursts == 3        # 35000-byte bursts: the client asks again after each


def test_crc32_is_px4s(tree):
    srv, log, blob, _ = tree
    # PX4's crc32part: zlib's table CRC without the inversions; the value of "123456789" from 0 is 0x2DFD2D88
    assert px4_crc32(b"123456789") == 0x2DFD2D88
    assert px4_crc32(b"6789", px4_crc32(b"12345")) == px4_crc32(b"123456789")
    assert px4_crc32(blob) == (~zlib.crc32(blob, 0xFFFFFFFF)) & 0xFFFFFFFF
    r = parse(srv.handle(req("CalcFileCRC32", b"/log/2026-01-02/10_00_00.ulg"), 0.0))
    assert struct.unpack("<I", r["data"])[0] == px4_crc32(blob)
    assert nak_code(srv.handle(req("CalcFileCRC32", b"/log"), 0.0)) == ERR["FileNotFound"]


@pytest.mark.parametrize("opcode", ["CreateFile", "WriteFile", "RemoveFile", "CreateDirectory", "RemoveDirectory",
                                    "OpenFileWO", "TruncateFile", "Rename"])
def test_writing_is_refused(tree, opcode):
    srv, log, blob, _ = tree
    assert nak_code(srv.handle(req(opcode, b"/log/2026-01-02/10_00_00.ulg"), 0.0)) == ERR["FileProtected"]
    assert (log / "2026-01-02" / "10_00_00.ulg").read_bytes() == blob


def test_bad_requests_get_a_nak(tree):
    srv, *_ = tree
    assert nak_code(srv.handle(req("ListDirectory", b"/log", size=240), 0.0)) == ERR["InvalidDataSize"]
    assert nak_code(srv.handle(_HDR.pack(1, 0, 77, 0, 0, 0, 0, 0) + bytes(MAX_DATA), 0.0)) == ERR["UnknownCommand"]
    assert nak_code(srv.handle(req("ListDirectory", b"/parameters.params"), 0.0)) == ERR["FileNotFound"]
    assert nak_code(srv.handle(req("ListDirectory", b"/log", offset=99), 0.0)) == ERR["EOF"]
    assert nak_code(srv.handle(req("OpenFileRO", b"/log/2026-01-02"), 0.0)) == ERR["FileNotFound"]
    assert nak_code(srv.handle(req("OpenFileRO", b"\xff\xfe"), 0.0)) == ERR["FileNotFound"]
    # a short payload is padded, not fatal: OpenFileRO of "" (the root, a directory)
    assert nak_code(srv.handle(b"\x01\x02\x00\x04", 0.0)) == ERR["FileNotFound"]
    assert parse(srv.handle(req("None"), 0.0))["opcode"] == OP["ACK"]


@pytest.mark.parametrize("path, code", [
    (b"/log/../../secret.txt", "FileProtected"),
    (b"../secret.txt", "FileProtected"),
    (b"/log/2026-01-02/../../../secret.txt", "FileProtected"),
    (b"/log/escape", "FileProtected"),              # symlink to a file outside
    (b"/log/2026-01-03/up/secret.txt", "FileProtected"),
    (b"/etc/passwd", "FileNotFound"),               # an absolute host path names nothing here
    (b"//etc/passwd", "FileNotFound"),
    (b"/fs/microsd/../secret.txt", "FileProtected"),
    (b"/log/nope.ulg", "FileNotFound"),
])
def test_paths_out_of_the_root_get_a_nak(tree, path, code):
    srv, log, _blob, outside = tree
    for op in ("OpenFileRO", "ListDirectory", "CalcFileCRC32"):
        assert nak_code(srv.handle(req(op, path), 0.0)) == ERR[code], (op, path)
    srv.handle(req("ResetSessions"), 0.0)


def test_a_symlink_that_stays_inside_is_served(tree):
    srv, log, blob, _ = tree
    assert parse(srv.handle(req("CalcFileCRC32", b"/log/2026-01-03/inner"), 0.0))["opcode"] == OP["ACK"]


_PARTS = st.sampled_from(["..", ".", "", "log", "2026-01-02", "2026-01-03", "10_00_00.ulg", "escape", "up",
                          "inner", "secret.txt", "fs", "microsd", "parameters.params", "etc", "passwd", "\\..",
                          "..\\..", "%2e%2e", "\u2025", "log\0..", " "])


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(parts=st.lists(st.one_of(_PARTS, st.text(max_size=6)), max_size=8), lead=st.booleans(),
       junk=st.binary(max_size=8))
def test_fuzzed_paths_never_leave_the_root(tree, parts, lead, junk):
    """Whatever the path, the server either refuses it or names something inside the served tree; and what it
    reads is never the secret outside it."""
    srv, log, _blob, outside = tree
    raw = (("/" if lead else "") + "/".join(parts)).encode("utf-8", "surrogatepass") + junk
    root = os.path.realpath(log)
    try:
        node = srv.resolve(raw)
    except FtpError as err:
        assert err.code in (ERR["FileProtected"], ERR["FileNotFound"])
    else:
        if node.kind == "real":
            assert os.path.commonpath([root, os.path.realpath(node.path)]) == root
    for op in ("OpenFileRO", "CalcFileCRC32", "ListDirectory"):
        r = parse(srv.handle(req(op, raw[:MAX_DATA]), 0.0))
        assert r["opcode"] in (OP["ACK"], OP["NAK"])
        if op == "OpenFileRO" and r["opcode"] == OP["ACK"]:
            data = parse(srv.handle(req("ReadFile", size=MAX_DATA), 0.0))["data"]
            assert b"secret" not in data
        srv.handle(req("ResetSessions"), 0.0)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(payload=st.binary(max_size=260), opcode=st.sampled_from(sorted(OP.values()) + [16, 77, 255]))
def test_fuzzed_requests_get_an_answer_never_an_exception(tree, payload, opcode):
    srv, *_ = tree
    raw = payload[:3] + bytes([opcode]) + payload[4:]
    reply = srv.handle(raw, 0.0)
    if reply is not None:
        assert len(reply) == 12 + MAX_DATA and parse(reply)["opcode"] in (OP["ACK"], OP["NAK"])
    for t in (0.1, 0.2):
        for p in srv.tick(t):
            assert parse(p)["req"] == OP["BurstReadFile"]
    srv.handle(req("ResetSessions"), 0.3)


def test_an_unreadable_file_is_nak_fail_errno(tree, monkeypatch):
    """The file system refusing (here: open() raising EACCES, since the tests may run as root, who reads anything)
    is NAK FailErrno with the errno, as PX4 answers; the server goes on serving."""
    import errno

    import fahex_sitl.mavlink.ftp_server as ftp_server

    srv, *_ = tree

    def refuse(*_a, **_k):
        raise PermissionError(errno.EACCES, "Permission denied")

    monkeypatch.setattr(ftp_server, "open", refuse, raising=False)
    r = parse(srv.handle(req("OpenFileRO", b"/log/2026-01-02/10_00_00.ulg"), 0.0))
    assert r["opcode"] == OP["NAK"] and list(r["data"]) == [ERR["FailErrno"], errno.EACCES]
    monkeypatch.undo()
    assert parse(srv.handle(req("OpenFileRO", b"/log/2026-01-02/10_00_00.ulg"), 0.0))["opcode"] == OP["ACK"]
