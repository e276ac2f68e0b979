"""Optical and electronic faults of single sensing units, inside the simulator's signal chain.

Each fault acts where it happens physically, between the optics and the ADC of
:class:`~circumsense.sim.source.SimSource` (the wire and link faults of ``fault=`` and
:mod:`circumsense.sim.faults` act on whole frames after the ADC). Unit indices are 0-based in
configuration order; a fault is active for frames at ``t_start_s <= t < t_end_s`` (simulated s).

==================  ================================================================================
``dead_led``        the emitter gives no light: every optical signal of the unit that its own LED
                    makes (the scene, the window's reflection, a film's backscatter, what it lends
                    its neighbours as crosstalk) is 0; the detector still sees its dark current and
                    the ambient light. The LED draws no current (:meth:`SensorFaultInjector.led_drive`).
``fouled_window``   a film (blood, mucus) on the unit's face: light to and from the scene passes it
                    twice, ``transmission`` of it survives (round trip, default 0.5), and the film
                    scatters ``backscatter`` of the clean unit's peak signal straight back into the
                    detector (default 0.15), whatever lies beyond. The electronics stay live: the
                    reading is ``backscatter + transmission × scene`` (+ the window) through the
                    normal gain, offset and noise.
``gain_drift``      the unit's optical output ramps linearly by ``change`` (default -0.3: down 30 %)
                    over ``over_s`` seconds (default 60) from ``t_start_s``, then holds. ``cause``:
                    ``efficiency`` (default: the emitter's radiant efficiency falls -- junction
                    heating, die degradation -- at an unchanged drive current) or ``current``
                    (the LED's drive current sags -- a rising series resistance at a joint, a
                    weakening driver -- and the light follows it, an LED being linear in current
                    in its working range).
``stuck_mid``       the phototransistor fails to a constant collector current: the output node sits
                    at the level that reads ``level_counts`` (default 512) whatever the light, with
                    the load resistor, soft cap, pull-up probe and ADC noise working as before.
``led_stuck_on``    the LED's switch fails closed (a shorted driver transistor or pin): the LED stays lit
                    through the dark conversion and the pull-up probe, which then see the scene as the
                    lit conversion does; its current is normal. Protocol v3 (LED switching) only.
``intermittent``    a cracked connector or joint on the unit's signal line: it alternates between
                    closed (good readings) and open, as a random telegraph with mean dwell times
                    ``good_s`` (default 0.5 s) and ``bad_s`` (default 0.05 s), starting open at
                    ``t_start_s``. Open, the ADC input floats: a conversion returns the charge the
                    sample-and-hold and the pin kept -- halfway between the conversion before it
                    (the previous channel's probe, or its reading without probes) and full scale
                    (the pin's own last pull-up probe), ±2 counts -- and the probe lifts the pin to
                    full scale (the floating input of :mod:`circumsense.sim.faults`); without
                    probes (protocol v1) the pin keeps only the previous conversion's charge.
==================  ================================================================================

``swapped_calibration`` (a host-side mistake, two units' calibration entries exchanged) is
:func:`swapped_calibration`.

URL form (the ``sensor_fault=`` option of ``sim://``; items separated by commas, or the option
repeated)::

    KIND:UNIT@T_START[-T_END][:NAME=VALUE]...

    sensor_fault=dead_led:1@2                    unit 1's LED dies at 2 s
    sensor_fault=fouled_window:0@1-5:transmission=0.4:backscatter=0.2
    sensor_fault=gain_drift:2@0:change=-0.3:over_s=60:cause=current
    sensor_fault=stuck_mid:3@4:level_counts=600,intermittent:0@3-9:good_s=0.4:bad_s=0.05

Library form: ``SimSource(..., sensor_faults=[SensorFault("dead_led", unit=1, t_start_s=2.0)])``
or ``sim.sensor_faults.add(fault)`` on a running source.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from circumsense.errors import ConfigError
from circumsense.messages import FloatArray

SENSOR_FAULT_KINDS = ("dead_led", "fouled_window", "gain_drift", "stuck_mid", "intermittent", "led_stuck_on")
#: The parameters each kind takes (the others keep their defaults and are ignored).
SENSOR_FAULT_PARAMS: dict[str, tuple[str, ...]] = {
    "dead_led": (),
    "fouled_window": ("transmission", "backscatter"),
    "gain_drift": ("change", "over_s", "cause"),
    "stuck_mid": ("level_counts",),
    "intermittent": ("good_s", "bad_s"),
    "led_stuck_on": (),
}
GAIN_DRIFT_CAUSES = ("efficiency", "current")
_GRAMMAR = "KIND:UNIT@T_START[-T_END][:NAME=VALUE]..."


@dataclass(frozen=True)
class SensorFault:
    """One unit's fault (module docstring for the physics of each kind).

    Attributes
    ----------
    kind : str
        One of :data:`SENSOR_FAULT_KINDS`.
    unit : int
        Unit index, 0-based, configuration order.
    t_start_s, t_end_s : float
        Active for frames at ``t_start_s <= t < t_end_s``, simulated s (``t_end_s`` inf: for good).
    transmission, backscatter : float
        ``fouled_window``: round-trip transmission of the film (0 < x <= 1) and its own
        backscatter as a share of the clean unit's peak signal (>= 0).
    change, over_s, cause : float, float, str
        ``gain_drift``: total relative change of the optical output (> -1; -0.3: down 30 %), the
        ramp's duration, s (> 0), and its cause, ``"efficiency"`` or ``"current"``.
    level_counts : float
        ``stuck_mid``: the reading the stuck output gives without noise, counts (1..950).
    good_s, bad_s : float
        ``intermittent``: mean dwell closed and open, s (> 0).
    """

    kind: str
    unit: int
    t_start_s: float = 0.0
    t_end_s: float = math.inf
    transmission: float = 0.5
    backscatter: float = 0.15
    change: float = -0.3
    over_s: float = 60.0
    cause: str = "efficiency"
    level_counts: float = 512.0
    good_s: float = 0.5
    bad_s: float = 0.05

    def __post_init__(self) -> None:
        where = f"sensor fault {self.kind!r}"
        if self.kind not in SENSOR_FAULT_KINDS:
            raise ConfigError(f"sensor fault kind {self.kind!r}: expected one of {', '.join(SENSOR_FAULT_KINDS)}")
        if isinstance(self.unit, bool) or not isinstance(self.unit, int | np.integer) or self.unit < 0:
            raise ConfigError(f"{where}: unit = {self.unit!r}: expected a unit index, an integer >= 0")
        if not (math.isfinite(self.t_start_s) and self.t_start_s >= 0):
            raise ConfigError(f"{where}: t_start_s = {self.t_start_s!r}: expected a time >= 0 s")
        if not self.t_end_s > self.t_start_s:
            raise ConfigError(f"{where}: t_end_s = {self.t_end_s!r}: expected a time > t_start_s = {self.t_start_s}")
        checks: dict[str, tuple[bool, str]] = {
            "transmission": (0 < self.transmission <= 1, "0 < x <= 1"),
            "backscatter": (0 <= self.backscatter <= 10, "0 <= x <= 10 (a share of the peak signal)"),
            "change": (-1 < self.change <= 10, "-1 < x <= 10 (relative: -0.3 is down 30 %)"),
            "over_s": (0 < self.over_s < math.inf, "a duration > 0 s"),
            "cause": (self.cause in GAIN_DRIFT_CAUSES, " or ".join(GAIN_DRIFT_CAUSES)),
            "level_counts": (1 <= self.level_counts <= 950, "1..950 counts (below the output's cap)"),
            "good_s": (0 < self.good_s < math.inf, "a mean dwell > 0 s"),
            "bad_s": (0 < self.bad_s < math.inf, "a mean dwell > 0 s"),
        }
        for name, (ok, expected) in checks.items():
            if not ok:
                raise ConfigError(f"{where}: {name} = {getattr(self, name)!r}: expected {expected}")

    def active(self, t_s: float) -> bool:
        return self.t_start_s <= t_s < self.t_end_s


def parse_sensor_fault(item: str) -> SensorFault:
    """One ``KIND:UNIT@T_START[-T_END][:NAME=VALUE]...`` item (module docstring).

    Raises
    ------
    ConfigError
        One line naming the item, the part that is wrong and what was expected.
    """
    head, *rest = item.split(":")
    where = f"sensor_fault item {item!r}"
    if head not in SENSOR_FAULT_KINDS:
        raise ConfigError(f"{where}: kind {head!r}: expected one of {', '.join(SENSOR_FAULT_KINDS)} "
                          f"(form {_GRAMMAR})")
    if not rest or "@" not in rest[0]:
        raise ConfigError(f"{where}: expected {_GRAMMAR}, e.g. {head}:1@2.0")
    unit_text, _, when = rest[0].partition("@")
    if not unit_text.isdigit():
        raise ConfigError(f"{where}: unit {unit_text!r}: expected a unit index, an integer >= 0")
    start_text, dash, end_text = when.partition("-")
    try:
        t_start = float(start_text)
        t_end = float(end_text) if dash else math.inf
    except ValueError:
        raise ConfigError(f"{where}: time {when!r}: expected T_START or T_START-T_END in s, e.g. 2 or 2-5") from None
    if not (math.isfinite(t_start) and t_start >= 0 and (math.isfinite(t_end) or not dash)):
        raise ConfigError(f"{where}: time {when!r}: expected finite times >= 0 s")
    params: dict[str, Any] = {}
    allowed = SENSOR_FAULT_PARAMS[head]
    for part in rest[1:]:
        name, eq, value = part.partition("=")
        if not eq or name not in allowed:
            known = ", ".join(allowed) if allowed else "none"
            raise ConfigError(f"{where}: parameter {part!r}: expected NAME=VALUE with NAME one of {known}")
        if name in params:
            raise ConfigError(f"{where}: parameter {name} given twice")
        if name == "cause":
            params[name] = value
            continue
        try:
            params[name] = float(value)
        except ValueError:
            raise ConfigError(f"{where}: parameter {name}={value!r}: expected a number") from None
    try:
        return SensorFault(head, int(unit_text), t_start, t_end, **params)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def parse_sensor_faults(text: str) -> tuple[SensorFault, ...]:
    """Comma-separated items of :func:`parse_sensor_fault`."""
    return tuple(parse_sensor_fault(item.strip()) for item in text.split(",") if item.strip())


def format_sensor_fault(fault: SensorFault) -> str:
    """The URL item of ``fault`` (its parameters that differ from the defaults)."""
    when = f"{fault.t_start_s:g}" + ("" if math.isinf(fault.t_end_s) else f"-{fault.t_end_s:g}")
    default = SensorFault(fault.kind, 0)
    params = [f"{n}={getattr(fault, n)}" if n == "cause" else f"{n}={getattr(fault, n):g}"
              for n in SENSOR_FAULT_PARAMS[fault.kind] if getattr(fault, n) != getattr(default, n)]
    return ":".join([fault.kind, f"{fault.unit}@{when}", *params])


class SensorFaultInjector:
    """The sensor faults of one simulated ring, applied inside :class:`~circumsense.sim.source.SimSource`.

    The source calls, per frame at time ``t``: :meth:`optical` (the light reaching each
    detector), :meth:`detector` (the phototransistor), :meth:`connector` (the signal line,
    channel level). :meth:`led_drive` is each unit's LED drive current relative to nominal, for
    an LED current model (``RawFrame.led_counts``): the firmware's LED current readout is not in
    this simulator yet, so this is the hook it should scale by.

    Parameters
    ----------
    n_units : int
    faults : iterable of SensorFault
    rng : numpy.random.Generator
        The intermittent connector's dwell times and the floating input's noise (its own stream).
    """

    def __init__(self, n_units: int, faults: Iterable[SensorFault] = (), rng: np.random.Generator | None = None
                 ) -> None:
        self.n_units = n_units
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.faults: list[SensorFault] = []
        self._telegraph: dict[int, tuple[bool, float]] = {}  # fault index -> (open, next switch time s)
        for f in faults:
            self.add(f)

    def add(self, fault: SensorFault) -> None:
        """Inject ``fault`` (from its ``t_start_s`` on).

        Raises
        ------
        ConfigError
            A unit this ring does not have.
        """
        if not fault.unit < self.n_units:
            raise ConfigError(f"sensor fault {format_sensor_fault(fault)!r}: unit {fault.unit}: expected a unit "
                              f"index 0..{self.n_units - 1}")
        self.faults.append(fault)

    @property
    def active(self) -> bool:
        """True when any fault is injected (active now or later): the source then calls the hooks."""
        return bool(self.faults)

    def _ramp(self, f: SensorFault, t_s: float) -> float:
        return 1.0 + f.change * min(max(t_s - f.t_start_s, 0.0) / f.over_s, 1.0)

    def led_drive(self, t_s: float) -> FloatArray:
        """Each unit's LED drive current relative to nominal, shape (n_units,) (0: a dead LED draws none)."""
        out = np.ones(self.n_units)
        for f in self.faults:
            if not f.active(t_s):
                continue
            if f.kind == "dead_led":
                out[f.unit] = 0.0
            elif f.kind == "gain_drift" and f.cause == "current":
                out[f.unit] *= self._ramp(f, t_s)
        return out

    def stuck_units(self, t_s: float) -> np.ndarray:
        """Units whose phototransistor is stuck (``stuck_mid``) at ``t_s``, shape (n_units,) bool."""
        return self._active_units("stuck_mid", t_s)

    def stuck_on_units(self, t_s: float) -> np.ndarray:
        """Units whose LED cannot be switched off (``led_stuck_on``) at ``t_s``, shape (n_units,) bool."""
        return self._active_units("led_stuck_on", t_s)

    def _active_units(self, kind: str, t_s: float) -> np.ndarray:
        out = np.zeros(self.n_units, dtype=bool)
        for f in self.faults:
            if f.kind == kind and f.active(t_s):
                out[f.unit] = True
        return out

    def emission(self, t_s: float) -> FloatArray:
        """Each unit's emitted light relative to nominal, shape (n_units,): drive × efficiency."""
        out = self.led_drive(t_s)
        for f in self.faults:
            if f.kind == "gain_drift" and f.cause == "efficiency" and f.active(t_s):
                out[f.unit] *= self._ramp(f, t_s)
        return out

    def optical(self, scene: FloatArray, window: FloatArray, t_s: float) -> FloatArray:
        """Relative light on each detector from its own LED, shape (n_units,).

        Parameters
        ----------
        scene : ndarray, shape (n_units,)
            Relative response to what lies beyond the unit's face (through its window).
        window : ndarray, shape (n_units,)
            The window's own reflection (0 where there is none).
        """
        transmission = np.ones(self.n_units)
        backscatter = np.zeros(self.n_units)
        for f in self.faults:
            if f.kind == "fouled_window" and f.active(t_s):
                # a second film on top of a first: the new one's scatter passes the old one's loss
                backscatter[f.unit] += transmission[f.unit] * f.backscatter
                transmission[f.unit] *= f.transmission
        return self.emission(t_s) * (window + backscatter + transmission * scene)

    def detector(self, relative: FloatArray, t_s: float, electronics: Any) -> FloatArray:
        """The phototransistors: a stuck one's constant current, as the equivalent relative response.

        The electronics model takes light in; a phototransistor stuck at a constant current is
        handed to it as the light that gives that current's output at this instant (the dark
        current and the ambient are part of the stuck current, so they are subtracted out), so the
        load resistor, soft cap, pull-up probe and noise run unchanged.

        Parameters
        ----------
        relative : ndarray, shape (n_units,)
        t_s : float
            The sample instant, s.
        electronics : Electronics
            Its ``gains`` and ``params`` (peak output, dark offset, ambient, LED warm-up).
        """
        stuck = [f for f in self.faults if f.kind == "stuck_mid" and f.active(t_s)]
        if not stuck:
            return relative
        p = electronics.params
        out = np.array(relative, dtype=np.float64, copy=True)
        for f in stuck:
            u = f.unit
            v = f.level_counts / p.counts_per_v
            v_lin = p.saturation_v * math.atanh(min(v / p.saturation_v, 1.0 - 1e-12))
            led = float(np.asarray(p.led_gain_at(t_s)))
            ambient = float(np.asarray(p.ambient_at(t_s)))
            out[u] = (v_lin - electronics.gains.dark_v[u] - ambient) / (electronics.gains.peak_v[u] * led)
        return out

    def connector(self, readings: FloatArray, probe: FloatArray | None, t_s: float,
                  channels: Sequence[int] | np.ndarray, full_scale_counts: float
                  ) -> tuple[FloatArray, FloatArray | None]:
        """The signal lines: an intermittent unit's channel floats while its connector is open.

        Parameters
        ----------
        readings, probe : ndarray, shape (n_channels,)
            The frame's conversions (probe None without the pull-up probe).
        channels : sequence of int, shape (n_units,)
            The channel of each unit.
        """
        opened: list[int] = []
        for i, f in enumerate(self.faults):
            if f.kind != "intermittent":
                continue
            if not f.active(t_s):
                self._telegraph.pop(i, None)
                continue
            state = self._telegraph.get(i)
            is_open, switch_s = state if state is not None else (True, f.t_start_s + self._dwell(f.bad_s))
            while t_s >= switch_s:  # a frame period may hold several switches: the last state holds
                is_open = not is_open
                switch_s += self._dwell(f.bad_s if is_open else f.good_s)
            self._telegraph[i] = (is_open, switch_s)
            if is_open:
                opened.append(int(channels[f.unit]))
        if not opened:
            return readings, probe
        r = readings.copy()
        p = None if probe is None else probe.copy()
        before = probe if probe is not None else readings  # the conversions in the firmware's order
        n = before.shape[0]
        for c in opened:
            previous = float(before[(c - 1) % n])
            kept = 0.5 * (previous + full_scale_counts) if probe is not None else previous
            r[c] = float(np.clip(np.rint(kept + self.rng.normal(0.0, 2.0)), 0.0, full_scale_counts))
            if p is not None:
                p[c] = full_scale_counts
        return r, p

    def _dwell(self, mean_s: float) -> float:
        return float(self.rng.exponential(mean_s))


def swapped_calibration(calibration: Any, unit_a: int | str, unit_b: int | str) -> Any:
    """A copy of ``calibration`` with the curves of two units exchanged (names kept in place).

    The host-side fault ``swapped_calibration``: a calibration file whose entries for two units were
    swapped (a mislabelled connector, an edited file). Units by index (configuration order) or name.

    Raises
    ------
    ConfigError
        A unit the calibration does not have, or the same unit twice.
    """
    units = list(calibration.units)
    names = [u.name for u in units]

    def index(u: int | str) -> int:
        if isinstance(u, str):
            if u not in names:
                raise ConfigError(f"swapped_calibration: unit {u!r}: expected one of {', '.join(names)}")
            return names.index(u)
        if not 0 <= u < len(units):
            raise ConfigError(f"swapped_calibration: unit {u}: expected an index 0..{len(units) - 1}")
        return int(u)

    a, b = index(unit_a), index(unit_b)
    if a == b:
        raise ConfigError(f"swapped_calibration: unit {names[a]!r} twice: expected two different units")
    units[a], units[b] = replace(units[b], name=names[a]), replace(units[a], name=names[b])
    return replace(calibration, units=tuple(units))


__all__ = [
    "GAIN_DRIFT_CAUSES",
    "SENSOR_FAULT_KINDS",
    "SENSOR_FAULT_PARAMS",
    "SensorFault",
    "SensorFaultInjector",
    "format_sensor_fault",
    "parse_sensor_fault",
    "parse_sensor_faults",
    "swapped_calibration",
]
