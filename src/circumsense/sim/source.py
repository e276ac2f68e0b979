"""The simulated source: RawFrames like any other source, plus the ground truth.

Per frame at simulated time ``t = t0 + seq / rate_hz``: the robot's true cables
give the true disk poses (kinematics), the ring gives each unit's ray
(sensing), the world gives each ray's gap, incidence and albedo, the optics and
electronics give ADC counts. Unit ``u`` is read on channel
``config.unit_channels[u]``; a channel no unit reads is 0 counts (a grounded
input). The frame carries the cable lengths the controller knows; the
:class:`Truth` of the same instant carries what really happened.

Randomness: one user seed, split with ``numpy.random.SeedSequence.spawn`` into
independent streams for the units' gains, the ADC noise, the encoders and the
motion capture, so switching mocap off does not change the readings.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from circumsense.config import Config
from circumsense.errors import ConfigError
from circumsense.messages import FloatArray, RawFrame
from circumsense.sensing import SensorLayout
from circumsense.sim.electronics import Electronics, ElectronicsParams, UnitGains
from circumsense.sim.mocap import MocapParams
from circumsense.sim.motion import Motion
from circumsense.sim.optics import RadiometricResponse, SensorResponse
from circumsense.sim.stage import StagePoints, displacement_stage
from circumsense.sim.world import World


@dataclass(frozen=True, slots=True)
class Truth:
    """What really happened at one frame's instant.

    Attributes
    ----------
    t_s : float
        Simulated time, s (equal to the frame's ``t_s``).
    gap_mm : ndarray, shape (n_units,)
        True gap along each unit's ray from its true pose, mm; inf if nothing is hit.
    cos_incidence, albedo : ndarray, shape (n_units,)
        Of the surface each ray hits (0 where none).
    cable_lengths_mm : ndarray, shape (n_cables_total,)
        True cable lengths, mm.
    T_world_disk : ndarray, shape (n_rings, 4, 4)
        True pose of each ring's disk.
    p_world_sensor_mm, o_world_sensor : ndarray, shape (n_units, 3)
        True unit positions (mm) and outward directions, world frame.
    mocap_t_s : ndarray, shape (k,)
        Motion-capture samples taken since the previous frame (k = 0, 1 or 2 at
        180 Hz vs 100 Hz), s.
    mocap_gap_mm : ndarray, shape (k, n_units)
        Their noisy gaps, mm. The true gap at a mocap instant is interpolated
        linearly between this frame's and the previous frame's true gaps (10 ms
        apart: exact for the piecewise-linear approach profiles up to the
        robot's slow curvature; a ray cast per mocap sample would double the
        per-frame cost).
    """

    t_s: float
    gap_mm: FloatArray
    cos_incidence: FloatArray
    albedo: FloatArray
    cable_lengths_mm: FloatArray
    T_world_disk: FloatArray
    p_world_sensor_mm: FloatArray
    o_world_sensor: FloatArray
    mocap_t_s: FloatArray
    mocap_gap_mm: FloatArray


#: The paper's motion capture: 180 Hz, σ = 0.05 mm.
DEFAULT_MOCAP = MocapParams()


def _between(gap_a: FloatArray, gap_b: FloatArray, w: FloatArray) -> FloatArray:
    """Gaps at fractions ``w (k,)`` between two frames' true gaps ``(n_units,)``: linear where both
    are finite, else the nearer frame's value (a plate appearing or vanishing). Shape (k, n_units)."""
    w2 = w[:, None]
    both = np.isfinite(gap_a) & np.isfinite(gap_b)
    with np.errstate(invalid="ignore"):
        lerp = gap_a + w2 * (gap_b - gap_a)
    return np.where(both, lerp, np.where(w2 < 0.5, gap_a, gap_b))


class SimSource:
    """A simulated ring (or rings) on a moving robot in a world of obstacles.

    Parameters
    ----------
    config : Config
        Robot, rings, channel mapping and ``rate_hz``.
    world : World
    motion : Motion
        Its ``robot`` must match ``config.segments``.
    seed : int
        The only source of randomness.
    response : SensorResponse, optional
        Default :class:`RadiometricResponse` (the tabulated emitter-detector integral).
    electronics : ElectronicsParams, optional
        Default :class:`ElectronicsParams`.
    mocap : MocapParams or None
        Motion-capture stream in :class:`Truth`; None switches it off (faster).
    t0_s : float
        Time of frame 0, s.
    probe : bool
        Fill ``RawFrame.probe_counts`` with the firmware's pull-up probe conversion
        (protocol v2, the firmware's default); False: frames as protocol v1 sends them.

    Examples
    --------
    >>> from circumsense.config import load_config
    >>> from circumsense.kinematics import Robot
    >>> from circumsense.sim.motion import Motion, StraightTrajectory
    >>> cfg = load_config()
    >>> robot = Robot(cfg.segments)
    >>> sim = SimSource(cfg, World(), Motion(robot, StraightTrajectory((60.0,))), seed=1)
    >>> frame, truth = sim.next_frame()
    >>> frame.readings_counts.shape, truth.gap_mm.tolist()
    ((4,), [inf, inf, inf, inf])
    """

    def __init__(self, config: Config, world: World, motion: Motion, seed: int,
                 response: SensorResponse | None = None, electronics: ElectronicsParams | None = None,
                 mocap: MocapParams | None = DEFAULT_MOCAP, t0_s: float = 0.0, probe: bool = True) -> None:
        if motion.robot.n_cables_total != config.n_cables_total:
            raise ConfigError(f"SimSource: motion.robot has {motion.robot.n_cables_total} cables, "
                              f"config {config.source} has {config.n_cables_total}")
        self.config = config
        self.world = world
        self.motion = motion
        self.layout = SensorLayout.from_config(config)
        self.response: SensorResponse = response if response is not None else RadiometricResponse()
        self.electronics_params = electronics if electronics is not None else ElectronicsParams()
        self.mocap_params = mocap
        self.seed = seed
        # spawn(7)[:5] equals spawn(5): the jitter and probe streams were added without changing the others.
        (ss_gains, ss_noise, ss_encoder, ss_mocap, self._ss_spare, ss_jitter,
         ss_probe) = np.random.SeedSequence(seed).spawn(7)
        n_units = self.layout.n_units
        gains = UnitGains.draw(self.electronics_params, n_units, np.random.default_rng(ss_gains))
        self.probe = probe
        self.electronics = Electronics(self.electronics_params, n_units, config.rate_hz,
                                       np.random.default_rng(ss_noise), gains=gains,
                                       probe_rng=np.random.default_rng(ss_probe))
        self._rng_encoder = np.random.default_rng(ss_encoder)
        self._rng_mocap = np.random.default_rng(ss_mocap)
        self._rng_jitter = np.random.default_rng(ss_jitter)
        self._crosstalk = self._crosstalk_matrix(self.electronics_params.crosstalk)
        self._channels = np.asarray(config.unit_channels, dtype=np.intp)
        self._n_channels = config.n_channels
        self._disks = list(self.layout.disks)
        self.t0_s = t0_s
        self.seq = 0
        self._empty_t = np.empty(0)
        self._empty_gap = np.empty((0, n_units))
        self._last_gap: FloatArray | None = None

    @property
    def n_units(self) -> int:
        return self.layout.n_units

    def _crosstalk_matrix(self, share: float) -> FloatArray | None:
        """``M (n_units, n_units)``: identity plus ``share`` between adjacent units of one ring; None if 0."""
        if share == 0.0:
            return None
        n = self.layout.n_units
        ring = self.layout.ring_of_unit
        m = np.eye(n)
        for i in range(n - 1):
            if ring[i] == ring[i + 1]:
                m[i, i + 1] = m[i + 1, i] = share
        return m

    def time_of(self, seq: int) -> float:
        """Simulated time of frame ``seq``, s."""
        return self.t0_s + seq / self.config.rate_hz

    def true_state(self, t_s: float) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray,
                                                 FloatArray, FloatArray, FloatArray]:
        """True cables, disk poses, rays and hits at ``t_s``.

        Returns
        -------
        cable_lengths_mm (n_cables_total,), T_world_disk (n_rings, 4, 4),
        p_world_sensor_mm (n_units, 3), o_world_sensor (n_units, 3),
        gap_mm, cos_incidence, albedo (n_units,)
        """
        q = self.motion.true_cable_lengths(t_s)
        T = self.motion.robot.T_world_disk(q, self._disks)
        p, o = self.layout.rays_world(T)
        gap, cos_inc, albedo = self.world.cast(t_s, p, o)
        return q, T, p, o, gap, cos_inc, albedo

    def true_gaps(self, t_s: float) -> FloatArray:
        """True gap of every unit at ``t_s``, mm, shape (n_units,)."""
        return self.true_state(t_s)[4]

    def next_frame(self) -> tuple[RawFrame, Truth]:
        """Advance one sample period: the frame and the truth of that instant."""
        seq = self.seq
        t = self.time_of(seq)
        jitter = self.electronics_params.sample_jitter_s
        t_sample = t + jitter * float(self._rng_jitter.standard_normal()) if jitter > 0 else t
        q, T, p, o, gap, cos_inc, albedo = self.true_state(t_sample)
        relative = self.response(gap, cos_inc, albedo)
        if self._crosstalk is not None:
            relative = self._crosstalk @ relative
        probe: FloatArray | None = None
        if self.probe:
            counts, probe_units = self.electronics.sample_with_probe(relative, t_sample)
            probe = np.zeros(self._n_channels)  # a channel no unit reads: a grounded pin
            probe[self._channels] = probe_units
        else:
            counts = self.electronics.sample(relative, t_sample)
        readings = np.zeros(self._n_channels)
        readings[self._channels] = counts
        known_q = self.motion.known_cable_lengths(q, self._rng_encoder)
        mocap_t, mocap_gap = self._empty_t, self._empty_gap
        if self.mocap_params is not None:
            t_prev = self.time_of(seq - 1) if seq > 0 else t - 1e-9
            mocap_t = self.mocap_params.sample_times(t_prev, t)
            if mocap_t.shape[0]:
                prev = self._last_gap if self._last_gap is not None else gap
                mocap_gap = self.mocap_params.measure(
                    _between(prev, gap, (mocap_t - t_prev) / (t - t_prev)), self._rng_mocap)
            self._last_gap = gap
        self.seq = seq + 1
        frame = RawFrame(t_s=t, seq=seq, readings_counts=readings, cable_lengths_mm=known_q,
                         device_t_us=round(t * 1e6), probe_counts=probe)
        truth = Truth(t_s=t, gap_mm=gap, cos_incidence=cos_inc, albedo=albedo, cable_lengths_mm=q,
                      T_world_disk=T, p_world_sensor_mm=p, o_world_sensor=o,
                      mocap_t_s=mocap_t, mocap_gap_mm=mocap_gap)
        return frame, truth

    def frames(self, duration_s: float) -> Iterator[tuple[RawFrame, Truth]]:
        """Frames (with truth) for ``duration_s`` of simulated time from the current one."""
        n = round(duration_s * self.config.rate_hz)
        for _ in range(n):
            yield self.next_frame()

    def __iter__(self) -> Iterator[RawFrame]:
        """Endless RawFrames, as any source yields them (truth discarded)."""
        while True:
            yield self.next_frame()[0]

    def stage_points(self, seed: int | None = None, distance_mm: FloatArray | None = None,
                     samples_per_point: int = 10) -> StagePoints:
        """Calibration points of *these* units on a simulated displacement stage.

        ``seed`` None derives the bench's noise stream from the source's seed.
        """
        rng = np.random.default_rng(self._ss_spare if seed is None else seed)
        return displacement_stage(self.response, self.electronics_params, self.electronics.gains, rng,
                                  distance_mm=distance_mm, samples_per_point=samples_per_point,
                                  fs_hz=self.config.rate_hz)
