"""Front-end electronics, ADC and noise of the sensing units (docs/design.md, "The sensor").

Signal chain per unit, one sample::

    relative response r  ->  V_lin = peak_v[u] r + dark_v[u] + ambient_v      (volts)
                         ->  V = V_sat tanh(V_lin / V_sat)                      (soft cap near Vcc - 0.3 V)
                         ->  counts = clip(round(V / V_ref 1024 + n), 0, 1023)  (10-bit ADC, 5 V)

with noise ``n = white + drift + spikes`` in counts: white Gaussian, a
one-pole (AR(1)) low-pass Gaussian drift below ``drift_cutoff_hz``, and rare
spikes of random sign. Layout: time series are ``(n_samples, n_units)``.

The firmware's liveness probe (wire protocol v2) converts each channel a second
time with the ATmega328P's internal pull-up of the pin enabled. The output node is
the phototransistor (a current source) into the load resistor ``R_L`` to ground; the
pull-up ``R_pu`` (datasheet 20-50 kΩ, drawn per unit) adds the current
``(V_ref - V_probe) / R_pu`` to the photocurrent, under the same soft cap::

    V_probe = V_sat tanh( (V_lin + r (V_ref - V_probe)) / V_sat ),   r = R_L / R_pu

(solved by fixed-point iteration). Below the cap that is the divider
``V + (V_ref - V) r / (1 + r)``: 24-58 counts at a dark reading, ≥ 9.8 counts at 450
counts (50 kΩ); near the cap the shift shrinks towards zero but never turns negative.
The probe conversion shares the slow drift of the reading (it is taken ~100 µs later)
and has its own white noise and spikes.

LED switching (wire protocol v3, :meth:`Electronics.sample_leds`): the firmware lights each
unit's LED on its own and converts every channel dark (LED off), with the probe (LED off),
lit (LED on) and the LED's current through the shared sense resistor::

    dark:  V_dark = dark_v[u] + ambient(t_u - Δ)                                (no LED light)
    lit:   V_lit  = V_sat tanh((peak_v[u] g(t) drive[u] eff[u] r + dark_v[u] + ambient(t_u)) / V_sat)
    LED:   V_led  = R_sense I[u],   I[u] = drive[u] (V_pin - Vf[u]) / (R_series + R_sense + R_pin)

(one shared LED line: every LED lit at once through the common pin and sense resistor, the
node solved in :meth:`LedState.current_a`, the sense reading their sum, each LED's light
following its current relative to a healthy ring's.)

so lit - dark holds the unit's own light only and cancels the ambient (but for the flicker
that changes in Δ, the time between the dark and the lit samples: ~0.36 ms). ``t_u`` is unit
``u``'s own instant in the frame (:meth:`ElectronicsParams.lit_offset_s`: the firmware converts
the units one after the other, 578 µs apart with one LED per unit), so the units' dark samples
see a flickering ambient at different phases, as the host does on a real ring; the probe, the
conversion after the dark one, sees it 107 µs later. ``drive`` and
``eff`` (:class:`LedState`, 1 for a healthy unit) are the handles for faults: drive 0 is a dead
(open) LED, no light and no current; eff < 1 a fouled window or an aged emitter, less light at
the same current. Vf spreads part to part (``led_vf_spread_v``), and the current with it. The
lit conversion uses the reading's noise stream (a healthy unit's lit counts are the v2 reading,
draw for draw); dark, probe and LED have their own draws. The slow drift is taken as common to
the conversions of a channel (they are within 0.5 ms, its cut-off is 1 Hz), so lit - dark
cancels it: a drift of the LED's own output is the LED warm-up (``led_warmup_k``), in lit only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from circumsense.errors import ConfigError
from circumsense.messages import BoolArray, FloatArray


@dataclass(frozen=True)
class ElectronicsParams:
    """Parameters of the front end, ADC and noise; every field is overridable.

    Attributes
    ----------
    v_ref_v : float
        ADC reference, V (Arduino UNO: 5 V, 4.9 mV per count).
    adc_bits : int
        ADC resolution, bits (UNO: 10 -> counts 0-1023).
    saturation_v : float
        Soft cap of the phototransistor output, V (Vcc - 0.3 V).
    peak_v_median, peak_v_sigma_ln : float
        Output at the response peak, V: log-normal across units (median, σ of ln)
        -- part-to-part gain spread (assumed).
    peak_v_min, peak_v_max : float
        Clip of the drawn peak, V, so the peak stays inside the ADC range.
    dark_v_min, dark_v_max : float
        Dark current + ambient offset per unit, V, drawn uniformly (assumed).
    ambient_v : float
        Extra common ambient-light offset, V (0 in a dark lumen).
    white_var_counts2 : float
        Variance of the fast white noise before rounding, counts² (rounding adds
        ~1/12 count², so the fast variance seen in counts is ~1.14 counts²: docs/design.md, "The sensor").
    drift_var_counts2 : float
        Stationary variance of the slow drift, counts².
    drift_cutoff_hz : float
        -3 dB frequency of the one-pole drift filter, Hz (< 5 Hz).
    spike_rate : float
        Probability that a sample carries a spike (assumed 0.1-0.5 %).
    spike_min_counts, spike_max_counts : float
        Spike magnitude range, counts, uniform, random sign.
    flicker_v : float
        Peak-to-peak ambient lamp flicker at the output, V (0: none). The
        ambient is ``ambient_v + flicker_v (1 + cos(2π f t)) / 2`` at the
        sample instant: at exactly 100 Hz sampling, 100 Hz flicker (50 Hz mains)
        aliases to a constant and 120 Hz (60 Hz mains) to 20 Hz.
    flicker_hz : float
        Flicker frequency, Hz (twice the mains frequency; a PWM-dimmed lamp's frequency).
    flicker_from_s, flicker_until_s : float
        The flicker is on from the first instant until the second (default: always), the steady
        ``ambient_v`` outside: a lamp switched to a flickering setting for a while.
    sample_jitter_s : float
        σ of the sample instant's jitter about its nominal time, s (0: none).
    crosstalk : float
        Share of each neighbouring unit's (same ring, adjacent index) optical
        response that leaks into a unit's detector (0: none; assumed 0-0.05).
    led_tempco_per_k : float
        Relative LED output change per kelvin (IR LEDs: about -0.4 %/K).
    led_warmup_k, led_warmup_tau_s : float
        LED junction warm-up ``ΔT(t) = led_warmup_k (1 - exp(-t / τ))`` after
        power-on, K and s (0 K: no drift, the default).
    load_ohm : float
        Phototransistor load resistor, Ω (1.2 kΩ on the paper's ring, docs/hardware.md), for the pull-up probe.
    pullup_ohm_min, pullup_ohm_max : float
        Range of the AVR pin's internal pull-up, Ω, drawn uniformly per unit
        (ATmega328P datasheet R_PU: 20-50 kΩ).
    led_pin_v : float
        Voltage of the digital pin driving a lit LED, V (the AVR's V_OH: Vcc).
    led_pin_ohm : float
        The pin driver's output resistance, Ω (~25 Ω from the ATmega328P datasheet's V_OH
        against source current at 5 V).
    led_series_ohm : float
        Each LED's series resistor, Ω (the ring's 1.2 kΩ).
    sense_ohm : float
        The shared low-side LED-current sense resistor, Ω (100 Ω: ~2.9 mA reads ~0.29 V,
        ~59 counts; docs/hardware.md).
    led_vf_v, led_vf_spread_v : float
        The IR LED's forward voltage at ~3 mA, V, and its part-to-part spread, ± V, drawn
        uniformly per unit (assumed: 1.2 V ± 0.1 V).
    sense_white_var_counts2 : float
        White noise of the LED-current conversion, counts² (a low-impedance node: the ADC's own
        noise; assumed 0.25).
    adc_conversion_s, led_settle_s : float
        The firmware's conversion spacing (13 ADC clocks at 125 kHz and the loop: 107 µs) and
        its LED settling wait (SETTLE_US, 150 µs): they set when the dark and lit samples are
        taken, :meth:`dark_to_lit_s`.
    """

    v_ref_v: float = 5.0
    adc_bits: int = 10
    saturation_v: float = 4.7
    peak_v_median: float = 2.0
    peak_v_sigma_ln: float = 0.5
    peak_v_min: float = 0.5
    peak_v_max: float = 4.0
    dark_v_min: float = 0.02
    dark_v_max: float = 0.08
    ambient_v: float = 0.0
    white_var_counts2: float = 0.99
    drift_var_counts2: float = 0.36
    drift_cutoff_hz: float = 1.0
    spike_rate: float = 0.002
    spike_min_counts: float = 5.0
    spike_max_counts: float = 50.0
    flicker_v: float = 0.0
    flicker_hz: float = 100.0
    flicker_from_s: float = -math.inf
    flicker_until_s: float = math.inf
    sample_jitter_s: float = 0.0
    crosstalk: float = 0.0
    led_tempco_per_k: float = -0.004
    led_warmup_k: float = 0.0
    led_warmup_tau_s: float = 60.0
    load_ohm: float = 1200.0
    pullup_ohm_min: float = 20_000.0
    pullup_ohm_max: float = 50_000.0
    led_pin_v: float = 5.0
    led_pin_ohm: float = 25.0
    led_series_ohm: float = 1200.0
    sense_ohm: float = 100.0
    led_vf_v: float = 1.2
    led_vf_spread_v: float = 0.1
    sense_white_var_counts2: float = 0.25
    adc_conversion_s: float = 107e-6
    led_settle_s: float = 150e-6

    def __post_init__(self) -> None:
        checks = {
            "v_ref_v": self.v_ref_v > 0,
            "adc_bits": 1 <= self.adc_bits <= 24,
            "saturation_v": 0 < self.saturation_v,
            "peak_v_median": self.peak_v_median > 0,
            "peak_v_sigma_ln": self.peak_v_sigma_ln >= 0,
            "peak_v_min": 0 < self.peak_v_min <= self.peak_v_max,
            "dark_v_min": 0 <= self.dark_v_min <= self.dark_v_max,
            "white_var_counts2": self.white_var_counts2 >= 0,
            "drift_var_counts2": self.drift_var_counts2 >= 0,
            "drift_cutoff_hz": self.drift_cutoff_hz > 0,
            "spike_rate": 0 <= self.spike_rate <= 1,
            "spike_min_counts": 0 <= self.spike_min_counts <= self.spike_max_counts,
            "flicker_v": self.flicker_v >= 0,
            "flicker_hz": self.flicker_hz >= 0,
            "sample_jitter_s": self.sample_jitter_s >= 0,
            "crosstalk": 0 <= self.crosstalk < 0.5,
            "led_tempco_per_k": abs(self.led_tempco_per_k) < 0.1,
            "led_warmup_k": self.led_warmup_k >= 0,
            "led_warmup_tau_s": self.led_warmup_tau_s > 0,
            "load_ohm": self.load_ohm > 0,
            "pullup_ohm_min": 0 < self.pullup_ohm_min <= self.pullup_ohm_max,
            "led_pin_v": self.led_pin_v > 0,
            "led_pin_ohm": self.led_pin_ohm >= 0,
            "led_series_ohm": self.led_series_ohm > 0,
            "sense_ohm": self.sense_ohm >= 0,
            "led_vf_v": 0 <= self.led_vf_v - self.led_vf_spread_v
                        and self.led_vf_v + self.led_vf_spread_v < self.led_pin_v,
            "led_vf_spread_v": self.led_vf_spread_v >= 0,
            "sense_white_var_counts2": self.sense_white_var_counts2 >= 0,
            "adc_conversion_s": self.adc_conversion_s > 0,
            "led_settle_s": self.led_settle_s >= 0,
            "flicker_until_s": self.flicker_until_s > self.flicker_from_s,
        }
        for name, ok in checks.items():
            if not ok:
                raise ConfigError(f"ElectronicsParams.{name} = {getattr(self, name)!r}: out of range "
                                  "(see the attribute's documentation)")

    def ambient_at(self, t_s: float | FloatArray) -> float | FloatArray:
        """Common ambient offset at sample instants ``t_s``, V (steady + lamp flicker)."""
        if self.flicker_v == 0.0:
            return self.ambient_v
        t = np.asarray(t_s)
        on = (t >= self.flicker_from_s) & (t < self.flicker_until_s)
        return self.ambient_v + np.where(on, 0.5 * self.flicker_v * (1.0 + np.cos(2.0 * math.pi * self.flicker_hz * t)),
                                         0.0)

    def led_gain_at(self, t_s: float | FloatArray) -> float | FloatArray:
        """LED output relative to cold, ``1 + tempco ΔT(t)`` (1 without warm-up)."""
        if self.led_warmup_k == 0.0:
            return 1.0
        return 1.0 + self.led_tempco_per_k * self.led_warmup_k * (
            1.0 - np.exp(-np.asarray(t_s) / self.led_warmup_tau_s))

    def dark_to_lit_s(self, n_units: int, shared: bool = False) -> FloatArray:
        """Time from each unit's dark sample to its lit sample, s, shape (n_units,).

        One LED per unit: dark, probe, LED on, the settling wait, lit: ``2 conversions + settle``
        (364 µs by default, as measured under simavr). One shared LED line: every dark and probe
        first, then every lit after one wait: unit ``i`` waits ``(2 n - i)`` conversions + settle.
        """
        i = np.arange(n_units, dtype=np.float64)
        k = 2.0 * n_units - i if shared else np.full(n_units, 2.0)
        return k * self.adc_conversion_s + self.led_settle_s

    def lit_offset_s(self, n_units: int, shared: bool = False) -> FloatArray:
        """Each unit's lit sample after the frame's instant (unit 0's lit sample), s, shape (n_units,).

        The firmware converts the units one after the other. One LED per unit: a unit's dark, probe,
        the settling wait, lit and LED current (``4 conversions + settle``, 578 µs by default) before
        the next unit's; one shared LED line: the lit conversions follow each other (``i``
        conversions). The dark sample of unit ``i`` is :meth:`dark_to_lit_s` before its lit one.
        Only the ambient flicker sees these instants (a change within a frame is what lit - dark
        cannot cancel, and what the host can see in the units' dark samples).
        """
        i = np.arange(n_units, dtype=np.float64)
        if shared:
            return i * self.adc_conversion_s
        return i * (4.0 * self.adc_conversion_s + self.led_settle_s)

    @property
    def led_loop_ohm(self) -> float:
        """Resistance in a lit LED's loop besides the LED, Ω: series + sense + the pin's driver."""
        return self.led_series_ohm + self.sense_ohm + self.led_pin_ohm

    @property
    def full_scale_counts(self) -> int:
        """Largest ADC code (1023 for 10 bits)."""
        return (1 << self.adc_bits) - 1

    @property
    def counts_per_v(self) -> float:
        """ADC codes per volt (1024 / 5 V for the UNO)."""
        return (1 << self.adc_bits) / self.v_ref_v


@dataclass(frozen=True)
class UnitGains:
    """Static per-unit draws: peak output and dark offset.

    Attributes
    ----------
    peak_v : ndarray, shape (n_units,)
        Output at the response peak before the soft cap, V.
    dark_v : ndarray, shape (n_units,)
        Dark + ambient offset, V.
    """

    peak_v: FloatArray
    dark_v: FloatArray

    @classmethod
    def draw(cls, params: ElectronicsParams, n_units: int, rng: np.random.Generator) -> UnitGains:
        """Draw ``n_units`` units' gains and offsets from ``rng``."""
        peak = params.peak_v_median * np.exp(params.peak_v_sigma_ln * rng.standard_normal(n_units))
        peak = np.clip(peak, params.peak_v_min, params.peak_v_max)
        dark = rng.uniform(params.dark_v_min, params.dark_v_max, n_units)
        return cls(peak_v=peak, dark_v=dark)

    @property
    def n_units(self) -> int:
        return int(self.peak_v.shape[0])


@dataclass
class LedState:
    """Each unit's IR LED in the simulation: its forward voltage and the fault handles.

    A small, stable API for fault models: change ``drive`` and ``efficiency`` (in place or with
    the methods) between frames; the next :meth:`Electronics.sample_leds` uses them.

    Attributes
    ----------
    vf_v : ndarray, shape (n_units,)
        Forward voltage at the ring's ~3 mA, V (drawn per unit: part-to-part spread).
    drive : ndarray, shape (n_units,)
        LED current relative to the unit's healthy current; light follows it too. 1: healthy;
        0: a dead (open) LED or a broken wire, no light, no current; 0.8: a weakened driver or a
        resistor gone high. A shorted LED is ``drive`` ≈ 1.3 (the current with Vf = 0) and
        ``efficiency`` 0 (no light).
    efficiency : ndarray, shape (n_units,)
        Light reaching the detector per unit of current, relative to calibration: 1 healthy;
        < 1 a fouled or fogged window or an aged emitter (the current is unchanged, so the
        current measurement cannot see it); 0 a window covered by something opaque.

    Examples
    --------
    >>> leds = LedState.healthy(np.array([1.2, 1.25]))
    >>> leds.kill(1); leds.set_efficiency(0, 0.5)
    >>> leds.light_factor().tolist(), leds.drive.tolist()
    ([0.5, 0.0], [1.0, 0.0])
    """

    vf_v: FloatArray
    drive: FloatArray
    efficiency: FloatArray

    @classmethod
    def healthy(cls, vf_v: FloatArray) -> LedState:
        """Every LED lit as calibrated, with these forward voltages."""
        n = vf_v.shape[0]
        return cls(vf_v=np.asarray(vf_v, dtype=np.float64), drive=np.ones(n), efficiency=np.ones(n))

    @classmethod
    def draw(cls, params: ElectronicsParams, n_units: int, rng: np.random.Generator) -> LedState:
        """Healthy LEDs whose forward voltages spread uniformly by ``led_vf_spread_v``."""
        spread = params.led_vf_spread_v
        return cls.healthy(params.led_vf_v + rng.uniform(-spread, spread, n_units))

    def kill(self, unit: int) -> None:
        """Unit ``unit``'s LED goes open: no light, no current."""
        self.drive[unit] = 0.0

    def set_drive(self, unit: int, factor: float) -> None:
        """Scale unit ``unit``'s LED current (and so its light) to ``factor`` of healthy (>= 0)."""
        if not factor >= 0.0:
            raise ConfigError(f"LedState.set_drive: factor = {factor!r}: expected >= 0")
        self.drive[unit] = factor

    def set_efficiency(self, unit: int, factor: float) -> None:
        """Scale the light of unit ``unit`` reaching its detector to ``factor`` (>= 0), current unchanged."""
        if not factor >= 0.0:
            raise ConfigError(f"LedState.set_efficiency: factor = {factor!r}: expected >= 0")
        self.efficiency[unit] = factor

    def light_factor(self, params: ElectronicsParams | None = None, shared: bool = False) -> FloatArray:
        """Light relative to calibration, shape (n_units,): ``drive * efficiency`` with one LED lit at a
        time; on a shared line (``params`` needed) ``efficiency`` times the LED's current relative to
        its current with every LED of the ring healthy (LED light follows its current)."""
        if not shared:
            return self.drive * self.efficiency
        if params is None:
            raise ConfigError("LedState.light_factor: a shared line needs the ElectronicsParams")
        healthy = LedState.healthy(self.vf_v).current_a(params, shared=True)
        return self.efficiency * np.divide(self.current_a(params, shared=True), healthy,
                                           out=np.zeros_like(healthy), where=healthy > 0)

    def current_a(self, params: ElectronicsParams, shared: bool = False) -> FloatArray:
        """Each LED's current while lit, A, shape (n_units,).

        One LED at a time: ``drive (V_pin - Vf) / (R_series + R_sense + R_pin)``. A shared line lights
        them all at once: the common pin and sense resistor carry the sum, so the cathodes sit at
        ``(R_sense + R_pin) I_total`` and each LED draws ``drive (V_pin - Vf - that) / R_series``:
        less than alone (four LEDs at 100 Ω: 22 % less), and more when another LED dies.
        """
        headroom = np.maximum(params.led_pin_v - self.vf_v, 0.0)
        if not shared:
            return self.drive * headroom / params.led_loop_ohm
        common = params.sense_ohm + params.led_pin_ohm
        g = self.drive / params.led_series_ohm  # each branch's conductance, scaled by its drive
        total = float((g * headroom).sum()) / (1.0 + common * float(g.sum()))
        return np.maximum(g * (headroom - common * total), 0.0)

    def sense_a(self, params: ElectronicsParams, lit: BoolArray) -> float:
        """The current through the shared sense resistor with the LEDs in ``lit`` on at once, A.

        One pin per LED: each branch is its pin and series resistor, the sense resistor is common,
        so the cathodes sit at ``R_sense I_total`` (one LED alone: :meth:`current_a`). Used where
        an LED that should be off is on during another's current conversion (``led_stuck_on``).
        """
        headroom = np.maximum(params.led_pin_v - self.vf_v, 0.0)[lit]
        g = self.drive[lit] / (params.led_series_ohm + params.led_pin_ohm)
        return float((g * headroom).sum()) / (1.0 + params.sense_ohm * float(g.sum()))


@dataclass(frozen=True)
class LedSample:
    """The four conversions of one v3 frame, counts, shape (n_units,) each (see the module docstring).

    ``lit - dark`` is what ``RawFrame.readings_counts`` carries; ``led`` is the same value for every
    unit on a shared LED line (one conversion for the ring).
    """

    lit: FloatArray
    dark: FloatArray
    probe: FloatArray
    led: FloatArray


def linear_volts_from_response(relative: FloatArray, gains: UnitGains, params: ElectronicsParams,
                               t_s: float | FloatArray | None = None) -> FloatArray:
    """Output voltage before the soft cap, V, shape (..., n_units) (see :func:`volts_from_response`)."""
    if t_s is None:
        return gains.peak_v * relative + gains.dark_v + params.ambient_v
    return gains.peak_v * params.led_gain_at(t_s) * relative + gains.dark_v + params.ambient_at(t_s)


def volts_from_response(relative: FloatArray, gains: UnitGains, params: ElectronicsParams,
                        t_s: float | FloatArray | None = None) -> FloatArray:
    """Noise-free output voltage, V, of units seeing ``relative`` response, shape (..., n_units).

    ``t_s`` (scalar, or shape (n_samples, 1) for a block) sets the ambient flicker
    phase and the LED warm-up; None: steady ambient, cold LED.
    """
    v_lin = linear_volts_from_response(relative, gains, params, t_s)
    return params.saturation_v * np.tanh(v_lin / params.saturation_v)


def probe_volts(v_lin: FloatArray, pullup_ohm: FloatArray, params: ElectronicsParams) -> FloatArray:
    """Noise-free output with the pin's pull-up on, V, from the uncapped output ``v_lin`` (module docstring).

    The pull-up's current depends on the node voltage it produces, so the node is solved by
    iteration; each step contracts the error by ``r tanh' <= r`` (< 0.06), so four steps leave
    well under a millivolt.
    """
    r = params.load_ohm / pullup_ohm
    v_sat = params.saturation_v
    v = v_sat * np.tanh(v_lin / v_sat)  # the reading: the start, and a lower bound
    for _ in range(4):
        v = v_sat * np.tanh((v_lin + r * (params.v_ref_v - v)) / v_sat)
    return v


def counts_from_volts(volts: FloatArray, noise_counts: FloatArray, params: ElectronicsParams) -> FloatArray:
    """ADC codes (float array of integers) of ``volts`` plus ``noise_counts``, rounded and clipped."""
    counts = np.rint(volts * params.counts_per_v + noise_counts)
    return np.minimum(np.maximum(counts, 0.0), float(params.full_scale_counts))


@dataclass
class NoiseProcess:
    """Streaming noise generator, counts, shape (n_samples, n_units) per call.

    The drift state carries across calls, so ``next(a)`` then ``next(b)`` is one
    continuous stream (not bit-identical to ``next(a + b)``: draws are made per
    call). :meth:`next_one` serves single samples from an internal block.
    """

    params: ElectronicsParams
    n_units: int
    fs_hz: float
    rng: np.random.Generator
    block: int = 256
    _drift: FloatArray = field(init=False, repr=False)
    _buffer: FloatArray = field(init=False, repr=False)
    _drift_buffer: FloatArray = field(init=False, repr=False)
    _pos: int = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not self.fs_hz > 0:
            raise ConfigError(f"NoiseProcess.fs_hz = {self.fs_hz}: expected a rate > 0 Hz")
        # Start the drift in its stationary distribution, so no warm-up transient.
        self._drift = math.sqrt(self.params.drift_var_counts2) * self.rng.standard_normal(self.n_units)
        self._buffer = np.empty((0, self.n_units))
        self._drift_buffer = self._buffer
        self._pos = 0

    @property
    def drift_pole(self) -> float:
        """AR(1) coefficient a = exp(-2π f_c / f_s) of the drift filter."""
        return math.exp(-2.0 * math.pi * self.params.drift_cutoff_hz / self.fs_hz)

    def next(self, n_samples: int) -> FloatArray:
        """The next ``n_samples`` noise samples, counts, shape (n_samples, n_units)."""
        return self.next_parts(n_samples)[0]

    def next_parts(self, n_samples: int) -> tuple[FloatArray, FloatArray]:
        """Like :meth:`next` (the same draws), with the slow drift part alone as a second array."""
        p, n, rng = self.params, self.n_units, self.rng
        white = math.sqrt(p.white_var_counts2) * rng.standard_normal((n_samples, n))
        a = self.drift_pole
        innov = math.sqrt(p.drift_var_counts2 * (1.0 - a * a)) * rng.standard_normal((n_samples, n))
        drift = np.empty((n_samples, n))
        x = self._drift
        # x[k] = a x[k-1] + e[k]: a loop over samples, vectorised over units (cheap per block).
        for k in range(n_samples):
            x = a * x + innov[k]
            drift[k] = x
        self._drift = x
        hit = rng.random((n_samples, n)) < p.spike_rate
        mag = rng.uniform(p.spike_min_counts, p.spike_max_counts, (n_samples, n))
        sign = np.where(rng.random((n_samples, n)) < 0.5, -1.0, 1.0)
        return white + drift + np.where(hit, sign * mag, 0.0), drift

    def next_one(self) -> FloatArray:
        """The next single noise sample, counts, shape (n_units,)."""
        return self.next_one_parts()[0]

    def next_one_parts(self) -> tuple[FloatArray, FloatArray]:
        """The next single noise sample and its drift part, counts, shape (n_units,) each."""
        if self._pos >= self._buffer.shape[0]:
            self._buffer, self._drift_buffer = self.next_parts(self.block)
            self._pos = 0
        k = self._pos
        self._pos = k + 1
        return self._buffer[k], self._drift_buffer[k]


def fast_noise(params: ElectronicsParams, shape: tuple[int, ...], rng: np.random.Generator) -> FloatArray:
    """White noise plus spikes, counts (the noise of one conversion without the slow drift)."""
    white = math.sqrt(params.white_var_counts2) * rng.standard_normal(shape)
    hit = rng.random(shape) < params.spike_rate
    mag = rng.uniform(params.spike_min_counts, params.spike_max_counts, shape)
    sign = np.where(rng.random(shape) < 0.5, -1.0, 1.0)
    return white + np.where(hit, sign * mag, 0.0)


class Electronics:
    """Units' electronics with their noise: relative response in, ADC counts out.

    Parameters
    ----------
    params : ElectronicsParams
    n_units : int
    fs_hz : float
        Sampling rate, Hz (sets the drift filter's pole).
    rng : numpy.random.Generator
        Source of the unit draws (if ``gains`` is None) and of the noise.
    gains : UnitGains, optional
        Use these units instead of drawing new ones (e.g. the stage calibrates
        the very units the live simulation uses).
    probe_rng : numpy.random.Generator, optional
        Source of the units' pull-up resistances and of the probe conversions'
        own noise; None: no probe (:meth:`sample_with_probe` refuses). A separate
        stream, so adding the probe changed none of the other draws.
    led_rng : numpy.random.Generator, optional
        Source of the LEDs' forward voltages (:attr:`leds`) and of the dark and LED-current
        conversions' own noise; None: no LED switching (:meth:`sample_leds` refuses). A
        separate stream again: the other draws are those of a simulator without it.

    Attributes
    ----------
    leds : LedState or None
        The units' LEDs (with ``led_rng``): the fault handles ``drive`` and ``efficiency``.
    """

    def __init__(self, params: ElectronicsParams, n_units: int, fs_hz: float, rng: np.random.Generator,
                 gains: UnitGains | None = None, probe_rng: np.random.Generator | None = None,
                 led_rng: np.random.Generator | None = None) -> None:
        if gains is not None and gains.n_units != n_units:
            raise ConfigError(f"Electronics: gains has {gains.n_units} units, expected n_units = {n_units}")
        self.params = params
        self.gains = gains if gains is not None else UnitGains.draw(params, n_units, rng)
        self.noise = NoiseProcess(params, n_units, fs_hz, rng)
        self.probe_rng = probe_rng
        self.pullup_ohm: FloatArray | None = None
        if probe_rng is not None:
            self.pullup_ohm = probe_rng.uniform(params.pullup_ohm_min, params.pullup_ohm_max, n_units)
        self.led_rng = led_rng
        self.leds: LedState | None = None if led_rng is None else LedState.draw(params, n_units, led_rng)

    def sample(self, relative: FloatArray, t_s: float | None = None) -> FloatArray:
        """One sample of every unit, counts, shape (n_units,), from responses of shape (n_units,).

        ``t_s``: the sample instant, s (ambient flicker, LED warm-up); None ignores both. With
        :attr:`leds`, its light factors apply (a dead LED reads the dark level here too).
        """
        volts = volts_from_response(self._lit(relative), self.gains, self.params, t_s)
        return counts_from_volts(volts, self.noise.next_one(), self.params)

    def sample_with_probe(self, relative: FloatArray, t_s: float | None = None) -> tuple[FloatArray, FloatArray]:
        """One sample and its pull-up probe conversion, counts, shape (n_units,) each.

        The reading is the one :meth:`sample` would give (the same noise stream).
        """
        rng, pullup = self._probe()
        p = self.params
        v_lin = linear_volts_from_response(self._lit(relative), self.gains, p, t_s)
        noise, drift = self.noise.next_one_parts()
        counts = counts_from_volts(p.saturation_v * np.tanh(v_lin / p.saturation_v), noise, p)
        probe = counts_from_volts(probe_volts(v_lin, pullup, p), drift + fast_noise(p, drift.shape, rng), p)
        return counts, probe

    def sample_block_with_probe(self, relative: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Consecutive samples and their probes, counts, shape (n_samples, n_units) each."""
        rng, pullup = self._probe()
        p = self.params
        v_lin = linear_volts_from_response(np.asarray(relative, dtype=np.float64), self.gains, p)
        noise, drift = self.noise.next_parts(v_lin.shape[0])
        counts = counts_from_volts(p.saturation_v * np.tanh(v_lin / p.saturation_v), noise, p)
        probe = counts_from_volts(probe_volts(v_lin, pullup, p), drift + fast_noise(p, drift.shape, rng), p)
        return counts, probe

    def sample_leds(self, relative: FloatArray, t_s: float | None = None, shared: bool = False,
                    stuck_on: BoolArray | None = None) -> LedSample:
        """One v3 frame: every unit's lit, dark, probe and LED-current conversions, counts (module docstring).

        Parameters
        ----------
        relative : ndarray, shape (n_units,)
            Each unit's optical response to its own LED (the caller leaves out crosstalk when the
            LEDs are lit one at a time: no neighbour's LED is on during a unit's lit conversion).
        t_s : float, optional
            The frame's instant, s (flicker, LED warm-up): unit ``i``'s lit sample is
            :meth:`ElectronicsParams.lit_offset_s` after it, its dark one
            :meth:`ElectronicsParams.dark_to_lit_s` before that. None: steady ambient, cold LED.
        shared : bool
            One LED line for the ring: the LED conversion is the sum of every unit's current,
            sent for each unit, and the darks are taken further ahead of the lits.
        stuck_on : ndarray of bool, shape (n_units,), optional
            LEDs that cannot be switched off (one pin per LED): their current flows through the
            shared sense resistor during every other unit's LED-current conversion too. (What they
            do to their own unit's dark conversion is the caller's: it sees the scene.)
        """
        rng, pullup = self._probe()
        if self.led_rng is None or self.leds is None:
            raise ConfigError("Electronics: built without led_rng, so it has no LED switching")
        p, g, leds = self.params, self.gains, self.leds
        v_lit = linear_volts_from_response(self._lit(relative, shared), g, p, t_s)
        ambient_dark: float | FloatArray = p.ambient_v
        ambient_probe: float | FloatArray = p.ambient_v
        if t_s is not None and p.flicker_v != 0.0:
            # each unit's samples at their own instants in the frame: the flicker moves between them
            t_lit = t_s + p.lit_offset_s(g.n_units, shared)
            v_lit = v_lit + (p.ambient_at(t_lit) - p.ambient_at(t_s))
            t_dark = t_lit - p.dark_to_lit_s(g.n_units, shared)
            ambient_dark = p.ambient_at(t_dark)
            ambient_probe = p.ambient_at(t_dark + p.adc_conversion_s)  # the probe: the next conversion
        v_dark = g.dark_v + ambient_dark
        v_probe = g.dark_v + ambient_probe
        noise, drift = self.noise.next_one_parts()
        v_sat = p.saturation_v
        lit = counts_from_volts(v_sat * np.tanh(v_lit / v_sat), noise, p)
        dark = counts_from_volts(v_sat * np.tanh(v_dark / v_sat), drift + fast_noise(p, drift.shape, self.led_rng), p)
        probe = counts_from_volts(probe_volts(v_probe, pullup, p), drift + fast_noise(p, drift.shape, rng), p)
        current_a = leds.current_a(p, shared)
        sense_v = np.full(g.n_units, current_a.sum()) if shared else current_a
        if stuck_on is not None and stuck_on.any() and not shared:
            units = np.arange(g.n_units)
            others_on = [stuck_on & (units != i) for i in units]
            sense_v = np.array([leds.sense_a(p, on | (units == i)) if on.any() else current_a[i]
                                for i, on in zip(units, others_on, strict=True)])
        k = 1 if shared else g.n_units
        white = math.sqrt(p.sense_white_var_counts2) * self.led_rng.standard_normal(k)
        led = counts_from_volts(sense_v * p.sense_ohm, np.broadcast_to(white, (g.n_units,)), p)
        return LedSample(lit=lit, dark=dark, probe=probe, led=led)

    def _lit(self, relative: FloatArray, shared: bool = False) -> FloatArray:
        """The response scaled by the LEDs' light factors (unchanged without :attr:`leds`: 1.0 x r = r exactly)."""
        if self.leds is None:
            return relative
        return np.asarray(relative, dtype=np.float64) * self.leds.light_factor(self.params, shared)

    def _probe(self) -> tuple[np.random.Generator, FloatArray]:
        if self.probe_rng is None or self.pullup_ohm is None:
            raise ConfigError("Electronics: built without probe_rng, so it has no pull-up probe")
        return self.probe_rng, self.pullup_ohm

    def sample_block(self, relative: FloatArray) -> FloatArray:
        """Consecutive samples, counts, shape (n_samples, n_units), from responses of that shape."""
        relative = np.asarray(relative, dtype=np.float64)
        volts = volts_from_response(relative, self.gains, self.params)
        return counts_from_volts(volts, self.noise.next(relative.shape[0]), self.params)
