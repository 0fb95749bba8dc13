"""A broken vehicle YAML gives one clear line naming the file and the key."""

import subprocess
import sys
from pathlib import Path

import pytest

from fahex_sitl.config import ConfigError
from fahex_sitl.model.vehicle import DEFAULT_VEHICLE_PATH, VehicleConfig, default_vehicle, load_vehicle

GOOD = DEFAULT_VEHICLE_PATH.read_text()


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "vehicle.yaml"
    p.write_text(text)
    return p


def test_default_vehicle_is_table_1():
    v = default_vehicle()
    assert (v.mass, v.gravity, v.geometry.arm_length) == (0.6656, 9.81, 0.15)
    assert v.inertia == (0.0411, 0.0478, 0.0599)
    assert (v.rotors.k_t, v.rotors.k_q, v.rotors.omega_max) == (3.4e-5, 3.4e-6, 600.0)
    assert v.geometry.tilt_deg == 20.0 and v.rotors.time_constant == (0.02,) * 6
    # the shipped YAML and the dataclass defaults agree
    assert v.replace(name=VehicleConfig().name) == VehicleConfig()


@pytest.mark.parametrize("old,new,key,what", [
    ("mass: 0.6656", "mass: -1.0", "mass", "must be > 0.0"),
    ("mass: 0.6656", "mass: heavy", "mass", "expected a number"),
    ("mass: 0.6656", "mas: 0.6656", "mas", "unknown key"),
    ("inertia: [0.0411, 0.0478, 0.0599]", "inertia: [0.0411, 0.0, 0.0599]", "inertia[1]", "must be > 0.0"),
    ("inertia: [0.0411, 0.0478, 0.0599]", "inertia: [0.0411, 0.0478]", "inertia", "expected 3 elements"),
    ("tilt_deg: 20.0", "tilt_deg: 95.0", "geometry.tilt_deg", "must be <= 89.0"),
    ("tilt_deg: 20.0", "tilt_deg: 56.309932474020215", "geometry", "singular"),
    ("spin: [1, -1, 1, -1, 1, -1]", "spin: [1, -1, 1, -1, 1, 2]", "geometry.spin[5]", "expected one of"),
    ("omega_max: 600.0", "omega_max: true", "rotors.omega_max", "expected a number"),
    ("  k_t: 3.4e-5", "  k_t: 3.4e-5\n  k_x: 1", "rotors.k_x", "unknown key"),
    ("length_max: 3.0", "length_max: 0.05", "payload.length_max", "must be >= length_min"),
    ("inertia: [0.0411, 0.0478, 0.0599]", "inertia: [0.0411, 0.0478, 0.5]", "inertia", "triangle inequality"),
])
def test_mistakes_name_file_and_key(tmp_path, old, new, key, what):
    assert old in GOOD
    p = _write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(ConfigError) as exc:
        load_vehicle(p)
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith(f"{p}: {key}: "), msg
    assert what in msg


def test_syntax_error_and_missing_file(tmp_path):
    p = _write(tmp_path, "mass: [0.6\nrotors: {")
    with pytest.raises(ConfigError, match=r"YAML syntax error: line \d+"):
        load_vehicle(p)
    with pytest.raises(ConfigError, match="file not found"):
        load_vehicle(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match="file is empty"):
        load_vehicle(_write(tmp_path, "# nothing\n"))
    with pytest.raises(ConfigError, match="expected a mapping"):
        load_vehicle(_write(tmp_path, "- 1\n- 2\n"))


def test_scalar_time_constant_is_broadcast(tmp_path):
    p = _write(tmp_path, GOOD.replace("time_constant: [0.02, 0.02, 0.02, 0.02, 0.02, 0.02]", "time_constant: 0.03"))
    assert load_vehicle(p).rotors.time_constant == (0.03,) * 6


def test_cli_prints_one_line_and_exits_2(tmp_path):
    p = _write(tmp_path, GOOD.replace("mass: 0.6656", "mass: 0"))
    r = subprocess.run([sys.executable, "-m", "fahex_sitl.cli", "attainable", "--vehicle", str(p), "--no-plots"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0, r.stderr
    assert r.stderr.startswith(f"error: {p}: mass: must be > 0.0")
    assert "Traceback" not in r.stderr


def test_hash_ignores_name_and_noise_but_not_physics():
    v = default_vehicle()
    assert v.hash() == v.replace(name="other").hash()
    assert v.hash() != v.replace(mass=0.7).hash()
