"""The disk poses and sensor rays compiled (circumsense.kinematics.pose_kernel, with numba) against their
numpy code: the same bits where numpy's sine and cosine are the C library's, agreement to the last few
bits otherwise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from circumsense.config import SegmentConfig
from circumsense.kinematics import Robot, pose_kernel
from circumsense.sensing import RingGeometry, SensorLayout
from support.trig import numpy_trig_is_libm

pytest.importorskip("numba")

#: Agreement asked of every pose entry, position and direction where numpy's sin/cos are not the C
#: library's, relative to the largest entry of its kind (1 for rotations and directions, the robot's reach
#: for positions): ~4500 ULP of that scale, far below anything a gap or a position resolves.
REL_TOL = 1e-12


EXACT = numpy_trig_is_libm()


def _robots(rng: np.random.Generator) -> list[Robot]:
    out = []
    for n_segments in (1, 2, 4):
        segs = []
        for k in range(n_segments):
            segs.append(SegmentConfig(
                name=f"s{k}", length_mm=float(rng.uniform(20.0, 80.0)), cable_radius_mm=float(rng.uniform(1.0, 4.0)),
                n_cables=int(rng.choice([3, 4, 5])), n_disks=int(rng.integers(1, 12)),
                first_cable_azimuth_rad=float(rng.choice([0.0, rng.uniform(-math.pi, math.pi)])),
                cable_numbering=str(rng.choice(["clockwise", "counterclockwise"])),
                cable_model=str(rng.choice(["arc", "chord"]))))
        out.append(Robot(tuple(segs)))
    return out


def _bends(robot: Robot, rng: np.random.Generator, n: int):  # type: ignore[no-untyped-def]
    """Cable lengths of random arcs: straight (θ = 0 exactly), below and at the series threshold, and up
    to a half turn, in every direction."""
    small = pose_kernel._SMALL_THETA_RAD
    for i in range(n):
        theta = [0.0, 0.3 * small, small, 1.7 * small, rng.uniform(0.0, 3.0)][i % 5]
        arcs = np.array([[theta * rng.uniform(0.5, 1.0), rng.uniform(-math.pi, math.pi),
                          s.length_mm * rng.uniform(0.9, 1.1)] for s in robot.segments])
        yield robot.cable_lengths_from_arcs(arcs)


def _both(monkeypatch: pytest.MonkeyPatch, kernels: tuple, fn):  # type: ignore[no-untyped-def]
    with monkeypatch.context() as m:
        m.setattr(pose_kernel, "POSE_KERNEL", kernels[0])
        m.setattr(pose_kernel, "RAY_KERNEL", kernels[1])
        compiled = fn()
    with monkeypatch.context() as m:
        m.setattr(pose_kernel, "POSE_KERNEL", None)
        m.setattr(pose_kernel, "RAY_KERNEL", None)
        plain = fn()
    return compiled, plain


def _close(a: np.ndarray, b: np.ndarray, scale: float, what: str) -> None:
    assert a.shape == b.shape and a.dtype == b.dtype, what
    if EXACT:
        assert a.tobytes() == b.tobytes(), f"{what}: not the same bits (numpy's sin/cos are the C library's here)"
        return
    assert np.array_equal(np.isnan(a), np.isnan(b)), what
    err = float(np.nanmax(np.abs(a - b))) if a.size else 0.0
    assert err <= REL_TOL * scale, f"{what}: {err:.3g} > {REL_TOL:g} x {scale:.3g}"


def test_compiled_poses_and_rays_agree_with_numpy(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every disk of random robots (1-4 segments, 3-5 cables, both numberings, arc and chord cables, bases
    and tips among the disks) and random rings on them, at random bends including straight and the
    series threshold: every pose entry, position and direction is the same (``EXACT``) or agrees to
    ``REL_TOL``."""
    kernels = pose_kernel.build()
    assert None not in kernels, "numba is installed but the pose kernels did not compile"
    rng = np.random.default_rng(12)
    for robot in _robots(rng):
        disks = [(k, g) for k, s in enumerate(robot.segments) for g in range(0, s.n_disks + 1)]
        rings = tuple((k, g, RingGeometry(int(rng.integers(1, 9)), 11.0, 5.76, float(rng.uniform(-3, 3)),
                                          float(rng.uniform(-1, 1)))) for k, g in disks[::3])
        layout = SensorLayout.from_rings(rings)
        reach = sum(s.length_mm for s in robot.segments) * 1.1 + 10.0
        for q in _bends(robot, rng, 40):
            T1, T0 = _both(monkeypatch, kernels, lambda q=q, r=robot, d=disks: r.T_world_disk(q, d))
            _close(T1[:, :3, :3], T0[:, :3, :3], 1.0, "rotations")
            _close(T1[:, :3, 3], T0[:, :3, 3], reach, "disk positions")
            assert np.array_equal(T1[:, 3], T0[:, 3])
            Tr = robot.T_world_disk(q, layout.disks)
            (p1, o1), (p0, o0) = _both(monkeypatch, kernels, lambda Tr=Tr, lay=layout: lay.rays_world(Tr))
            _close(p1, p0, reach, "sensor positions")
            _close(o1, o0, 1.0, "directions")


def test_backbone_and_jacobian_agree(monkeypatch: pytest.MonkeyPatch) -> None:
    """The other users of the pose arithmetic (the backbone polyline, the Jacobian) agree too."""
    kernels = pose_kernel.build()
    rng = np.random.default_rng(5)
    robot = _robots(rng)[2]
    q = next(_bends(robot, rng, 5))
    b1, b0 = _both(monkeypatch, kernels, lambda: robot.backbone_points(q, 7))
    _close(b1, b0, 400.0, "backbone")
    j1, j0 = _both(monkeypatch, kernels, lambda: robot.jacobian_disk_position(q, 3, 1))
    if EXACT:
        assert j1.tobytes() == j0.tobytes()
    else:
        assert np.abs(j1 - j0).max() <= 1e-6  # central differences of 1e-6 mm: round-off / 2e-6
