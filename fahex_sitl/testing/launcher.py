"""Start ``fahex-sitl`` commands by forking a pre-loaded process: a vehicle starts in a tenth of a second.

A fresh ``fahex-sitl run`` process spends about 1.7 s of CPU before it flies: Python's, numpy's, numba's and
pymavlink's imports, numba's first dispatch (its registries, and SciPy's BLAS for its check) and loading the flight
code from numba's cache. A test suite that starts a vehicle per test pays that every time. The :class:`Launcher`
pays it once: it is one helper process that imports the ``run`` stack, loads the flight code, and then forks a child
for each command it is asked to start. The child runs the ``fahex-sitl`` program (its console-script entry point,
as the installed script runs it: :func:`program`) with the command line, in the caller's working directory and
environment, with the caller's standard streams, exactly as ``fahex-sitl ARGS`` would; only the start-up work is
already done. Its exit status, signals and streams are those of a process of the caller's
(:class:`LaunchedProcess` has ``subprocess.Popen``'s ``pid``, ``poll``, ``wait``, ``send_signal``, ``terminate``,
``kill``, ``returncode``, ``stdout`` and ``stderr``).

:class:`~fahex_sitl.testing.Sitl` starts its vehicles this way (``FAHEX_SITL_FORK=0`` in the environment, or
``Sitl(fork=False)``, starts a fresh ``fahex-sitl run`` process instead). A caller whose environment differs from
the launcher's in anything read at import (``NUMBA_*``, ``PYTHON*``, ``MAVLINK*``, ``FAHEX_*``) gets a fresh
process, since a forked child would carry the launcher's settings. When the caller exits, the launcher sees its
socket close, stops its children (SIGTERM, then SIGKILL after 5 s) and exits.

Protocol (one ``AF_UNIX``/``SOCK_SEQPACKET`` socket pair): the caller sends ``{"argv", "cwd", "env", "sigint"}`` as
JSON with three file descriptors (the child's stdin, stdout and stderr) attached; the launcher answers
``{"pid": N}`` (or ``{"error": text}``), and later ``{"exit": N, "status": S}`` (``os.waitpid``'s status) when that
child ends.
"""

from __future__ import annotations

import atexit
import functools
import importlib.metadata
import io
import json
import os
import runpy
import select
import signal
import socket
import subprocess
import sys
import threading
import time
import traceback
from typing import IO, Callable, Sequence

__all__ = ["Launcher", "LaunchedProcess", "default_launcher", "fork_enabled", "launcher_for"]

_MAX_MESSAGE = 1 << 20
#: environment variables read when modules are imported: a child forked from a launcher started with other values
#: would not see the caller's
_IMPORT_TIME_PREFIXES = ("NUMBA_", "PYTHON", "MAVLINK", "FAHEX_", "MPLBACKEND", "OMP_", "OPENBLAS_", "MKL_")


def fork_enabled() -> bool:
    """Whether :class:`~fahex_sitl.testing.Sitl` forks its vehicles from a launcher (``FAHEX_SITL_FORK``; default
    on Linux, where the launcher reaps its children by pidfd)."""
    return sys.platform.startswith("linux") and os.environ.get("FAHEX_SITL_FORK", "1") not in ("0", "false", "no")


def _import_time_env(env: dict[str, str]) -> dict[str, str]:
    return {k: v for k, v in env.items() if k.startswith(_IMPORT_TIME_PREFIXES)}


# ---- the caller's side ----------------------------------------------------------------------------------------------
class LaunchedProcess:
    """A command started by a :class:`Launcher`: the parts of ``subprocess.Popen`` a caller uses."""

    def __init__(self, launcher: "Launcher", pid: int, argv: list[str], stdout: IO | None, stderr: IO | None):
        self._launcher = launcher
        self.pid = pid
        self.args = argv
        self.stdout = stdout
        self.stderr = stderr
        self.returncode: int | None = None
        self._done = threading.Event()

    def _ended(self, status: int | None) -> None:
        # None: the launcher itself is gone, so the exit status is lost (the child was stopped with it)
        self.returncode = os.waitstatus_to_exitcode(status) if status is not None else -signal.SIGKILL
        self._done.set()

    def poll(self) -> int | None:
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if not self._done.wait(timeout):
            raise subprocess.TimeoutExpired(self.args, timeout)
        assert self.returncode is not None
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.returncode is None:     # never signal a pid that may already belong to another process
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:
                pass

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    def __repr__(self) -> str:
        return f"LaunchedProcess(pid={self.pid}, returncode={self.returncode})"


class Launcher:
    """One pre-loaded helper process that starts ``fahex-sitl`` command lines as its forked children."""

    def __init__(self, ready_timeout: float = 300.0):
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.env = dict(os.environ)
        self._proc = subprocess.Popen([sys.executable, "-m", "fahex_sitl.testing.launcher", str(theirs.fileno())],
                                      pass_fds=[theirs.fileno()], stdin=subprocess.DEVNULL,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        theirs.close()
        self._sock = ours
        self._lock = threading.Lock()            # one start at a time: the answers come back in order
        self._children: dict[int, LaunchedProcess] = {}
        self._early_exits: dict[int, int] = {}
        self._answers: list[dict] = []
        self._answered = threading.Condition()
        self._closed = False
        self._sock.settimeout(ready_timeout)     # the first start on a machine compiles the flight code
        ready = self._recv()
        self._sock.settimeout(None)
        if ready is None or "ready" not in ready:
            err = self._proc.stderr.read().decode(errors="replace") if self._proc.stderr else ""
            self._proc.kill()
            raise RuntimeError(f"the fahex-sitl launcher did not start:\n{err}")
        self.warm_up_error: str | None = ready.get("warm_up_error")
        threading.Thread(target=self._drain_stderr, name="fahex-launcher-stderr", daemon=True).start()
        threading.Thread(target=self._read, name="fahex-launcher", daemon=True).start()

    def _recv(self) -> dict | None:
        try:
            data = self._sock.recv(_MAX_MESSAGE)
        except OSError:
            return None
        return json.loads(data) if data else None

    def _drain_stderr(self) -> None:
        assert self._proc.stderr is not None
        for _ in iter(self._proc.stderr.readline, b""):
            pass

    def _read(self) -> None:
        while (msg := self._recv()) is not None:
            if "exit" in msg:
                with self._answered:
                    child = self._children.pop(msg["exit"], None)
                    if child is None:       # ended before its start was answered to the caller
                        self._early_exits[msg["exit"]] = msg["status"]
                if child is not None:
                    child._ended(msg["status"])
            else:
                with self._answered:
                    self._answers.append(msg)
                    self._answered.notify_all()
        with self._answered:
            self._closed = True
            children, self._children = list(self._children.values()), {}
            self._answered.notify_all()
        for child in children:
            child._ended(None)

    def compatible(self, env: dict[str, str]) -> bool:
        """Whether a child forked now would see what a fresh process with ``env`` would see at import."""
        return not self._closed and _import_time_env(env) == _import_time_env(self.env)

    def popen(self, argv: Sequence[str], *, cwd: str | os.PathLike | None = None, env: dict[str, str] | None = None,
              stdin: int | IO | None = None, stdout: int | IO | None = None,
              stderr: int | IO | None = None) -> LaunchedProcess:
        """Start ``fahex-sitl argv[1:]`` (``argv[0]`` is its name) as a child; streams as ``subprocess.Popen``'s:
        None (the caller's), ``subprocess.DEVNULL``, ``subprocess.PIPE``, ``subprocess.STDOUT`` (stderr only), a
        file descriptor or a file."""
        fds, keep, pipes = [], [], {}
        for name, spec, default in (("stdin", stdin, 0), ("stdout", stdout, 1), ("stderr", stderr, 2)):
            if spec is subprocess.STDOUT and name == "stderr":
                fds.append(fds[1])
            elif spec is None:
                fds.append(default)
            elif spec == subprocess.DEVNULL:
                fd = os.open(os.devnull, os.O_RDWR)
                keep.append(fd)
                fds.append(fd)
            elif spec == subprocess.PIPE:
                r, w = os.pipe()
                ours, theirs = (w, r) if name == "stdin" else (r, w)
                pipes[name] = os.fdopen(ours, "wb" if name == "stdin" else "rb")
                keep.append(theirs)
                fds.append(theirs)
            else:
                fds.append(spec if isinstance(spec, int) else spec.fileno())
        request = {"argv": list(map(str, argv)), "cwd": os.fspath(cwd) if cwd is not None else os.getcwd(),
                   "env": dict(os.environ if env is None else env),
                   "sigint_ignored": signal.getsignal(signal.SIGINT) is signal.SIG_IGN}
        try:
            with self._lock:
                try:
                    socket.send_fds(self._sock, [json.dumps(request).encode()], fds)
                except OSError as exc:
                    raise RuntimeError(f"the fahex-sitl launcher has exited ({exc})") from None
                with self._answered:
                    while not self._answers and not self._closed:
                        self._answered.wait()
                    if not self._answers:
                        raise RuntimeError("the fahex-sitl launcher has exited")
                    answer = self._answers.pop(0)
                    if "error" in answer:
                        raise RuntimeError(f"the fahex-sitl launcher could not start {argv!r}: {answer['error']}")
                    child = LaunchedProcess(self, answer["pid"], list(argv), pipes.get("stdout"),
                                            pipes.get("stderr"))
                    early = self._early_exits.pop(child.pid, None)
                    if early is None:
                        self._children[child.pid] = child
            if early is not None:
                child._ended(early)
            return child
        finally:
            for fd in keep:
                os.close(fd)

    def run(self, argv: Sequence[str], *, cwd: str | os.PathLike | None = None, env: dict[str, str] | None = None,
            timeout: float | None = None) -> subprocess.CompletedProcess:
        """As ``subprocess.run(argv, capture_output=True, text=True, timeout=...)``."""
        child = self.popen(argv, cwd=cwd, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE)
        out: dict[str, bytes] = {}

        def drain(name: str, f: IO) -> None:
            out[name] = f.read()
            f.close()

        readers = [threading.Thread(target=drain, args=(n, f), daemon=True)
                   for n, f in (("stdout", child.stdout), ("stderr", child.stderr))]
        for t in readers:
            t.start()
        try:
            child.wait(timeout)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
            raise
        for t in readers:
            t.join()
        return subprocess.CompletedProcess(list(argv), child.returncode, out["stdout"].decode(errors="replace"),
                                           out["stderr"].decode(errors="replace"))

    def close(self) -> None:
        """Stop the launcher (and with it any child still running)."""
        try:
            self._sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        try:
            self._proc.wait(15)
        except subprocess.TimeoutExpired:
            self._proc.kill()


_DEFAULT: Launcher | None = None
_DEFAULT_LOCK = threading.Lock()


def default_launcher() -> Launcher:
    """This process's launcher, started on first use (stopped when this process exits)."""
    global _DEFAULT
    with _DEFAULT_LOCK:
        if _DEFAULT is None or _DEFAULT._closed:
            _DEFAULT = Launcher()
            atexit.register(_DEFAULT.close)
        return _DEFAULT


def launcher_for(env: dict[str, str] | None = None) -> Launcher | None:
    """This process's launcher if a child forked from it would be what a fresh ``fahex-sitl`` process with ``env``
    (default: this process's environment) would be; None where a fresh process is needed."""
    if not fork_enabled():
        return None
    launcher = default_launcher()
    return launcher if launcher.compatible(dict(os.environ if env is None else env)) else None


# ---- the launcher's side ----------------------------------------------------------------------------------------------
def _warm_up() -> None:
    """Import what ``fahex-sitl run`` imports and load its flight code (compiling it on an empty numba cache)."""
    import tempfile
    from pathlib import Path

    from pymavlink import mavutil  # noqa: F401

    from ..sitl.process import daemon  # noqa: F401

    program()
    from ..sitl.process.stack import build_stack

    with tempfile.TemporaryDirectory(prefix="fahex_launcher_") as tmp:
        for payload in (False, True):       # the flight logger, and the payload's kernels
            build_stack(payload=payload, warm_up=True, log_dir=Path(tmp))


def _child(request: dict, fds: list[int], sock: socket.socket) -> None:
    """In the forked child: become ``fahex-sitl ARGS`` in the caller's directory, environment and streams."""
    code = 1
    try:
        sock.close()
        for target, fd in enumerate(fds):
            os.dup2(fd, target)
        for fd in set(fds):
            if fd > 2:
                os.close(fd)
        signal.signal(signal.SIGINT, signal.SIG_IGN if request["sigint_ignored"] else signal.default_int_handler)
        for sig in (signal.SIGTERM, signal.SIGCHLD, signal.SIGPIPE):
            signal.signal(sig, signal.SIG_DFL)
        os.chdir(request["cwd"])
        os.environ.clear()
        os.environ.update(request["env"])
        unbuffered = bool(os.environ.get("PYTHONUNBUFFERED"))
        sys.stdin = io.TextIOWrapper(io.FileIO(0, "r", closefd=False))
        sys.stdout = io.TextIOWrapper(io.FileIO(1, "w", closefd=False), line_buffering=os.isatty(1),
                                      write_through=unbuffered)
        sys.stderr = io.TextIOWrapper(io.FileIO(2, "w", closefd=False), errors="backslashreplace",
                                      line_buffering=True)
        sys.argv = list(request["argv"])
        code = _exit_code(program(), sys.argv[1:])
    except BaseException:       # noqa: BLE001 - the child must never return into the launcher's loop
        traceback.print_exc()
        code = 1
    finally:
        try:
            atexit._run_exitfuncs()
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


@functools.cache
def program() -> Callable[[list[str]], object]:
    """The ``fahex-sitl`` program's ``main(argv)``: the console-script entry point of the installed distribution
    (what the ``fahex-sitl`` script runs), or, from a source tree that was never installed, what
    ``python -m fahex_sitl.cli`` runs. A launcher starts the program as a process starter does, by its name."""
    found = importlib.metadata.entry_points(group="console_scripts", name="fahex-sitl")
    for ep in found:
        return ep.load()

    def as_module(args: list[str]) -> object:
        sys.argv[1:] = args
        runpy.run_module("fahex_sitl.cli", run_name="__main__", alter_sys=True)
        return 0

    return as_module


def _exit_code(main, args: list[str]) -> int:
    """What the interpreter would exit with after ``sys.exit(main(args))``."""
    try:
        result = main(args)
    except SystemExit as exc:
        result = exc.code
    except KeyboardInterrupt:
        traceback.print_exc()
        return 128 + signal.SIGINT
    if result is None:
        return 0
    if isinstance(result, int):
        return result & 0xFF
    print(result, file=sys.stderr)
    return 1


class _Children:
    """The launcher's children, each reaped when it ends: by its pidfd where the kernel has them (Linux >= 5.3),
    else by polling every 50 ms."""

    def __init__(self) -> None:
        self.by_fd: dict[int, int] = {}     # pidfd -> pid
        self.polled: set[int] = set()

    def add(self, pid: int) -> None:
        try:
            self.by_fd[os.pidfd_open(pid)] = pid
        except (AttributeError, OSError):
            self.polled.add(pid)

    def wait_fds(self) -> tuple[list[int], float | None]:
        return list(self.by_fd), (0.05 if self.polled else None)

    def ended(self, readable: list[int]) -> list[tuple[int, int]]:
        out = []
        for fd in readable:
            if fd in self.by_fd:
                pid = self.by_fd.pop(fd)
                os.close(fd)
                out.append((pid, os.waitpid(pid, 0)[1]))
        for pid in list(self.polled):
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                self.polled.discard(pid)
                out.append((pid, status))
        return out

    def pids(self) -> list[int]:
        return [*self.by_fd.values(), *self.polled]


def _serve(sock: socket.socket) -> None:
    children = _Children()
    while True:
        fds, timeout = children.wait_fds()
        readable, _, _ = select.select([sock, *fds], [], [], timeout)
        for pid, status in children.ended(readable):
            sock.send(json.dumps({"exit": pid, "status": status}).encode())
        if sock not in readable:
            continue
        try:
            data, fds, _, _ = socket.recv_fds(sock, _MAX_MESSAGE, 3)
        except OSError:
            data, fds = b"", []
        if not data:                        # the caller has gone
            _stop_children(children.pids())
            return
        try:
            request = json.loads(data)
            sys.stdout.flush()
            sys.stderr.flush()
            pid = os.fork()
        except Exception as exc:     # noqa: BLE001 - told to the caller
            for fd in fds:
                os.close(fd)
            sock.send(json.dumps({"error": repr(exc)}).encode())
            continue
        if pid == 0:
            _child(request, fds, sock)
        for fd in fds:
            os.close(fd)
        children.add(pid)
        sock.send(json.dumps({"pid": pid}).encode())


def _stop_children(pids: list[int]) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
    deadline = time.monotonic() + 5.0
    while pids and time.monotonic() < deadline:
        pids = [p for p in pids if os.waitpid(p, os.WNOHANG) == (0, 0)]
        time.sleep(0.05)
    for pid in pids:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)


def _launcher_main(fd: int) -> None:
    sock = socket.socket(fileno=fd)
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # a terminal's Ctrl-C stops the caller; the launcher follows it
    error = None
    try:
        _warm_up()
    except Exception:   # noqa: BLE001 - the children then load the flight code themselves, as fresh processes do
        error = traceback.format_exc()
        print(error, file=sys.stderr)
    sock.send(json.dumps({"ready": True, "warm_up_error": error}).encode())
    _serve(sock)


if __name__ == "__main__":
    _launcher_main(int(sys.argv[1]))
