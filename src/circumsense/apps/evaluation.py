"""Streaming evaluation of a run against ground truth: the figures of ``summary.json``.

Everything here is O(1) in the run length (bounded memory for an hour-long run):
sums for the RMSE, a fixed log-spaced histogram for compute-time percentiles, a
bounded time line for the figures. The only list that grows is the zone events,
a few per obstacle approach.

Definitions (docs/evaluation.md):

- **RMSE** compares the pipeline's gap with the motion-capture gap at the frame
  time, over the frames where the unit reports ``IN_RANGE`` (contact and
  out-of-range readings carry no distance). This is what the paper did with its
  NOKOV system.
- **Zone events**: the true zone of a unit (from its true gap and the same
  thresholds) entering ``WARNING`` or ``INTRUSION``; the crossing time is
  interpolated between frames. It is *detected* when the pipeline first reports
  that zone or a worse one (``INTRUSION`` for an intrusion event) for that unit;
  latency = detected − true. A detection already standing at the crossing gives
  a latency <= 0 (early); an event whose true zone ends before any detection is
  *missed*.
- **False intrusion onsets**: the pipeline entering ``INTRUSION`` for a unit whose
  true gap exceeds ``intrusion_mm + false_alarm_margin_mm`` at that moment.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from circumsense.config import Config
from circumsense.messages import FloatArray, MapUpdate, RangeStatus, RawFrame, Truth, Zone
from circumsense.session import Step
from circumsense.viz.figures import TimelineRow


class MocapAligner:
    """The motion-capture gap at a frame's time, interpolated between the 180 Hz samples around it.

    A frame is evaluated once the first mocap sample after it has arrived, i.e. one frame late;
    memory is a few samples.
    """

    def __init__(self) -> None:
        self.t: deque[float] = deque(maxlen=8)
        self.gap: deque[FloatArray] = deque(maxlen=8)

    def push(self, truth: Truth) -> None:
        for k in range(truth.mocap_t_s.shape[0]):
            self.t.append(float(truth.mocap_t_s[k]))
            self.gap.append(np.minimum(truth.mocap_gap_mm[k], 1e3))  # inf (nothing in view) would make 0 * inf

    def at(self, t_s: float) -> FloatArray | None:
        ts = list(self.t)
        for k in range(len(ts) - 1):
            if ts[k] <= t_s <= ts[k + 1]:
                w = (t_s - ts[k]) / (ts[k + 1] - ts[k]) if ts[k + 1] > ts[k] else 0.0
                return np.asarray((1 - w) * self.gap[k] + w * self.gap[k + 1])
        return None


class LogHistogram:
    """Percentiles of a positive quantity in bounded memory (log-spaced bins, 0.23 % resolution)."""

    def __init__(self, lo: float = 1e-7, hi: float = 10.0, bins_per_decade: int = 1000) -> None:
        self.lo, self.hi = lo, hi
        self.n_bins = math.ceil(math.log10(hi / lo) * bins_per_decade)
        self.scale = bins_per_decade
        self.counts = np.zeros(self.n_bins + 2, dtype=np.int64)  # under- and overflow at the ends
        self.n = 0
        self.total = 0.0
        self.max = 0.0

    def add(self, x: float) -> None:
        if x <= self.lo:
            i = 0
        elif x >= self.hi:
            i = self.n_bins + 1
        else:
            i = 1 + math.floor(math.log10(x / self.lo) * self.scale)
        self.counts[i] += 1
        self.n += 1
        self.total += x
        self.max = max(self.max, x)

    def percentile(self, q: float) -> float:
        """The q-th percentile (0-100), at the upper edge of its bin."""
        if self.n == 0:
            return math.nan
        rank = q / 100.0 * self.n
        i = int(np.searchsorted(np.cumsum(self.counts), max(rank, 1), side="left"))
        if i == 0:
            return self.lo
        if i > self.n_bins:
            return self.max
        return min(self.lo * 10 ** (i / self.scale), self.max)


def _hist_ms(h: LogHistogram) -> dict[str, float]:
    return {"p50": 1000 * h.percentile(50), "p99": 1000 * h.percentile(99), "max": 1000 * h.max,
            "mean": 1000 * h.total / max(h.n, 1)}


@dataclass
class ZoneEvent:
    unit: str
    zone: str
    true_t_s: float
    detected_t_s: float | None = None
    missed: bool = False

    @property
    def latency_ms(self) -> float | None:
        return None if self.detected_t_s is None else 1000.0 * (self.detected_t_s - self.true_t_s)

    def as_dict(self) -> dict[str, Any]:
        return {"unit": self.unit, "zone": self.zone, "true_t_s": round(self.true_t_s, 6),
                "detected_t_s": None if self.detected_t_s is None else round(self.detected_t_s, 6),
                "latency_ms": None if self.latency_ms is None else round(self.latency_ms, 3),
                "missed": self.missed}


def _stats(values: list[float]) -> dict[str, float | int | None]:
    if not values:
        return {"p50": None, "p95": None, "mean": None, "std": None, "max": None, "n": 0}
    a = np.asarray(values)
    return {"p50": float(np.percentile(a, 50)), "p95": float(np.percentile(a, 95)),
            "mean": float(a.mean()), "std": float(a.std()), "max": float(a.max()), "n": int(a.size)}


@dataclass
class _Level:
    """Tracking of one event level (warning or intrusion) for every unit."""

    name: str
    threshold_mm: float
    detect_zones: tuple[int, ...]
    true_in: np.ndarray
    det_in: np.ndarray
    det_onset_t: np.ndarray
    pending: list[ZoneEvent | None]


@dataclass
class Evaluator:
    """Accumulates a run's figures frame by frame; a session sink that asks for the ground truth.

    As a sink (:meth:`on_step`) it scores each frame against the simulated motion capture at the
    frame's time, one frame late (the mocap sample after the frame must have arrived). Or call
    :meth:`add` with every map update and the ground truth of the same instant.
    """

    wants_truth = True

    config: Config
    timeline_s: float = 60.0
    false_alarm_margin_mm: float = 0.25
    unit_names: list[str] = field(init=False)
    events: list[ZoneEvent] = field(init=False, default_factory=list)

    def __post_init__(self) -> None:
        n = self.config.n_units
        self.unit_names = self.config.unit_names()
        self.sq_err = np.zeros(n)
        self.sum_err = np.zeros(n)
        self.n_err = np.zeros(n, dtype=np.int64)
        self.err_edges_mm = np.linspace(-2.0, 2.0, 401)
        self.err_hist = np.zeros((n, 400), dtype=np.int64)
        self.compute = LogHistogram()  # steady state: after the filters' windows have filled
        self.compute_all = LogHistogram()  # every frame, warm-up included
        f = self.config.filter
        self.warmup_frames = max(f.ma_window, f.iqr_window, f.fast_window)
        self.frames = 0
        self.first_t_s: float | None = None
        self.last_t_s = 0.0
        self.false_intrusion_onsets = 0
        self.zone_frames = np.zeros((n, 4), dtype=np.int64)
        z = self.config.zones
        self.levels = [
            _Level("warning", z.warning_mm, (Zone.WARNING, Zone.INTRUSION), np.zeros(n, bool), np.zeros(n, bool),
                   np.full(n, np.nan), [None] * n),
            _Level("intrusion", z.intrusion_mm, (Zone.INTRUSION,), np.zeros(n, bool), np.zeros(n, bool),
                   np.full(n, np.nan), [None] * n),
        ]
        self._prev_true_gap: FloatArray | None = None
        self._prev_t_s = 0.0
        maxlen = max(10, int(self.timeline_s * self.config.rate_hz))
        self.timeline: deque[TimelineRow] = deque(maxlen=maxlen)
        self.snapshot: MapUpdate | None = None
        self.snapshot_cable_lengths_mm: FloatArray | None = None
        self._unit_channels = np.asarray(self.config.unit_channels, dtype=np.intp)
        self._snapshot_score = -1
        self._aligner = MocapAligner()
        self._pending: tuple[MapUpdate, RawFrame, FloatArray] | None = None

    def on_step(self, step: Step) -> None:
        """Score the previous frame now that the mocap samples after it have arrived (polls are skipped)."""
        if step.frame is None or step.update is None or step.truth is None:
            return
        far = self.config.ranging.max_distance_mm
        self._aligner.push(step.truth)
        if self._pending is not None:
            update, frame, true_gap = self._pending
            mocap = self._aligner.at(update.t_s)
            self.add(update, frame, true_gap, None if mocap is None else np.minimum(mocap, far))
        self._pending = (step.update, step.frame, np.minimum(step.truth.gap_mm, far * 10))

    def close(self) -> None:
        """Score the last frame too: no mocap sample came after it, so against the mocap sample before it
        when there is one, else the true gap."""
        if self._pending is not None:
            update, frame, true_gap = self._pending
            self._pending = None
            last = None if not self._aligner.gap else np.asarray(self._aligner.gap[-1])
            far = self.config.ranging.max_distance_mm
            self.add(update, frame, true_gap, None if last is None else np.minimum(last, far))

    def add(self, update: MapUpdate, frame: RawFrame, true_gap_mm: FloatArray,
            mocap_gap_mm: FloatArray | None = None) -> None:
        """Fold in one frame.

        Parameters
        ----------
        update : MapUpdate
            What the pipeline said.
        frame : RawFrame
            The frame the update came from (raw readings for the time line, actuation for the map figure).
        true_gap_mm : ndarray, shape (n_units,)
            True gap per unit at the frame time, mm (inf where no surface).
        mocap_gap_mm : ndarray, shape (n_units,), optional
            The motion-capture gap at the frame time; defaults to the true gap.
        """
        t = update.t_s
        if self.first_t_s is None:
            self.first_t_s = t
        self.frames += 1
        self.last_t_s = t
        self.compute_all.add(update.compute_s)
        if self.frames > self.warmup_frames:
            self.compute.add(update.compute_s)
        ref = true_gap_mm if mocap_gap_mm is None else mocap_gap_mm
        ok = (update.status == RangeStatus.IN_RANGE) & np.isfinite(ref)
        if ok.any():
            err = np.where(ok, update.gap_mm - ref, 0.0)
            self.sq_err += err * err
            self.sum_err += err
            self.n_err += ok
            bins = np.clip(np.searchsorted(self.err_edges_mm, err) - 1, 0, 399)
            idx = np.flatnonzero(ok)
            np.add.at(self.err_hist, (idx, bins[idx]), 1)
        self.zone_frames[np.arange(update.n_units), update.zones] += 1
        self._track_events(t, update.zones, true_gap_mm)
        raw_counts = frame.readings_counts[self._unit_channels]
        self.timeline.append(TimelineRow(t, raw_counts, update.filtered_counts, update.gap_mm, update.gap_min_mm,
                                         update.gap_max_mm, true_gap_mm, update.zones.copy()))
        score = int((update.zones == Zone.INTRUSION).sum() * 4 + (update.zones == Zone.WARNING).sum() * 2)
        if (score >= self._snapshot_score and score > 0) or self.snapshot is None:
            self.snapshot, self._snapshot_score = update, max(score, self._snapshot_score)
            self.snapshot_cable_lengths_mm = frame.cable_lengths_mm

    def _track_events(self, t: float, zones: np.ndarray, true_gap: FloatArray) -> None:
        prev_gap = self._prev_true_gap
        for level in self.levels:
            det_now = np.isin(zones, level.detect_zones)
            onset = det_now & ~level.det_in
            level.det_onset_t = np.where(onset, t, level.det_onset_t)
            true_now = true_gap <= level.threshold_mm
            if level.name == "intrusion":
                false = onset & (true_gap > level.threshold_mm + self.false_alarm_margin_mm)
                self.false_intrusion_onsets += int(false.sum())
            for i in np.flatnonzero(true_now & ~level.true_in):
                t_cross = t
                if prev_gap is not None and math.isfinite(prev_gap[i]) and prev_gap[i] != true_gap[i]:
                    frac = (prev_gap[i] - level.threshold_mm) / (prev_gap[i] - true_gap[i])
                    t_cross = self._prev_t_s + min(max(frac, 0.0), 1.0) * (t - self._prev_t_s)
                ev = ZoneEvent(self.unit_names[i], level.name, t_cross)
                self.events.append(ev)
                if det_now[i]:
                    ev.detected_t_s = float(level.det_onset_t[i])
                else:
                    level.pending[i] = ev
            for j, waiting in enumerate(level.pending):
                if waiting is None:
                    continue
                if det_now[j]:
                    waiting.detected_t_s = t
                    level.pending[j] = None
                elif not true_now[j]:
                    waiting.missed = True
                    level.pending[j] = None
            level.true_in = true_now
            level.det_in = det_now
        self._prev_true_gap = np.asarray(true_gap, dtype=float).copy()
        self._prev_t_s = t

    # --- results ----------------------------------------------------------------------------------------
    def rmse_mm(self) -> tuple[float, dict[str, float | None]]:
        per = {name: (float(math.sqrt(self.sq_err[i] / self.n_err[i])) if self.n_err[i] else None)
               for i, name in enumerate(self.unit_names)}
        n = int(self.n_err.sum())
        overall = float(math.sqrt(self.sq_err.sum() / n)) if n else math.nan
        return overall, per

    def latencies_ms(self, zone: str) -> list[float]:
        return [e.latency_ms for e in self.events if e.zone == zone and e.latency_ms is not None]

    def summary(self) -> dict[str, Any]:
        """The ``summary.json`` document."""
        overall, per = self.rmse_mm()
        n = int(self.n_err.sum())
        intr = [e for e in self.events if e.zone == "intrusion"]
        warn = [e for e in self.events if e.zone == "warning"]
        pending = [e for e in intr if e.detected_t_s is None and not e.missed]
        duration = (self.last_t_s - self.first_t_s) if self.first_t_s is not None else 0.0
        return {
            "frames": self.frames,
            "duration_s": round(duration, 6),
            "rmse_mm": {"overall": overall, "per_unit": per, "n_samples": n,
                        "bias_mm": float(self.sum_err.sum() / n) if n else None,
                        "compared_against": "simulated motion capture (180 Hz, ±0.1 mm) at the frame time, "
                                            "frames where the unit reports in_range"},
            "frame_compute_ms": {**_hist_ms(self.compute),
                                 "excludes_first_frames": self.warmup_frames,
                                 "all_frames": _hist_ms(self.compute_all)},
            "intrusion_latency_ms": _stats(self.latencies_ms("intrusion")),
            "warning_latency_ms": _stats(self.latencies_ms("warning")),
            "intrusions": {"true": len(intr), "detected": sum(e.detected_t_s is not None for e in intr),
                           "missed": sum(e.missed for e in intr), "pending_at_end": len(pending)},
            "warnings": {"true": len(warn), "detected": sum(e.detected_t_s is not None for e in warn),
                         "missed": sum(e.missed for e in warn)},
            "false_intrusion_onsets": self.false_intrusion_onsets,
            "zone_fraction": {
                name: {Zone(z).name.lower(): float(self.zone_frames[i, z] / max(self.frames, 1))
                       for z in range(4)} for i, name in enumerate(self.unit_names)},
            "zone_events": [e.as_dict() for e in self.events],
        }
