"""The package's import rules, read from its sources with ``ast`` (``tools/import_graph.py``, which prints the graph):
no import circle between modules nor between packages anywhere in ``fahex_sitl``, the SITL's three rooms in the order
``fahex_sitl.sitl.LAYERS`` declares (process -> vehicle -> autopilot), and nothing in the SITL importing the command
line, the test harness, the benchmarks, the campaigns or the design toolkit. Every import counts: at module level,
inside a function, under ``TYPE_CHECKING``."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("import_graph", ROOT / "tools" / "import_graph.py")
graph = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("import_graph", graph)
_spec.loader.exec_module(graph)

#: What lies above the SITL: it runs the SITL (or designs what it flies), the SITL never imports it.
ABOVE_SITL = ("fahex_sitl.cli", "fahex_sitl.testing", "fahex_sitl.perf", "fahex_sitl.campaign",
              "fahex_sitl.scenarios", "fahex_sitl.design", "fahex_sitl.robust", "fahex_sitl.plots")


@pytest.fixture(scope="module")
def arrows():
    return graph.arrows()


def _show(arrs) -> str:
    return "\n".join(f"{a.source} -> {a.target} (line {a.line}, {a.kind})" for a in arrs)


def test_no_import_circle_between_modules(arrows):
    circles = graph.circles(graph.graph(arrows))
    assert circles == [], "\n".join(" ".join(c) for c in circles)


def test_no_import_circle_between_packages(arrows):
    circles = graph.circles(graph.graph(arrows, graph.package_of()))
    assert circles == [], "\n".join(" ".join(c) for c in circles)


def test_the_sitl_rooms_import_one_way(arrows):
    layers = graph.sitl_layers()
    assert [room[0].rsplit(".", 1)[1] for room in layers] == ["process", "vehicle", "autopilot"]
    breaks = graph.layer_breaks(arrows, layers)
    assert breaks == [], _show(a for a, _ in breaks)


def test_the_sitl_imports_nothing_above_it(arrows):
    up = [a for a in arrows if a.source.startswith("fahex_sitl.sitl")
          and any(a.target == p or a.target.startswith(p + ".") for p in ABOVE_SITL)]
    assert up == [], _show(up)


def test_each_room_says_what_it_is_and_may_import():
    import fahex_sitl.sitl as sitl

    for (room,) in sitl.LAYERS:
        doc = importlib.import_module(f"fahex_sitl.sitl.{room}").__doc__ or ""
        assert "import" in doc.lower() and len(doc.split()) > 40, room


# ---- the checker finds what it is meant to find -------------------------------------------------------------------
def _package(tmp_path: Path, files: dict[str, str]) -> dict[str, Path]:
    for rel, text in files.items():
        p = tmp_path / "fahex_sitl" / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return graph.modules(tmp_path / "fahex_sitl")


def test_the_checker_sees_lazy_and_type_checking_imports_and_upward_arrows(tmp_path):
    mods = _package(tmp_path, {
        "__init__.py": "",
        "sitl/__init__.py": "",
        "sitl/process/__init__.py": "",
        "sitl/process/daemon.py": "from ..vehicle import router\n",
        "sitl/vehicle/__init__.py": "",
        "sitl/vehicle/router.py": "def f():\n    from ..process import daemon\n",          # a lazy import back up
        "sitl/autopilot/__init__.py": "",
        "sitl/autopilot/core.py": ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                                   "    from ..vehicle.router import f\n"),
    })
    arrs = graph.arrows(mods)
    kinds = {(a.source, a.target): a.kind for a in arrs}
    assert kinds[("fahex_sitl.sitl.vehicle.router", "fahex_sitl.sitl.process.daemon")] == "function"
    assert kinds[("fahex_sitl.sitl.autopilot.core", "fahex_sitl.sitl.vehicle.router")] == "type_checking"
    assert graph.circles(graph.graph(arrs)) == [["fahex_sitl.sitl.process.daemon", "fahex_sitl.sitl.vehicle.router"]]
    layers = [[f"fahex_sitl.sitl.{r}"] for r in ("process", "vehicle", "autopilot")]
    assert {(a.source, a.target) for a, _ in graph.layer_breaks(arrs, layers)} == {
        ("fahex_sitl.sitl.vehicle.router", "fahex_sitl.sitl.process.daemon"),
        ("fahex_sitl.sitl.autopilot.core", "fahex_sitl.sitl.vehicle.router")}
