"""Each unit's LED current: its fingerprint at start, its optical reference while it runs.

With LED switching (wire protocol v3) every frame carries each unit's LED current, measured
through the ring's sense resistor (docs/hardware.md). Two checks use it (docs/latency.md,
"A unit that lies"):

**Identity, at start.** The calibration file records each unit's LED current on the stage
(``fingerprint.led_current_counts``). Over the first ``health.fingerprint_frames`` frames the
host averages each unit's current and compares it, *relative to its ring* (each unit's ratio to
its fingerprint divided by the ring's median ratio, so a supply a few percent off moves every unit
alike and cancels), with the fingerprint. A unit off by more than
``health.fingerprint_tolerance_frac`` is not the unit calibrated under that name -- a swapped
connector, an edited file, another ring's calibration: it is named (with the unit whose fingerprint
it does match, when one does) and stays ``UNKNOWN`` for the session, until it is recalibrated or the
check is switched off (``health.fingerprint_check = false``, ``--accept-fingerprint``). So do the
other units of its ring: a mismatch is strong evidence, a match weak (LEDs of one build draw
currents within a few percent of each other), so a file that fails on one unit may be another
ring's, its other units matching by chance. Until the
check is done the units with a fingerprint are ``UNKNOWN`` ("checking"). The LED current does not
depend on what is in front of the unit, so tissue in view at start changes nothing here.

The check tells units apart by the spread of their LEDs' forward voltages: units whose currents
lie within the tolerance of each other cannot be told apart this way (``calibrate check`` in a
tube of known bore can: docs/calibration.md).

**Drift.** An LED's light is proportional to its current in its working range, so a current that
sags (a joint's rising resistance, a weakening driver, the supply) dims the unit by the same
factor. The running mean of each unit's current (time constant ``health.drift_smoothing_frames``)
against its reference -- the fingerprint, or where the calibration has none, the mean of the
session's first frames (also where the identity check is off: the units accepted as they are) --
rescales the unit's reading: ``reading x reference / current``. Beyond
``health.drift_max_frac`` the unit is ``UNKNOWN`` ("drifted: recalibrate"): a change that large is a
failing part, not a drift to follow. A loss of the emitter's *efficiency* at an unchanged current
does not show in the current; it is bounded in the zones by the ``[tissue]`` range and found by
``calibrate check``.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from circumsense.calibration import Calibration
from circumsense.config import Config, HealthConfig
from circumsense.messages import BoolArray, FloatArray

log = logging.getLogger("circumsense.health")


def led_window(h: HealthConfig, n_units: int, shared_line: bool) -> tuple[float, float]:
    """The LED current a healthy unit's field may read, counts: ``health.led_min_counts`` ..
    ``health.led_max_counts`` for one LED; for one line (``shared_line``), from one LED's minimum (the
    line open, every LED dead) to every LED's maximum."""
    return h.led_min_counts, (n_units if shared_line else 1) * h.led_max_counts


class LedReference:
    """The identity check and the drift rescale of every unit (module docstring).

    Parameters
    ----------
    config : Config
        ``health`` (the check's switch, frames, tolerance; the drift's limit and smoothing) and
        the rings' membership.
    calibration : Calibration
        In the configuration's unit order; ``fingerprint.led_current_counts`` of each unit (None:
        no fingerprint, no identity check for the unit).
    """

    def __init__(self, config: Config, calibration: Calibration) -> None:
        h = config.health
        self.h = h
        self.names = [u.name for u in calibration.units]
        self.n_units = n = len(self.names)
        fp = [u.fingerprint.led_current_counts for u in calibration.units]
        self.fingerprint = np.array([math.nan if x is None else float(x) for x in fp])
        self.ring_of_unit = np.repeat(np.arange(len(config.rings)), [r.n_units for r in config.rings])
        self.check_identity = h.enabled and h.fingerprint_check
        self._frames = 0
        self._sum = np.zeros(n)
        self._count = np.zeros(n)
        self._alpha = 1.0 / h.drift_smoothing_frames
        self._mean: FloatArray | None = None  # running mean of each unit's LED current, counts
        self.reference = self.fingerprint.copy()  # what the current is compared with, counts
        self.foreign = np.zeros(n, dtype=bool)  # failed the identity check: unknown for the session
        self.checking = np.zeros(n, dtype=bool)
        self.drifted = np.zeros(n, dtype=bool)
        self.rose = np.zeros(n, dtype=bool)
        self.scale: FloatArray = np.ones(n)  #: factor applied to each unit's reading
        # One LED line (``sampling.led_line = "shared"``): one current for every LED, sent in every unit's
        # field; an LED that dies or opens takes about its share, 1/n, off it; one that shorts or weakens, less.
        self.shared_line = config.led_line == "shared"
        self.line_tolerance_frac = 0.5 / n  #: this frame's line current off its reference by more: all unknown
        #: ... and its running mean off it by more (one LED weakened or shorted, or the supply moved): all unknown
        self.line_drift_frac = min(h.led_line_tolerance_frac, self.line_tolerance_frac)
        self.line_changed = False
        self._line_counts = self._line_reference = self._line_mean = math.nan
        self.done = False  #: the identity check has run (or has nothing to check)
        self._reasons = [""] * n
        self._foreign_reason = [""] * n
        self._seen_led = False

    def step(self, led_counts: FloatArray | None) -> BoolArray:
        """Take one frame's LED currents (None: the frame has none); the units to report ``UNKNOWN``.

        :attr:`scale` is then the factor for this frame's readings; :meth:`reasons` says why.
        """
        if led_counts is None or not self.h.enabled:
            self.checking[:] = False
            return self.foreign
        if not self._seen_led:
            self._seen_led = True
            self.checking = np.isfinite(self.fingerprint) if self.check_identity else self.checking
            blind = np.flatnonzero(~np.isfinite(self.fingerprint)).tolist()
            if self.shared_line:
                log.warning("one LED line (sampling.led_line = \"shared\"): every unit carries the line's one "
                            "current, so the LED fingerprint cannot tell the units apart: a swapped or another "
                            "ring's calibration goes unnoticed (`calibrate check` in a tube is the identity check)%s",
                            "; and with no fingerprint, an LED dead before the session starts is not seen either"
                            if blind else "")
            if self.check_identity and blind:
                log.warning("%s: the calibration holds no LED fingerprint, so %s identity is not checked: another "
                            "ring's or a swapped calibration would go unnoticed (and could read safe). Recalibrate "
                            "on this ring with LED currents (protocol v3), or `calibrate check` it in a tube",
                            ", ".join(self.names[u] for u in blind), "its" if len(blind) == 1 else "their")
        h = self.h
        led = np.asarray(led_counts, dtype=np.float64)
        lo, hi = led_window(h, self.n_units, self.shared_line)
        healthy = (led >= lo) & (led <= hi)  # the others are the health check's
        if not self.done:
            self._sum += np.where(healthy, led, 0.0)
            self._count += healthy
            self._frames += 1
            if self._frames >= h.fingerprint_frames:
                self._finish_check()
        if self._mean is not None:
            self._mean = np.where(healthy, self._mean + self._alpha * (led - self._mean), self._mean)
            ratio = self._mean / self.reference
            known = np.isfinite(ratio)
            # a current that rose past led_rise_max_frac is no drift to follow: a shorted LED draws more and
            # gives no light (review: ~1.3x, under led_max_counts for a unit drawing <= 57 counts, read safe)
            self.rose = known & (ratio > 1.0 + h.led_rise_max_frac)
            self.drifted = known & ((np.abs(ratio - 1.0) > h.drift_max_frac) | self.rose)
            self.scale = np.where(known & ~self.drifted, 1.0 / np.where(known, ratio, 1.0), 1.0)
        if self.shared_line and self.done:
            # One line: its current is every LED's, so a change cannot be told from one LED's. No rescale (a
            # 50 % sag of one LED moves the line 9 %: rescaling every unit by it left that one reading far,
            # review), and every unit unknown when this frame's current is off the reference by half an LED's
            # share (an LED died or opened: on its first frame), or the running mean by led_line_tolerance_frac
            # (an LED shorted, +5 % at four units; one weakened by more than ~16 %; or the supply moved).
            self.scale = np.ones(self.n_units)
            self.drifted = np.zeros(self.n_units, dtype=bool)
            finite = np.isfinite(led)
            self._line_counts = float(np.median(led[finite])) if finite.any() else math.nan
            mean = float(np.nanmedian(self._mean)) if self._mean is not None and np.isfinite(self._mean).any() \
                else self._line_counts
            now = abs(self._line_counts / self._line_reference - 1.0)
            smooth = abs(mean / self._line_reference - 1.0)
            # NaN (no current on this frame, no reference) is no proof: unknown
            self.line_changed = not (now <= self.line_tolerance_frac and smooth <= self.line_drift_frac)
            self._line_mean = mean
        bad = self.foreign | self.checking | self.drifted
        if self.line_changed:
            bad = np.ones(self.n_units, dtype=bool)
        if bad.any() or any(self._reasons):
            for u in range(self.n_units):
                self._reasons[u] = self._reason(u) if bad[u] else ""
        return bad

    def _reason(self, u: int) -> str:
        if self.foreign[u]:
            return self._foreign_reason[u]
        if self.checking[u]:
            return f"checking the LED fingerprint (the first {self.h.fingerprint_frames} frames)"
        if self.line_changed:
            return (f"LED or optics: the LED line's current {self._line_counts:.0f} counts (running mean "
                    f"{self._line_mean:.1f}) against {self._line_reference:.1f}, more than "
                    f"{100 * self.line_tolerance_frac:.1f} % on a frame or {100 * self.line_drift_frac:g} % on the "
                    "mean: an LED on the line died, opened, shorted or weakened (or the supply moved), and the "
                    "current cannot tell which; every unit is unknown")
        assert self._mean is not None
        if self.rose[u]:
            return (f"LED or optics: LED current {self._mean[u]:.1f} counts against {self.reference[u]:.1f} "
                    f"({100 * (self._mean[u] / self.reference[u] - 1):+.0f} %, more than health.led_rise_max_frac "
                    f"= {self.h.led_rise_max_frac:g}): a shorted LED (it draws more and gives no light) or its wiring")
        return (f"drifted: LED current {self._mean[u]:.1f} counts against {self.reference[u]:.1f} "
                f"({100 * (self._mean[u] / self.reference[u] - 1):+.0f} %, more than "
                f"health.drift_max_frac = {self.h.drift_max_frac:g}): recalibrate")

    def _finish_check(self) -> None:
        self.done = True
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = self._sum / self._count
        self._mean = mean.copy()
        # where the calibration has no fingerprint, or the check is off (the units accepted as they are),
        # the session's own first frames are the reference
        # (one LED line: its fingerprint is the line's current, which identifies no unit, so accepting the units
        # accepts nothing; it stays the reference, or an LED dead before the session would be the reference)
        use_fingerprint = self.check_identity or self.shared_line
        self.reference = np.where(np.isfinite(self.fingerprint), self.fingerprint, mean) if use_fingerprint \
            else mean
        if self.shared_line:  # every unit's field is the line's: its reference is one number
            known = np.isfinite(self.reference)
            self._line_reference = float(np.median(self.reference[known])) if known.any() else math.nan
        if not self.check_identity:
            self.checking[:] = False
            return
        ratio = mean / self.fingerprint
        common = np.ones(self.n_units)
        for ring in np.unique(self.ring_of_unit):
            members = (self.ring_of_unit == ring) & np.isfinite(ratio)
            if members.any():
                common[self.ring_of_unit == ring] = float(np.median(ratio[members]))
        relative = mean / common  # each unit's current with the ring's common change taken out
        off = np.isfinite(ratio) & (np.abs(relative / self.fingerprint - 1.0) > self.h.fingerprint_tolerance_frac)
        tol = self.h.fingerprint_tolerance_frac
        for u in np.flatnonzero(off).tolist():
            ring = self.ring_of_unit == self.ring_of_unit[u]
            matches = [self.names[j] for j in np.flatnonzero(ring & np.isfinite(self.fingerprint)).tolist()
                       if j != u and abs(relative[u] / self.fingerprint[j] - 1.0) <= tol]
            like = f"; it matches the fingerprint of {' or '.join(matches)} (calibrations swapped?)" if matches else ""
            self._foreign_reason[u] = (
                f"fingerprint: LED current {mean[u]:.1f} counts ({relative[u]:.1f} with the ring's common change "
                f"taken out), calibrated {self.fingerprint[u]:.1f}: not the unit calibrated as {self.names[u]}"
                f"{like}. Recalibrate, or accept it with --accept-fingerprint")
            log.warning("%s: %s", self.names[u], self._foreign_reason[u])
        # A mismatch is strong evidence, a match weak (units of one build draw currents within a few %
        # of each other): a ring with any unit off may carry another ring's calibration, whose other
        # units then match by chance (measured: seed 0's file on seed 4's simulated ring passed unit 0,
        # which read safe with the darkest tissue at 1.9 mm). Every unit of that ring is unknown.
        suspect = off.copy()
        for ring in np.unique(self.ring_of_unit[off]).tolist():
            members = self.ring_of_unit == ring
            failed_units = np.flatnonzero(members & off).tolist()
            failed = ", ".join(self.names[j] for j in failed_units)
            verb = "does" if len(failed_units) == 1 else "do"
            for u in np.flatnonzero(members & ~off).tolist():  # with or without a fingerprint of its own
                suspect[u] = True
                own = (f"{self.names[u]}'s match (within {100 * tol:g} %) proves little"
                       if math.isfinite(self.fingerprint[u]) else f"{self.names[u]} has no fingerprint to check")
                self._foreign_reason[u] = (
                    f"fingerprint: {failed} of this ring {verb} not match the calibration, so it may be another "
                    f"ring's or swapped, and {own}: recalibrate, or accept it with --accept-fingerprint")
            if (members & ~off).any():
                log.warning("%s: %s", failed, "every unit of the ring is unknown (the calibration may not be "
                            "this ring's); --accept-fingerprint to use it anyway")
        self.foreign = suspect
        self.checking[:] = False

    def reasons(self) -> list[str]:
        """Why each unit is reported unknown by these checks ("" where it is not), after :meth:`step`."""
        return self._reasons
