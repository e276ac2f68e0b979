"""Experiments section ``latency``: how fast a unit's zone follows tissue, and false alarms.

Three runs of the real pipeline on the simulator (paper noise and spikes), each calibrated on the
simulated stage like ``circumsense demo``. The tissue is the *edge of* ``[tissue]``: the darkest,
most tilted surface the zone rule allows for (albedo ``0.35 x reflectance_min_rel``, tilted by
``max_tilt_deg``), where the rule's thresholds sit at the true distances; for any brighter or less
tilted tissue the same reports come earlier (at a larger true gap) -- the price of the range, given
for the calibration tissue too.

1. **Randomised approaches at 100 Hz.** Plates approach the units in turn from 5.5 mm to a near
   gap of 0.7-0.9 mm, dwell 0.3 s and retreat. Speeds are log-uniform from 0.5 mm/s (slow drift)
   to 500 mm/s, and a quarter of the events are *sudden impacts* (the plate appears at the near
   gap from one frame to the next). Latency = first ``INTRUSION`` (``WARNING`` or worse) report
   minus the true crossing of ``zones.intrusion_mm`` (``zones.warning_mm``), interpolated between
   frames (:class:`~circumsense.apps.evaluation.Evaluator`).
2. The same at **1 kHz** (the windows are in samples, so 10x shorter in time).
3. **A static scene** with spikes: plates approach at 20 mm/s and park at 1.3, 1.6 and 2.5 mm, nothing
   in front of the fourth unit, for one simulated hour (``--quick``: 1 minute). Approach events:
   240 at 100 Hz and 20 at 1 kHz (``--quick``: 24 and 6); every ``INTRUSION`` onset is a false alarm
   (the nearest plate is 0.3 mm outside the intrusion zone, beyond the evaluator's 0.25 mm margin).
   The static scene's counts are drawn in blocks (no ray casting per frame: nothing moves); the
   pipeline still runs frame by frame.

``run_latency_events``, ``run_static_scene`` are reused by ``benchmarks/bench_latency.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from circumsense import session
from circumsense.apps.evaluation import Evaluator
from circumsense.apps.experiments.base import ExperimentContext, SectionResult, quiet_health_log
from circumsense.config import Config
from circumsense.kinematics import Robot
from circumsense.messages import FloatArray, RawFrame, Zone
from circumsense.pipeline import Pipeline
from circumsense.sensing import SensorLayout
from circumsense.session import SourceDefaults, Step
from circumsense.sim.motion import Motion, StraightTrajectory
from circumsense.sim.scenario import Approach, ApproachSchedule, tilted_normal
from circumsense.sim.source import SimFrameSource, SimSource
from circumsense.sim.world import TISSUE_ALBEDO, World

PAPER_LATENCY_MS = (185.0, 22.0)  #: paper §V: intrusion response 185 ± 22 ms
STATIC_GAPS_MM = (1.3, 1.6, 2.5, math.inf)


def edge_tissue(config: Config) -> tuple[float, float]:
    """The darkest, most tilted tissue of ``config.tissue``: its albedo and tilt, degrees."""
    return TISSUE_ALBEDO * config.tissue.reflectance_min_rel, config.tissue.max_tilt_deg


def _schedule(config: Config, approaches: list[Approach], period_s: float, albedo: float = TISSUE_ALBEDO,
              tilt_deg: float = 0.0) -> tuple[World, Motion, ApproachSchedule]:
    """World and straight robot with the plates of ``approaches`` on their units' rays."""
    robot = Robot(config.segments)
    motion = Motion(robot, StraightTrajectory(tuple(s.length_mm for s in config.segments)))
    layout = SensorLayout.from_config(config)
    T = motion.T_world_disk(0.0, list(layout.disks))
    p, o = layout.rays_world(T)
    idx = [a.unit for a in approaches]
    normals = np.array([tilted_normal(o[u], T[layout.ring_of_unit[u], :3, 2], math.radians(tilt_deg))
                        for u in idx]).reshape(-1, 3)
    schedule = ApproachSchedule(tuple(approaches), period_s, p[idx], o[idx], normals, radius_mm=4.0, albedo=albedo)
    return World((schedule,)), motion, schedule


def random_approaches(config: Config, n_events: int, seed: int, *, far_mm: float = 5.5,
                      speed_range_mm_s: tuple[float, float] = (0.5, 500.0), impact_fraction: float = 0.25,
                      dwell_s: float = 0.3, pause_s: float = 0.3) -> tuple[list[Approach], float]:
    """``n_events`` approaches, units in turn, one at a time; returns them and the period, s."""
    rng = np.random.default_rng(seed)
    lo, hi = (math.log10(v) for v in speed_range_mm_s)
    out = []
    t = 0.5  # let the filters warm up
    for k in range(n_events):
        speed = 1e6 if rng.random() < impact_fraction else 10.0 ** rng.uniform(lo, hi)
        a = Approach(unit=k % config.n_units, t_start_s=t, far_mm=far_mm, near_mm=float(rng.uniform(0.7, 0.9)),
                     speed_mm_s=float(speed), dwell_s=dwell_s)
        out.append(a)
        t = a.t_end_s + pause_s
    return out, t + pause_s


@dataclass
class LatencyRun:
    latencies_ms: list[float]  #: intrusion entries, ms after the true crossing (negative: before it)
    n_events: int
    missed: int
    false_onsets: int
    rmse_mm: float
    frames: int
    warning_latencies_ms: list[float] = field(default_factory=list)  #: warning entries, ms
    warning_events: int = 0
    warning_missed: int = 0


def run_latency_events(config: Config, n_events: int, seed: int, *, albedo: float | None = None,
                       tilt_deg: float | None = None) -> LatencyRun:
    """Run the randomised approaches through the pipeline and score them (default: the edge tissue)."""
    edge_albedo, edge_tilt = edge_tissue(config)
    approaches, period_s = random_approaches(config, n_events, seed)
    world, motion, _ = _schedule(config, approaches, period_s, edge_albedo if albedo is None else albedo,
                                 edge_tilt if tilt_deg is None else tilt_deg)
    source = SimSource(config, world, motion, seed, mocap=None)
    pipe = Pipeline(config, source.stage_calibration(seed=seed)[1])
    ev = Evaluator(config, timeline_s=0.1)
    session.run(SimFrameSource(source, frames=round(period_s * config.rate_hz)), pipe, [ev])
    s = ev.summary()
    return LatencyRun(latencies_ms=ev.latencies_ms("intrusion"), n_events=s["intrusions"]["true"],
                      missed=s["intrusions"]["missed"], false_onsets=ev.false_intrusion_onsets,
                      rmse_mm=float(s["rmse_mm"]["overall"]), frames=ev.frames,
                      warning_latencies_ms=ev.latencies_ms("warning"), warning_events=s["warnings"]["true"],
                      warning_missed=s["warnings"]["missed"])


@dataclass
class StaticRun:
    duration_s: float
    frames: int
    false_intrusion_onsets: int
    intrusion_frames: int
    unknown_frames: int
    unknown_onsets: int = 0  #: times a unit turned unknown (false here: the scene and every unit are healthy)
    unknown_reasons: dict[str, int] = field(default_factory=dict)  #: onsets by the reason's first word
    zone_fraction: dict[str, list[float]] = field(default_factory=dict)  #: per zone, each unit's share of frames


#: The static scene's plates come from here at this speed, then park (a unit cannot tell which side of
#: its response's peak tissue it starts against is: it would read unknown, not be tested).
STATIC_FROM_MM, STATIC_SPEED_MM_S = 5.5, 20.0


def run_static_scene(config: Config, duration_s: float, seed: int, block: int = 4096, *,
                     albedo: float | None = None, tilt_deg: float | None = None) -> StaticRun:
    """Plates parked at :data:`STATIC_GAPS_MM` for ``duration_s`` (default: the edge tissue); count
    intrusion reports. Frames as protocol v2 sends them (readings with the probe)."""
    n = config.n_units
    edge_albedo, edge_tilt = edge_tissue(config)
    gaps = np.array([STATIC_GAPS_MM[u % len(STATIC_GAPS_MM)] for u in range(n)])
    approaches = [Approach(unit=u, t_start_s=0.0, far_mm=float(g), near_mm=float(g), speed_mm_s=1.0,
                           dwell_s=duration_s + 1.0) for u, g in enumerate(gaps) if math.isfinite(g)]
    world, motion, _ = _schedule(config, approaches, duration_s + 2.0, edge_albedo if albedo is None else albedo,
                                 edge_tilt if tilt_deg is None else tilt_deg)
    source = SimSource(config, world, motion, seed, mocap=None, leds=False)
    pipe = Pipeline(config, source.stage_calibration(seed=seed)[1])
    q, _, _, _, gap, cos_inc, surface_albedo = source.true_state(0.0)
    ramp_s = (STATIC_FROM_MM - float(np.min(gaps))) / STATIC_SPEED_MM_S
    t = np.arange(round(ramp_s * config.rate_hz) + 1)[:, None] / config.rate_hz
    ramp_gap = np.where(np.isfinite(gap), np.maximum(gap, STATIC_FROM_MM - STATIC_SPEED_MM_S * t), gap)
    relative = np.array([source.response(g, cos_inc, surface_albedo) for g in ramp_gap])  # (frames, units)
    warm = relative.shape[0] + max(config.filter.ma_window, config.filter.iqr_window)
    counter = _StaticCounter(n, warm_up=warm)
    frames = _StaticSceneFrames(source, config, relative, q, round(duration_s * config.rate_hz) + warm, block)
    session.run(frames, pipe, [counter])
    return StaticRun(duration_s=duration_s, frames=frames.total - warm, false_intrusion_onsets=counter.onsets,
                     intrusion_frames=counter.intrusion, unknown_frames=counter.unknown,
                     unknown_onsets=counter.unknown_onsets, unknown_reasons=counter.reasons,
                     zone_fraction={Zone(z).name.lower(): (counter.zone_frames[:, z] / max(frames.total - warm, 1))
                                    .round(4).tolist() for z in range(4)})


class _StaticSceneFrames(SourceDefaults):
    """Frames of a scene where nothing moves after the plates' approach: ``relative`` (frames, units) is
    each unit's response frame by frame up to the last row, which then holds; the counts are drawn in
    blocks (no ray casting per frame)."""

    def __init__(self, source: SimSource, config: Config, relative: FloatArray, q: FloatArray, total: int,
                 block: int) -> None:
        self.source, self.config, self.relative, self.q = source, config, relative, q
        self.total, self.block, self.seq = total, block, 0
        self.channels = np.asarray(config.unit_channels)
        self._counts = self._probes = np.empty((0, config.n_units))

    @property
    def exhausted(self) -> bool:
        return self.seq >= self.total

    def read(self, timeout_s: float | None = None) -> RawFrame | None:
        if self.seq >= self.total:
            return None
        k = self.seq % self.block
        if k == 0:
            m = min(self.block, self.total - self.seq)
            rows = np.minimum(np.arange(self.seq, self.seq + m), self.relative.shape[0] - 1)
            self._counts, self._probes = self.source.electronics.sample_block_with_probe(self.relative[rows])
        readings = np.zeros(self.config.n_channels)
        readings[self.channels] = self._counts[k]
        probe = np.zeros(self.config.n_channels)
        probe[self.channels] = self._probes[k]
        frame = RawFrame(t_s=self.seq / self.config.rate_hz, seq=self.seq, readings_counts=readings,
                         cable_lengths_mm=self.q, probe_counts=probe)
        self.seq += 1
        return frame


class _StaticCounter:
    """Counts, after the warm-up, intrusion onsets, unknown onsets (with their reasons) and each unit's
    frames per zone of a static scene."""

    wants_truth = False

    def __init__(self, n_units: int, warm_up: int) -> None:
        self.warm_up = warm_up
        self.onsets = self.intrusion = self.unknown = self.unknown_onsets = 0
        self.reasons: dict[str, int] = {}
        self.zone_frames = np.zeros((n_units, 4), dtype=np.int64)  # by Zone value
        self.was_in = np.zeros(n_units, dtype=bool)
        self.was_unknown = np.zeros(n_units, dtype=bool)

    def on_step(self, step: Step) -> None:
        u = step.update
        if step.frame is None or u is None:
            return
        now_in = u.zones == Zone.INTRUSION
        now_unknown = u.zones == Zone.UNKNOWN
        if step.index >= self.warm_up:
            self.onsets += int((now_in & ~self.was_in).sum())
            self.intrusion += int(now_in.sum())
            self.unknown += int(now_unknown.sum())
            self.zone_frames[np.arange(u.zones.size), u.zones] += 1
            for unit in np.flatnonzero(now_unknown & ~self.was_unknown).tolist():
                self.unknown_onsets += 1
                key = (u.reasons[unit] or "?").split(":")[0]
                self.reasons[key] = self.reasons.get(key, 0) + 1
        self.was_in, self.was_unknown = now_in, now_unknown

    def close(self) -> None:
        return None


def _stats(values: list[float], n_events: int) -> dict[str, float | int | None]:
    if not values:
        return {"p50": None, "p95": None, "max": None, "mean": None, "n_events": n_events}
    a = np.asarray(values)
    return {"p50": float(np.percentile(a, 50)), "p95": float(np.percentile(a, 95)), "max": float(a.max()),
            "mean": float(a.mean()), "n_events": n_events}


def run(ctx: ExperimentContext) -> SectionResult:
    """The ``latency`` section of ``circumsense experiments`` (its spurious health flags are counted, not printed)."""
    with quiet_health_log():
        return _run_section(ctx)


def _run_section(ctx: ExperimentContext) -> SectionResult:
    cfg = ctx.config
    n_events = 24 if ctx.quick else 240
    n_events_1k = 6 if ctx.quick else 20
    static_s = 60.0 if ctx.quick else 3600.0
    edge_albedo, edge_tilt = edge_tissue(cfg)
    ctx.progress("latency", 0.0)
    r100 = run_latency_events(cfg, n_events, ctx.seed)
    ctx.progress("latency", 0.25)
    r1k = run_latency_events(cfg.with_overrides(rate_hz=1000.0), n_events_1k, ctx.seed + 1)
    ctx.progress("latency", 0.4)
    rcal = run_latency_events(cfg, n_events, ctx.seed, albedo=TISSUE_ALBEDO, tilt_deg=0.0)
    ctx.progress("latency", 0.6)
    static = run_static_scene(cfg, static_s, ctx.seed + 2)
    ctx.progress("latency", 0.8)
    static_cal = run_static_scene(cfg, min(static_s, 60.0), ctx.seed + 2, albedo=TISSUE_ALBEDO, tilt_deg=0.0)
    ctx.progress("latency", 1.0)
    per_hour = static.false_intrusion_onsets * 3600.0 / static.duration_s
    s100, s1k = _stats(r100.latencies_ms, r100.n_events), _stats(r1k.latencies_ms, r1k.n_events)
    w100, w1k = (_stats(r100.warning_latencies_ms, r100.warning_events),
                 _stats(r1k.warning_latencies_ms, r1k.warning_events))
    scal, wcal = _stats(rcal.latencies_ms, rcal.n_events), _stats(rcal.warning_latencies_ms, rcal.warning_events)
    gaps = [g if math.isfinite(g) else None for g in STATIC_GAPS_MM]
    results = {"latency": {
        "tissue": {"albedo": edge_albedo, "tilt_deg": edge_tilt,
                   "note": "the darkest, most tilted tissue of [tissue]: the zone thresholds' own distances"},
        "intrusion_ms": s100 | {"missed": r100.missed},
        "warning_ms": w100 | {"missed": r100.warning_missed},
        "false_alarms_per_hour": per_hour,
        "false_alarms": {"onsets": static.false_intrusion_onsets, "simulated_s": static.duration_s,
                         "static_gaps_mm": gaps,
                         "unknown_unit_frames": static.unknown_frames,
                         "unknown_onsets": static.unknown_onsets,
                         "unknown_onsets_per_unit_hour": static.unknown_onsets * 3600.0
                         / (static.duration_s * cfg.n_units),
                         "unknown_onsets_by_reason": static.unknown_reasons,
                         "zone_fraction": static.zone_fraction},
        "intrusion_ms_1khz": s1k | {"missed": r1k.missed},
        "warning_ms_1khz": w1k | {"missed": r1k.warning_missed},
        "false_onsets_during_approaches": r100.false_onsets,
        "calibration_tissue": {
            "albedo": TISSUE_ALBEDO, "tilt_deg": 0.0,
            "note": "brighter than the edge of [tissue]: the same reports come earlier, at larger true gaps",
            "intrusion_ms": scal | {"missed": rcal.missed}, "warning_ms": wcal | {"missed": rcal.warning_missed},
            "intrusion_onsets_beyond_margin": rcal.false_onsets,
            "static_gaps_mm": gaps, "static_simulated_s": static_cal.duration_s,
            "static_zone_fraction": static_cal.zone_fraction},
        "paper_ms": {"mean": PAPER_LATENCY_MS[0], "std": PAPER_LATENCY_MS[1]},
    }}

    def fmt(x: float | int | None) -> str:
        return "–" if x is None else f"{x:.1f}"

    def row(name: str, st: dict[str, float | int | None], paper: str = "–") -> str:
        return f"| {name} | {fmt(st['p50'])} | {fmt(st['p95'])} | {fmt(st['max'])} | {paper} |"

    def zones_at(fr: dict[str, list[float]]) -> str:
        parts = []
        for u, g in enumerate(gaps):
            shares = {z: fr[z][u] for z in ("safe", "warning", "intrusion", "unknown") if fr[z][u] > 0}
            parts.append(f"{'nothing' if g is None else f'{g:g} mm'}: "
                         + ", ".join(f"{z} {100 * v:.0f} %" for z, v in shares.items()))
        return "; ".join(parts)

    md = [
        "## Zone latency and false alarms",
        "",
        f"Tissue at the edge of `[tissue]` (albedo {edge_albedo:.2f}, tilted {edge_tilt:g}°), where the zone "
        f"thresholds sit at the true distances: {r100.n_events} randomised approaches at 100 Hz (0.5-500 mm/s, a "
        f"quarter sudden impacts), {r1k.n_events} at 1 kHz; a static scene with spikes for "
        f"{static.duration_s / 60:.0f} simulated min"
        + (" (`--quick`; the full run simulates one hour)" if ctx.quick else "") + ".",
        "",
        "| entry latency (ms after the true crossing) | p50 | p95 | max | paper |",
        "|---|---|---|---|---|",
        row("intrusion, 100 Hz", s100, f"{PAPER_LATENCY_MS[0]:.0f} ± {PAPER_LATENCY_MS[1]:.0f}"),
        row("warning, 100 Hz", w100),
        row("intrusion, 1 kHz", s1k),
        row("warning, 1 kHz", w1k),
        row("intrusion, 100 Hz, calibration tissue", scal),
        row("warning, 100 Hz, calibration tissue", wcal),
        "",
        f"Missed: {r100.missed} intrusions and {r100.warning_missed} warnings (100 Hz), {r1k.missed} and "
        f"{r1k.warning_missed} (1 kHz). False intrusion onsets: {static.false_intrusion_onsets} in the static scene "
        f"({per_hour:.2f} per hour), {r100.false_onsets} during the approaches. Healthy units turned unknown "
        f"{static.unknown_onsets} times in the static scene ({static.unknown_frames} unit-frames; by reason: "
        + (", ".join(f"{k} {v}" for k, v in sorted(static.unknown_reasons.items())) or "none")
        + ").",
        "",
        f"The price, on calibration tissue (albedo {TISSUE_ALBEDO}, normal incidence): entries come before the "
        f"true crossing (negative latencies above); {rcal.false_onsets} intrusion onsets of {rcal.n_events} came "
        f"more than 0.25 mm early. The static plates read: {zones_at(static_cal.zone_fraction)} "
        f"(edge tissue: {zones_at(static.zone_fraction)}). docs/latency.md.",
        "",
    ]
    return SectionResult(results=results, report_md="\n".join(md))
