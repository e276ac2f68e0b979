"""Ray casting against spheres, straight and curved lumens and a peristaltic wall: analytic distances."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from circumsense.config import RingConfig, SegmentConfig
from circumsense.errors import ConfigError
from circumsense.kinematics import Robot
from circumsense.sensing import RingGeometry, SensorLayout
from circumsense.sim.lumens import CurvedTube, PeristalticTube, Sphere, Tube
from circumsense.sim.world import World

RING = RingConfig()  # sleeve D_o = 11 mm: units at 5.5 mm from the backbone


def _rays(theta_rad: float = 0.0, phi_rad: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The default ring's rays on disk 5 of a 60 mm segment bent by (θ, φ)."""
    robot = Robot((SegmentConfig(),))
    layout = SensorLayout.from_rings(((0, 5, RingGeometry.from_config(RING)),))
    q = robot.cable_lengths_from_arcs(np.array([[theta_rad, phi_rad, 60.0]]))
    return layout.rays_world(robot.T_world_disk(q, layout.disks))


def _march(inside: Callable[[np.ndarray], bool], p: np.ndarray, o: np.ndarray, d_max: float = 50.0) -> float:
    """Reference: first d where ``inside(p + d o)`` flips, by a fine march then bisection (to 1e-10 mm)."""
    start = inside(p)
    ds = np.linspace(0.0, d_max, 4001)
    for a, b in itertools.pairwise(ds):
        if inside(p + b * o) != start:
            for _ in range(60):
                m = 0.5 * (a + b)
                a, b = (m, b) if inside(p + m * o) == start else (a, m)
            return 0.5 * (a + b)
    return math.inf


@pytest.mark.parametrize("radius_mm", [5.6, 8.0, 12.5])
def test_tube_around_straight_robot_gives_radius_minus_half_sleeve(radius_mm: float) -> None:
    """Lumen of radius R coaxial with the straight backbone (the z axis): every unit sits at D_o/2 = 5.5 mm
    from the axis looking radially out, so it meets the wall after R - 5.5 mm, at normal incidence."""
    p, o = _rays()
    gap, cos_inc, albedo = Tube((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), radius_mm).intersect(0.0, p, o)
    np.testing.assert_allclose(gap, radius_mm - 5.5, atol=1e-12)
    np.testing.assert_allclose(cos_inc, 1.0, atol=1e-12)
    np.testing.assert_allclose(albedo, 0.35)


def test_tube_narrower_than_sleeve_is_contact() -> None:
    p, o = _rays()
    gap, cos_inc, _ = Tube((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 5.0).intersect(0.0, p, o)
    assert gap.tolist() == [0.0] * 4 and cos_inc.tolist() == [1.0] * 4


def test_off_centre_tube_in_the_ray_plane() -> None:
    """Tube of radius 8 about the line x = 1 (parallel to z). Unit looking along +x from (5.5, 0):
    wall at x = 9, gap 3.5. Unit looking along -y from (0, -5.5): wall at y = -sqrt(64 - 1), gap
    sqrt(63) - 5.5, incidence cos = |y_hit| / 8."""
    tube = Tube((1.0, 0.0, 0.0), (0.0, 0.0, 1.0), 8.0)
    p = np.array([[5.5, 0.0, 3.0], [0.0, -5.5, 3.0]])
    o = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    gap, cos_inc, _ = tube.intersect(0.0, p, o)
    assert gap[0] == pytest.approx(3.5) and cos_inc[0] == pytest.approx(1.0)
    assert gap[1] == pytest.approx(math.sqrt(63.0) - 5.5) and cos_inc[1] == pytest.approx(math.sqrt(63.0) / 8)


def test_ray_along_tube_axis_misses() -> None:
    gap, _, _ = Tube((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 4.0).intersect(0.0, np.zeros((1, 3)),
                                                                      np.array([[0.0, 0.0, 1.0]]))
    assert np.isinf(gap[0])


@settings(max_examples=40)
@given(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0), st.floats(0.0, 2 * math.pi), st.floats(-0.9, 0.9))
def test_tilted_tube_matches_a_marched_reference(x: float, y: float, az: float, oz: float) -> None:
    """A tube of radius 6 about an axis tilted 20° in the x-z plane, ray origins inside, any direction."""
    axis = np.array([math.sin(0.35), 0.0, math.cos(0.35)])
    tube = Tube((0.5, 0.0, 0.0), tuple(axis), 6.0)
    p = np.array([x, y, 1.0])
    s = math.sqrt(1 - oz * oz)
    o = np.array([s * math.cos(az), s * math.sin(az), oz])

    def inside(v: np.ndarray) -> bool:
        rel = v - np.array([0.5, 0.0, 0.0])
        return float(np.linalg.norm(rel - (rel @ axis) * axis)) < 6.0

    gap, _, _ = tube.intersect(0.0, p[None], o[None])
    ref = _march(inside, p, o, d_max=80.0)
    if math.isinf(ref):
        assert gap[0] > 80.0
    else:
        assert gap[0] == pytest.approx(ref, abs=1e-7)


@pytest.mark.parametrize(("theta_rad", "phi_rad"), [(0.4, 0.0), (1.0, 2.0), (math.pi / 2, -0.7)])
def test_curved_tube_along_the_bent_robot_gives_radius_minus_half_sleeve(theta_rad: float, phi_rad: float) -> None:
    """A lumen whose centre line is the robot's own PCC arc: every disk plane is a cross-section of the
    torus (it contains the bend axis and the radial direction), so every unit is 5.5 mm from the centre
    line and looks along a radius of the cross-section circle: gap r - 5.5 mm, normal incidence."""
    p, o = _rays(theta_rad, phi_rad)
    tube = CurvedTube.along_arc(theta_rad, phi_rad, 60.0, 7.0)
    gap, cos_inc, _ = tube.intersect(0.0, p, o)
    np.testing.assert_allclose(gap, 1.5, atol=1e-9)
    np.testing.assert_allclose(cos_inc, 1.0, atol=1e-9)


@settings(max_examples=30)
@given(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(0.0, 2 * math.pi), st.floats(-0.9, 0.9))
def test_curved_tube_matches_a_marched_reference(x: float, y: float, az: float, oz: float) -> None:
    """Torus (bend radius 20, lumen 4) in the x-y plane about the origin; origins near (20, 0, 0)."""
    tube = CurvedTube((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 20.0, 4.0)
    p = np.array([20.0 + x, 0.0 + y, 0.5])
    s = math.sqrt(1 - oz * oz)
    o = np.array([s * math.cos(az), s * math.sin(az), oz])

    def inside(v: np.ndarray) -> bool:
        return (math.hypot(v[0], v[1]) - 20.0) ** 2 + v[2] ** 2 < 16.0

    gap, cos_inc, _ = tube.intersect(0.0, p[None], o[None])
    ref = _march(inside, p, o, d_max=60.0)
    assert gap[0] == pytest.approx(ref, abs=1e-7)
    assert 0.0 <= cos_inc[0] <= 1.0


def test_sphere_distance_and_incidence() -> None:
    """Sphere radius 2 at (10, 0, 0). Ray from the origin along +x: gap 8, cos 1. Ray from (0, 1, 0)
    along +x: hit where (x - 10)² + 1 = 4, x = 10 - √3, cos = √3 / 2 (normal (-√3, 1, 0)/2). Ray along
    +y misses; origin inside the sphere is contact."""
    sphere = Sphere((10.0, 0.0, 0.0), 2.0, albedo=0.5)
    p = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [10.5, 0.0, 0.0]])
    o = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    gap, cos_inc, albedo = sphere.intersect(0.0, p, o)
    assert gap[0] == pytest.approx(8.0) and cos_inc[0] == pytest.approx(1.0)
    assert gap[1] == pytest.approx(10.0 - math.sqrt(3.0)) and cos_inc[1] == pytest.approx(math.sqrt(3.0) / 2)
    assert np.isinf(gap[2])
    assert gap[3] == 0.0 and albedo[3] == 0.5


def test_sphere_behind_the_ray_misses() -> None:
    gap, _, _ = Sphere((-10.0, 0.0, 0.0), 2.0).intersect(0.0, np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0]]))
    assert np.isinf(gap[0])


def _wave(**kw: float) -> PeristalticTube:
    args = dict(radius_mm=8.0, amplitude_mm=2.0, half_width_mm=5.0, speed_mm_s=10.0, z0_mm=0.0)
    args.update(kw)
    return PeristalticTube((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), **args)  # type: ignore[arg-type]


def test_peristaltic_wall_perpendicular_rays_see_the_local_radius() -> None:
    """Units at z = 30 on the straight robot look perpendicular to the axis: gap R(30, t) - 5.5. The
    bump (centre z0 + v t) is at z = 30 at t = 3 s: R = 8 - 2 = 6, gap 0.5; at t = 0 the wall at z = 30
    is relaxed (|30 - 0| > w): gap 2.5. At t = 2.75 s the bump is 2.5 mm away: b = (1 + cos(π/2))/2 =
    0.5, R = 7, gap 1.5, and the wall slopes by dR/dz = -A b'(s): incidence cos = 1 / sqrt(1 + R'²)."""
    wave = _wave()
    p, o = _rays()
    assert p[0, 2] == pytest.approx(30.0)
    for t, expected in ((0.0, 2.5), (3.0, 0.5), (2.75, 1.5)):
        gap, cos_inc, _ = wave.intersect(t, p, o)
        np.testing.assert_allclose(gap, expected, atol=1e-12)
    slope = 2.0 * 0.5 * math.pi / 5.0 * math.sin(math.pi * 2.5 / 5.0)
    _, cos_inc, _ = wave.intersect(2.75, p, o)
    np.testing.assert_allclose(cos_inc, 1.0 / math.sqrt(1.0 + slope ** 2), atol=1e-12)
    r, dr = wave.radius_at(np.array([30.0]), 2.75)
    assert r[0] == pytest.approx(7.0) and abs(dr[0]) == pytest.approx(slope)


def test_peristaltic_wall_repeats_with_its_wavelength_and_squeezes_into_contact() -> None:
    wave = _wave(wavelength_mm=20.0, amplitude_mm=3.0)
    p, o = _rays()
    g0, _, _ = wave.intersect(3.0, p, o)  # a contraction centred at z = 30: R = 5 < 5.5, contact
    g1, _, _ = wave.intersect(5.0, p, o)  # the next one (20 mm later) arrives 2 s later
    assert g0.tolist() == [0.0] * 4 and g1.tolist() == [0.0] * 4
    g2, _, _ = wave.intersect(4.0, p, o)  # half way between contractions: relaxed
    np.testing.assert_allclose(g2, 2.5, atol=1e-12)


@settings(max_examples=30)
@given(st.floats(0.0, 2 * math.pi), st.floats(-0.6, 0.6), st.floats(0.0, 6.0))
def test_peristaltic_oblique_rays_match_a_marched_reference(az: float, oz: float, t_s: float) -> None:
    wave = _wave()
    p = np.array([0.3, -0.2, 28.0])
    s = math.sqrt(1 - oz * oz)
    o = np.array([s * math.cos(az), s * math.sin(az), oz])

    def inside(v: np.ndarray) -> bool:
        return math.hypot(v[0], v[1]) < float(wave.radius_at(np.array([v[2]]), t_s)[0][0])

    gap, _, _ = wave.intersect(t_s, p[None], o[None])
    assert gap[0] == pytest.approx(_march(inside, p, o, d_max=20.0), abs=1e-6)


def test_world_takes_the_nearest_of_lumen_and_sphere() -> None:
    """A sphere of radius 0.5 centred 1.5 mm beyond unit 1 inside an 8 mm lumen: unit 1 sees the
    sphere at 1.0 mm; the others see the lumen wall at 2.5 mm."""
    p, o = _rays()
    world = World((Tube((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 8.0), Sphere(tuple(p[1] + 1.5 * o[1]), 0.5)))
    gap, _, _ = world.cast(0.0, p, o)
    np.testing.assert_allclose(gap, [2.5, 1.0, 2.5, 2.5], atol=1e-12)


@pytest.mark.parametrize(("make", "field"), [
    (lambda: Tube((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 4.0), "Tube.axis"),
    (lambda: Sphere((0.0, 0.0, 0.0), -1.0), "Sphere.radius_mm"),
    (lambda: CurvedTube((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 3.0, 4.0), "CurvedTube.radius_mm"),
    (lambda: CurvedTube.along_arc(0.0, 0.0, 60.0, 4.0), "theta_rad"),
    (lambda: _wave(amplitude_mm=9.0), "PeristalticTube.amplitude_mm"),
])
def test_bad_geometry_names_the_field(make: Callable[[], object], field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        make()
