"""Rotor geometry and effectiveness matrix: the figures of docs/vehicle.md §2 (our geometry choice, β = 20°)."""

import numpy as np
import pytest

from fahex_sitl.config import ConfigError, from_mapping
from fahex_sitl.model.geometry import (attainable_polytope, axis_range, effectiveness_matrix, hover_thrusts,
                                       lateral_force_polygon, rotor_geometry)
from fahex_sitl.model.vehicle import GeometryConfig, VehicleConfig, default_vehicle


@pytest.fixture(scope="module")
def vehicle():
    return default_vehicle()


def test_hover_thrust_and_speed(vehicle):
    # docs/vehicle.md §2: hover rotor thrust 1.158 N (omega ≈ 184.6 rad/s) = m g / (6 cos β)
    f = hover_thrusts(vehicle)
    assert np.allclose(f, 1.158, atol=5e-4)
    assert np.allclose(np.sqrt(f / vehicle.rotors.k_t), 184.6, atol=0.1)
    assert np.allclose(f, vehicle.weight / (6 * np.cos(np.deg2rad(20))), rtol=1e-12)


def test_condition_number(vehicle):
    # docs/vehicle.md §2: cond(M) ≈ 12.4
    assert np.linalg.cond(effectiveness_matrix(vehicle)) == pytest.approx(12.4, abs=0.1)


def test_thrust_directions_are_unit_and_canted(vehicle):
    rg = rotor_geometry(vehicle)
    assert np.allclose(np.linalg.norm(rg.direction, axis=1), 1.0)
    # each rotor's axis makes exactly beta with -z_B
    assert np.allclose(np.degrees(np.arccos(-rg.direction[:, 2])), 20.0)
    # motor 1 on +x_B, numbering toward +y_B
    assert np.allclose(rg.position[0], [0.15, 0, 0])
    assert rg.position[1, 1] > 0


def test_hover_lateral_force_is_a_triangle(vehicle):
    # docs/vehicle.md §2: at hover the lateral force set is a triangle, 1.19 N (edge midpoints) to 2.38 N (vertices)
    poly = lateral_force_polygon(vehicle)
    assert len(poly) == 3
    assert np.allclose(np.hypot(poly[:, 0], poly[:, 1]), 2.38, atol=5e-3)
    lo, hi = axis_range(vehicle, 1)
    assert lo == pytest.approx(-1.19, abs=5e-3) and hi == pytest.approx(2.38, abs=5e-3)
    lo, hi = axis_range(vehicle, 0)  # ±x 1.37 N
    assert lo == pytest.approx(-1.37, abs=5e-3) and hi == pytest.approx(1.37, abs=5e-3)


def test_hover_torque_limits(vehicle):
    # docs/vehicle.md §2: hover torque limits about ±0.43 / ±0.37 / ±1.01 N m, bound by omega >= 0
    for axis, lim in ((3, 0.43), (4, 0.37), (5, 1.01)):
        lo, hi = axis_range(vehicle, axis)
        assert hi == pytest.approx(lim, abs=5e-3)
        assert lo == pytest.approx(-lim, abs=5e-3)
        # the binding bound is the lower one (f = 0), far from f_max
        w = np.zeros(6)
        w[2] = -vehicle.weight
        w[axis] = hi
        f = np.linalg.solve(effectiveness_matrix(vehicle), w)
        assert f.min() == pytest.approx(0.0, abs=1e-9) and f.max() < 0.5 * vehicle.f_max


def test_attainable_polytopes_contain_hover_and_match_ranges(vehicle):
    ams = attainable_polytope(vehicle, "moment")
    assert np.allclose(ams.max(axis=0)[[0, 2]], [0.428, 1.009], atol=2e-3)
    afs = attainable_polytope(vehicle, "force")
    # at zero torque, the full upward force 6 f_max cos β is attainable and nothing downward
    assert afs[:, 2].min() == pytest.approx(-6 * vehicle.f_max * np.cos(np.deg2rad(20)), rel=1e-9)
    assert afs[:, 2].max() == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("beta", [5.0, 20.0, 40.0, 55.0])
def test_design_pairing_invertible(beta):
    # docs/vehicle.md §2: with this pairing M is invertible for 0 < β < 56.3°
    v = from_mapping(VehicleConfig, {"geometry": {"tilt_deg": beta}})
    assert np.linalg.cond(effectiveness_matrix(v)) < 1e4


def test_singular_geometries_are_refused():
    # docs/vehicle.md §2: the opposite pairing is singular at 33.7° (= atan(2/3)), ours at 56.3° (= atan(3/2));
    # the loader refuses both with a one-line error naming the key
    spin = [-1, 1, -1, 1, -1, 1]
    with pytest.raises(ConfigError, match=r"^bad.yaml: geometry: effectiveness matrix is singular"):
        from_mapping(VehicleConfig, {"geometry": {"tilt_deg": float(np.degrees(np.arctan(2 / 3))), "spin": spin}},
                     "bad.yaml")
    with pytest.raises(ConfigError, match=r"singular"):
        from_mapping(VehicleConfig, {"geometry": {"tilt_deg": float(np.degrees(np.arctan(1.5)))}}, "bad.yaml")
    ok = from_mapping(VehicleConfig, {"geometry": {"tilt_deg": 20.0, "spin": spin}})
    assert np.isfinite(np.linalg.cond(effectiveness_matrix(ok)))


def test_azimuth_offset_rotates_lateral_set():
    v0 = default_vehicle()
    v60 = from_mapping(VehicleConfig, {"geometry": {"azimuth_offset_deg": 60.0}})
    assert GeometryConfig().azimuth_offset_deg == 0.0
    # rotating every arm by 60° turns the triangle by 60° (it points the other way)
    assert axis_range(v60, 1)[1] == pytest.approx(-axis_range(v0, 1)[0], abs=1e-9)
