"""SimSource: frames with the right shapes, rate, channel mapping; truth; determinism."""

from __future__ import annotations

import numpy as np
import pytest

from circumsense.config import Config, RingConfig, SegmentConfig
from circumsense.errors import ConfigError
from circumsense.kinematics import Robot
from circumsense.messages import RawFrame
from circumsense.sim.motion import Motion, SlowBendTrajectory, StraightTrajectory
from circumsense.sim.source import SimSource
from circumsense.sim.world import MovingPlate, Plane, World


def _config() -> Config:
    """Units read scrambled channels 5, 2, 0, 3 of a 6-channel frame (1 and 4 unused)."""
    return Config(rings=(RingConfig(channels=(5, 2, 0, 3)),), rate_hz=100.0)


def _straight(config: Config, encoder_noise_mm: float = 0.0) -> Motion:
    return Motion(Robot(config.segments), StraightTrajectory((60.0,)), encoder_noise_mm)


def test_frames_shapes_rate_and_seq() -> None:
    cfg = _config()
    sim = SimSource(cfg, World(), _straight(cfg), seed=1)
    out = list(sim.frames(0.5))
    assert len(out) == 50
    frames = [f for f, _ in out]
    assert all(isinstance(f, RawFrame) for f in frames)
    assert [f.seq for f in frames] == list(range(50))
    np.testing.assert_allclose(np.diff([f.t_s for f in frames]), 0.01)
    assert frames[0].readings_counts.shape == (6,)
    assert frames[0].cable_lengths_mm.shape == (3,)
    truth = out[10][1]
    assert truth.t_s == frames[10].t_s
    assert truth.gap_mm.shape == (4,) and truth.T_world_disk.shape == (1, 4, 4)
    assert truth.p_world_sensor_mm.shape == (4, 3)


def test_channel_mapping() -> None:
    """A plate close to unit 0 only (normal incidence, 0.8 mm) lights channel 5; channels 1 and 4 read 0."""
    cfg = _config()
    motion = _straight(cfg)
    probe = SimSource(cfg, World(), motion, seed=0)
    _, truth = probe.next_frame()
    p, o = truth.p_world_sensor_mm, truth.o_world_sensor
    world = World((MovingPlate(p[0], -o[0], lambda t: 0.8, radius_mm=2.0),))
    sim = SimSource(cfg, world, motion, seed=0)
    readings = np.stack([sim.next_frame()[0].readings_counts for _ in range(20)])
    med = np.median(readings, axis=0)
    assert med[5] > 5 * max(med[2], med[0], med[3])
    assert np.all(readings[:, [1, 4]] == 0)
    assert np.all(np.isinf(sim.true_gaps(0.0)[1:])) and sim.true_gaps(0.0)[0] == pytest.approx(0.8)


def test_same_seed_identical_streams_and_mocap_independent() -> None:
    cfg = _config()
    world = World((Plane((9.0, 0.0, 0.0), (-1.0, 0.0, 0.0)),))
    motion = Motion(Robot(cfg.segments), SlowBendTrajectory((60.0,), period_s=2.0), encoder_noise_mm=0.01)

    def run(seed: int, mocap: bool = True) -> tuple[np.ndarray, np.ndarray]:
        sim = SimSource(cfg, world, motion, seed=seed) if mocap else SimSource(cfg, world, motion, seed,
                                                                                 mocap=None)
        fr = [f for f, _ in sim.frames(1.0)]
        return np.stack([f.readings_counts for f in fr]), np.stack([f.cable_lengths_mm for f in fr])

    a, qa = run(3)
    b, qb = run(3)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(qa, qb)
    assert not np.array_equal(a, run(4)[0])
    np.testing.assert_array_equal(a, run(3, mocap=False)[0])


def test_known_cables_carry_encoder_noise_truth_does_not() -> None:
    cfg = _config()
    sim = SimSource(cfg, World(), _straight(cfg, encoder_noise_mm=0.02), seed=5)
    frame, truth = sim.next_frame()
    np.testing.assert_array_equal(truth.cable_lengths_mm, np.full(3, 60.0))
    assert 0 < np.abs(frame.cable_lengths_mm - 60.0).max() < 0.2


def test_mocap_stream_at_180_hz_with_its_noise() -> None:
    """Over 2 s: 361 samples (t = 0 and 360 more), σ ≈ 0.05 mm around the true 0.8 mm gap."""
    cfg = _config()
    motion = _straight(cfg)
    _, truth0 = SimSource(cfg, World(), motion, seed=0).next_frame()
    p, o = truth0.p_world_sensor_mm, truth0.o_world_sensor
    world = World((MovingPlate(p[0], -o[0], lambda t: 0.8, radius_mm=2.0),))
    sim = SimSource(cfg, world, motion, seed=2)
    truths = [t for _, t in sim.frames(2.0)]
    t_m = np.concatenate([t.mocap_t_s for t in truths])
    g_m = np.concatenate([t.mocap_gap_mm for t in truths])
    assert t_m.shape == (359,)  # frames at 0 .. 1.99 s: mocap samples 0 .. 358 / 180 s
    np.testing.assert_allclose(np.diff(t_m), 1 / 180)
    assert g_m[:, 0].mean() == pytest.approx(0.8, abs=0.01)
    assert g_m[:, 0].std() == pytest.approx(0.05, rel=0.2)


def test_stage_points_use_the_live_units() -> None:
    cfg = _config()
    sim = SimSource(cfg, World(), _straight(cfg), seed=9)
    pts = sim.stage_points()
    assert pts.readings_counts.shape == (60, 4)
    np.testing.assert_array_equal(pts.readings_counts, SimSource(cfg, World(), _straight(cfg), 9)
                                  .stage_points().readings_counts)


def test_robot_config_mismatch() -> None:
    cfg = _config()
    motion = Motion(Robot((SegmentConfig(n_cables=4),)), StraightTrajectory((60.0,)))
    with pytest.raises(ConfigError, match="cables"):
        SimSource(cfg, World(), motion, seed=0)
