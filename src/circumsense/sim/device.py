"""``sim://``: a simulated Arduino behind a pyserial URL (no hardware needed).

``serial.serial_for_url("sim://?seed=1&rate=100&channels=4")`` returns a port
whose bytes are binary frames (or CSV lines) from the simulator, produced in real
time at ``rate`` Hz (or as fast as they are read with ``pace=fast``). A simulated
frame with pull-up probe readings (``RawFrame.probe_counts``, as the firmware's
default build sends) goes out as protocol v2, one without as v1; more than 13
channels do not fit a v2 frame and go out as v1 without the probes.
``SerialSource`` registers the package (``register_sim_scheme``) so pyserial finds the
``circumsense.sim.protocol_sim`` handler.

URL options (all optional; each at most once, except ``sensor_fault``)::

    seed=0          simulator seed, an integer >= 0
    rate=100        frame rate, Hz (default: the configuration's rate_hz)
    channels=4      channels per frame, 1..26 (default: the configuration's n_channels)
    format=binary   "binary" (protocol v3, v2 or v1: what the frames carry) or "csv" (lines of analogRead values)
    pace=realtime   "realtime" (frames due by the wall clock) or "fast" (on demand)
    config=PATH     configuration file for the simulator (default: shipped defaults)
    frames=N        stop after N frames, an integer >= 0 (then the port reads empty)

    scene=demo      what the ring sees (circumsense.sim.scenes):
                    demo   the demo's plates approaching every unit in turn, the robot bending
                    plate  a plate facing one unit:  unit=U (0-based, default 0), gap_mm=G (required),
                           albedo=A (absolute, 0 < A <= 1; the calibration target is 0.35),
                           tilt_deg=T (0..80), from_mm=F&speed_mm_s=V (approach from F, then hold)
                    tube   the straight robot inside a tube:  bore_mm=D (inner diameter, required),
                           albedo=A; every unit sees D/2 - its sleeve radius
                    stage  a displacement stage in front of every unit (unit=U: only that one),
                           moved by the application (SimDevice.stage); gap_mm=G its start
                           (default 0), speed_mm_s=V its travel (default 5), albedo=A

    sensor_fault=KIND:UNIT@T_START[-T_END][:NAME=VALUE]...
                    a unit's optical or electronic fault inside the simulator, from T_START s
                    (to T_END s); KIND one of dead_led, fouled_window, gain_drift, stuck_mid,
                    intermittent, led_stuck_on; items separated by commas (circumsense.sim.sensor_faults)

    flicker=V@HZ[@T_START[-T_END]]
                    a lamp on the ring flickering V volts peak to peak at the output (0 < V <= 5) at HZ
                    (0 < HZ <= 1e6), from T_START s (to T_END s), else throughout: a PWM-dimmed light
                    (circumsense.sim.electronics.ElectronicsParams.flicker_v; docs/safety.md)

    fault=...       wire faults, comma-separated, each NAME:P with probability P per frame:
                    flip:P     flip one random bit of the frame
                    drop:P     the frame never leaves the device (a sequence gap)
                    garbage:P  random bytes (1-20) before the frame
                    truncate:P only the first half of the frame is sent

Every bad option is one :class:`~circumsense.errors.ConfigError` line naming the option, the value
and what was expected; an unknown option is refused.

What the host can ask the device (``SerialSource.device`` reaches it, the port's ``device``):

- :meth:`SimDevice.truth_for` -- the simulated truth of every frame sent (a bounded deque of
  ``(seq, truth)``), for the sinks that ask (a recorder, an evaluator);
- :meth:`SimDevice.known_cable_lengths` -- the cable lengths the simulated robot's controller
  knows at each frame (what a real robot's actuation stream carries), which ``SerialSource``
  puts in ``RawFrame.cable_lengths_mm`` when no actuation input is configured;
- :meth:`SimDevice.follow_actuation` -- make the simulated robot take the cable lengths an
  :class:`~circumsense.io.actuation.ActuationInput` holds (fed over UDP by ``ActuationServer``);
- :attr:`SimDevice.stage` -- the displacement stage of ``scene=stage`` (:class:`~circumsense.sim.scenes.SimStage`).
"""

from __future__ import annotations

import collections
import math
import urllib.parse
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from circumsense.config import Config, load_config
from circumsense.errors import ConfigError
from circumsense.sim.electronics import ElectronicsParams
from circumsense.sim.scenes import SCENE_KEYS, SceneSpec, SimStage, build_scene, check_scene, parse_scene_option
from circumsense.sim.sensor_faults import SensorFault, parse_sensor_faults

_FAULT_NAMES = ("flip", "drop", "garbage", "truncate")
_PORT_KEYS = ("seed", "rate", "channels", "format", "pace", "fault", "config", "frames", "scene",
              *SCENE_KEYS, "sensor_fault", "flicker")
_EXPECTED = {
    "seed": "an integer >= 0", "rate": "a rate in Hz, 0 < rate <= 100000",
    "channels": "an integer 1..26", "format": '"binary" or "csv"', "pace": '"realtime" or "fast"',
    "fault": f"NAME:P items with NAME in {', '.join(_FAULT_NAMES)} and 0 <= P <= 1",
    "frames": "an integer >= 0", "config": "a file path",
    "flicker": "V@HZ[@T_START[-T_END]] with 0 < V <= 5 (volts peak to peak), 0 < HZ <= 1e6 and times in s, "
               "T_END > T_START >= 0",
}


@dataclass(frozen=True)
class SimPortOptions:
    """Parsed ``sim://`` URL options (see the module docstring)."""

    seed: int = 0
    rate_hz: float | None = None
    channels: int | None = None
    format: str = "binary"
    pace: str = "realtime"
    faults: dict[str, float] = field(default_factory=dict)
    config_path: Path | None = None
    frames: int | None = None
    scene: SceneSpec = field(default_factory=SceneSpec)
    sensor_faults: tuple[SensorFault, ...] = ()
    #: (volts peak to peak, Hz, from s, until s) of a flickering lamp, or None
    flicker: tuple[float, float, float, float] | None = None

    def electronics(self) -> ElectronicsParams | None:
        """The simulator's front end with the URL's lamp (None: the defaults)."""
        if self.flicker is None:
            return None
        volts, hz, t0, t1 = self.flicker
        return ElectronicsParams(flicker_v=volts, flicker_hz=hz, flicker_from_s=t0, flicker_until_s=t1)


def _flicker_option(value: str) -> tuple[float, float, float, float]:
    """``V@HZ[@T_START[-T_END]]`` (module docstring); ValueError if bad."""
    parts = value.split("@")
    if len(parts) not in (2, 3):
        raise ValueError
    volts, hz = float(parts[0]), float(parts[1])
    t0, t1 = 0.0, math.inf
    if len(parts) == 3:
        start, dash, end = parts[2].partition("-")
        t0 = float(start)
        t1 = float(end) if dash else math.inf
    if not (0 < volts <= 5 and 0 < hz <= 1e6 and 0 <= t0 < t1):  # NaN fails every comparison
        raise ValueError
    return volts, hz, t0, t1


def _port_option(key: str, value: str) -> Any:
    """The value of one port option (not a scene or sensor-fault option); ValueError if bad."""
    if key in ("seed", "frames"):
        if not value.isdigit():  # refuses "-1", "+1", " 1", "abc"
            raise ValueError
        return int(value)
    if key == "rate":
        rate = float(value)
        if not (0 < rate <= 100_000):
            raise ValueError
        return rate
    if key == "channels":
        if not value.isdigit() or not 1 <= int(value) <= 26:
            raise ValueError
        return int(value)
    if key in ("format", "pace"):
        if value not in {"format": ("binary", "csv"), "pace": ("realtime", "fast")}[key]:
            raise ValueError
        return value
    if key == "fault":
        faults: dict[str, float] = {}
        for item in filter(None, value.split(",")):
            name, _, p = item.partition(":")
            if name not in _FAULT_NAMES:
                raise ValueError
            faults[name] = float(p) if p else 0.01
            if not 0 <= faults[name] <= 1:
                raise ValueError
        return faults
    if key == "config":
        if not value:
            raise ValueError
        return Path(value)
    if key == "flicker":
        return _flicker_option(value)
    raise AssertionError(key)


def parse_sim_url(url: str) -> SimPortOptions:
    """Parse a ``sim://?key=value&...`` URL (module docstring for the options).

    Checks every option on its own and the scene's options together; what needs the configuration
    (a unit index, the tube's bore against the sleeve) is checked when the device is built
    (:func:`check_sim_url` does both without building it).

    Raises
    ------
    ConfigError
        Unknown option, an option given twice, or a bad value: one line naming the option, the
        value and what was expected.
    """
    parts = urllib.parse.urlsplit(url)
    if parts.scheme != "sim":
        raise ConfigError(f"{url}: expected a sim:// URL")
    names = {"rate": "rate_hz", "config": "config_path", "fault": "faults"}
    opts: dict[str, Any] = {}
    scene: dict[str, Any] = {}
    sensor_faults: list[SensorFault] = []
    seen: set[str] = set()
    for key, value in urllib.parse.parse_qsl(parts.query, keep_blank_values=True):
        if key not in _PORT_KEYS:
            raise ConfigError(f"{url}: unknown sim:// option {key!r} (known: {', '.join(_PORT_KEYS)})")
        if key in seen and key != "sensor_fault":
            raise ConfigError(f"{url}: sim:// option {key} given twice: expected it at most once")
        seen.add(key)
        try:
            if key == "sensor_fault":
                sensor_faults.extend(parse_sensor_faults(value))
            elif key == "scene":
                scene["kind"] = parse_scene_option(key, value)
            elif key in SCENE_KEYS:
                scene[key] = parse_scene_option(key, value)
            else:
                opts[names.get(key, key)] = _port_option(key, value)
        except ConfigError as exc:
            raise ConfigError(f"{url}: {exc}") from None
        except ValueError:
            raise ConfigError(f"{url}: sim:// option {key}={value!r}: expected {_EXPECTED[key]}") from None
    spec = SceneSpec(**scene)
    try:
        check_scene(spec)
    except ConfigError as exc:
        raise ConfigError(f"{url}: {exc}") from None
    return SimPortOptions(**opts, scene=spec, sensor_faults=tuple(sensor_faults))


def check_sim_url(url: str, config: Config | None = None) -> SimPortOptions:
    """:func:`parse_sim_url`, and what needs the configuration (the URL's ``config=``, else ``config``).

    Lets an application refuse a bad ``sim://`` URL at once, before it opens the port (a port that
    will not open is retried, as a ring that is being plugged in).
    """
    from circumsense.sim.scenes import check_scene_against

    options = parse_sim_url(url)
    cfg = load_config(options.config_path) if options.config_path is not None or config is None else config
    try:
        check_scene_against(options.scene, cfg)
        for f in options.sensor_faults:
            if f.unit >= cfg.n_units:
                raise ConfigError(f"sim:// option sensor_fault: unit {f.unit}: expected a unit index "
                                  f"0..{cfg.n_units - 1} ({cfg.n_units} units in {cfg.source})")
    except ConfigError as exc:
        raise ConfigError(f"{url}: {exc}") from None
    return options


def make_sim_source(config: Config, seed: int) -> Any:
    """The project simulator on its demo scenario (plates approaching every unit, slow bend)."""
    from circumsense.sim.scenario import demo_scenario
    from circumsense.sim.source import SimSource

    world, motion, _schedule = demo_scenario(config, seed)
    return SimSource(config, world, motion, seed=seed)


def calibrate_sim(config: Config, seed: int) -> Any:
    """A calibration of the very units behind ``sim://?seed=SEED``: their displacement stage.

    The same stage calibration as ``demo`` (:meth:`~circumsense.sim.source.SimSource.stage_calibration`),
    so ``run``/``record`` on ``sim://`` and ``demo`` calibrate alike. The units' gains depend on the
    seed alone (not on the scene), and the stage sees them through their windows
    (``optical_offset_mm``), so one calibration serves every scene of that seed.
    """
    return make_sim_source(config, seed).stage_calibration()[1]


def _fit_channels(values: Any, n_channels: int) -> np.ndarray:
    """``values`` cut, or padded with 0 counts (a grounded input), to ``n_channels``."""
    counts = np.asarray(values, dtype=np.float64)
    out = np.zeros(n_channels)
    k = min(n_channels, counts.shape[0])
    out[:k] = counts[:k]
    return out


def _sim_readings(sim: Any, n_channels: int, known: collections.deque[tuple[int, np.ndarray]] | None = None
                  ) -> Iterator[tuple[Any, ...]]:
    """(counts, probe, truth, dark, led) per frame from the simulator: arrays of shape (n_channels,)
    (probe, dark and led None when the frame has none; counts are the RawFrame's, lit - dark with dark).

    ``known`` collects ``(seq, cable lengths the controller knows)`` of every frame produced.
    """
    while True:
        frame, truth = sim.next_frame()
        if known is not None:
            known.append((frame.seq, frame.cable_lengths_mm))
        probe, dark, led = (getattr(frame, name, None) for name in ("probe_counts", "dark_counts", "led_counts"))
        yield (_fit_channels(frame.readings_counts, n_channels),
               None if probe is None else _fit_channels(probe, n_channels), truth,
               None if dark is None else _fit_channels(dark, n_channels),
               None if led is None else _fit_channels(led, n_channels))


def _counts(values: Any) -> np.ndarray:
    """Whole ADC codes 0..1023 of ``values`` (what a 10-bit conversion can send)."""
    return np.clip(np.round(values), 0, 1023).astype(np.int64)


def _pop_seq(q: collections.deque[tuple[int, Any]], seq: int) -> Any:
    """The entry of ``seq`` in a deque ordered by seq, dropping older ones; None if absent."""
    while q and q[0][0] < seq:
        q.popleft()
    if q and q[0][0] == seq:
        return q.popleft()[1]
    return None


class SimDevice:
    """The simulated Arduino: produces the byte stream of one ``sim://`` port.

    Parameters
    ----------
    options : SimPortOptions
        Parsed URL.

    Raises
    ------
    ConfigError
        A scene or sensor-fault option the configuration contradicts (a unit it does not have,
        a tube narrower than the sleeve).

    Attributes
    ----------
    sim : SimSource
        The simulator behind the port (its scene's world and motion, its sensor faults).
    scene : Scene
        The scene built from the URL (:func:`circumsense.sim.scenes.build_scene`).
    """

    def __init__(self, options: SimPortOptions) -> None:
        from circumsense.sim.source import SimSource

        self.options = options
        config = load_config(options.config_path)
        if options.rate_hz is not None:
            config = config.with_overrides(rate_hz=options.rate_hz)
        self.config = config
        self.rate_hz = config.rate_hz
        self.n_channels = options.channels if options.channels is not None else config.n_channels
        self.seq = 0
        self.scene = build_scene(config, options.scene, options.seed, rate_hz=self.rate_hz,
                                 next_seq=lambda: self.seq)
        self.sim = SimSource(config, self.scene.world, self.scene.motion, seed=options.seed,
                             electronics=options.electronics())
        for fault in options.sensor_faults:
            self.sim.sensor_faults.add(fault)
        self._known: collections.deque[tuple[int, np.ndarray]] = collections.deque(maxlen=100_000)
        self._gen = _sim_readings(self.sim, self.n_channels, self._known)
        self._rng = np.random.default_rng(options.seed + 7919)
        self.sent = 0
        self.dropped = 0
        self.truth: collections.deque[tuple[int, Any]] = collections.deque(maxlen=100_000)

    @property
    def stage(self) -> SimStage | None:
        """The simulated displacement stage (``scene=stage``), else None."""
        return self.scene.stage

    def known_cable_lengths(self, seq: int) -> np.ndarray | None:
        """The cable lengths (mm, shape (n_cables_total,)) the simulated robot's controller knew at
        frame ``seq``: what a real robot's actuation stream would carry. None if unknown; entries
        older than ``seq`` are discarded (ask in frame order)."""
        q = _pop_seq(self._known, seq)
        return None if q is None else np.array(q, dtype=np.float64)

    def follow_actuation(self, actuation: Any | None) -> None:
        """Make the simulated robot take the cable lengths ``actuation.latest()`` holds at every frame
        (an :class:`~circumsense.io.actuation.ActuationInput`, fed by ``ActuationServer`` over UDP):
        a perfect actuator. None hands the robot back to its scene's trajectory.

        Raises
        ------
        ConfigError
            An input for a different number of cables than the simulated robot has.
        """
        if actuation is None:
            self.scene.commands.follow(None)
            return
        n = getattr(actuation, "n_cables", self.scene.commands.n_cables)
        if n != self.scene.commands.n_cables:
            raise ConfigError(f"sim:// actuation: the input holds {n} cable lengths, the simulated robot has "
                              f"{self.scene.commands.n_cables} ({self.config.source})")
        self.scene.commands.follow(lambda: actuation.latest()[0])

    def truth_for(self, seq: int) -> Any:
        """The truth of frame ``seq`` (None if it was dropped or is gone); older entries are discarded."""
        return _pop_seq(self.truth, seq)

    def next_bytes(self) -> bytes | None:
        """The bytes of the next frame (faulty if asked; ``b""`` if dropped), ``None`` at the end."""
        from circumsense.codec.wire import MAX_CHANNELS_BY_VERSION, encode_frame

        if self.options.frames is not None and self.seq >= self.options.frames:
            return None
        try:
            # (counts, probe, truth[, dark, led]): a 3-tuple is a simulator without LED switching
            counts, probe_counts, truth, *leds = next(self._gen)
        except StopIteration:
            return None
        dark_counts, led_counts = leds if leds else (None, None)
        seq = self.seq
        self.seq += 1
        device_t_us = round(seq * 1e6 / self.rate_hz)
        v3 = (dark_counts is not None and led_counts is not None and probe_counts is not None
              and self.n_channels <= MAX_CHANNELS_BY_VERSION[3])
        # the wire's readings are the lit conversion in every version (v1/v2: what an LED that is
        # always on reads); the simulator's frame holds lit - dark (RawFrame's convention)
        lit = counts if dark_counts is None else np.asarray(counts) + np.asarray(dark_counts)
        readings = _counts(lit)
        if self.options.format == "csv":
            data = (",".join(str(int(v)) for v in readings) + "\n").encode("ascii")
        else:
            probe = None
            if probe_counts is not None and self.n_channels <= MAX_CHANNELS_BY_VERSION[2]:
                probe = _counts(probe_counts)
            if v3:
                data = encode_frame(seq & 0xFFFF, device_t_us & 0xFFFFFFFF, readings, probe,
                                    dark=_counts(dark_counts), led=_counts(led_counts))
            else:
                data = encode_frame(seq & 0xFFFF, device_t_us & 0xFFFFFFFF, readings, probe)
        faults = self.options.faults
        rng = self._rng
        if faults:
            if rng.random() < faults.get("drop", 0.0):
                self.dropped += 1
                return b""
            if rng.random() < faults.get("flip", 0.0):
                buf = bytearray(data)
                i = int(rng.integers(len(buf)))
                buf[i] ^= 1 << int(rng.integers(8))
                data = bytes(buf)
            if rng.random() < faults.get("truncate", 0.0):
                data = data[: len(data) // 2]
            if rng.random() < faults.get("garbage", 0.0):
                data = rng.integers(0, 256, int(rng.integers(1, 21))).astype(np.uint8).tobytes() + data
        self.truth.append((seq, truth))
        self.sent += 1
        return data
