"""The zone rule: one place that decides each unit's zone, its severity and why (docs/design.md, "Zones").

Severity orders the zones for combining units and for the decision's hysteresis:
``SAFE < WARNING < UNKNOWN < INTRUSION``. ``UNKNOWN`` ranks above ``WARNING``: not knowing may hide
an intrusion. A disk's zone is its worst unit's.

Per unit and frame, :class:`ZoneRule` takes two estimates of the unit's state — the *smoothed*
reading (Tukey fences + MA(10), the one the reported gap comes from) and the *fast* reading
(running median of the last ``filter.fast_window`` raw samples) — with the ranging's status and the health checks:

1. **Unknown first.** No valid smoothed reading, an out-of-range reading from a unit whose
   calibrated band ends before the warning distance (it cannot tell "beyond the band" from "inside
   the warning zone"), or a failed health check: ``UNKNOWN`` at once, with the reason.
2. **Entry is immediate.** The candidate is the worse of the smoothed and the fast zone (the fast
   path may only add ``WARNING`` or ``INTRUSION``; it never makes a unit safer). If the candidate
   is at least as severe as the zone held, it is taken now.
3. **Exit needs evidence.** A less severe zone is taken only after ``release_samples``
   consecutive frames in which both estimates clear the thresholds raised by ``hysteresis_mm``;
   until then the zone held stands (reason: recovering). Leaving ``UNKNOWN`` after a failed health
   check goes through the same dwell; a unit's first decision, and its first after a missing
   sample, is taken as it is (there is nothing to hold).

Both estimates are compared in counts: for each unit and threshold d the signed reading ``t(d)``
with ``gap(V) <= d  <=>  sign V >= t(d)`` is precomputed from the calibration
(:func:`~circumsense.ranging.reading_at_or_nearer`), so a frame's decision is a few
comparisons per unit and the worse estimate is simply the larger signed reading.

Staleness (no fresh reading within ``zones.stale_s``) and a faulty link turn units ``UNKNOWN``
through :func:`with_unknown`, the one way a map update is made unknown after the fact.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from circumsense.calibration.curves import Curves
from circumsense.config import Config
from circumsense.mapping import zone_kernel
from circumsense.messages import BoolArray, FloatArray, IntArray, MapUpdate, RangeStatus, Zone
from circumsense.ranging import curve_sign, light_zero, reading_at_or_nearer

#: Severity of each zone, indexed by ``Zone`` value: SAFE 0 < WARNING 1 < UNKNOWN 2 < INTRUSION 3.
SEVERITY = np.array([2, 0, 1, 3], dtype=np.int8)
#: The zone of each severity (the inverse of :data:`SEVERITY`).
ZONE_BY_SEVERITY = np.array([Zone.SAFE, Zone.WARNING, Zone.UNKNOWN, Zone.INTRUSION], dtype=np.int8)
#: :data:`ZONE_BY_SEVERITY` indexed by the severity a unit holds, -1 (nothing held: unknown) included.
_ZONE_BY_HELD = np.append(ZONE_BY_SEVERITY, np.int8(Zone.UNKNOWN))
_SEV_SAFE, _SEV_WARNING, _SEV_UNKNOWN, _SEV_INTRUSION = 0, 1, 2, 3
_NOTHING_HELD = -1
# Plain ints in the per-frame code: an IntEnum member lookup costs more than the comparison.
_UNKNOWN, _WARNING, _INTRUSION = int(Zone.UNKNOWN), int(Zone.WARNING), int(Zone.INTRUSION)
_INVALID, _OUT_OF_RANGE = int(RangeStatus.INVALID), int(RangeStatus.OUT_OF_RANGE)

REASON_INVALID = "invalid reading (missing sample)"
REASON_BAND = "out of range, but the calibrated band ends before the warning distance"
REASON_STALE = "stale: no fresh reading"


def reason_recovering(release_samples: int) -> str:
    return f"recovering: waiting for {release_samples} consistent samples"


def worst_zone(zones: IntArray) -> Zone:
    """The most severe zone among ``zones`` (``UNKNOWN`` if empty)."""
    if zones.size == 0:
        return Zone.UNKNOWN
    return Zone(int(ZONE_BY_SEVERITY[SEVERITY[zones].max()]))


def is_safe(zone: int) -> bool:
    """Only ``SAFE`` is safe; ``UNKNOWN`` is not."""
    return int(zone) == Zone.SAFE


def with_unknown(update: MapUpdate, unknown: BoolArray, reason: str | Sequence[str],
                 t_s: float | None = None) -> MapUpdate:
    """``update`` with the units in ``unknown`` turned ``UNKNOWN`` for ``reason``: no gap, no obstacle point.

    Parameters
    ----------
    update : MapUpdate
    unknown : ndarray of bool, shape (n_units,)
    reason : str or sequence of str
        One reason for every unit turned unknown, or each unit's own (indexed by unit).
    t_s : float, optional
        The time the update now stands for (a poll's present); default the update's own.
    """
    n = update.n_units
    old = update.reasons if update.reasons else ("",) * n
    return replace(
        update, t_s=update.t_s if t_s is None else t_s,
        zones=np.where(unknown, Zone.UNKNOWN, update.zones).astype(np.int8),
        gap_mm=np.where(unknown, np.nan, update.gap_mm),
        gap_min_mm=np.where(unknown, np.nan, update.gap_min_mm),
        gap_max_mm=np.where(unknown, np.nan, update.gap_max_mm),
        status=np.where(unknown, RangeStatus.INVALID, update.status).astype(np.int8),
        p_world_obstacle_mm=np.where(unknown[:, None], np.nan, update.p_world_obstacle_mm),
        reasons=tuple((reason if isinstance(reason, str) else reason[i]) if u else r
                      for i, (u, r) in enumerate(zip(unknown.tolist(), old, strict=True))),
        compute_s=0.0)


#: Lens-less reflective sensors of this class peak between 0.5 and 0.8 mm: a sensor face recessed
#: behind its sleeve or window by at least this much cannot be brought onto the near branch.
NEAR_PEAK_MAX_MM = 0.8
#: Light diffusing through tissue keeps the reading at contact at 30-60 % of the peak: the contact
#: reading assumed where the calibration did not measure one (a version-1 file).
CONTACT_FLOOR_FRAC = 0.3
#: Near the face a tilt dims the signal more than in the far field (``cos(tilt) ** tissue.tilt_exponent``):
#: the simulator's radiometric optics give the peak ``cos^2`` and the lowest near-branch reading (the
#: tilt limited by the face, as a rigid surface cannot cut through it) ``cos^1.5`` of normal incidence.
NEAR_PEAK_TILT_EXPONENT = 2.0
NEAR_FLOOR_TILT_EXPONENT = 1.5
#: Margins on the two near-branch levels, for noise and for sampling the peak between frames. The
#: proof level sits 10 % below the darkest tissue's lowest near-branch reading: ~3 counts for a unit
#: whose contact reading is ~100 counts, against ~1 count of noise (and the proof needs both the
#: smoothed and the fast reading below it). Lower, and calibration tissue held still at 4 mm (27 % of
#: its contact reading, against the darkest tissue's 34 %) could never prove it is on the far side.
NEAR_CROSS_MARGIN = 0.8
NEAR_PROOF_MARGIN = 0.9
#: A fall of the reading by this share of the peak (well above its noise) after it reached the darkest
#: tissue's peak: the tissue may be past its peak, on the near side, or moving away; it cannot tell.
NEAR_FALL_FRAC = 0.03
#: How long a unit's evidence of the far side outlives readings that are not data of the scene (a
#: health check failing for a few frames, a spike flagged): tissue the unit last saw beyond the proof
#: level (~2.4 mm for the darkest tissue) needs 50 ms to reach the peak (~0.8 mm) at 32 mm/s, faster
#: than tissue meets a continuum robot. Longer losses, and any lost frames, lose the evidence.
NEAR_EVIDENCE_HOLD_S = 0.05
#: The near field's rise to the peak and fall after it are read from a running median of this many raw
#: samples whatever ``filter.fast_window`` is: a double spike (two samples in a row, ~1.4 per unit-hour
#: at the simulator's spike rate) passes a median of 3 and, on tissue held still past the darkest
#: tissue's peak level, would latch INTRUSION for as long as the tissue stays; it cannot pass a median of 5.
NEAR_MEDIAN_WINDOW = 5
#: With ``zones.max_approach_mm_s``: the near field counts a reading as having reached the darkest
#: tissue's peak once it is within this many frames' travel of it (the median of 5 needs 3 samples).
NEAR_SKIP_FRAMES = 3

# Why each unit has its zone: a code per unit per frame, the text from this table (health reasons
# and the dwell's are added by the rule). The first four are the unknown reasons.
_R_HEALTH, _R_INVALID, _R_BAND, _R_RECOVERING, _R_NEAR_UNRESOLVED, _R_SAFE, _R_WARNING, _R_INTRUSION, \
    _R_NEAR_LATCHED, _R_HOLDING, _R_UNCALIBRATED = range(11)
#: The reason code of each row of ``ZoneRule.decide``'s causes, in order of precedence (the last: none).
_REASON_OF_CAUSE = np.array([_R_HEALTH, _R_UNCALIBRATED, _R_INVALID, _R_BAND, _R_NEAR_UNRESOLVED, _R_NEAR_LATCHED,
                             _R_RECOVERING, _R_HOLDING, _R_INTRUSION, _R_WARNING, _R_SAFE], dtype=np.intp)
REASON_NEAR_UNRESOLVED = ("near field: no evidence yet which side of the sensor's peak the reading is on "
                          "(start-up or after a gap in the data)")
REASON_NEAR_LATCHED = ("intrusion: near field: the reading fell back after reaching the peak of the darkest "
                       "tissue, and not yet below its contact reading (contact cannot be excluded)")
REASON_UNCALIBRATED = "not calibrated: the unit's calibration fit failed"


class ZoneRule:
    """The streaming zone decision of every unit (module docstring).

    Parameters
    ----------
    config : Config
        ``zones`` (thresholds, ``hysteresis_mm``, ``release_samples``), ``tissue`` (the range of
        tissue unlike the calibration target) and the rings' ``optical_offset_mm``.
    curves : Curves
        The units' calibrated curves (unit order): thresholds in counts, the band, the near field.
    """

    def __init__(self, config: Config, curves: Curves) -> None:
        zones = config.zones
        self.cfg = zones
        h = zones.hysteresis_mm
        s_min = config.tissue.scale_min
        self.sign = sign = curve_sign(curves)
        floor = light_zero(curves) * sign

        def darkest(signed_cal: FloatArray) -> FloatArray:
            """The darkest tissue's signed reading where the calibration target reads ``signed_cal``."""
            return np.asarray(floor + s_min * (signed_cal - floor), dtype=np.float64)

        # Approaches up to zones.max_approach_mm_s: each threshold is entered (and left) as far before it
        # as the tissue travels during the fast path's lag (docs/safety.md, "How fast").
        self.lead_mm = lead = zones.lead_mm(config.filter.fast_window, config.rate_hz)
        warning_mm, intrusion_mm = zones.warning_mm + lead, zones.intrusion_mm + lead
        self._thr_w = darkest(reading_at_or_nearer(curves, warning_mm))
        self._thr_i = darkest(reading_at_or_nearer(curves, intrusion_mm))
        self._thr_w_exit = darkest(reading_at_or_nearer(curves, warning_mm + h))
        self._thr_i_exit = darkest(reading_at_or_nearer(curves, intrusion_mm + h))
        #: Where an out-of-range reading proves the gap beyond the warning distance.
        self.out_of_range_is_safe: BoolArray = curves.gap_far_mm > warning_mm
        self.calibrated: BoolArray = curves.ok
        # The near branch: a reading below the peak may come from either side of it.
        offsets = np.repeat([r.optical_offset_mm for r in config.rings], [r.n_units for r in config.rings])
        self.near_possible: BoolArray = curves.ok & (curves.near_branch != 0) & (offsets < NEAR_PEAK_MAX_MM)
        measured = curves.near_branch == 1
        near_edge = np.where(curves.rising, curves.v_high, curves.v_low) * sign
        peak = np.where(measured, curves.peak_reading * sign, near_edge)  # unknown: the band's top at least
        contact = np.where(measured, curves.contact_reading * sign, floor + CONTACT_FLOOR_FRAC * (peak - floor))
        t = config.tissue
        tilt_cos = math.cos(math.radians(t.max_tilt_deg))
        peak_scale = t.reflectance_min_rel * tilt_cos ** NEAR_PEAK_TILT_EXPONENT
        floor_scale = t.reflectance_min_rel * tilt_cos ** NEAR_FLOOR_TILT_EXPONENT
        #: Signed reading at which the darkest, most tilted tissue may be at (or past) its peak.
        self.near_cross = floor + NEAR_CROSS_MARGIN * peak_scale * (peak - floor)
        if zones.max_approach_mm_s > 0.0:
            # A fast approach crosses the peak between samples: the running median of the near field may
            # never show it. Whatever comes within NEAR_SKIP_FRAMES frames' travel of the darkest tissue's
            # peak may be past it by the time the median shows the fall.
            travel_mm = NEAR_SKIP_FRAMES * zones.max_approach_mm_s / config.rate_hz
            peak_gap = np.where(measured, curves.peak_gap_mm, curves.gap_near_mm)  # unmeasured: the band's edge
            skip = darkest(reading_at_or_nearer(curves, peak_gap + travel_mm))
            self.near_cross = np.fmin(self.near_cross, skip)
        #: Signed reading below which no tissue in the range can be on the near branch.
        self.near_proof = floor + NEAR_PROOF_MARGIN * floor_scale * (contact - floor)
        self._near_fall = NEAR_FALL_FRAC * np.abs(peak - floor)
        n = curves.n_units
        self.n_units = n
        self._far_known = np.zeros(n, dtype=bool)  # evidence that the unit is on the far branch
        self._latched = np.zeros(n, dtype=bool)  # the reading fell back after reaching the darkest tissue's peak
        self._top = np.full(n, -np.inf)  # the highest signed reading since it reached that peak
        self._no_data_run = np.zeros(n, dtype=np.int64)  # frames in a row without data of the scene
        self._evidence_hold_frames = int(NEAR_EVIDENCE_HOLD_S * config.rate_hz)
        self._held = np.full(n, _NOTHING_HELD, dtype=np.int8)  # severity held; -1: nothing to hold
        self._release_run = np.zeros(n, dtype=np.int64)
        w, i = zones.warning_mm, zones.intrusion_mm
        self._reason_text = np.array((
            "", REASON_INVALID, REASON_BAND, reason_recovering(zones.release_samples), REASON_NEAR_UNRESOLVED,
            f"safe: beyond {w:g} mm even for the darkest, most tilted tissue of [tissue]",
            f"warning: within {w:g} mm for the darkest, most tilted tissue of [tissue]",
            f"intrusion: within {i:g} mm for the darkest, most tilted tissue of [tissue]",
            REASON_NEAR_LATCHED,
            f"holding the zone until {zones.release_samples} consistent samples clear it by {h:g} mm",
            REASON_UNCALIBRATED), dtype=object)
        self._always = np.ones(n, dtype=bool)
        self._uncalibrated = ~curves.ok
        # The four thresholds in one array, [[warning, warning exit], [intrusion, intrusion exit]]: one
        # comparison gives the entry and the exit severities of every unit (``_severities``).
        self._thr = np.array([[self._thr_w, self._thr_w_exit], [self._thr_i, self._thr_i_exit]])
        # The status that makes a unit unknown beyond its band: OUT_OF_RANGE where the band ends before
        # the warning distance, a status no reading has (-1) elsewhere (one comparison per frame).
        self._no_band_status = np.where(self.out_of_range_is_safe, -1, _OUT_OF_RANGE).astype(np.int8)
        # The last reasons and the codes they came from: the codes rarely change from frame to frame.
        self._reason_codes = b""
        self._reasons: tuple[str, ...] = ()
        self.zone: IntArray = np.zeros(n, dtype=np.int8)
        self.ambiguous: BoolArray = np.zeros(n, dtype=bool)  #: units whose reading may be on the near branch
        zone_kernel.compile_kernel()  # now (or the cached machine code loaded), not at the first frame

    def _severities(self, signed: FloatArray) -> IntArray:
        """Severities from a signed reading at the entry and at the exit thresholds, shape (2, n_units), in
        one comparison: safe 0, warning 1 or intrusion 3 (NaN: safe, no evidence of more).

        ``thr_i >= thr_w``, so a reading past the intrusion threshold is past the warning one too: 1 + 2.
        """
        past = (signed >= self._thr).view(np.int8)
        sev: IntArray = past[0] + 2 * past[1]
        return sev

    def decide(self, filtered_counts: FloatArray, fast_counts: FloatArray, status: IntArray,
               unhealthy: BoolArray, health_reasons: list[str], evidence: BoolArray | None = None,
               data_gap: bool = False, near_counts: FloatArray | None = None) -> tuple[IntArray, tuple[str, ...]]:
        """Zones after one frame, and why each unit has its zone.

        Parameters
        ----------
        filtered_counts : ndarray, shape (n_units,)
            The smoothed reading (Tukey + MA), counts; NaN where missing.
        fast_counts : ndarray, shape (n_units,)
            The fast path's running median, counts (NaN: no fast evidence).
        status : ndarray of int8, shape (n_units,)
            :class:`~circumsense.messages.RangeStatus` of the smoothed reading.
        unhealthy : ndarray of bool, shape (n_units,)
            Units failing a health check (:class:`~circumsense.health.HealthMonitor`).
        health_reasons : list of str
            Why each unhealthy unit failed ("" for the others).
        evidence : ndarray of bool, shape (n_units,), optional
            Units whose reading this frame is real data of the scene, for the near field's evidence
            (default: the units not unknown). A unit unknown for a reason outside it -- the link's
            good frames after a fault, say -- still gives evidence.
        data_gap : bool
            Frames were lost just before this one: the near field's evidence is lost with them (the
            tissue may have crossed the peak unseen).
        near_counts : ndarray, shape (n_units,), optional
            The running median of :data:`NEAR_MEDIAN_WINDOW` raw samples, counts, from which the rise
            to the peak and the fall after it are read (default: the nearer-looking estimate).

        Returns
        -------
        zones : ndarray of int8, shape (n_units,)
            :class:`~circumsense.messages.Zone` per unit (also kept as :attr:`zone`).
        reasons : tuple of str
            Per unit, why it has its zone. :attr:`ambiguous` says which units' readings may be on
            the near branch this frame (their gap cannot be bounded away from contact).
        """
        if data_gap:
            self._top[:] = -np.inf
            self._latched[:] = self._far_known[:] = False
        kernel = zone_kernel.KERNEL
        if kernel is not None:  # the same rule compiled, unit by unit (circumsense.mapping.zone_kernel)
            zone = np.empty(self.n_units, dtype=np.int8)
            ambiguous = np.empty(self.n_units, dtype=bool)
            code = np.empty(self.n_units, dtype=np.intp)
            # contiguous inputs: the compiled code has one version, for contiguous arrays (the fast
            # path's median is a column of its sorted window)
            kernel(np.ascontiguousarray(filtered_counts), np.ascontiguousarray(fast_counts),
                   np.ascontiguousarray(filtered_counts if near_counts is None else near_counts),
                   near_counts is not None, np.ascontiguousarray(status), np.ascontiguousarray(unhealthy),
                   np.ascontiguousarray(unhealthy if evidence is None else evidence), evidence is not None,
                   self.sign, self._no_band_status, self._thr, self.near_proof, self.near_cross, self._near_fall,
                   self.near_possible, self._uncalibrated, self._evidence_hold_frames, self.cfg.release_samples,
                   _ZONE_BY_HELD, _REASON_OF_CAUSE, self._no_data_run, self._top, self._latched, self._far_known,
                   self._held, self._release_run, zone, ambiguous, code)
            self.zone, self.ambiguous = zone, ambiguous
            return zone, self._reason_texts(code, unhealthy, health_reasons)
        invalid = status == _INVALID
        no_band = status == self._no_band_status  # out of range where the band ends before the warning distance
        unknown = invalid | no_band | unhealthy
        # The nearer-looking of the two estimates (fmax ignores a NaN one).
        signed = np.fmax(filtered_counts * self.sign, fast_counts * self.sign)
        # The near branch: evidence of the far side is a reading below any tissue's contact reading. A
        # reading that reached the darkest tissue's peak and then falls back may come from tissue past
        # its peak (or moving away: it cannot tell); a gap in the data (or a fault) loses the evidence.
        no_data = unknown if evidence is None else ~evidence | invalid
        self._no_data_run = (self._no_data_run + 1) * no_data
        lost = no_data & (self._no_data_run > self._evidence_hold_frames)
        hold = no_data ^ lost  # a short loss: the evidence stands, not updated from what is not data
        proof = signed < self.near_proof
        near = signed if near_counts is None else near_counts * self.sign
        reached = (near >= self.near_cross) | (self._top > -np.inf)
        lost_or_proof = lost | proof
        top = np.where(lost_or_proof, -np.inf, np.where(reached, np.fmax(self._top, near), -np.inf))
        self._top = np.where(hold, self._top, top)
        fell = (self._top >= self.near_cross) & (near < self._top - self._near_fall)
        self._latched = np.where(hold, self._latched, ~lost_or_proof & (self._latched | fell))
        self._far_known = np.where(hold, self._far_known, ~lost & ((self._far_known & ~self._latched) | proof))
        ambiguous = self.near_possible & ~(unknown | self._far_known)
        latched = ambiguous & self._latched
        unresolved = ambiguous ^ latched
        self.ambiguous = ambiguous
        sev = self._severities(signed)  # rows: entry, exit (the exit never more severe than the entry)
        sev[:, latched] = _SEV_INTRUSION
        entry, exit_ = sev
        held = self._held
        escalate = entry >= held
        releasing = ~escalate & (exit_ < held)
        run = (self._release_run + 1) * releasing
        release_now = releasing & (run >= self.cfg.release_samples)
        new = np.where(escalate, entry, np.where(release_now, exit_, held))
        # After a failed health check (or a reading whose branch is unknown) the way out goes through
        # the dwell; after a mere missing sample the next valid sample is taken as it is.
        out = unknown | unresolved
        new[out] = _NOTHING_HELD
        new[unhealthy | unresolved] = _SEV_UNKNOWN
        run[release_now | out] = 0
        zone = _ZONE_BY_HELD[new]  # nothing held (-1, the last entry): unknown
        self._release_run, self._held, self.zone = run, new, zone
        # Why: the first cause that applies (argmax finds the first True row; the last row, always
        # True, is the default). One (11, n) array, where np.select would loop over the causes.
        causes = np.array([unhealthy, self._uncalibrated, invalid, no_band, unresolved, latched,
                           new == _SEV_UNKNOWN, new > entry, zone == _INTRUSION, zone == _WARNING, self._always])
        code = _REASON_OF_CAUSE[causes.argmax(axis=0)]
        return zone, self._reason_texts(code, unhealthy, health_reasons)

    def _reason_texts(self, code: np.ndarray, unhealthy: BoolArray, health_reasons: list[str]) -> tuple[str, ...]:
        """The texts of the reason codes, the health checks' own where they decided.

        Without a health reason the texts follow from the codes alone, which seldom change between
        frames: the last tuple is handed out again while they do not (tuples are immutable).
        """
        if np.count_nonzero(unhealthy):
            self._reason_codes = b""  # the health checks' texts change with their readings: not kept
            text = np.where(code == _R_HEALTH, np.array(health_reasons, dtype=object), self._reason_text[code])
            return tuple(text.tolist())
        key = code.tobytes()
        if key != self._reason_codes:
            self._reason_codes, self._reasons = key, tuple(self._reason_text[code].tolist())
        return self._reasons
