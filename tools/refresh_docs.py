#!/usr/bin/env python3
"""Regenerate every figure of README.md and docs/*.md from the commands' ``--json`` output.

The text stays hand-written; the figures in it are marked, and only what is between the marks is rewritten:

    <!--v SOURCE/PATH FORMAT-->0.6751<!--/v-->       a value: PATH into the JSON of SOURCE, printed with FORMAT
    <!--stamp GROUP-->measured ... on ...<!--/stamp-->  when and where the figures of GROUP were produced

SOURCE is one of :data:`SOURCES` (``design`` is ``fahex-sitl design --json``, ``bench`` is ``fahex-sitl bench
--json``, ...); PATH is a ``/``-separated path of keys and list indices (``loops/thrust/gamma``); FORMAT is a Python
format spec (``.4f``, ``,d``, ``.1%``), optionally after a scale (``1e3*+.0f``: the value times 1000). A stamp of a
group is rewritten whenever its source is run (the group ``figures`` stands for all the sources that are not
measurements of speed). ``tests/test_docs_numbers.py`` checks the marked values against a fresh run.

Usage (from the repository root; every source the documents use is run unless told otherwise):

    python tools/refresh_docs.py                          # run everything (design, analyze, ..., bench): ~20 min
    python tools/refresh_docs.py --only design,analyze    # just these sources
    python tools/refresh_docs.py --skip bench,bench_campaign,bench_design,soak,campaign_mu
    python tools/refresh_docs.py --figures                # the commands also write their figures to docs/img
    python tools/refresh_docs.py --reuse                  # rewrite from the JSON saved by an earlier run
    python tools/refresh_docs.py --list                   # the sources, their commands and where they are used

The JSON of each run is kept in ``out/docs_json/SOURCE.json`` (``--json-dir``).
"""

from __future__ import annotations

import argparse
import ast
import datetime
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
IMG = ROOT / "docs" / "img"

VALUE = re.compile(r"<!--v (?P<key>\S+?)(?: (?P<fmt>\S+?))?-->(?P<text>.*?)<!--/v-->", re.S)
STAMP = re.compile(r"<!--stamp (?P<group>\S+?)-->(?P<text>.*?)<!--/stamp-->", re.S)
#: A key path that is a measurement of speed even inside a deterministic source (a campaign's wall time).
MEASURED_PATH = re.compile(r"(^|/)(seconds|flight_seconds|flights_per_second|wall_seconds)$")


@dataclass(frozen=True)
class Source:
    """One ``fahex-sitl`` command whose JSON the documents quote.

    ``argv(tmp, img)`` gives its arguments (``img``: where to write figures, or None for none); ``measured``: its
    figures are speed measurements (stamped, never compared with a fresh run); ``env``: extra environment
    (``{tmp}`` is replaced by the run's temporary directory); ``collect``: figures it writes under ``tmp`` that go to
    docs/img."""

    argv: object
    measured: bool = False
    env: dict = field(default_factory=dict)
    collect: tuple[str, ...] = ()


def _figs(img, args_with: list[str], args_without: list[str] | None = None) -> list[str]:
    return args_with if img is not None else (args_without if args_without is not None else ["--no-plots"])


MU_CAMPAIGN = "fahex_sitl/data/campaigns/mu_paper_box.yaml"

SOURCES: dict[str, Source] = {
    "design": Source(lambda tmp, img: ["design", "--json", "--output", str(tmp / "controllers"),
                                       *_figs(img, ["--out", str(img)])]),
    "analyze": Source(lambda tmp, img: ["analyze", "--json", *_figs(img, ["--out", str(img)])]),
    "attainable": Source(lambda tmp, img: ["attainable", "--json", *_figs(img, ["--out", str(img)])]),
    "openloop": Source(lambda tmp, img: ["openloop", "--json", *_figs(img, ["--out", str(img)])]),
    "scenario_5_1": Source(lambda tmp, img: ["scenario", "missions/paper_5_1_hover_payload.yaml", "--json",
                                             *_figs(img, ["--plots", "--out", str(img)], [])]),
    "scenario_5_2": Source(lambda tmp, img: ["scenario", "missions/paper_5_2_waypoints.yaml", "--json",
                                             *_figs(img, ["--plots", "--out", str(img)], [])]),
    "scenario_rotor": Source(lambda tmp, img: ["scenario", "missions/rotor_failure_hover.yaml", "--json",
                                               *_figs(img, ["--plots", "--out", str(img)], [])]),
    "montecarlo": Source(lambda tmp, img: ["montecarlo", "missions/paper_5_2_waypoints.yaml", "--draws", "200",
                                           "--seed", "0", "--json", *_figs(img, ["--out", str(img)])]),
    "campaign_mu": Source(lambda tmp, img: ["campaign", MU_CAMPAIGN, "--json", "--out", str(tmp / "mu"),
                                            *_figs(img, [])], collect=("mu/campaign_*.png",)),
    "bench": Source(lambda tmp, img: ["bench", "--json"], measured=True),
    "bench_design": Source(lambda tmp, img: ["bench", "--json", "--design", "--no-sitl", "--quick"], measured=True),
    "bench_campaign": Source(lambda tmp, img: ["bench", "--json", "--campaign"], measured=True),
    "soak": Source(lambda tmp, img: ["bench", "--json", "--soak", "1"], measured=True),
    # the first flight on an empty numba cache: its wall time is the compile
    "compile": Source(lambda tmp, img: ["scenario", "fahex_sitl/data/campaigns/hover_pulse.yaml", "--json"],
                      measured=True, env={"NUMBA_CACHE_DIR": "{tmp}/numba"}),
    # not a command: the input counts of the fuzz tests, read from tests/test_fuzz.py
    "fuzz": Source(None),
}


def fuzz_counts(path: Path = ROOT / "tests" / "test_fuzz.py") -> dict:
    """``N_MAVLINK``, ``N_MISSION_FILES``, ``N_YAML`` and the hypothesis examples (``max_examples``) of the fuzz
    tests, and their total."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name) \
                and node.targets[0].id.startswith("N_") and isinstance(node.value, ast.Constant):
            out[node.targets[0].id] = int(node.value.value)
    examples = [int(k.value.value) for k in ast.walk(tree) if isinstance(k, ast.keyword) and k.arg == "max_examples"
                and isinstance(k.value, ast.Constant)]
    out["hypothesis_examples"] = sum(examples)
    out["total"] = sum(v for k, v in out.items() if k.startswith("N_")) + out["hypothesis_examples"]
    return out


def derive(source: str, data: dict) -> dict:
    """``data`` with the ``derived`` values the documents quote that no command prints directly."""
    if source == "analyze" and data.get("nominal_gain"):
        data.setdefault("derived", {})["worst_over_nominal"] = data["worst_case_gain"] / data["nominal_gain"] - 1.0
    return data


def lookup(data, path: str):
    """The value at ``path`` (``a/b/0/c``) in ``data``; KeyError naming the path if it is not there."""
    x = data
    for part in path.split("/"):
        if isinstance(x, list):
            x = x[int(part)]
        elif isinstance(x, dict) and part in x:
            x = x[part]
        else:
            raise KeyError(f"{path}: no {part!r} (have {sorted(x) if isinstance(x, dict) else type(x).__name__})")
    return x


def split_key(key: str) -> tuple[str, str]:
    source, _, path = key.partition("/")
    return source, path


def parse_format(fmt: str | None) -> tuple[float, str]:
    """(scale, Python format spec) of a marker's FORMAT."""
    fmt = fmt or "g"
    if "*" in fmt:
        scale, _, spec = fmt.partition("*")
        return float(scale), spec
    return 1.0, fmt


def format_value(value, fmt: str | None) -> str:
    """A JSON value as the documents print it."""
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, str):
        return value
    scale, spec = parse_format(fmt)
    v = value * scale
    if spec.endswith("d"):
        v = int(round(v))
    return format(v, spec)


def parse_shown(text: str, fmt: str | None) -> float:
    """The number a marker shows, back in the JSON's units (inverse of :func:`format_value`)."""
    scale, spec = parse_format(fmt)
    t = text.strip().replace(",", "").replace("−", "-").replace("+", "")
    if spec.endswith("%"):
        return float(t.rstrip("%")) / 100.0 / scale
    return float(t) / scale


def resolution(text: str, fmt: str | None) -> float:
    """Half a unit of the last digit a marker shows, in the JSON's units: the documents cannot be closer than that."""
    scale, spec = parse_format(fmt)
    m = re.search(r"\.(\d+)([fe%])", spec)
    if spec.endswith("d"):
        half = 0.5
    elif m and m.group(2) == "e":
        mant, _, exp = text.lower().partition("e")
        half = 0.5 * 10.0 ** (int(exp) - int(m.group(1)))
    elif m:
        half = 0.5 * 10.0 ** -int(m.group(1)) / (100.0 if m.group(2) == "%" else 1.0)
    else:
        half = abs(parse_shown(text, fmt)) * 5e-7 if text.strip() else 0.0
    return half / scale


def markers(text: str):
    """``(source, path, fmt, shown, match)`` for every value marker of ``text``."""
    for m in VALUE.finditer(text):
        source, path = split_key(m.group("key"))
        yield source, path, m.group("fmt"), m.group("text"), m


def is_measured(source: str, path: str) -> bool:
    """A speed figure: stamped with its date and machine, never compared with a fresh run."""
    return (source in SOURCES and SOURCES[source].measured) or bool(MEASURED_PATH.search(path))


def machine() -> str:
    """``a 2-core AMD EPYC (Linux 6.18)``: cores, CPU model, system and kernel release."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    release = ".".join(platform.release().split(".")[:2])
    return f"a {os.cpu_count()}-core {model} ({platform.system()} {release})"


def run_record() -> dict:
    """When, where and under what load a source is run (kept in its saved JSON as ``_run``)."""
    from fahex_sitl import __version__

    return {"date": datetime.date.today().isoformat(), "machine": machine(), "version": __version__,
            "load_average": round(os.getloadavg()[0], 1) if hasattr(os, "getloadavg") else None}


def stamp_text(measured: bool, run: dict | None = None) -> str:
    """``measured 2026-12-21 on a 2-core ... (Linux 6.18), load average 0.3, fahex-sitl 0.1.0``: a speed figure's
    stamp says how busy the machine was when the run started (other jobs slow every figure down)."""
    run = run or run_record()
    load = f", load average {run['load_average']:g}" if measured and run.get("load_average") is not None else ""
    return (f"{'measured' if measured else 'generated'} {run['date']} on {run['machine']}{load}, "
            f"fahex-sitl {run['version']}")


STAMP_FORMAT = re.compile(r"(measured|generated) (\d{4}-\d{2}-\d{2}) on a \d+-core .+ \(.+\)"
                          r"(, load average [\d.]+)?, fahex-sitl \S+$")


def used_sources(paths=DOCS) -> dict[str, list[str]]:
    """Every source the documents quote, with the files that quote it."""
    out: dict[str, list[str]] = {}
    for p in paths:
        for source, *_ in markers(p.read_text(encoding="utf-8")):
            files = out.setdefault(source, [])
            if p.name not in files:
                files.append(p.name)
    return out


def run_source(name: str, img: Path | None, tmp: Path) -> dict:
    """Run one source (in the repository root) and return its parsed JSON."""
    src = SOURCES[name]
    if src.argv is None:
        return {**fuzz_counts(), "_run": run_record()}
    env = dict(os.environ)
    for k, v in src.env.items():
        env[k] = v.replace("{tmp}", str(tmp))
    cmd = [sys.executable, "-m", "fahex_sitl.cli", *src.argv(tmp, img)]
    print(f"refresh_docs: {name}: fahex-sitl {' '.join(cmd[3:])}", file=sys.stderr, flush=True)
    record = run_record()
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    if r.returncode not in (0, 1) or not r.stdout.strip():
        raise SystemExit(f"error: {name}: fahex-sitl exited {r.returncode}: {r.stderr.strip()[-2000:]}")
    data = json.loads(r.stdout)
    data["_run"] = record
    if img is not None:
        for pattern in src.collect:
            for f in tmp.glob(pattern):
                shutil.copy2(f, img / f.name)
    return data


def rewrite(text: str, data: dict[str, dict], stamps: dict[str, str]) -> str:
    """``text`` with every marker whose source is in ``data`` (and every stamp in ``stamps``) rewritten."""
    def value(m: re.Match) -> str:
        source, path = split_key(m.group("key"))
        if source not in data:
            return m.group(0)
        new = format_value(lookup(data[source], path), m.group("fmt"))
        fmt = f" {m.group('fmt')}" if m.group("fmt") else ""
        return f"<!--v {m.group('key')}{fmt}-->{new}<!--/v-->"

    def stamp(m: re.Match) -> str:
        g = m.group("group")
        return f"<!--stamp {g}-->{stamps[g]}<!--/stamp-->" if g in stamps else m.group(0)

    return STAMP.sub(stamp, VALUE.sub(value, text))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="refresh_docs.py", description=__doc__.splitlines()[0])
    ap.add_argument("--only", default=None, help="comma-separated sources to run (default: every one used)")
    ap.add_argument("--skip", default="", help="comma-separated sources not to run")
    ap.add_argument("--figures", action="store_true", help="the commands also write their figures into docs/img")
    ap.add_argument("--reuse", action="store_true", help="run nothing: rewrite from the JSON in --json-dir")
    ap.add_argument("--json-dir", type=Path, default=ROOT / "out" / "docs_json")
    ap.add_argument("--list", action="store_true", help="list the sources and the files that quote them")
    args = ap.parse_args(argv)
    used = used_sources()
    unknown = sorted(set(used) - set(SOURCES))
    if unknown:
        raise SystemExit(f"error: the documents quote unknown sources {unknown}; known: {sorted(SOURCES)}")
    if args.list:
        for name, files in sorted(used.items()):
            src = SOURCES[name]
            cmd = "tests/test_fuzz.py constants" if src.argv is None else \
                "fahex-sitl " + " ".join(src.argv(Path("TMP"), None))
            print(f"{name:15s} {'measured ' if src.measured else ''}{cmd}  <- {', '.join(files)}")
        return 0
    names = [n for n in (args.only.split(",") if args.only else used) if n and n not in args.skip.split(",")]
    bad = sorted(set(names) - set(SOURCES))
    if bad:
        raise SystemExit(f"error: --only: unknown sources {bad}; known: {sorted(SOURCES)}")
    args.json_dir.mkdir(parents=True, exist_ok=True)
    data: dict[str, dict] = {}
    with tempfile.TemporaryDirectory(prefix="refresh_docs_") as tmp:
        for name in names:
            saved = args.json_dir / f"{name}.json"
            if args.reuse:
                if not saved.exists():
                    raise SystemExit(f"error: --reuse: no {saved}")
                data[name] = derive(name, json.loads(saved.read_text()))
                continue
            sub = Path(tmp) / name
            sub.mkdir()
            data[name] = derive(name, run_source(name, IMG if args.figures else None, sub))
            saved.write_text(json.dumps(data[name], indent=1, sort_keys=True, default=float) + "\n")
    # a group's stamp: the speed sources, and a deterministic one whose wall time is quoted (the campaign)
    unknown_load = {**run_record(), "load_average": None}     # JSON saved without its run record: load unknown
    stamps = {n: stamp_text(True, data[n].get("_run", unknown_load)) for n in data
              if SOURCES[n].measured or n == "campaign_mu"}
    if any(not SOURCES[n].measured for n in data):
        stamps["figures"] = stamp_text(False, next(data[n]["_run"] for n in data if "_run" in data[n])
                                       if any("_run" in data[n] for n in data) else None)
    for p in DOCS:
        old = p.read_text(encoding="utf-8")
        new = rewrite(old, data, stamps)
        if new != old:
            p.write_text(new, encoding="utf-8")
            print(f"refresh_docs: rewrote {p.relative_to(ROOT)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
