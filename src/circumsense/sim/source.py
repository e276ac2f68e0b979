"""The simulated source: RawFrames like any other source, plus the ground truth.

Per frame at simulated time ``t = t0 + seq / rate_hz``: the robot's true cables
give the true disk poses (kinematics), the ring gives each unit's ray
(sensing), the world gives each ray's gap, incidence and albedo, the optics and
electronics give ADC counts. Unit ``u`` is read on channel
``config.unit_channels[u]``; a channel no unit reads is 0 counts (a grounded
input). The frame carries the cable lengths the controller knows; the
:class:`Truth` of the same instant carries what really happened.

Optics: each unit sees its scene through its ring's window (``optical_offset_mm``:
:class:`~circumsense.sim.optics.OpticalWindow`); sensor faults
(:mod:`circumsense.sim.sensor_faults`) act inside the chain: on the light, the
phototransistor and the signal line.

Randomness: one user seed, split with ``numpy.random.SeedSequence.spawn`` into
independent streams for the units' gains, the ADC noise, the encoders and the
motion capture, so switching mocap off does not change the readings.

LED switching (``leds=True``, wire protocol v3 as the firmware's default build): the frame's
``readings_counts`` is lit - dark, with ``dark_counts``, ``probe_counts`` (taken LED off) and
``led_counts`` beside it. Its lit conversion is the reading a simulator without LED switching
gives, draw for draw, where no crosstalk is configured (lit one at a time, no neighbour's LED
is on); the dark and LED conversions draw from a stream of their own. The units' LEDs
(``sim.electronics.leds``: :class:`~circumsense.sim.electronics.LedState`) exist in every mode,
so a fault model can kill one or dim it whatever the frames carry.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Iterator
from dataclasses import replace

import numpy as np

from circumsense.calibration import Calibration, fit_calibration
from circumsense.codec.wire import WireRoundTrip
from circumsense.config import Config
from circumsense.errors import ConfigError
from circumsense.messages import FloatArray, RawFrame, Truth
from circumsense.sensing import SensorLayout
from circumsense.session import SourceDefaults
from circumsense.sim.electronics import Electronics, ElectronicsParams, UnitGains
from circumsense.sim.mocap import MocapParams
from circumsense.sim.motion import Motion
from circumsense.sim.optics import DEFAULT_WINDOW_REFLECTION, OpticalWindow, RadiometricResponse, SensorResponse
from circumsense.sim.sensor_faults import SensorFault, SensorFaultInjector
from circumsense.sim.stage import StagePoints, displacement_stage
from circumsense.sim.world import World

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
        (protocol v2); False: frames as protocol v1 sends them (and no LED switching).
    leds : bool or None
        Switch the LEDs as the firmware's default build does (protocol v3): readings are
        lit - dark, with ``dark_counts`` and ``led_counts``; needs ``probe``. False: frames as
        protocol v2 sends them. None (the default): as ``probe``.
    shared_led_line : bool or None
        With ``leds``: one line drives every LED (``make LED_SHARED=1``): every unit's LED is on
        during each lit conversion (the crosstalk matrix applies) and ``led_counts`` holds the
        ring's total current for every unit. None (the default): as the configuration's
        ``sampling.led_line`` says.
    sensor_faults : iterable of SensorFault
        Unit faults inside the signal chain (:mod:`circumsense.sim.sensor_faults`); more can be
        added later with ``sim.sensor_faults.add(fault)``.
    window_reflection : float
        Reflection of the window in front of a recessed unit (``optical_offset_mm > 0``), as a
        share of the peak signal (:data:`~circumsense.sim.optics.DEFAULT_WINDOW_REFLECTION`).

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
                 mocap: MocapParams | None = DEFAULT_MOCAP, t0_s: float = 0.0, probe: bool = True,
                 leds: bool | None = None, shared_led_line: bool | None = None,
                 sensor_faults: Iterable[SensorFault] = (),
                 window_reflection: float = DEFAULT_WINDOW_REFLECTION) -> None:
        if leds is None:
            leds = probe  # the firmware's default build (v3) switches the LEDs; v1 frames (no probe) cannot
        if leds and not probe:
            raise ConfigError("SimSource: leds=True needs probe=True (protocol v3 carries the pull-up probe)")
        if shared_led_line is None:
            shared_led_line = bool(leds) and config.led_line == "shared"
        if shared_led_line and not leds:
            raise ConfigError("SimSource: shared_led_line=True needs leds=True")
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
        # spawn(9)[:5] equals spawn(5): the jitter, probe, LED and fault streams were added in turn without
        # changing the streams before them.
        (ss_gains, ss_noise, ss_encoder, ss_mocap, self._ss_spare, ss_jitter,
         ss_probe, ss_led, ss_faults) = np.random.SeedSequence(seed).spawn(9)
        n_units = self.layout.n_units
        gains = UnitGains.draw(self.electronics_params, n_units, np.random.default_rng(ss_gains))
        self.probe = probe
        self.leds = leds
        self.shared_led_line = shared_led_line
        self.electronics = Electronics(self.electronics_params, n_units, config.rate_hz,
                                       np.random.default_rng(ss_noise), gains=gains,
                                       probe_rng=np.random.default_rng(ss_probe),
                                       led_rng=np.random.default_rng(ss_led))
        self._rng_encoder = np.random.default_rng(ss_encoder)
        self._rng_mocap = np.random.default_rng(ss_mocap)
        self._rng_jitter = np.random.default_rng(ss_jitter)
        offsets = [r.optical_offset_mm for r in config.rings for _ in range(r.n_units)]
        self.window = OpticalWindow.from_offsets(np.asarray(offsets, dtype=np.float64), window_reflection)
        self.sensor_faults = SensorFaultInjector(n_units, sensor_faults, np.random.default_rng(ss_faults))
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
        faults = self.sensor_faults if self.sensor_faults.active else None
        if faults is None:
            relative = self.window(self.response, gap, cos_inc, albedo)
        else:  # the light each unit's own LED puts on its detector: film, window, emitter
            relative = faults.optical(self.window.scene(self.response, gap, cos_inc, albedo),
                                      self.window.reflection, t)
        if self._crosstalk is not None and (self.shared_led_line or not self.leds):
            # LEDs lit one at a time: no neighbour's light reaches a unit during its lit conversion
            relative = self._crosstalk @ relative
        if faults is not None:
            relative = faults.detector(relative, t_sample, self.electronics)
        probe: FloatArray | None = None
        dark: FloatArray | None = None
        led: FloatArray | None = None
        full_scale = float(self.electronics_params.full_scale_counts)
        if self.leds:
            stuck_on = faults.stuck_on_units(t) if faults is not None else None
            smp = self.electronics.sample_leds(relative, t_sample, shared=self.shared_led_line, stuck_on=stuck_on)
            lit, dark_u, probe_u, led_u = smp.lit, smp.dark, smp.probe, smp.led
            if faults is not None:
                drive = faults.led_drive(t)  # the fault models' LED current (a dead LED draws none)
                if not self.shared_led_line:
                    led_u = led_u * drive
                elif (drive != 1.0).any():  # one line: the line's current is every LED's, in every field
                    leds = self.electronics.leds
                    assert leds is not None
                    params = self.electronics_params
                    faulty = replace(leds, drive=leds.drive * drive)
                    led_u = led_u * (faulty.current_a(params, shared=True).sum()
                                     / leds.current_a(params, shared=True).sum())
                # a stuck phototransistor reads its constant current with the LED off too; an LED that
                # cannot be switched off lights the dark conversion and the probe as it lights the lit one
                stuck = faults.stuck_units(t) | stuck_on
                if stuck.any():
                    probe_u = np.where(stuck, lit + (probe_u - dark_u), probe_u)
                    dark_u = np.where(stuck, lit, dark_u)
            lit_c, probe = self._per_channel(lit), self._per_channel(probe_u)
            dark, led = self._per_channel(dark_u), self._per_channel(led_u)
            if faults is not None:
                lit_c, probe = faults.connector(lit_c, probe, t, self._channels, full_scale)
                dark, _ = faults.connector(dark, None, t, self._channels, full_scale)
            readings = lit_c - dark
        else:
            if self.probe:
                counts, probe_units = self.electronics.sample_with_probe(relative, t_sample)
                probe = self._per_channel(probe_units)
            else:
                counts = self.electronics.sample(relative, t_sample)
            readings = self._per_channel(counts)
            if faults is not None:
                readings, probe = faults.connector(readings, probe, t, self._channels, full_scale)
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
                         device_t_us=round(t * 1e6), probe_counts=probe, dark_counts=dark, led_counts=led)
        truth = Truth(t_s=t, gap_mm=gap, cos_incidence=cos_inc, albedo=albedo, cable_lengths_mm=q,
                      T_world_disk=T, p_world_sensor_mm=p, o_world_sensor=o,
                      mocap_t_s=mocap_t, mocap_gap_mm=mocap_gap)
        return frame, truth

    def _per_channel(self, per_unit: FloatArray) -> FloatArray:
        """Per-unit counts placed on the units' channels, 0 on a channel no unit reads."""
        out = np.zeros(self._n_channels)
        out[self._channels] = per_unit
        return out

    def frames(self, duration_s: float) -> Iterator[tuple[RawFrame, Truth]]:
        """Frames (with truth) for ``duration_s`` of simulated time from the current one."""
        n = round(duration_s * self.config.rate_hz)
        for _ in range(n):
            yield self.next_frame()

    def __iter__(self) -> Iterator[RawFrame]:
        """Endless RawFrames, as any source yields them (truth discarded)."""
        while True:
            yield self.next_frame()[0]

    def stage_calibration(self, *, model: str = "logistic4", seed: int | None = None
                          ) -> tuple[StagePoints, Calibration]:
        """Calibrate *these* units on the simulated displacement stage, as a user would on the bench.

        The one stage calibration of the simulator: ``demo``, ``run``/``record`` on ``sim://``, the
        closed loop and the experiments all calibrate this way (60 points per unit, ``model``), so
        a simulated session always runs on the curves its own units were fitted to.

        Returns
        -------
        points : StagePoints
            The stage readings (write them with :func:`~circumsense.calibration.write_points_csv`).
        calibration : Calibration
        """
        pts = self.stage_points(seed=seed)
        calib = fit_calibration(pts.distance_mm, pts.readings_counts, self.config.unit_names(), model=model,
                                source=f"simulated displacement stage, simulator seed {self.seed}, "
                                       f"stage seed {seed if seed is not None else 'derived'}")
        if pts.led_current_counts is not None:
            calib = calib.with_led_fingerprints(list(pts.led_current_counts))
        if pts.dark_counts is not None:
            calib = calib.with_dark_fingerprints(list(pts.dark_counts))
        return pts, calib

    def stage_points(self, seed: int | None = None, distance_mm: FloatArray | None = None,
                     samples_per_point: int = 10) -> StagePoints:
        """Calibration points of *these* units on a simulated displacement stage.

        ``seed`` None derives the bench's noise stream from the source's seed. With ``leds`` the
        points are lit - dark as the frames' readings are: the stage's readings less each unit's
        dark level (its dark offset and the steady ambient; the averaged dark conversion's own
        noise, ~0.3 counts over 10 samples, is left out).
        """
        rng = np.random.default_rng(self._ss_spare if seed is None else seed)
        p = self.electronics_params
        light: FloatArray | None = None
        if self.shared_led_line:  # every LED lit together, at the shared line's current, as in the frames
            assert self.electronics.leds is not None
            factor = self.electronics.leds.light_factor(p, shared=True)
            light = factor[:, None] * (np.eye(self.n_units) if self._crosstalk is None else self._crosstalk)
        pts = displacement_stage(self.response, p, self.electronics.gains, rng,
                                 distance_mm=distance_mm, samples_per_point=samples_per_point,
                                 fs_hz=self.config.rate_hz, window=self.window, light=light)
        if not self.leds:
            return pts
        dark = (self.electronics.gains.dark_v + p.ambient_v) * p.counts_per_v
        assert self.electronics.leds is not None
        # the LED currents the stage session saw (its mean over every sample), the units' fingerprint; one LED
        # line sends the line's one current in every unit's field
        current_counts = self.electronics.leds.current_a(p, self.shared_led_line) * p.sense_ohm * p.counts_per_v
        if self.shared_led_line:
            current_counts = np.full(self.n_units, current_counts.sum())
        n_samples = pts.readings_counts.shape[0] * samples_per_point
        led = current_counts + rng.normal(0.0, math.sqrt(p.sense_white_var_counts2 + 1 / 12) / math.sqrt(n_samples),
                                          current_counts.shape)
        # the mean LED-off conversion over the session, as calibrate record measures it (the dark-level
        # check's first reference)
        dark_mean = dark + rng.normal(0.0, math.sqrt(p.sense_white_var_counts2 + 1 / 12) / math.sqrt(n_samples),
                                      dark.shape)
        return replace(pts, readings_counts=pts.readings_counts - dark, led_current_counts=led, dark_counts=dark_mean)


class SimFrameSource(SourceDefaults):
    """A :class:`SimSource` as a session source (:class:`circumsense.session.Source`).

    Frames come as fast as they are read (``pace="fast"``) or when the wall clock reaches their
    simulated time (``pace="realtime"``, the live demo). With ``wire`` every frame travels through
    the firmware's wire protocol and back (:class:`~circumsense.codec.wire.WireRoundTrip`), so a
    simulated run exercises the bytes real hardware sends. The truth of each frame is kept until a
    sink asks for it (:meth:`truth`).

    Parameters
    ----------
    sim : SimSource
    frames : int, optional
        Stop after this many frames (then :attr:`exhausted`); endless if omitted.
    pace : {"fast", "realtime"}
    wire : bool
    """

    def __init__(self, sim: SimSource, *, frames: int | None = None, pace: str = "fast", wire: bool = False) -> None:
        if pace not in ("fast", "realtime"):
            raise ConfigError(f"pace = {pace!r}: expected \"fast\" or \"realtime\"")
        self.sim = sim
        self.frames_left = frames
        self.pace = pace
        self.wire = WireRoundTrip(sim.config.n_channels) if wire else None
        self._truth: dict[int, Truth] = {}
        self._wall0: float | None = None
        self._t_last = sim.t0_s
        self._done = False

    @property
    def exhausted(self) -> bool:
        return self._done

    def read(self, timeout_s: float | None = None) -> RawFrame | None:
        if self.frames_left is not None and self.frames_left <= 0:
            self._done = True
            return None
        frame, truth = self.sim.next_frame()
        if self.frames_left is not None:
            self.frames_left -= 1
        if self.pace == "realtime":
            now = time.monotonic()
            if self._wall0 is None:
                self._wall0 = now - (frame.t_s - self.sim.t0_s)
            delay = self._wall0 + (frame.t_s - self.sim.t0_s) - now
            if delay > 0:
                time.sleep(delay)
        self._t_last = frame.t_s
        self._truth = {frame.seq: truth}  # one frame's truth at a time: sinks ask in the same loop turn
        if self.wire is not None:
            carried = self.wire.carry(frame)
            if carried is None:  # cannot happen without damage: the round trip is lossless
                raise RuntimeError(f"frame {frame.seq} did not survive the wire round trip")
            frame = carried
        return frame

    def truth(self, seq: int) -> Truth | None:
        return self._truth.get(seq)

    def now_s(self) -> float:
        """The simulated present: the last frame's time."""
        return self._t_last
