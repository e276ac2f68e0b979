"""Ray casting against analytic distances."""

from __future__ import annotations

import math

import numpy as np
import pytest

from circumsense.config import RingConfig, SegmentConfig
from circumsense.errors import ConfigError
from circumsense.kinematics import Robot
from circumsense.sensing import RingGeometry, SensorLayout
from circumsense.sim.world import MovingPlate, Plane, World


def _straight_rays() -> tuple[np.ndarray, np.ndarray]:
    """Default ring (4 units at -90° + i Δα, Δα = 2 · 5.76 / 11 rad ≈ 60.005°, radius 5.5 mm)
    on disk 5 of a straight 60 mm robot."""
    robot = Robot((SegmentConfig(),))
    layout = SensorLayout.from_rings(((0, 5, RingGeometry.from_config(RingConfig())),))
    return layout.rays_world(robot.T_world_disk(robot.straight_cable_lengths(), layout.disks))


ALPHA = -np.pi / 2 + np.arange(4) * 2 * 5.76 / 11.0


def test_plane_at_known_offset_from_straight_robot() -> None:
    """Plane x = 8 mm facing -x. Unit at azimuth α sits at x = 5.5 cos α looking along (cos α, sin α):
    gap = (8 - 5.5 cos α) / cos α, cos_incidence = cos α; unit 0 (at -90°) runs parallel: no hit;
    unit 3 (at 90.014°) looks slightly away: no hit."""
    p, o = _straight_rays()
    gap, cos_inc, albedo = World((Plane((8.0, 0.0, 0.0), (-1.0, 0.0, 0.0)),)).cast(0.0, p, o)
    alpha = ALPHA
    expected = (8.0 - 5.5 * np.cos(alpha[1:3])) / np.cos(alpha[1:3])
    np.testing.assert_allclose(gap[1:3], expected, atol=1e-9)
    np.testing.assert_allclose(cos_inc[1:3], np.cos(alpha[1:3]), atol=1e-12)
    assert np.all(np.isinf(gap[[0, 3]]))
    np.testing.assert_allclose(p[:, :2], 5.5 * np.stack([np.cos(alpha), np.sin(alpha)], axis=1), atol=1e-12)
    assert albedo[1] == pytest.approx(0.35)
    assert p[1, 2] == pytest.approx(30.0)  # disk 5 of 10 on a 60 mm segment


def test_plate_at_normal_incidence_follows_its_profile() -> None:
    """Plate facing unit 3 (near +y, looking outward), standoff s(t) = 3 - t: gap s, cos 1; others miss it."""
    p, o = _straight_rays()
    plate = MovingPlate(anchor_mm=p[3], normal=-o[3], standoff_mm=lambda t: 3.0 - t, radius_mm=3.0)
    world = World((plate,))
    for t in (0.0, 1.0, 2.2):
        gap, cos_inc, _ = world.cast(t, p, o)
        assert gap[3] == pytest.approx(3.0 - t)
        assert cos_inc[3] == pytest.approx(1.0)
        assert np.all(np.isinf(gap[:3]))


def test_finite_plate_misses_beyond_its_radius_and_absent_plate_misses() -> None:
    p = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    o = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    plate = MovingPlate(np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, -1.0]),
                        lambda t: math.inf if t > 1 else 1.0, radius_mm=1.5)
    gap, _, _ = World((plate,)).cast(0.0, p, o)
    assert gap[0] == pytest.approx(1.0) and np.isinf(gap[1])
    gap, _, _ = World((plate,)).cast(2.0, p, o)
    assert np.all(np.isinf(gap))


def test_nearest_surface_wins_and_back_side_is_contact() -> None:
    """Two planes z = 2 and z = 5 facing -z: a ray up from the origin sees 2. A ray whose origin is
    past the z = 2 plane's front face (inside the obstacle) reports contact: 0 at cos 1."""
    world = World((Plane((0, 0, 5.0), (0, 0, -1.0)), Plane((0, 0, 2.0), (0, 0, -1.0), albedo=0.5)))
    p = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 3.0]])
    o = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    gap, cos_inc, albedo = world.cast(0.0, p, o)
    assert gap.tolist() == [2.0, 0.0]
    assert cos_inc[1] == 1.0 and albedo[0] == 0.5


def test_tilted_plane_distance() -> None:
    """Plane through (0,0,4) with normal tilted 30° from -z: ray up the z axis hits at 4, cos 30°."""
    n = (math.sin(math.radians(30)), 0.0, -math.cos(math.radians(30)))
    gap, cos_inc, _ = World((Plane((0, 0, 4.0), n),)).cast(0.0, np.zeros((1, 3)), np.array([[0, 0, 1.0]]))
    assert gap[0] == pytest.approx(4.0) and cos_inc[0] == pytest.approx(math.cos(math.radians(30)))


def test_degenerate_normal() -> None:
    with pytest.raises(ConfigError, match=r"MovingPlate\.normal"):
        MovingPlate(np.zeros(3), np.zeros(3), lambda t: 1.0)
