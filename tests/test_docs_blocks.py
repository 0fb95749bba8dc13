"""Every shell and Python block of the README and of docs/ runs as written.

How a document is run (one test per document, its blocks in order, in one working directory, as a reader would):

- ```` ```bash ````/```` ```sh ```` blocks run with ``bash -e``; ```` ```python ```` blocks run with the test's
  interpreter. The working directory holds links to the repository's ``missions/``, ``tools/`` and ``fahex_sitl/``,
  so the paths the documents use (``missions/square.waypoints``, ``fahex_sitl/data/campaigns/...``) resolve; ``PATH``
  starts with this interpreter's ``bin`` (``fahex-sitl``, ``python``, ``dask``, ``mavproxy.py``).
- A block whose first line is ``# NAME.ext`` (the campaign file, a user's test file) is a file: it is written into the
  working directory for the blocks after it.
- ```` ```text ```` and ```` ```console ```` blocks are output samples and interactive sessions: not run. Every
  fenced block must say which it is (an untagged fence is a failure).
- Every block runs in a private network namespace (``unshare -rn``, loopback up): the documents use PX4's ports
  (14550, 14540, 18570, 14580) and Dask's 8786 exactly as a user would, and none of it can meet a SITL, a ground
  station or a scheduler of the machine's. Without ``unshare`` the test is skipped, saying so.
- Background jobs (``… &``) are killed (SIGTERM, then SIGKILL) when the block's shell has exited.
- A block with ``fahex-sitl run`` in the foreground runs until the vehicle prints ``fahex-sitl: ready``, then gets
  SIGINT (a user's Ctrl-C) 2 s later: it must exit 0, stopped cleanly. A block listed in :data:`LONG` (the shipped
  11,000-flight campaign, about 4 min on 2 cores) gets SIGINT after its bound and must exit with the status the
  documents give for Ctrl-C (130).
- A Python block that talks to the PX4 API port (14540) or GCS port (14550) is run while a ``fahex-sitl run
  --speedup 10`` flies in the background, as its text says.
- Install lines (``pip install``) are not run here: the quick start's are what ``.ci/run`` runs before this suite
  (checked: its command is the README's, verbatim), the wheel's are what ``tests/test_wheel.py`` runs. Every
  ``pip install`` line must be one of :data:`INSTALL_LINES`, which says what of it runs here.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from sitl_helpers import ROOT, warm_numba_cache

pytestmark = pytest.mark.slow

DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```([^\n`]*)\n(.*?)^```[ \t]*$", re.S | re.M)
RUN = {"bash": "bash", "sh": "bash", "python": "python"}
NOT_RUN = {"text", "console", "yaml", "toml", "json"}     # yaml & co. only as files (``# NAME.ext`` first line)

#: Blocks (by a line they contain) that run longer than a test should: SIGINT after the bound, and the status the
#: documents give for Ctrl-C.
LONG = {"fahex-sitl campaign fahex_sitl/data/campaigns/mu_paper_box.yaml":
        dict(after_s=10.0, status=130, why="11,000 flights, about 4 min on 2 cores; Ctrl-C keeps what is done")}

#: Lines with installs: who runs them, and what of the line runs here (None: nothing).
INSTALL_LINES = {
    "pip install -e . && fahex-sitl run": (".ci/run installs the package before the suite", "fahex-sitl run"),
    'pip install -e ".[test]" && python -m pytest -q --durations=15': (".ci/run runs this line, verbatim", None),
    "pip install build && python -m build": ("tests/test_wheel.py builds the sdist and the wheel", None),
    "pip install dist/fahex_sitl-*.whl": ("tests/test_wheel.py installs the wheel into a fresh venv and flies", None),
}


@dataclass
class Block:
    doc: str
    line: int
    lang: str
    text: str

    @property
    def where(self) -> str:
        return f"{self.doc}:{self.line}"


def blocks(path: Path) -> list[Block]:
    text = path.read_text(encoding="utf-8")
    out = []
    for m in FENCE.finditer(text):
        out.append(Block(path.name, text.count("\n", 0, m.start()) + 1, m.group(1).strip(), m.group(2)))
    return out


def file_name(b: Block) -> str | None:
    """``NAME.ext`` if the block is a file (its first line is ``# NAME.ext`` or ``# NAME.ext: ...``)."""
    m = re.match(r"#\s*([\w.-]+\.(?:yaml|yml|py|json|waypoints|plan))\b", b.text)
    return m.group(1) if m else None


def have_unshare() -> str | None:
    """None if ``unshare -rn`` works here, else why not."""
    if shutil.which("unshare") is None:
        return "unshare (util-linux) is not installed"
    r = subprocess.run(["unshare", "-rn", "sh", "-c", "ip link set lo up"], capture_output=True, text=True)
    return None if r.returncode == 0 else f"unshare -rn fails here: {r.stderr.strip()}"


def workdir(tmp: Path) -> Path:
    for name in ("missions", "tools", "fahex_sitl"):
        (tmp / name).symlink_to(ROOT / name)
    return tmp


def environment() -> dict:
    env = {k: v for k, v in os.environ.items()      # a user's shell: nothing this test process set for itself
           if not k.startswith(("PYTEST_", "PYTHONPATH", "COV_", "FAHEX_SITL_FORK", "MAVLINK"))}
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def in_namespace(cmd: list[str]) -> list[str]:
    """``cmd`` in a private network namespace with its loopback up."""
    return ["unshare", "-rn", "sh", "-c", 'ip link set lo up && exec "$@"', "sh", *cmd]


def run_script(cmd: list[str], cwd: Path, *, timeout: float, ready: str | None = None, after_s: float | None = None
               ) -> tuple[int, str]:
    """Run ``cmd`` in its own process group; SIGINT it ``after_s`` seconds after ``ready`` appears in its output (or
    after ``after_s`` seconds if ``ready`` is None and ``after_s`` is given). Returns (status, output); the group is
    killed afterwards (background jobs included)."""
    p = subprocess.Popen(cmd, cwd=cwd, env=environment(), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, start_new_session=True)
    os.set_blocking(p.stdout.fileno(), False)
    out = b""
    t0 = time.monotonic()
    seen_at = t0 if ready is None else None
    interrupted = False
    try:
        while p.poll() is None:
            chunk = p.stdout.read() or b""
            out += chunk
            if ready is not None and seen_at is None and ready.encode() in out:
                seen_at = time.monotonic()
            if after_s is not None and seen_at is not None and not interrupted and time.monotonic() - seen_at > after_s:
                os.killpg(p.pid, signal.SIGINT)
                interrupted = True
            if time.monotonic() - t0 > timeout:
                raise AssertionError(f"timed out after {timeout:.0f} s; output:\n{out.decode(errors='replace')[-4000:]}")
            time.sleep(0.05)
        out += p.stdout.read() or b""
        return p.returncode, out.decode(errors="replace")
    finally:
        for sig in (signal.SIGTERM, signal.SIGKILL):
            try:
                os.killpg(p.pid, sig)
            except ProcessLookupError:
                break
            time.sleep(0.5)
        p.wait(10)


def foreground_run(text: str) -> bool:
    """A ``fahex-sitl run`` that the block waits for (not sent to the background with ``&``)."""
    for line in text.splitlines():
        code = line.split("#", 1)[0].strip()
        if re.search(r"(^|&&\s*)fahex-sitl run\b", code) and not code.endswith("&"):
            return True
    return False


def without_installs(b: Block) -> str:
    """The block with each install line replaced by what of it runs here (:data:`INSTALL_LINES`)."""
    lines = []
    for line in b.text.splitlines():
        code = line.split("#", 1)[0].strip()
        if "pip install" in code:
            assert code in INSTALL_LINES, f"{b.where}: an install line no test runs: {code!r}"
            rest = INSTALL_LINES[code][1]
            if rest is None:
                continue
            line = rest
        lines.append(line)
    return "\n".join(lines) + "\n"


def run_block(b: Block, cwd: Path) -> str:
    """Run one block; returns its output (AssertionError with the output if it fails)."""
    text = without_installs(b)
    if not text.strip():
        return ""
    long = next((v for k, v in LONG.items() if k in text), None)
    script = cwd / f"block_{b.doc}_{b.line}.{'py' if b.lang == 'python' else 'sh'}"
    if b.lang == "python":
        script.write_text(text)
        cmd = [sys.executable, script.name]
        if re.search(r"0\.0\.0\.0:145[45]0", text):      # a client of the PX4 ports: a vehicle flies beside it
            wrapper = cwd / f"{script.stem}_with_sitl.sh"
            wrapper.write_text(f"fahex-sitl run --speedup 10 --quiet &\n{sys.executable} {script.name}\n")
            cmd = ["bash", "-e", wrapper.name]
    else:
        script.write_text(text)
        cmd = ["bash", "-e", script.name]
    if long is not None:
        status, out = run_script(in_namespace(cmd), cwd, timeout=long["after_s"] + 120, after_s=long["after_s"])
        assert status == long["status"], f"{b.where} ({long['why']}): exit {status}, expected {long['status']}:\n{out}"
        return out
    if foreground_run(text):
        status, out = run_script(in_namespace(cmd), cwd, timeout=600, ready="fahex-sitl: ready", after_s=2.0)
        assert status == 0 and "stopped (SIGINT)" in out, f"{b.where}: exit {status} after Ctrl-C:\n{out[-4000:]}"
        return out
    status, out = run_script(in_namespace(cmd), cwd, timeout=600)
    assert status == 0, f"{b.where}: exit {status}:\n{out[-4000:]}"
    return out


@pytest.fixture(scope="module", autouse=True)
def _warm():
    warm_numba_cache()


def test_every_fence_says_what_it_is():
    for doc in DOCS:
        for b in blocks(doc):
            assert b.lang in RUN or b.lang in NOT_RUN, f"{b.where}: fence language {b.lang!r}: say bash, python, " \
                                                       f"or text/console for output that is not run"
            if b.lang in NOT_RUN - {"text", "console"}:
                assert file_name(b), f"{b.where}: a {b.lang} block is run only as a file: start it with '# NAME.{b.lang}'"


def test_quick_start_test_command_is_what_ci_runs():
    """The README's suite command is .ci/run's, verbatim; the editable install it makes points at this clone."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").strip().splitlines()[-1]
    assert ci == 'pip install -e ".[test]" && python -m pytest -q --durations=15'
    assert f"\n{ci}  #" in readme
    import fahex_sitl

    assert Path(fahex_sitl.__file__).resolve().parent == ROOT / "fahex_sitl"


@pytest.mark.parametrize("doc", [d.name for d in DOCS if any(b.lang in RUN for b in blocks(d))])
def test_document_blocks_run_as_written(doc, tmp_path):
    why = have_unshare()
    if why is not None:
        pytest.skip(f"the blocks use PX4's fixed ports; they run only in a private network namespace: {why}")
    path = next(d for d in DOCS if d.name == doc)
    cwd = workdir(tmp_path)
    ran = 0
    for b in blocks(path):
        name = file_name(b)
        if name is not None:
            (cwd / name).write_text(b.text)
            if b.lang not in RUN or name.startswith("test_"):
                continue                          # a file a later block uses (a campaign, a user's test file)
        if b.lang in RUN:
            run_block(b, cwd)
            ran += 1
    assert ran > 0


def _anchors(path: Path) -> set[str]:
    """GitHub's heading anchors of a markdown file."""
    out = set()
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.startswith("#"):
            title = line.lstrip("#").strip().lower()
            out.add(re.sub(r"\s", "-", re.sub(r"[^\w\s-]", "", title)))
    return out


def test_links_and_images_resolve():
    """Every relative link and image of the README and docs/ names a file that exists (and a heading that exists)."""
    bad = []
    for doc in DOCS:
        text = FENCE.sub("", doc.read_text(encoding="utf-8"))
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if re.match(r"[a-z]+://", target):
                continue
            file, _, anchor = target.partition("#")
            dest = (doc.parent / file) if file else doc
            if not dest.exists():
                bad.append(f"{doc.name}: {target}: no {dest.relative_to(ROOT)}")
            elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
                bad.append(f"{doc.name}: {target}: no heading #{anchor} in {dest.name}")
    assert bad == []


#: Wording that tells how the code got here instead of what it does (history belongs in commit messages).
HISTORY = re.compile(r"\b(earlier|last|previous|two) sessions?\b|\bruns? [A-D] and [A-D]\b|\bprevious code\b|"
                     r"found and fixed|half an hour (earlier|ago)|\bsessions? ago\b|#\s*issue \d+|\bissue \d+:|"
                     r"\bthe old code\b|\bnow fixed\b|\bpreviously\b|\bthe earlier design\b|\bwe shipped before\b",
                     re.I)


def test_readme_is_short_and_nothing_shipped_tells_history():
    assert len((ROOT / "README.md").read_text(encoding="utf-8").splitlines()) <= 250
    files = [*DOCS, *(ROOT / "fahex_sitl").rglob("*.py"), *(ROOT / "fahex_sitl" / "data").rglob("*.yaml"),
             *(ROOT / "missions").iterdir(), *(ROOT / "tools").glob("*.py"), *(ROOT / "tests").glob("*.py"),
             ROOT / "pyproject.toml"]
    bad = []
    for f in files:
        for n, line in enumerate(f.read_text(encoding="utf-8").splitlines(), 1):
            if HISTORY.search(line) and f.name != "test_docs_blocks.py":
                bad.append(f"{f.relative_to(ROOT)}:{n}: {line.strip()}")
    assert bad == []
