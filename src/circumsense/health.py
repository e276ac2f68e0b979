"""Sensor and link health: which units can be believed right now (SPEC §8, docs/latency.md).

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
    repeats (~6e-6 per frame with the SPEC's 0.2 % spikes; benchmarks/bench_latency.py counts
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
- **jump**: at least ``h.jump_min_units`` units of one ring stepping by ``h.jump_counts`` or more
  in the same direction between two consecutive samples: ambient light or a supply glitch, which
  an obstacle cannot do to units looking 60° apart. The jumped units stay unhealthy until their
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
from typing import Protocol

import numpy as np

from circumsense.calibration import Calibration
from circumsense.config import Config
from circumsense.filtering.ring import SMALL, any_true, finite_max, finite_min
from circumsense.mapping.decision import signed_reading_thresholds
from circumsense.messages import FloatArray

log = logging.getLogger("circumsense.health")

BoolArray = np.ndarray

#: 0.0 as a 0-d float64 array: a ufunc takes it without the per-call conversion of a Python float.
_ZERO = np.array(0.0)


class LinkStatus(Protocol):
    """What the health monitor reads from a link report (``circumsense.io.serial_source.LinkHealth``)."""

    @property
    def crc_errors(self) -> int: ...

    @property
    def connected(self) -> bool: ...


#: Set bits of every 16-bit history of the probe check (the vectorised path's popcount).
_POPCOUNT = np.array([bin(i).count("1") for i in range(1 << 16)], dtype=np.int64)


def _all_responded(raw: list[float], probe: list[float], silent: float, frac: float, full: float) -> bool:
    """Every input moved with its pull-up, and none like an open one (a plain loop: the cheapest test)."""
    a, b = frac * full, 1.0 - frac  # p - r < frac (full - r)  <=>  p < frac full + (1 - frac) r
    for r, p in zip(raw, probe, strict=True):
        if not (silent < abs(p - r) and p < a + b * r and p < full):  # NaN fails: the full loop decides
            return False
    return True


class HealthMonitor:
    """Streaming health checks for every unit of a configuration.

    Parameters
    ----------
    config : Config
        ``config.health`` thresholds, ring membership of each unit.
    calibration : Calibration
        The units' calibrations, in unit order (for the band check).
    """

    def __init__(self, config: Config, calibration: Calibration) -> None:
        h = config.health
        self.h = h
        self.enabled = h.enabled
        n = config.n_units
        self.n_units = n
        a = calibration.arrays()
        rising_is_near = np.asarray(a.k_per_mm) < 0
        self._sign = np.where(rising_is_near, 1.0, -1.0)
        v_near = np.where(rising_is_near, a.v_high, a.v_low)
        margin = h.band_margin_frac * np.abs(np.asarray(a.v_high) - np.asarray(a.v_low))
        peak_limit = v_near * self._sign + margin  # signed reading above this: brighter than any surface
        dark_limit = np.asarray(a.epsilon) * self._sign - margin  # signed reading below: darker than dark
        # The same test on the unsigned reading: outside [band_lo, band_hi].
        band_hi = np.where(self._sign > 0, peak_limit, -dark_limit)
        band_lo = np.where(self._sign > 0, dark_limit, -peak_limit)
        self._band_mid, self._band_half = 0.5 * (band_hi + band_lo), 0.5 * (band_hi - band_lo)
        # The probe vouches for readings up to probe_max_counts only: say so for a unit that can read
        # SAFE above that (a high-gain unit, or an inverted circuit whose safe readings are the high ones).
        sign, warn_thr = signed_reading_thresholds(calibration, config.zones.warning_mm)
        self.probe_blind_units = [u for u in range(n) if sign[u] < 0 or warn_thr[u] > h.probe_max_counts]
        for u in self.probe_blind_units:
            log.warning("unit %d can read safe above health.probe_max_counts = %.0f counts (%s at the %.1f mm "
                        "warning distance): there the pull-up probe cannot vouch for it, and a stuck unit needs "
                        "%d identical readings", u, h.probe_max_counts,
                        "falling readings" if sign[u] < 0 else f"{warn_thr[u]:.0f} counts",
                        config.zones.warning_mm, h.stuck_samples)
        # Bounds of the band screen in check(): inside [max band_lo, min band_hi], shrunk by a margin far
        # above the rounding of |fast - mid| > half, no unit can be out of its band.
        screen_margin = 1e-9 * (1.0 + float(np.max(np.abs(np.concatenate([band_lo, band_hi])))))
        self._band_screen_lo = float(np.max(band_lo)) + screen_margin
        self._band_screen_hi = float(np.min(band_hi)) - screen_margin
        ring_of_unit = np.repeat(np.arange(len(config.rings)), [r.n_units for r in config.rings])
        self._ring_masks = [ring_of_unit == r for r in range(len(config.rings))]
        self._ring_min = [min(h.jump_min_units, r.n_units) if r.n_units >= 2 else 0 for r in config.rings]
        self._prev_raw = np.full(n, np.nan)
        self._rail_run = np.zeros(n, dtype=np.int64)
        self._rail_high = np.zeros(n, dtype=bool)
        # Per unit: consecutive frames without a response to the pull-up probe, and whether this frame's
        # reading = probe = previous reading (or a grounded input); lists at a few units, arrays beyond.
        self._probe_hist: list[int] | np.ndarray = [0] * n  # bit k: unanswered k frames ago
        self._probe_frozen: list[bool] | np.ndarray = [False] * n
        self._probe_open: list[bool] | np.ndarray = [False] * n  # lifted like an open input
        self._last_probe = np.full(n, np.nan)
        self._probe_bad = np.zeros(n, dtype=bool)
        self._probe_running = False  # some unit's history holds an unanswered frame
        self._probe_any = False
        # Frame number of each unit's last change; "never" is far in the future, so a unit whose
        # reading has never changed is never called stuck.
        self._last_change: list[int] | np.ndarray = (
            [2**62] * n if n <= SMALL else np.full(n, 2**62, dtype=np.int64))
        self._frame = 0
        self._rail_any = self._jump_any = self._any_bad = False
        self._none = np.zeros(n, dtype=bool)
        self._jump_active = np.zeros(n, dtype=bool)
        self._jump_base = np.full(n, np.nan)
        self._jump_t = np.full(n, -math.inf)
        self._jump_frames = np.zeros(n, dtype=np.int64)
        self._median_frames = config.filter.fast_window + 1
        self._last_seq: int | None = None
        self._link_reason = ""
        self._link_good_run = 0
        self._crc_seen: int | None = None
        self._link_pending = ""
        self._reasons: list[str] = [""] * n
        self.unhealthy: BoolArray = np.zeros(n, dtype=bool)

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
        if last is not None:
            lost = seq - last - 1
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
              all_finite: bool | None = None, probe_counts: FloatArray | None = None) -> BoolArray:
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
        all_finite : bool, optional
            Whether every raw reading is finite, if the caller knows (it saves a test per frame).
        probe_counts : ndarray, shape (n_units,), optional
            The units' pull-up probe conversions, counts (``RawFrame.probe_counts``); None when the
            source has no probe: the stuck check then falls back to repetition.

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
        prev = self._prev_raw
        small = self.n_units <= SMALL
        # Each check first asks "anything at all?" with one reduction: at a few units numpy's
        # per-call overhead, not the arithmetic, is the cost, and the answer is almost always no.
        last_change = self._last_change
        if small:  # a plain loop: cheaper than the four numpy calls below at a few units
            raw_list, prev_list = raw_counts.tolist(), prev.tolist()
            max_step = 0.0
            for u, (r, q) in enumerate(zip(raw_list, prev_list, strict=True)):
                d = abs(r - q)
                if d > 0.0:  # NaN (either sample missing) compares False
                    last_change[u] = frame
                    max_step = max(max_step, d)
            stuck_any = frame - min(last_change) >= h.stuck_samples - 1
        else:
            abs_step = np.abs(raw_counts - prev)  # NaN where either sample is missing
            assert isinstance(last_change, np.ndarray)  # an array beyond SMALL units (__init__)
            np.copyto(last_change, frame, where=abs_step > _ZERO)  # NaN compares False
            stuck_any = frame - int(np.min(last_change)) >= h.stuck_samples - 1
            max_step = float(np.fmax.reduce(abs_step, initial=0.0))
        if probe_counts is not None:
            self._probe(raw_counts, probe_counts, prev, (raw_list, prev_list) if small else None)
        elif self._probe_any:
            self._probe_none()
        if all_finite is None:
            all_finite = math.isfinite(sum(raw_list) if small else float(np.sum(raw_counts)))  # NaN, inf propagate
        if all_finite and small:
            lo, hi = min(raw_list), max(raw_list)
        else:
            lo, hi = finite_min(raw_counts), finite_max(raw_counts)
        if lo <= h.rail_low_counts or hi >= h.rail_high_counts or self._rail_any:
            self._rail_high = raw_counts >= h.rail_high_counts
            at_rail = (raw_counts <= h.rail_low_counts) | self._rail_high
            self._rail_run = np.where(at_rail, self._rail_run + 1, 0)
            self._rail_any = any_true(at_rail)
        # Screen first: a fast reading inside every unit's band (with a margin covering the rounding
        # of the exact test) cannot fail it, so the exact per-unit test runs only near a band edge.
        band: BoolArray | None = None
        if self.n_units <= SMALL:  # one list for both ends
            fast_list = [v for v in fast_counts.tolist() if v == v]
            near_edge = bool(fast_list) and (min(fast_list) < self._band_screen_lo
                                             or max(fast_list) > self._band_screen_hi)
        else:
            near_edge = finite_min(fast_counts) < self._band_screen_lo or finite_max(fast_counts) > self._band_screen_hi
        if near_edge:
            band = np.abs(fast_counts - self._band_mid) > self._band_half  # NaN: False
            band_any = any_true(band)
        else:
            band_any = False
        if self._jump_any or max_step >= h.jump_counts:
            self._jumps(t_s, raw_counts - prev, fast_counts)
        if all_finite:
            np.copyto(prev, raw_counts)
        else:
            np.copyto(prev, raw_counts, where=np.isfinite(raw_counts))
        if not (stuck_any or self._rail_any or band_any or self._jump_any or link_reason or self._any_bad
                or self._probe_any):
            self.unhealthy = self._none
            return self._none  # the common frame
        if band is None:
            band = self._none
        rail = (self._rail_run >= h.rail_samples) | (self._rail_high & (self._rail_run >= h.rail_high_samples))
        stuck = ((frame - np.asarray(last_change)) >= h.stuck_samples - 1) | self._probe_bad
        bad = rail | stuck | band | self._jump_active
        if link_reason:
            bad = np.ones(self.n_units, dtype=bool)
        self._update_reasons(bad, rail, stuck, band, link_reason, raw_counts, fast_counts, frame)
        self._any_bad = any_true(bad)
        self.unhealthy = bad
        return bad

    def _probe(self, raw: FloatArray, probe: FloatArray, prev: FloatArray,
               lists: tuple[list[float], list[float]] | None = None) -> None:
        """The pull-up probe checks (module docstring) on one frame; before ``prev`` takes this frame.

        ``lists``: ``raw`` and ``prev`` as lists, when the caller has them already (a few units).
        """
        h = self.h
        self._last_probe = probe
        top, silent, low, need = h.probe_max_counts, h.probe_silent_counts, h.rail_low_counts, h.probe_frames
        full, frac, mask = h.rail_high_counts, h.probe_open_frac, (1 << h.probe_window) - 1
        if self.n_units > SMALL:  # vectorised; below, a list loop beats numpy's per-call overhead
            shift = probe - raw
            limit = frac * (full - raw)
            if not (self._probe_running or self._probe_any) and not (
                    float(np.fmin.reduce(np.abs(shift), initial=np.inf)) <= silent
                    or float(np.fmax.reduce(shift - limit, initial=-np.inf)) >= 0.0
                    or float(np.fmax.reduce(probe, initial=-np.inf)) >= full):
                return  # the common frame: every input responded, none like an open one (NaN: no evidence)
            in_range = raw <= top
            quiet = in_range & (np.abs(shift) <= silent)  # NaN compares False: no evidence
            hist_a = ((np.asarray(self._probe_hist, dtype=np.int64) << 1) | quiet) & mask
            frozen_a = quiet & (probe == raw) & ((raw == prev) | (raw <= low) | np.isnan(prev))
            open_a = (in_range & (shift >= limit)) | ((probe >= full) & (raw < full))
            bad_a = frozen_a | open_a | (_POPCOUNT[hist_a] >= need)
            self._probe_hist, self._probe_frozen, self._probe_open = hist_a, frozen_a, open_a
            self._probe_running = any_true(hist_a != 0)
            any_bad = any_true(bad_a)
            if any_bad or self._probe_any:
                self._probe_bad = bad_a
            self._probe_any = any_bad
            return
        raw_list, prev_list = lists if lists is not None else (raw.tolist(), prev.tolist())
        probe_list = probe.tolist()
        if not (self._probe_running or self._probe_any) and _all_responded(raw_list, probe_list, silent, frac, full):
            return  # the common frame (a NaN reading fails the test and takes the full loop)
        hist, frozen, opened = self._probe_hist, self._probe_frozen, self._probe_open
        any_bad = running = False
        for u, (r, p, q) in enumerate(zip(raw_list, probe_list, prev_list, strict=True)):
            opened[u] = (r <= top and p - r >= frac * (full - r)) or (p >= full and r < full)
            quiet = r <= top and abs(p - r) <= silent  # NaN compares False: no evidence either way
            hist[u] = ((hist[u] << 1) | quiet) & mask
            frozen[u] = quiet and p == r and (r == q or r <= low or q != q)  # q NaN: no reading before
            any_bad |= frozen[u] or opened[u] or hist[u].bit_count() >= need
            running |= hist[u] != 0
        if any_bad:
            self._probe_bad = np.array([f or o or k.bit_count() >= need
                                        for f, o, k in zip(frozen, opened, hist, strict=True)])
        elif self._probe_any:
            self._probe_bad = self._none
        self._probe_any = any_bad
        self._probe_running = running

    def _probe_none(self) -> None:
        """A frame without probe readings: no probe evidence, its runs start again."""
        self._probe_hist = [0] * self.n_units
        self._probe_frozen = [False] * self.n_units
        self._probe_open = [False] * self.n_units
        self._probe_bad = self._none
        self._probe_any = self._probe_running = False

    def _jumps(self, t_s: float, step: FloatArray, fast: FloatArray) -> None:
        h = self.h
        active = self._jump_active
        if active.any():
            self._jump_frames[active] += 1
            # The median needs fast_window + 1 frames to show the new level and to drop a short flash.
            settled = self._jump_frames > self._median_frames
            back = settled & (np.abs(fast - self._jump_base) <= 0.5 * h.jump_counts)  # NaN: not back
            expired = (t_s - self._jump_t) > h.jump_hold_s
            active &= ~(back | expired)
            self._jump_any = bool(active.any())
        up = step >= h.jump_counts
        down = step <= -h.jump_counts
        if not (up.any() or down.any()):
            return
        for mask, need in zip(self._ring_masks, self._ring_min, strict=True):
            if need == 0:
                continue
            for direction in (up, down):
                hit = direction & mask
                if int(hit.sum()) >= need:
                    new = hit & ~active
                    self._jump_base = np.where(new, self._prev_raw, self._jump_base)
                    self._jump_t = np.where(new, t_s, self._jump_t)
                    self._jump_frames[new] = 0
                    active |= new
        self._jump_any = bool(active.any())

    def _update_reasons(self, bad: BoolArray, rail: BoolArray, stuck: BoolArray, band: BoolArray,
                        link_reason: str, raw: FloatArray, fast: FloatArray, frame: int) -> None:
        h = self.h
        for u in range(self.n_units):
            if not bad[u]:
                reason = ""
            elif link_reason:
                reason = link_reason
            elif self._probe_open[u]:  # the probe's verdicts first: they name the fault, a rail only its symptom
                reason = (f"disconnected: the pull-up lifts the input from {raw[u]:.0f} to "
                          f"{self._last_probe[u]:.0f} counts (an open input: cable unplugged?)")
            elif self._probe_frozen[u] and raw[u] <= h.rail_low_counts:
                reason = (f"no signal: input held at {raw[u]:.0f} counts, the pull-up probe cannot lift it "
                          "(shorted to ground?)")
            elif self._probe_frozen[u]:
                reason = (f"stuck: reading, pull-up probe and last reading all {raw[u]:.0f} counts "
                          "(a frozen conversion)")
            elif rail[u] and self._rail_high[u]:
                reason = f"saturated: {h.rail_high_samples}+ samples at full scale ({raw[u]:.0f} counts)"
            elif rail[u]:
                reason = (f"no signal: {h.rail_samples}+ samples at the low rail ({raw[u]:.0f} counts): dead unit, "
                          "broken wire or grounded input")
            elif self._probe_bad[u]:
                unanswered = int(self._probe_hist[u]).bit_count()
                reason = (f"stuck: the pull-up probe went unanswered in {unanswered} of the last "
                          f"{h.probe_window} frames ({raw[u]:.0f} counts; a live input shifts by >= ~10)")
            elif stuck[u]:
                reason = f"stuck: {frame - self._last_change[u] + 1} identical readings ({raw[u]:.0f} counts)"
            elif band[u]:
                reason = f"out of calibrated band: median {fast[u]:.0f} counts beyond the peak or dark level"
            else:
                reason = (f"implausible jump: >= {h.jump_counts:.0f} counts on several units at once "
                          "(ambient light or supply)")
            old = self._reasons[u]
            if reason and not old:
                log.warning("unit %d unknown: %s", u, reason)
            elif old and not reason:
                log.info("unit %d recovered (was: %s)", u, old)
            self._reasons[u] = reason

    def reasons(self) -> list[str]:
        """Why each unit is unhealthy ("" for a healthy one), after the last :meth:`check`."""
        return self._reasons
