"""Sensor and link health: which units can be believed right now (docs/latency.md).

A unit that fails any check is *unhealthy*: the pipeline reports its zone ``UNKNOWN`` with the
reason, never ``SAFE``. Checks run on every frame, vectorised over units, from the frame's time
stamp and sequence number only (no wall clock), so a replay reproduces them bit for bit.

Per unit (``h`` = :class:`~circumsense.config.HealthConfig`):

- **rail**: the raw reading at or below ``h.rail_low_counts`` for ``h.rail_samples`` consecutive
  samples (a dead unit or a grounded input reads 0; so does a healthy dark unit hit by a negative
  spike, for one sample), or at or above ``h.rail_high_counts`` for ``h.rail_high_samples`` (1):
  the output caps near Vcc - 0.3 V, so full scale is never a healthy reading;
- **stuck, by the pull-up probe** (frames that carry ``probe_counts``, wire protocol v2): the
  firmware converts each channel a second time with the pin's internal pull-up on, which lifts a
  live input by the divider of its 1.2 kΩ load against the 20-50 kΩ pull-up, ≥ ~10 counts at
  readings up to ``h.probe_max_counts`` (450; 24-58 counts at a dark reading). There, a unit is
  stuck when

  * its reading, its probe and its previous reading are bit-identical (or there is no previous
    reading: a unit stuck from power-on), or its reading sits at the low rail with a probe that did
    not lift it: a frozen conversion or a grounded input, flagged on the very first such frame. A
    healthy unit gets there only if a spike of just the right size hits the probe *and* its reading
    repeats (~6e-6 per frame with 0.2 % spikes; benchmarks/bench_latency.py counts
    them): a short UNKNOWN; or
  * the probe went unanswered, ``|probe - reading| <= h.probe_silent_counts`` (4), in
    ``h.probe_frames`` (3) of the last ``h.probe_window`` (5) frames -- the median of 5 shifts at or
    below 4 counts: an input held by a stiff source (a short to a supply, a mux reading another
    node twice) whose conversions still differ by their noise. Flagged on the 3rd such frame and
    held while the majority lasts; a healthy unit needs 3 spikes in 5 frames to get there;

- **disconnected, by the pull-up probe**: the probe lifts the input by at least
  ``h.probe_open_frac`` (0.25) of the way to full scale at a reading up to ``h.probe_max_counts``
  (a connected load allows at most ~0.06, with the strongest, 20 kΩ pull-up, plus a 50-count spike),
  or to full scale itself at any reading below it (a connected output caps near Vcc - 0.3 V, so
  its probe cannot get there): nothing holds the pin -- an open input, an unplugged ring cable.
  Flagged on the first such frame;

- **stuck, by repetition** (the fallback where there is no probe -- protocol v1, CSV -- or it is
  not conclusive): ``h.stuck_samples`` bit-identical raw readings in a row. With ~1 count of white
  noise a healthy unit repeats a value n times with probability ≈ (2π σ²)^(-(n-1)/2) / √n, 3e-9 per
  sample for n = 20 at σ² = 1.07 counts²: a trade between false flags and delay, and 20 samples is
  200 ms at 100 Hz (20 ms at 1 kHz). Only a unit whose reading has changed at least once is checked
  (a *freeze* of a live unit): a noise-free synthetic input is constant from the start, and so is a
  unit stuck since power-on, which only the probe can tell apart. It also runs beside the probe: a
  reading that stops varying while its probe still moves is a fault of the firmware, not the input;
- **band**: the running median (fast path) beyond the calibrated peak, or below the dark level,
  by more than ``h.band_margin_frac`` of the calibrated band -- more (or less) light than any
  surface the unit was calibrated on can give;
- **jump** (frames without LED switching, protocols v1 and v2): at least ``h.jump_min_units``
  units of one ring stepping by ``h.jump_counts`` or more in the same direction between two
  consecutive samples: ambient light or a supply glitch, which an obstacle can hardly do to units
  looking 60° apart. With LED switching (v3) the reading is lit - dark, which cancels ambient
  light, and a narrowing lumen *does* move every unit at once, so the check is off there; light
  too bright to cancel shows in the dark conversion (``h.dark_max_counts``). The jumped units stay unhealthy until their
  running median (given ``fast_window + 1`` frames to settle) is back within ``h.jump_counts / 2``
  of the raw reading before the jump, at most ``h.jump_hold_s``;
- **missing**: a NaN reading (reported by the map as an invalid reading; no check needed here).

Per link (all units):

- a sequence-number gap losing more than ``h.max_frames_lost`` frames, a sequence number going
  backwards, or (through :meth:`HealthMonitor.set_link_health`) a rise of the link's CRC-error
  count or a disconnected port: unhealthy until ``h.link_recover_frames`` consecutive good frames;
- no frame at all: the map's ``stale_s`` makes every unit ``UNKNOWN`` (``Pipeline.poll``).

Recovery is automatic; every onset and recovery is logged on the ``circumsense.health`` logger.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from circumsense import health_kernel
from circumsense.calibration.curves import Curves
from circumsense.config import Config
from circumsense.fingerprint import led_window
from circumsense.messages import BoolArray, FloatArray, LinkStatus
from circumsense.ranging import curve_sign, reading_at_or_nearer

log = logging.getLogger("circumsense.health")

#: Set bits of every 16-bit history of the probe check (a popcount table).
_POPCOUNT = np.array([bin(i).count("1") for i in range(1 << 16)], dtype=np.int64)
#: A unit's last change "never" happened: far in the future, so it is never called stuck.
_NEVER = 2**62


def unit_list(units: list[int]) -> str:
    """``[0, 1, 2, 5]`` -> ``"units 0-2, 5"``; one unit -> ``"unit 5"`` (log lines stay one line at 512 units)."""
    if len(units) == 1:
        return f"unit {units[0]}"
    spans: list[str] = []
    start = prev = units[0]
    for u in [*units[1:], None]:
        if u is not None and u == prev + 1:
            prev = u
            continue
        spans.append(str(start) if start == prev else f"{start}-{prev}")
        if u is not None:
            start = prev = u
    return "units " + ", ".join(spans)


class HealthMonitor:
    """Streaming health checks for every unit of a configuration (the module docstring's checks).

    Parameters
    ----------
    config : Config
        ``config.health`` thresholds, ring membership of each unit.
    curves : Curves
        The units' calibrated curves, in unit order (for the band check).
    dark_reference_counts : ndarray, shape (n_units,), optional
        Each unit's dark level on the calibration stage (``fingerprint.dark_counts``; NaN: unmeasured):
        the dark-level check starts from it on the first frame, so a detector stuck before the session
        is caught too. Without it a unit's reference is its own first ``fingerprint_frames`` frames.
    """

    def __init__(self, config: Config, curves: Curves, dark_reference_counts: FloatArray | None = None) -> None:
        h = config.health
        self.h = h
        self.enabled = h.enabled
        n = config.n_units
        self.n_units = n
        sign = curve_sign(curves)
        margin = h.band_margin_frac * np.abs(curves.v_high - curves.v_low)
        floor = curves.floor_reading * sign
        # The brightest reading any tissue of [tissue] can give: its peak (or the band's top, where the
        # calibration saw no peak) scaled by the brightest tissue's reflectance.
        top = np.fmax(np.where(curves.rising, curves.v_high, curves.v_low) * sign, curves.peak_reading * sign)
        peak_limit = floor + config.tissue.scale_max * (top - floor) + margin  # above: brighter than any surface
        dark_limit = floor - margin  # signed reading below: darker than dark
        # The same test on the unsigned reading: outside [band_lo, band_hi].
        band_hi = np.where(sign > 0, peak_limit, -dark_limit)
        band_lo = np.where(sign > 0, dark_limit, -peak_limit)
        self._band_mid, self._band_half = 0.5 * (band_hi + band_lo), 0.5 * (band_hi - band_lo)
        # The probe vouches for readings up to probe_max_counts only: say so for a unit that can read
        # SAFE above that (a high-gain unit, or an inverted circuit whose safe readings are the high ones).
        warn_thr = reading_at_or_nearer(curves, config.zones.warning_mm)
        self.probe_blind_units = [u for u in range(n)
                                  if curves.ok[u] and (sign[u] < 0 or warn_thr[u] > h.probe_max_counts)]
        for u in self.probe_blind_units:
            log.warning("unit %d can read safe above health.probe_max_counts = %.0f counts (%s at the %.1f mm "
                        "warning distance): there the pull-up probe cannot vouch for it, and a stuck unit needs "
                        "%d identical readings", u, h.probe_max_counts,
                        "falling readings" if sign[u] < 0 else f"{warn_thr[u]:.0f} counts",
                        config.zones.warning_mm, h.stuck_samples)
        self._ring_of_unit = np.repeat(np.arange(len(config.rings)), [r.n_units for r in config.rings])
        # units of a ring that must jump together (a ring of one unit cannot tell a jump from an obstacle)
        need = np.array([min(h.jump_min_units, r.n_units) if r.n_units >= 2 else np.iinfo(np.int64).max
                         for r in config.rings])
        self._jump_need = need
        self._n_rings = len(config.rings)
        self._median_frames = config.filter.fast_window + 1
        self._frame = 0
        # The last valid raw reading, ADC conversion and probe reference: one array while they are the
        # same (frames without LED switching), so a frame updates it once (never written in place).
        self._prev_raw = self._prev_conversion = self._prev_reference = np.full(n, np.nan)
        self._none = np.zeros(n, dtype=bool)
        self._led_bad = self._dark_bad = self._none
        self._led_stays_on = False
        self.shared_line = config.led_line == "shared"  #: every LED on one line, one current for the line
        self._led_lo, self._led_hi = led_window(h, n, self.shared_line)
        # Each unit's dark level (LED off) on the calibration stage, or over the session's first frames where
        # the calibration has none: its reference.
        self._dark_ref_sum = np.zeros(n)
        self._dark_ref_frames = np.zeros(n, dtype=np.int64)
        self._dark_ref: FloatArray = np.full(n, np.nan)  # NaN until the unit's own frames have made it
        self._dark_ref_needed = h.fingerprint_frames
        self._dark_ref_pending = True  # some unit has no reference yet
        if dark_reference_counts is not None:
            calibrated = np.asarray(dark_reference_counts, dtype=np.float64)
            if calibrated.shape != (n,):
                raise ValueError(f"HealthMonitor: dark_reference_counts has shape {calibrated.shape}: expected ({n},)")
            self._dark_ref = np.where(np.isfinite(calibrated), calibrated, np.nan)
            self._dark_ref_pending = bool(np.isnan(self._dark_ref).any())
        self._dark_shift = np.zeros(n)
        self._dark_run = np.zeros(n, dtype=np.int64)
        self._dark_ok_run = np.zeros(n, dtype=np.int64)
        self._dark_moved = self._none
        # unit indices per ring, padded with n (a NaN slot) to the largest ring: the rings' medians at once
        sizes = [r.n_units for r in config.rings]
        self._ring_table = np.full((len(sizes), max(sizes)), n, dtype=np.intp)
        for ring in range(len(sizes)):
            members = np.flatnonzero(self._ring_of_unit == ring)
            self._ring_table[ring, :members.size] = members
        self._ring_width = max(sizes)
        self._ring_start = np.arange(len(sizes)) * self._ring_width
        self._dark_buf = np.full(n + 1, np.nan)
        # The flicker check: each unit's probe divider (the pull-up's share of the way to full scale, LED off)
        # over its first frames, and each ring's run of flickering frames and the time it stays unknown till.
        self._divider_buf = np.full((h.fingerprint_frames, n), np.nan)
        self._divider_frames = np.zeros(n, dtype=np.int64)
        self._divider: FloatArray = np.full(n, np.nan)
        self._divider_pending = True
        self._flicker_mean = np.full(n, np.nan)  # each unit's probe off its share, its running mean, counts
        self._flicker_alpha = 1.0 / config.filter.ma_window  # over the frames the readings are averaged over
        self._flicker = np.zeros(len(sizes))  # each ring's last flicker measure, counts (for the reason)
        self._flicker_run = np.zeros(len(sizes), dtype=np.int64)
        self._flicker_until = np.full(len(sizes), -np.inf)
        self._flicker_last_until = -math.inf  # the latest of them
        self._flicker_running = False  # some ring's run of flickering frames has begun
        self._flicker_bad = self._none
        self._last_led: FloatArray | None = None
        self._last_dark: FloatArray | None = None
        self._last_change = np.full(n, _NEVER, dtype=np.int64)  # frame of each unit's last change
        self._rail_run = np.zeros(n, dtype=np.int64)
        self._rail_high = np.zeros(n, dtype=bool)
        self._probe_hist = np.zeros(n, dtype=np.int64)  # bit k: the probe went unanswered k frames ago
        self._probe_frozen = np.zeros(n, dtype=bool)  # reading = probe = last reading (or a grounded input)
        self._probe_open = np.zeros(n, dtype=bool)  # lifted like an open input
        self._probe_bad = np.zeros(n, dtype=bool)
        self._last_probe = np.full(n, np.nan)
        self._jump_active = np.zeros(n, dtype=bool)
        self._jump_base = np.full(n, np.nan)
        self._jump_t = np.full(n, -math.inf)
        self._jump_frames = np.zeros(n, dtype=np.int64)
        self._last_seq: int | None = None
        self._link_reason = ""
        self._link_good_run = 0
        self._crc_seen: int | None = None
        self._link_pending = ""
        self._reasons: list[str] = [""] * n
        self._has_reason = np.zeros(n, dtype=bool)
        self._any_reason = False
        self.unhealthy: BoolArray = np.zeros(n, dtype=bool)
        #: The units failing their own checks (``unhealthy`` less the link's verdict), after :meth:`check`.
        self.unit_unhealthy: BoolArray = self.unhealthy
        #: Frames were lost (or the sequence went back) just before the last frame checked.
        self.data_gap = False
        # the compiled checks' constants, in health_kernel.health_step's order, and its scratch counts per ring
        self._kernel_constants = (
            float(h.rail_low_counts), float(h.rail_high_counts), int(h.rail_samples), int(h.rail_high_samples),
            int(h.stuck_samples), float(h.probe_max_counts), float(h.probe_silent_counts), (1 << h.probe_window) - 1,
            int(h.probe_frames), float(h.probe_open_frac), _POPCOUNT, self._band_mid, self._band_half,
            float(h.jump_counts), float(h.jump_hold_s), int(self._median_frames), self._ring_of_unit,
            np.asarray(self._jump_need, dtype=np.int64))
        self._up_count = np.zeros(self._n_rings, dtype=np.int64)
        self._down_count = np.zeros(self._n_rings, dtype=np.int64)
        if self.enabled:
            health_kernel.compile_kernel(self)  # now (or the cached machine code loaded), not at the first frame

    # --- link ---------------------------------------------------------------------------------------
    def set_link_health(self, link: LinkStatus | None) -> None:
        """Take the link's latest report; a new CRC error or a closed port flags the link at the next frame."""
        if link is None:
            return
        crc = int(link.crc_errors)
        if self._crc_seen is not None and crc > self._crc_seen:
            self._link_pending = f"link: {crc - self._crc_seen} corrupt frame(s) (CRC errors)"
        self._crc_seen = crc
        if not link.connected:
            self._link_pending = "link: port disconnected"

    @property
    def link_reason(self) -> str:
        """Why the link is not trusted now ("" if it is), including a report not yet seen by a frame."""
        return self._link_pending or self._link_reason

    def _link_step(self, seq: int) -> str:
        reason = self._link_pending
        self._link_pending = ""
        last = self._last_seq
        self.data_gap = False
        if last is not None:
            lost = seq - last - 1
            self.data_gap = lost != 0
            if lost < 0:
                reason = reason or f"link: sequence number went back from {last} to {seq}"
            elif lost > self.h.max_frames_lost:
                reason = reason or f"link: {lost} frame(s) lost before seq {seq}"
        self._last_seq = seq
        if reason:
            if not self._link_reason:
                log.warning("%s: all units unknown until %d good frames", reason, self.h.link_recover_frames)
            self._link_reason = reason
            self._link_good_run = 0
        elif self._link_reason:
            self._link_good_run += 1
            if self._link_good_run >= self.h.link_recover_frames:
                log.info("link recovered after %d good frames (was: %s)", self._link_good_run, self._link_reason)
                self._link_reason = ""
        return self._link_reason

    # --- per frame ----------------------------------------------------------------------------------
    def check(self, t_s: float, seq: int, raw_counts: FloatArray, fast_counts: FloatArray,
              valid: BoolArray, probe_counts: FloatArray | None = None, dark_counts: FloatArray | None = None,
              led_counts: FloatArray | None = None) -> BoolArray:
        """Run every check on one frame.

        Parameters
        ----------
        t_s : float
            Frame time, s.
        seq : int
            Frame sequence number (unwrapped).
        raw_counts : ndarray, shape (n_units,)
            The units' raw readings, counts (NaN = missing).
        fast_counts : ndarray, shape (n_units,)
            The running median of the fast path, counts (NaN during warm-up or when missing).
        valid : ndarray of bool, shape (n_units,)
            ``isfinite(raw_counts)``.
        probe_counts : ndarray, shape (n_units,), optional
            The units' pull-up probe conversions, counts (``RawFrame.probe_counts``); None when the
            source has no probe: the stuck check then falls back to repetition.
        dark_counts, led_counts : ndarray, shape (n_units,), optional
            With LED switching (wire protocol v3): each unit's conversion with its LED off and its LED
            current. ``raw_counts`` is then lit - dark; the rails and the repetition rule look at the
            ADC's own lit conversion, the probe at the dark one (it is taken with the LED off).

        Returns
        -------
        ndarray of bool, shape (n_units,)
            Unhealthy units (also in :attr:`unhealthy`; why in :meth:`reasons`).
        """
        if not self.enabled:
            return self.unhealthy
        h = self.h
        link_reason = self._link_step(seq)
        self._frame += 1
        frame = self._frame
        conversion = raw_counts if dark_counts is None else raw_counts + dark_counts  # the ADC's own (lit)
        reference = raw_counts if dark_counts is None else dark_counts  # what the pull-up probe shifts
        # LED switching: an LED that draws no current (or too much) cannot light its unit; a unit that reads
        # bright with its LED off is blinded by ambient light or held by something else.
        # One LED line: the window bounds the line's one current from below by one LED's minimum (the line
        # open, every LED dead) and from above by every LED's maximum; a single LED dying, shorting or
        # weakening moves it by a part of one share, which fingerprint.LedReference judges against its reference.
        if led_counts is None:
            self._led_bad = self._none
        else:
            self._led_bad = (led_counts < self._led_lo) | (led_counts > self._led_hi)
        # Every LED returns through one sense resistor and each current conversion lights one LED: more
        # than one unit reading high means an LED that should be dark is on during the others' -- one
        # that does not switch off, which lights its own unit's dark conversion too, so that unit's
        # lit - dark reads "nothing in view" whatever is there. Which one cannot be told for sure:
        # every unit on the sense input is unknown. (On one line every LED is meant to be on.)
        self._led_stays_on = (led_counts is not None and not self.shared_line
                              and int(np.count_nonzero(led_counts > h.led_max_counts)) >= 2)
        if self._led_stays_on:
            self._led_bad = np.ones(self.n_units, dtype=bool)
        self._dark_bad = dark_counts >= h.dark_max_counts if dark_counts is not None else self._none
        if dark_counts is not None:
            self._dark_level(dark_counts)
            self._dark_bad = self._dark_bad | self._dark_moved
        self._last_led, self._last_dark = led_counts, dark_counts
        kernel = health_kernel.KERNEL
        if kernel is not None:  # the same checks compiled, unit by unit (circumsense.health_kernel)
            bad, rail, repeated, band = self._checks_compiled(kernel, t_s, frame, raw_counts, fast_counts, valid,
                                                              conversion, reference, probe_counts, dark_counts)
        else:
            bad, rail, repeated, band = self._checks(t_s, frame, raw_counts, fast_counts, valid, conversion,
                                                     reference, probe_counts, dark_counts)
        if dark_counts is not None and probe_counts is not None:  # after the probe's verdicts on this frame
            self._flickers(t_s, dark_counts, probe_counts, rail)
            if self._flicker_bad is not self._none:
                bad = bad | self._flicker_bad
        elif self._flicker_bad is not self._none:
            self._flicker_bad = self._none
        self.unit_unhealthy = bad  # the units' own checks, without the link's verdict
        if link_reason:
            bad = np.ones(self.n_units, dtype=bool)
        self._update_reasons(bad, rail, repeated, band, link_reason, conversion, reference, fast_counts, frame)
        self.unhealthy = bad
        return bad

    def _dark_level(self, dark: FloatArray) -> None:
        """The dark-level check (module docstring): a unit whose LED-off conversion moved from its reference
        (its calibrated dark level, or its level over the session's first frames) by more than
        ``h.dark_shift_max_counts``, the ring's common change taken out, for ``h.dark_shift_frames`` frames
        in a row."""
        h = self.h
        if self._dark_ref_pending:
            # each unit's reference from its own present, not bright frames: one unit missing or bright
            # from power-on must not leave the others unchecked (the ring's median skips units without)
            take = np.isnan(self._dark_ref) & np.isfinite(dark) & (dark < h.dark_max_counts)
            self._dark_ref_sum += np.where(take, dark, 0.0)
            self._dark_ref_frames += take
            done = np.isnan(self._dark_ref) & (self._dark_ref_frames >= self._dark_ref_needed)
            if np.count_nonzero(done):
                self._dark_ref = np.where(done, self._dark_ref_sum / np.maximum(self._dark_ref_frames, 1),
                                          self._dark_ref)
                self._dark_ref_pending = bool(np.isnan(self._dark_ref).any())
        # The reference never follows the level: a reference that followed it down (to forgive light that
        # was there when it was taken) followed a detector stuck below it too, and read safe (review:
        # a lamp on every unit, one stuck at 60 counts, then the lamp off: 349 false-safe frames of 440).
        # A calibrated reference is taken on the stage, not in the session's first light.
        d = dark - self._dark_ref  # NaN where the unit has no reference yet: no verdict, not in the median
        table, count = self._ring_sorted(d)
        lo = self._ring_start + np.maximum(count - 1, 0) // 2
        common = np.where(count > 0, 0.5 * (table[lo] + table[lo + (count + 1) % 2]), 0.0)  # each ring's median
        self._dark_shift = d - common[self._ring_of_unit]  # signed, for the reason
        shift = np.abs(self._dark_shift)
        # Entry beyond the limit for dark_shift_frames frames; exit only back within half of it for as
        # many: a level sitting near the limit must not flicker between unknown and a reading of nothing.
        out = shift > h.dark_shift_max_counts  # NaN compares False
        back = shift <= 0.5 * h.dark_shift_max_counts
        # a frame without a verdict (the unit's dark conversion missing) holds both runs: alternate missing
        # conversions must not keep a stuck unit from ever reaching dark_shift_frames (review: 165 false
        # safes with every 2nd dark conversion NaN)
        verdict = np.isfinite(shift)
        self._dark_run = np.where(out, self._dark_run + 1, np.where(verdict, 0, self._dark_run))
        self._dark_ok_run = np.where(back, self._dark_ok_run + 1, np.where(verdict, 0, self._dark_ok_run))
        self._dark_moved = (self._dark_moved & (self._dark_ok_run < h.dark_shift_frames)) | \
            (self._dark_run >= h.dark_shift_frames)

    def _ring_sorted(self, values: FloatArray) -> tuple[FloatArray, np.ndarray]:
        """Each ring's ``values`` sorted, NaN (missing, or a shorter ring's padding) last: one sort of a (rings,
        largest ring) table, flattened; and the count of numbers in each ring."""
        self._dark_buf[:-1] = values
        table = np.sort(self._dark_buf[self._ring_table], axis=1).ravel()
        return table, self._ring_width - np.isnan(table).reshape(-1, self._ring_width).sum(axis=1)

    def _ring_second_largest(self, values: FloatArray) -> FloatArray:
        """Each ring's second largest of ``values`` (NaN left out; a ring with one number: it; none: NaN)."""
        table, count = self._ring_sorted(values)
        return np.where(count > 0, table[self._ring_start + np.maximum(count - 2, 0)], np.nan)

    def _flickers(self, t_s: float, dark: FloatArray, probe: FloatArray, rail: BoolArray) -> None:
        """The flicker check (docs/safety.md, "Flickering light"). lit - dark cancels only a light that holds
        still between a unit's dark and lit conversions (~0.36 ms apart); one that flickers faster than the
        frames (a PWM-dimmed lamp, in step with the frame rate or not) leaves its change in the reading. The
        probe is the conversion after the dark one, 107 µs later, with the LED still off: its shift from the
        dark one is the pull-up's, ``divider x (full scale - dark)``, plus the light's change in those 107 µs.
        Each unit's divider is its median over its first ``fingerprint_frames`` frames; a unit whose probe
        another check explains (open, frozen, unanswered, at a rail) or that is bright with its LED off has no
        say. A ring whose
        second-most-moved unit (of two units the lesser; a lone unit: itself) is off its expected
        shift, on the running mean over the ``ma_window`` frames the readings are averaged over (what a
        flicker leaves in them; a noisy unit's noise it averages out), by more than ``h.flicker_max_counts``
        -- or on the frame alone by more than three times that -- for ``h.dark_shift_frames`` frames in a row
        is unknown, every unit of it (the light is the ring's; each unit's phase differs), until it has been
        back within for ``h.flicker_hold_s``. A flicker at a multiple of 1 / 107 µs (9.35 kHz) moves no probe: that one
        the dark-level check sees (each unit is converted in its own slot of the frame, at its own phase)."""
        h = self.h
        full = h.rail_high_counts
        if self._divider_pending:
            take = np.isfinite(dark) & np.isfinite(probe) & (dark < h.dark_max_counts) & (self._divider_frames <
                                                                                        h.fingerprint_frames)
            rows = np.minimum(self._divider_frames, h.fingerprint_frames - 1)
            units = np.flatnonzero(take)
            self._divider_buf[rows[units], units] = (probe[units] - dark[units]) / (full - dark[units])
            self._divider_frames += take
            done = np.isnan(self._divider) & (self._divider_frames >= h.fingerprint_frames)
            if done.any():
                self._divider = np.where(done, np.median(self._divider_buf, axis=0), self._divider)
                self._divider_pending = bool(np.isnan(self._divider).any())
        # A unit whose probe another check explains (open, frozen, unanswered, at a rail), or that is bright with
        # its LED off (its probe compressed by the output's cap), has no say: NaN, and its mean starts again after.
        explained = self._probe_bad | rail | (dark >= h.dark_max_counts)
        moved = np.where(explained, np.nan, probe - dark - self._divider * (full - dark))  # NaN also: no reference
        mean = self._flicker_mean
        step = mean + self._flicker_alpha * (moved - mean)
        total = float(step.sum())
        if math.isnan(total):  # a fresh mean starts at its value, a missing conversion holds it
            step = np.where(np.isnan(mean), moved, np.where(np.isnan(moved), mean, step))
            step[explained] = np.nan
        self._flicker_mean = step
        limit = h.flicker_max_counts
        # A deep flicker shows on its first frames, before the mean has taken it in: three times the limit on this
        # frame alone (5 counts of noise on each conversion, ~7 on the difference, get there on two units of four
        # on ~0.07 % of frames, twice in a row ~5e-7). With every unit measured and within both limits no ring
        # is over and no run is going: nothing to rank (the usual frame).
        if math.isnan(total) or self._flicker_running or float(np.abs(step).max()) > limit \
                or float(np.abs(moved).max()) > 3.0 * limit:
            measure = self._ring_second_largest(np.abs(step))
            now = self._ring_second_largest(np.abs(moved))
            over = (measure > limit) | (now > 3.0 * limit)  # NaN compares False
            measure = np.fmax(measure, now)
            self._flicker_run = np.where(over, self._flicker_run + 1,
                                         np.where(np.isnan(measure), self._flicker_run, 0))
            self._flicker_running = bool(self._flicker_run.any())
            entered = self._flicker_run >= h.dark_shift_frames
            if entered.any():
                self._flicker = np.where(entered, measure, self._flicker)
                self._flicker_until = np.where(entered, t_s + h.flicker_hold_s, self._flicker_until)
                self._flicker_last_until = float(self._flicker_until.max())
        if t_s < self._flicker_last_until:
            held = t_s < self._flicker_until
            self._flicker_bad = held[self._ring_of_unit]
        else:
            self._flicker_bad = self._none

    def _checks_compiled(self, kernel: Any, t_s: float, frame: int, raw_counts: FloatArray, fast_counts: FloatArray,
                         valid: BoolArray, conversion: FloatArray, reference: FloatArray,
                         probe_counts: FloatArray | None, dark_counts: FloatArray | None
                         ) -> tuple[BoolArray, BoolArray, BoolArray, BoolArray]:
        """:meth:`_checks` by :data:`circumsense.health_kernel.KERNEL` (the state arrays updated in place)."""
        n = self.n_units
        if self._prev_conversion is self._prev_raw:  # three arrays from here: the kernel writes each
            self._prev_conversion = self._prev_raw.copy()
        if self._prev_reference is self._prev_raw or self._prev_reference is self._prev_conversion:
            self._prev_reference = self._prev_raw.copy()
        if probe_counts is not None:
            self._last_probe = probe_counts
        bad, rail, repeated, band = np.empty((4, n), dtype=bool)  # rows: contiguous, each its own verdict
        extra = self._led_bad | self._dark_bad  # the LED and dark checks (v3 frames), numpy's
        c = np.ascontiguousarray
        kernel(c(raw_counts), c(fast_counts), c(valid), c(conversion), c(reference),
               c(raw_counts if probe_counts is None else probe_counts), probe_counts is not None, dark_counts is None,
               float(t_s), frame, extra, *self._kernel_constants, self._up_count, self._down_count,
               self._prev_raw, self._prev_conversion, self._prev_reference, self._last_change, self._rail_run,
               self._rail_high, self._probe_hist, self._probe_frozen, self._probe_open, self._probe_bad,
               self._jump_active, self._jump_base, self._jump_t, self._jump_frames, bad, rail, repeated, band)
        return bad, rail, repeated, band

    def _checks(self, t_s: float, frame: int, raw_counts: FloatArray, fast_counts: FloatArray, valid: BoolArray,
                conversion: FloatArray, reference: FloatArray, probe_counts: FloatArray | None,
                dark_counts: FloatArray | None) -> tuple[BoolArray, BoolArray, BoolArray, BoolArray]:
        """The per-unit checks of one frame: (unhealthy before the link's verdict, rail, repeated, band)."""
        h = self.h
        prev = self._prev_raw
        step = raw_counts - prev  # NaN where either sample is missing
        self._last_change[np.abs(conversion - self._prev_conversion) > 0.0] = frame  # NaN compares False
        if probe_counts is not None:
            self._probe(reference, probe_counts, self._prev_reference, conversion, self._prev_conversion)
        else:  # no probe evidence: its runs start again
            self._probe_hist[:] = 0
            self._probe_frozen[:] = self._probe_open[:] = self._probe_bad[:] = False
        self._rail_high = conversion >= h.rail_high_counts
        at_rail = (conversion <= h.rail_low_counts) | self._rail_high
        self._rail_run = np.where(at_rail, self._rail_run + 1, 0)
        band = np.abs(fast_counts - self._band_mid) > self._band_half  # NaN: False
        if dark_counts is None:  # with LED switching lit - dark cancels ambient light: no jump to fear
            self._jumps(t_s, step, fast_counts)
        self._prev_raw = np.where(valid, raw_counts, prev)
        if conversion is raw_counts and self._prev_conversion is prev:
            self._prev_conversion = self._prev_raw
        else:
            self._prev_conversion = np.where(valid, conversion, self._prev_conversion)
        if reference is raw_counts and self._prev_reference is prev:
            self._prev_reference = self._prev_raw
        else:
            self._prev_reference = np.where(valid, reference, self._prev_reference)
        rail = (self._rail_run >= h.rail_samples) | (self._rail_high & (self._rail_run >= h.rail_high_samples))
        repeated = (frame - self._last_change) >= h.stuck_samples - 1
        bad = rail | repeated | self._probe_bad | band | self._jump_active | self._led_bad | self._dark_bad
        return bad, rail, repeated, band

    def _probe(self, raw: FloatArray, probe: FloatArray, prev: FloatArray, conversion: FloatArray,
               prev_conversion: FloatArray) -> None:
        """The pull-up probe checks (module docstring) on one frame.

        ``raw`` is the conversion the probe follows (the reading; with LED switching the dark one) and
        ``prev`` the last frame's; ``conversion`` is the ADC's own (lit) reading and ``prev_conversion``
        the last frame's. A frozen conversion returns one value to every conversion: with LED
        switching, the lit one, the dark one and the probe all equal the last lit reading.
        """
        h = self.h
        self._last_probe = probe
        shift = probe - raw
        in_range = raw <= h.probe_max_counts
        quiet = in_range & (np.abs(shift) <= h.probe_silent_counts)  # NaN compares False: no evidence
        self._probe_hist = ((self._probe_hist << 1) | quiet) & ((1 << h.probe_window) - 1)
        # Frozen: every conversion returns the last one. Without LED switching ``conversion`` is
        # ``raw``; with it the lit conversion must equal the dark one too: a healthy unit's dark level
        # repeats often (~1 count of noise), and a spike on its probe can meet it.
        repeats = (conversion == raw) & (conversion == prev_conversion)
        self._probe_frozen = quiet & (probe == raw) & (repeats | (raw <= h.rail_low_counts) | np.isnan(prev))
        full = h.rail_high_counts
        self._probe_open = (in_range & (shift >= h.probe_open_frac * (full - raw))) | ((probe >= full) & (raw < full))
        self._probe_bad = self._probe_frozen | self._probe_open | (_POPCOUNT[self._probe_hist] >= h.probe_frames)

    def _jumps(self, t_s: float, step: FloatArray, fast: FloatArray) -> None:
        """Track jumps (module docstring): a held jump ends when the readings are back or it expires;
        a new one needs a step of ``jump_counts`` on enough units of one ring, in one direction."""
        h = self.h
        active = self._jump_active
        if np.count_nonzero(active):
            self._jump_frames[active] += 1
            # The median needs fast_window + 1 frames to show the new level and to drop a short flash.
            settled = self._jump_frames > self._median_frames
            back = settled & (np.abs(fast - self._jump_base) <= 0.5 * h.jump_counts)  # NaN: not back
            expired = (t_s - self._jump_t) > h.jump_hold_s
            active &= ~(back | expired)
        if not np.count_nonzero(np.abs(step) >= h.jump_counts):  # NaN compares False
            return
        for direction in (step >= h.jump_counts, step <= -h.jump_counts):
            per_ring = np.bincount(self._ring_of_unit, weights=direction, minlength=self._n_rings)
            new = direction & (per_ring >= self._jump_need)[self._ring_of_unit] & ~active
            self._jump_base = np.where(new, self._prev_raw, self._jump_base)
            self._jump_t = np.where(new, t_s, self._jump_t)
            self._jump_frames[new] = 0
            active |= new

    def _update_reasons(self, bad: BoolArray, rail: BoolArray, repeated: BoolArray, band: BoolArray,
                        link_reason: str, conversion: FloatArray, reference: FloatArray, fast: FloatArray,
                        frame: int) -> None:
        """Reasons in words. ``conversion`` is the ADC's own (lit) reading, ``reference`` the one the
        pull-up probe follows (the dark one with LED switching, else the reading itself)."""
        n_bad = np.count_nonzero(bad)
        if not (n_bad or self._any_reason):  # the usual frame: every unit healthy now and before
            return
        h = self.h
        raw = conversion
        old = self._reasons
        changed = np.flatnonzero(bad | self._has_reason)
        onsets: dict[str, list[int]] = {}
        recoveries: dict[str, list[int]] = {}
        for u in changed.tolist():
            if not bad[u]:
                reason = ""
            elif link_reason:
                reason = link_reason
            elif self._led_stays_on and self._last_led is not None:
                high = np.flatnonzero(self._last_led > h.led_max_counts)
                # the one-line firmware sends the line's one current in every unit's field
                one_line = self.n_units >= 2 and bool(np.all(self._last_led == self._last_led[0]))
                hint = ("; every unit reads the same current, as firmware built with LED_SHARED=1 sends: if "
                        "yours is, set sampling.led_line = \"shared\"" if one_line else "")
                reason = (f"LED or optics: an LED stays lit: the LED current reads above {h.led_max_counts:.0f} "
                          f"counts on {unit_list(high.tolist())} with one LED meant to be on (a shorted LED "
                          f"driver or pin? it hides what its unit sees); every unit on the sense input is "
                          f"unknown{hint}")
            elif self._led_bad[u] and self._last_led is not None and self.shared_line:
                reason = (f"LED or optics: the LED line's current {self._last_led[u]:.0f} counts, expected "
                          f"{self._led_lo:.0f}-{self._led_hi:.0f} for {self.n_units} LEDs "
                          "(the line open, its LEDs dead, or shorted)")
            elif self._led_bad[u] and self._last_led is not None:
                reason = (f"LED or optics: LED current {self._last_led[u]:.0f} counts, expected "
                          f"{h.led_min_counts:.0f}-{h.led_max_counts:.0f} (a dead, open or shorted LED, or its wire)")
            elif self._probe_open[u]:  # the probe's verdicts first: they name the fault, a rail only its symptom
                reason = (f"disconnected: the pull-up lifts the input from {reference[u]:.0f} to "
                          f"{self._last_probe[u]:.0f} counts (an open input: cable unplugged?)")
            elif self._probe_frozen[u] and reference[u] <= h.rail_low_counts:
                reason = (f"no signal: input held at {reference[u]:.0f} counts, the pull-up probe cannot lift it "
                          "(shorted to ground?)")
            elif self._probe_frozen[u]:
                reason = (f"stuck: every conversion and the pull-up probe at {raw[u]:.0f} counts, as on the "
                          "last frame (a frozen conversion)")
            elif rail[u] and self._rail_high[u]:
                reason = f"saturated: {h.rail_high_samples}+ samples at full scale ({raw[u]:.0f} counts)"
            elif self._last_dark is not None and self._last_dark[u] >= h.dark_max_counts:
                reason = (f"bright with the LED off: {self._last_dark[u]:.0f} counts, expected < "
                          f"{h.dark_max_counts:.0f} (ambient light, a stuck detector, or an input held high)")
            elif self._flicker_bad[u]:
                reason = (f"ambient light flickering: a unit's LED-off conversions 107 us apart differ by "
                          f"{self._flicker[self._ring_of_unit[u]]:.0f} counts more than its pull-up probe's "
                          f"shift (limit {h.flicker_max_counts:g}): a light changing faster than lit - dark "
                          "cancels (a PWM-dimmed or flickering lamp); every unit of the ring")
            elif self._dark_moved[u] and self._last_dark is not None:
                reason = (f"dark level moved: {self._last_dark[u]:.0f} counts with the LED off against "
                          f"its reference {self._dark_ref[u]:.0f} ({self._dark_shift[u]:+.0f} with the "
                          f"ring's common "
                          f"change taken out, more than {h.dark_shift_max_counts:g}): a detector stuck at a "
                          "constant current, or light on this unit alone")
            elif rail[u]:
                reason = (f"no signal: {h.rail_samples}+ samples at the low rail ({raw[u]:.0f} counts): dead unit, "
                          "broken wire or grounded input")
            elif self._probe_bad[u]:
                unanswered = int(self._probe_hist[u]).bit_count()
                reason = (f"stuck: the pull-up probe went unanswered in {unanswered} of the last "
                          f"{h.probe_window} frames ({raw[u]:.0f} counts; a live input shifts by >= ~10)")
            elif repeated[u]:
                reason = f"stuck: {frame - self._last_change[u] + 1} identical readings ({raw[u]:.0f} counts)"
            elif band[u]:
                reason = f"out of calibrated band: median {fast[u]:.0f} counts beyond the peak or dark level"
            else:
                reason = (f"implausible jump: >= {h.jump_counts:.0f} counts on several units at once "
                          "(ambient light or supply)")
            if reason and not old[u]:
                onsets.setdefault(reason.split(":")[0] if link_reason else reason, []).append(u)
            elif old[u] and not reason:
                recoveries.setdefault(old[u], []).append(u)
            old[u] = reason
        self._has_reason = bad.copy()
        self._any_reason = bool(n_bad)
        for reason, units in onsets.items():
            log.warning("%s unknown: %s", unit_list(units), link_reason or reason)
        for reason, units in recoveries.items():
            log.info("%s recovered (was: %s)", unit_list(units), reason)

    def reasons(self) -> list[str]:
        """Why each unit is unhealthy ("" for a healthy one), after the last :meth:`check`."""
        return self._reasons
