"""The package as a user without an index gets it: ``python -m build`` makes an sdist and a wheel with every file the
package reads at run time, and the wheel installed into a fresh virtual environment runs ``fahex-sitl --version``
and flies, from the wheel and not from this repository.

To stay fast and offline the build runs without an isolated environment (``--no-isolation``: the test extra brings
``build`` and ``setuptools``), from a copy of the repository (so that the build's ``*.egg-info`` and ``build/`` never
touch the working tree other tests import from), and the venv is made with ``--system-site-packages`` over the test
environment with the wheel installed ``--no-deps`` over it. Everything runs from a temporary directory, and the test
asserts that the ``fahex_sitl`` imported there is the venv's own.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tarfile
import venv
import zipfile
from pathlib import Path

import pytest

from sitl_helpers import ROOT

pytestmark = pytest.mark.slow

#: The files the sdist must carry beside the package: what a user of the source needs.
SDIST_EXTRAS = ("README.md", "CHANGELOG.md", "pyproject.toml", "docs/sitl.md", "missions/square.waypoints",
                "tools/fly_mission.py", "tests/conftest.py")


def run(cmd, cwd, timeout=600, **kw):
    r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, **kw)
    assert r.returncode == 0, f"{cmd}: exit {r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """(sdist, wheel) built from a copy of the repository."""
    src = tmp_path_factory.mktemp("src") / "fahex_sitl_src"
    ignore = shutil.ignore_patterns(".git", ".venv", ".numba", "out", "log", "build", "dist", "*.egg-info",
                                    "__pycache__", ".pytest_cache", ".hypothesis", "*.tlog", "*.rrd")
    shutil.copytree(ROOT, src, ignore=ignore, symlinks=True)
    dist = tmp_path_factory.mktemp("dist")
    run([sys.executable, "-m", "build", "--no-isolation", "--outdir", str(dist), str(src)], cwd=src)
    sdists, wheels = sorted(dist.glob("*.tar.gz")), sorted(dist.glob("*.whl"))
    assert len(sdists) == 1 and len(wheels) == 1, sorted(p.name for p in dist.iterdir())
    return sdists[0], wheels[0]


def test_wheel_carries_every_data_file_and_one_version(built):
    from fahex_sitl import __version__

    sdist, wheel = built
    data = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "fahex_sitl" / "data").rglob("*") if p.is_file())
    assert data, "no shipped data?"
    names = set(zipfile.ZipFile(wheel).namelist())
    assert set(data) <= names, sorted(set(data) - names)
    assert f"fahex_sitl-{__version__}-py3-none-any.whl" == wheel.name
    meta = zipfile.ZipFile(wheel).read(f"fahex_sitl-{__version__}.dist-info/METADATA").decode()
    assert f"\nVersion: {__version__}\n" in meta
    with tarfile.open(sdist) as tar:
        members = {m.split("/", 1)[1] for m in tar.getnames() if "/" in m}
    assert set(data) | set(SDIST_EXTRAS) <= members, sorted((set(data) | set(SDIST_EXTRAS)) - members)


def test_wheel_installs_into_a_fresh_venv_and_flies(built, tmp_path):
    import sysconfig

    _, wheel = built
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=False)
    py = env_dir / "bin" / "python"
    # the dependencies from the test environment: its site-packages on the new venv's path (a .pth line adds the
    # directory only: the test environment's own .pth files, its editable install of this repository among them,
    # are not run)
    new_site = Path(run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                        cwd=tmp_path).stdout.strip())
    (new_site / "test_environment.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "--no-index", "--quiet",
         str(wheel)], cwd=tmp_path)
    cwd = tmp_path / "elsewhere"
    cwd.mkdir()
    # a user's fresh environment: HOME (and so the numba cache) in the test's directory; the flight compiles
    clean = {"PATH": f"{env_dir / 'bin'}:/usr/bin:/bin", "HOME": str(tmp_path)}
    where = run([str(py), "-c", "import fahex_sitl, importlib.metadata as m; "
                 "print(fahex_sitl.__file__); print(m.version('fahex-sitl')); print(fahex_sitl.__version__)"],
                cwd=cwd, env=clean).stdout.split()
    from fahex_sitl import __version__

    assert Path(where[0]).is_relative_to(env_dir), f"imported from {where[0]}, not from the new venv"
    assert where[1] == where[2] == __version__
    exe = env_dir / "bin" / "fahex-sitl"
    assert exe.exists(), "no fahex-sitl console script in the venv"
    r = run([str(exe), "--version"], cwd=cwd, env=clean)
    assert r.stdout.strip() == f"fahex-sitl {__version__}"
    # a short flight from the wheel's own data: the shipped campaign scenario (vehicle, controllers, scenario)
    scenario = Path(where[0]).parent / "data" / "campaigns" / "hover_pulse.yaml"
    r = run([str(exe), "scenario", str(scenario), "--json"], cwd=cwd, env=clean)
    flight = json.loads(r.stdout)
    assert flight["status"] == "completed" and flight["passed"], flight
    assert flight["metrics"]["t_end"] == pytest.approx(4.0)
