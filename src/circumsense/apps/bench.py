"""``circumsense bench``: the pipeline's cost as ratios against a plain Algorithm 1, measured in one run.

    circumsense bench [--frames N] [--sizes 4,64,512,4096] [--replay-seconds S] [--quick] [--json OUT]

Absolute times on shared machines move 2-3x from run to run; a ratio of two codes timed side by side
in the same process, on the same frames, moves much less. So for each size the benchmark steps the
pipeline (:class:`~circumsense.pipeline.Pipeline`) and the plain reference
(:class:`~circumsense.apps.bench_reference.ReferenceAlgorithm1`: what a user would write from the
paper with numpy) through the same frames, interleaved frame by frame (the pipeline first on even
frames, the reference first on odd ones), each call timed from outside with ``perf_counter_ns``,
warm-up frames (the filter windows filling) not counted. It prints, ratios first:

- per size, ``pipeline / reference`` of the p50 and of the p99 per-frame times (below 1: the
  pipeline is faster) and each one's cost per unit (p50 / units); how the cost per unit grows
  between the two largest sizes (the default sizes: 4096 vs 512 units);
- 64 x 8 units at 1 kHz (the 512-unit size): the pipeline's p99 as a share of the 1 ms frame, timed
  alone on the same frames (and, for comparison, as it was interleaved with the reference);
- replay throughput: a recording of 1 x 4 units at 100 Hz (the pipeline's own updates, written
  through :class:`~circumsense.io.recording.Recorder`) re-run by
  :func:`~circumsense.apps.replay.replay_recording`, in frames/s and times real time, and the
  time a one-hour recording (360 000 frames) takes at that rate;

then, as context only, the absolute p50 / p99 of both and the calibration fit time (4 units x 60
points). Sizes: 4 is the paper's ring (1 x 4 units on one segment, 100 Hz); a multiple of 8 is
``units / 8`` rings of 8 units, one per disk, 16 disks per segment (64: 8 x 8 on one segment of 8
disks; 512: 64 x 8 on 4 segments, at 1 kHz; 4096: 512 x 8 on 32 segments), 100 Hz except 512.

The frames: every unit sees a fixed gap drawn in 0.7-6 mm (so some units are in warning or intrusion,
some beyond the calibrated band), read through its own curve with 1.2 counts of noise and rounded,
with the firmware's pull-up probe; every segment bends (0.2-0.8 rad) and turns slowly.
No faults: the reference has no health checks, so faults would not compare like with like.

Figures, not assertions: nothing here checks a time against a target.
"""

from __future__ import annotations

import dataclasses
import functools
import gc
import json
import os
import platform
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from circumsense.apps.bench_reference import ReferenceAlgorithm1
from circumsense.calibration import Calibration, LogisticParams, fit_calibration, reading_from_gap
from circumsense.calibration.unit import NEAR_NONE
from circumsense.config import Config, config_from_dict, load_config
from circumsense.kinematics import Robot
from circumsense.messages import RawFrame
from circumsense.pipeline import Pipeline

DEFAULT_SIZES = (4, 64, 512, 4096)
DEFAULT_FRAMES = 10_000
QUICK_FRAMES = 200
DEFAULT_REPLAY_S = 3600.0  # an hour of 1x4 frames, recorded and replayed in full
QUICK_REPLAY_S = 5.0
#: Timed frames at a size are ``frames * min(1, 64 / units)``, at least this many (quick: the second).
MIN_TIMED_FRAMES, MIN_TIMED_FRAMES_QUICK = 200, 30
KHZ_UNITS = 512  #: the size measured at 1 kHz: 64 rings x 8 units
DISKS_PER_SEGMENT = 16
REPLAY_RATE_HZ = 100.0
ONE_HOUR_FRAMES = 360_000

#: The curves of the synthetic units: the paper's sensor shape (reading rises as the gap closes).
UNIT_PARAMS = tuple(LogisticParams(v_max=850.0 + 15.0 * i, k_per_mm=-2.0 - 0.06 * i, d0_mm=1.5 + 0.03 * i,
                                   epsilon=35.0 + 1.5 * i) for i in range(8))


#: The ``[tissue]`` of every size: tissue like the calibration target, seen face on. The pipeline still
#: computes the gap interval (the same work), but its near end is then the nominal gap, the one
#: gap Algorithm 1 knows, so both codes decide the zones from the same number.
TISSUE_AS_TARGET = {"reflectance_min_rel": 1.0, "reflectance_max_rel": 1.0, "max_tilt_deg": 0.0}


# -- what is measured ----------------------------------------------------------------------------------
def size_config(n_units: int) -> Config:
    """The configuration of one benchmark size (module docstring); built with ``config_from_dict``.

    Raises
    ------
    ValueError
        ``n_units`` is neither 4 nor a positive multiple of 8 (the command line checks first).
    """
    if n_units == 4:
        return config_from_dict({"tissue": TISSUE_AS_TARGET}, file="<bench 1x4>")
    if n_units < 8 or n_units % 8:
        raise ValueError(f"n_units = {n_units}: expected 4 or a positive multiple of 8")
    n_rings = n_units // 8
    per_segment = min(DISKS_PER_SEGMENT, n_rings)
    n_segments = -(-n_rings // per_segment)
    segments = [{"name": f"s{s}", "length_mm": 4.0 * per_segment, "n_disks": per_segment}
                for s in range(n_segments)]
    rings = [{"name": f"r{i}", "segment": i // per_segment, "disk": i % per_segment + 1, "n_units": 8,
              "unit_spacing_mm": 4.3, "channels": list(range(8 * i, 8 * i + 8))} for i in range(n_rings)]
    rate_hz = 1000.0 if n_units == KHZ_UNITS else 100.0
    return config_from_dict({"sampling": {"rate_hz": rate_hz}, "segments": segments, "rings": rings,
                             "tissue": TISSUE_AS_TARGET},
                            file=f"<bench {n_rings}x8>")


def size_label(config: Config) -> str:
    """``"64x8 units on 4 segments, 1000 Hz"``."""
    per_ring = {r.n_units for r in config.rings}
    shape = f"{len(config.rings)}x{per_ring.pop()}" if len(per_ring) == 1 else f"{config.n_units}"
    return (f"{shape} units on {len(config.segments)} segment{'s' if len(config.segments) > 1 else ''}, "
            f"{config.rate_hz:g} Hz")


@functools.lru_cache(maxsize=4)
def _fitted_units(seed: int) -> Calibration:
    d = np.linspace(0.6, 5.0, 60)
    rng = np.random.default_rng(seed)
    v = np.stack([reading_from_gap(d, p) for p in UNIT_PARAMS], axis=1) + rng.normal(0, 0.5, (60, len(UNIT_PARAMS)))
    return fit_calibration(d, v, [f"u{i}" for i in range(len(UNIT_PARAMS))], model="logistic4")


def synthetic_calibration(config: Config, seed: int = 0) -> Calibration:
    """A fitted logistic calibration for every unit of ``config``: 8 distinct units, fitted once per
    process on 60 noisy points each (0.6-5 mm), repeated round the units (fitting thousands would
    take minutes)."""
    base = _fitted_units(seed)
    names = config.unit_names()
    # The synthetic curves rise monotonically all the way to contact, and the units say so. A real stage
    # starting at 0.6 mm could not exclude a near branch, and the zone rule would keep every unit near
    # the band's top unknown until it had evidence (docs/design.md#the-near-branch): not Algorithm 1.
    units = tuple(dataclasses.replace(base.units[i % len(base.units)], name=n, near_branch=NEAR_NONE)
                  for i, n in enumerate(names))
    return Calibration(units=units, provenance={**base.provenance, "source": "circumsense bench (synthetic)"},
                       reading_unit=base.reading_unit)


def synthetic_frames(config: Config, n_frames: int, seed: int = 1, first: int = 0) -> list[RawFrame]:
    """Frames ``first`` ... ``first + n_frames - 1`` of a clean stream of ``config`` (module docstring).

    The units' gaps depend on ``seed`` only, so consecutive blocks (``first`` = 0, n, 2n, ...) join
    into one stream; the noise of each block is drawn from ``(seed, first)``.
    """
    rng = np.random.default_rng([seed, first])
    robot = Robot(config.segments)
    n_seg, n = len(config.segments), config.n_channels
    unit_of_channel = np.zeros(n, dtype=np.intp)
    unit_of_channel[list(config.unit_channels)] = np.arange(config.n_units) % len(UNIT_PARAMS)
    params = LogisticParams(*(np.array([getattr(p, f) for p in UNIT_PARAMS])[unit_of_channel]
                              for f in ("v_max", "k_per_mm", "d0_mm", "epsilon")))
    level = reading_from_gap(np.random.default_rng(seed).uniform(0.7, 6.0, n), params)
    lengths = np.array([s.length_mm for s in config.segments])
    frames = []
    for k in range(first, first + n_frames):
        t = k / config.rate_hz
        arcs = np.column_stack([0.5 + 0.3 * np.sin(2.0 * np.pi * 0.2 * t + np.arange(n_seg)),
                                np.full(n_seg, 0.2 * t), lengths])
        counts = np.round(level + rng.normal(0.0, 1.2, n))
        # the firmware's pull-up probe: the load's divider against ~35 kOhm lifts a live input
        probe = np.round(counts + 0.033 * (1023.0 - counts) + rng.normal(0.0, 1.2, n))
        frames.append(RawFrame(t_s=t, seq=k, readings_counts=counts,
                               cable_lengths_mm=robot.cable_lengths_from_arcs(arcs),
                               device_t_us=round(t * 1e6), probe_counts=probe))
    return frames


CLOCKS = ("cpu", "wall")


@dataclasses.dataclass(frozen=True)
class Timing:
    """Per-frame times of one code at one size, s (warm-up excluded), on two clocks.

    ``cpu_s`` is the thread's own CPU time (``time.thread_time_ns``): other processes do not move
    it, so it is what compares two codes on a shared machine. ``wall_s`` (``time.perf_counter_ns``)
    is what a real-time frame sees; on a quiet machine the two agree, under load the wall time of a
    long call grows with every time slice it waits for, that of a short call mostly in its p99.
    """

    cpu_s: np.ndarray
    wall_s: np.ndarray

    def p(self, clock: str, q: float) -> float:
        """The ``q``-th percentile of the ``clock`` ("cpu" or "wall") times, s."""
        times: np.ndarray = self.cpu_s if clock == "cpu" else self.wall_s
        return float(np.percentile(times, q))


@dataclasses.dataclass(frozen=True)
class SizeResult:
    """Pipeline and reference at one size."""

    n_units: int
    label: str
    rate_hz: float
    warmup_frames: int
    pipeline: Timing
    reference: Timing
    #: the pipeline alone on the same frames (a fresh one, no reference between its frames), if measured
    pipeline_alone: Timing | None = None

    @property
    def timed_frames(self) -> int:
        return int(self.pipeline.cpu_s.size)

    def ratio(self, clock: str, q: float) -> float:
        """Pipeline / reference of the ``q``-th percentile on ``clock``."""
        return self.pipeline.p(clock, q) / self.reference.p(clock, q)

    def per_unit_us(self, which: str) -> float:
        """CPU-time p50 per unit, µs, of ``"pipeline"`` or ``"reference"``."""
        timing: Timing = getattr(self, which)
        return 1e6 * timing.p("cpu", 50) / self.n_units


def _clock_overhead_ns(repeats: int = 2000) -> tuple[float, float]:
    """What :func:`time_interleaved`'s bracket adds to a call that does nothing: (CPU, wall), ns."""
    cpu, wall = np.empty(repeats), np.empty(repeats)
    tc, tw = time.thread_time_ns, time.perf_counter_ns

    def nothing(_: Any) -> None:
        return None

    for k in range(repeats):
        c0 = tc()
        w0 = tw()
        nothing(None)
        w1 = tw()
        c1 = tc()
        cpu[k], wall[k] = c1 - c0, w1 - w0
    return float(np.median(cpu)), float(np.median(wall))


def time_interleaved(steps: Sequence[Callable[[RawFrame], Any]], frames: Sequence[RawFrame],
                     warmup: int) -> list[Timing]:
    """Step every callable through every frame, interleaved, alternating which goes first.

    Returns per callable the times of the frames after ``warmup`` on both clocks (:class:`Timing`),
    less the median time the timing itself takes around an empty call (a few µs of CPU clock on a
    virtual machine, where reading it is a system call). The garbage collector is run once before
    the timed frames, then left on (a live session has it too), so its pauses land on whichever
    code happens to run.
    """
    n = len(steps)
    cpu = np.zeros((n, len(frames)))
    wall = np.zeros((n, len(frames)))
    tc, tw = time.thread_time_ns, time.perf_counter_ns
    cpu_overhead, wall_overhead = _clock_overhead_ns()
    for k, frame in enumerate(frames):
        if k == warmup:
            gc.collect()
        order = range(n) if k % 2 == 0 else range(n - 1, -1, -1)
        for i in order:
            c0 = tc()
            w0 = tw()
            steps[i](frame)
            w1 = tw()
            c1 = tc()
            cpu[i, k], wall[i, k] = c1 - c0, w1 - w0
    return [Timing(cpu_s=1e-9 * np.maximum(c[warmup:] - cpu_overhead, 0.0),
                   wall_s=1e-9 * np.maximum(w[warmup:] - wall_overhead, 0.0)) for c, w in zip(cpu, wall, strict=True)]


def timed_frames(n_units: int, frames: int, quick: bool) -> int:
    """Frames timed at a size: ``frames`` up to 64 units, fewer beyond (the reference gets slow)."""
    floor = MIN_TIMED_FRAMES_QUICK if quick else MIN_TIMED_FRAMES
    return max(floor, round(frames * min(1.0, 64.0 / n_units)))


def measure_size(n_units: int, n_timed: int, alone: bool = False) -> SizeResult:
    """Pipeline vs reference at one size, on the same frames (see :func:`time_interleaved`).

    With ``alone``, a fresh pipeline is then timed by itself on the same frames: between frames of a
    live session other code runs too, but not the reference, whose allocations evict the pipeline's
    state from the caches (at 512 units the interleaved pipeline took ~20 % longer, in blocks of frames
    alternating the two ways). Being measured after, not interleaved, that figure carries whatever
    the machine does meanwhile: on a shared virtual machine the same code's CPU time was seen to
    jump 1.8x from one block of 200 frames to the next.
    """
    config = size_config(n_units)
    calibration = synthetic_calibration(config)
    pipeline, reference = Pipeline(config, calibration), ReferenceAlgorithm1(config, calibration)
    f = config.filter
    # every window full (and the health checks' histories) before any frame counts
    warmup = 2 * max(f.iqr_window, f.ma_window, f.fast_window, config.health.stuck_samples)
    frames = synthetic_frames(config, warmup + n_timed)
    t_pipe, t_ref = time_interleaved([pipeline.step, reference.step], frames, warmup)
    t_alone = time_interleaved([Pipeline(config, calibration).step], frames, warmup)[0] if alone else None
    return SizeResult(n_units=config.n_units, label=size_label(config), rate_hz=config.rate_hz,
                      warmup_frames=warmup, pipeline=t_pipe, reference=t_ref, pipeline_alone=t_alone)


@dataclasses.dataclass(frozen=True)
class ReplayFigure:
    recorded_s: float
    frames: int
    generate_s: float
    replay_s: float
    mismatches: int
    compared: int

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.replay_s

    @property
    def x_real_time(self) -> float:
        return self.frames_per_s / REPLAY_RATE_HZ

    @property
    def one_hour_s(self) -> float:
        return ONE_HOUR_FRAMES / self.frames_per_s


def measure_replay(seconds: float, progress: TextIO | None = None) -> ReplayFigure:
    """Record ``seconds`` of 1 x 4 units at 100 Hz (frames and the pipeline's updates) through the
    Recorder into a temporary file, then time :func:`~circumsense.apps.replay.replay_recording` on it.

    With ``progress`` (a stream), a progress line on it while each of the two runs
    (:class:`~circumsense.apps.status.Progress`: the default hour takes minutes each). Counting a
    frame costs about a microsecond, a frame's replay about a millisecond.
    """
    from circumsense.apps.replay import replay_recording
    from circumsense.apps.status import Progress
    from circumsense.io.recording import Recorder

    config = load_config()
    calibration = synthetic_calibration(config)
    pipeline = Pipeline(config, calibration)
    n = max(1, round(seconds * REPLAY_RATE_HZ))
    with tempfile.TemporaryDirectory(prefix="circumsense-bench-") as tmp:
        path = Path(tmp) / "replay.mcap"
        made = Progress("bench: replay, recording", total=n, stream=progress) if progress is not None else None
        t0 = time.perf_counter()
        with Recorder(path, config, calibration) as recorder:
            block = 5000  # frames made a block at a time: memory stays small for an hour's recording
            for start in range(0, n, block):
                for frame in synthetic_frames(config, min(block, n - start), seed=7, first=start):
                    recorder.write_frame(frame)
                    recorder.write_update(pipeline.step(frame))
                    if made is not None:
                        made.advance()
        generate_s = time.perf_counter() - t0
        if made is not None:
            made.close()
        replayed = [Progress("bench: replay", total=n, stream=progress)] if progress is not None else []
        gc.collect()
        t0 = time.perf_counter()
        result = replay_recording(path, sinks=replayed)  # the session closes (erases) the progress line
        replay_s = time.perf_counter() - t0
    return ReplayFigure(recorded_s=n / REPLAY_RATE_HZ, frames=result.frames, generate_s=generate_s,
                        replay_s=replay_s, mismatches=result.mismatches, compared=result.compared)


def calibration_fit_s(repeats: int) -> tuple[float, float]:
    """(median, min) wall time of fitting 4 units x 60 points (logistic3), s."""
    d = np.linspace(0.6, 5.0, 60)
    rng = np.random.default_rng(2)
    v = np.stack([reading_from_gap(d, p) for p in UNIT_PARAMS[:4]], axis=1) + rng.normal(0, 1.2, (60, 4))
    names = [f"u{i}" for i in range(4)]
    fit_calibration(d, v, names, model="logistic3")  # import scipy once
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fit_calibration(d, v, names, model="logistic3")
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), float(min(times))


# -- the run -------------------------------------------------------------------------------------------
@dataclasses.dataclass
class BenchOptions:
    frames: int = DEFAULT_FRAMES
    sizes: tuple[int, ...] = DEFAULT_SIZES
    replay_seconds: float = DEFAULT_REPLAY_S
    quick: bool = False
    json_path: Path | None = None


def _load() -> float | None:
    """The 1-minute load average, where the system has one."""
    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):
        return None


def _ms(t_s: float) -> str:
    return f"{1e3 * t_s:8.3f}"


def _compiled_kernels() -> list[str]:
    """The stages the pipelines of this run ran compiled (numba), by name; none without numba."""
    from circumsense import health_kernel, ranging_kernel
    from circumsense.filtering import filter_kernel
    from circumsense.kinematics import pose_kernel
    from circumsense.mapping import zone_kernel

    return [name for name, k in (("filter", filter_kernel.KERNEL), ("health checks", health_kernel.KERNEL),
                                 ("disk poses", pose_kernel.POSE_KERNEL), ("sensor rays", pose_kernel.RAY_KERNEL),
                                 ("ranging", ranging_kernel.GAP_KERNEL), ("zone rule", zone_kernel.KERNEL))
            if k is not None]


def run_bench(options: BenchOptions, out: TextIO | None = None, progress: TextIO | None = None) -> dict[str, Any]:
    """Measure everything, print the report on ``out`` (default: standard output) and progress lines on
    ``progress`` (default: standard error); returns the figures (the ``--json`` document)."""
    t_start = time.perf_counter()
    out = sys.stdout if out is None else out
    progress = sys.stderr if progress is None else progress

    def note(text: str) -> None:
        print(f"bench: {text}", file=progress, flush=True)

    load_start, started = _load(), time.strftime("%Y-%m-%dT%H:%M:%S%z")
    results: list[SizeResult] = []
    for n_units in options.sizes:
        n_timed = timed_frames(n_units, options.frames, options.quick)
        note(f"{n_units} units: pipeline and reference interleaved on {n_timed} frames ...")
        t0 = time.perf_counter()
        r = measure_size(n_units, n_timed, alone=n_units == KHZ_UNITS)
        results.append(r)
        note(f"{n_units} units ({r.label}): {r.warmup_frames} warm-up + {n_timed} timed frames in "
             f"{time.perf_counter() - t0:.1f} s: ratio p50 {r.ratio('cpu', 50):.3f}x (CPU time)")
    khz = next((r for r in results if r.n_units == KHZ_UNITS), None)
    note(f"replay: recording {options.replay_seconds:g} s of 1x4 units at 100 Hz through the Recorder ...")
    replay = measure_replay(options.replay_seconds, progress=progress)
    note(f"replay: generated in {replay.generate_s:.1f} s, replayed in {replay.replay_s:.1f} s")
    fit_median_s, fit_min_s = calibration_fit_s(3 if options.quick else 7)

    load_end = _load()
    p = lambda *a: print(*a, file=out)  # noqa: E731
    p("circumsense bench: the pipeline against a plain reference of Algorithm 1 "
      "(circumsense.apps.bench_reference), interleaved frame by frame in one process, same frames, "
      "warm-up excluded")
    if load_start is not None and load_end is not None:
        # Other processes descheduling this one land in whichever code is running, in its wall time.
        p(f"load average {load_start:.1f} at the start, {load_end:.1f} at the end, on {os.cpu_count()} CPUs "
          "(above the CPU count, wall times are mostly other processes' time)")
    compiled = _compiled_kernels()
    p(f"compiled kernels (numba, the 'fast' extra): {', '.join(compiled) if compiled else 'none, the numpy code ran'}")
    p("")
    p("ratios (pipeline / reference; below 1 the pipeline is faster). CPU: the thread's own time, which other")
    p("processes do not move (compare these); wall: what a real-time frame sees (equal on a quiet machine)")
    p(f"  {'units':>5}  {'layout':<36} {'frames':>6}  {'CPU p50':>8}  {'CPU p99':>8}  {'wall p50':>8}  "
      f"{'wall p99':>8}   CPU per unit, p50: pipeline / reference")
    for r in results:
        cells = "  ".join(f"{r.ratio(clock, q):7.3f}x" for clock in CLOCKS for q in (50, 99))
        p(f"  {r.n_units:>5}  {r.label:<36} {r.timed_frames:>6}  {cells}"
          f"   {r.per_unit_us('pipeline'):8.3f} / {r.per_unit_us('reference'):8.3f} us")
    growth: dict[str, Any] | None = None
    if len(results) >= 2:
        a, b = sorted(results, key=lambda r: r.n_units)[-2:]
        growth = {"from_units": a.n_units, "to_units": b.n_units, "clock": "cpu",
                  "pipeline": b.per_unit_us("pipeline") / a.per_unit_us("pipeline"),
                  "reference": b.per_unit_us("reference") / a.per_unit_us("reference")}
        p(f"  cost per unit (CPU p50) at {b.n_units} vs {a.n_units} units: pipeline {growth['pipeline']:.3f}x, "
          f"reference {growth['reference']:.3f}x")
    if khz is not None and khz.pipeline_alone is not None:
        frame_s = 1e-3
        p(f"  64x8 units at 1 kHz: pipeline p99 = {khz.pipeline_alone.p('wall', 99) / frame_s:.3f}x the 1 ms frame "
          f"alone (CPU {khz.pipeline_alone.p('cpu', 99) / frame_s:.3f}x, wall p50 "
          f"{khz.pipeline_alone.p('wall', 50) / frame_s:.3f}x); interleaved with the reference "
          f"{khz.pipeline.p('wall', 99) / frame_s:.3f}x")
    else:
        p(f"  64x8 units at 1 kHz: not measured ({KHZ_UNITS} is not among --sizes)")
    p(f"  replay of a {replay.recorded_s:g} s recording (1x4 units, 100 Hz, {replay.frames} frames): "
      f"{replay.x_real_time:.2f}x real time (wall; {replay.frames_per_s:.0f} frames/s; a one-hour recording, "
      f"{ONE_HOUR_FRAMES} frames, in {replay.one_hour_s:.0f} s); {replay.mismatches} mismatches in "
      f"{replay.compared} map updates compared")
    p("")
    p("absolute times, ms per frame (context only: machines differ 2-3x from run to run)")
    p(f"  {'units':>5}  {'pipeline':>8} {'CPU p50':>8} {'p99':>8} {'wall p50':>8} {'p99':>8}   {'reference':>9} "
      f"{'CPU p50':>8} {'p99':>8} {'wall p50':>8} {'p99':>8}")
    for r in results:
        both = [" ".join(_ms(t.p(clock, q)) for clock in CLOCKS for q in (50, 99)) for t in (r.pipeline, r.reference)]
        p(f"  {r.n_units:>5}  {'':>8} {both[0]}   {'':>9} {both[1]}")
    p(f"  calibration fit, 4 units x 60 points (logistic3): median {1e3 * fit_median_s:.2f} ms, "
      f"min {1e3 * fit_min_s:.2f} ms (wall)")
    p(f"  replay recording generated (pipeline + Recorder) in {replay.generate_s:.1f} s, "
      f"replayed in {replay.replay_s:.1f} s")
    elapsed = time.perf_counter() - t_start
    figures: dict[str, Any] = {
        "command": "circumsense bench", "started": started,
        "machine": {"python": platform.python_version(), "numpy": np.__version__, "platform": platform.platform(),
                    "processor": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
                    "load_average_start": load_start, "load_average_end": load_end,
                    "compiled_kernels": compiled},
        "options": {"frames": options.frames, "sizes": list(options.sizes),
                    "replay_seconds": options.replay_seconds, "quick": options.quick},
        "sizes": [{"units": r.n_units, "layout": r.label, "rate_hz": r.rate_hz, "warmup_frames": r.warmup_frames,
                   "timed_frames": r.timed_frames,
                   "ratio": {clock: {"p50": r.ratio(clock, 50), "p99": r.ratio(clock, 99)} for clock in CLOCKS},
                   **{which: {**{f"{clock}_{q}_ms": 1e3 * getattr(r, which).p(clock, int(q[1:]))
                                 for clock in CLOCKS for q in ("p50", "p99")},
                              "cpu_per_unit_us": r.per_unit_us(which)} for which in ("pipeline", "reference")}}
                  for r in results],
        "per_unit_growth": growth,
        "khz_64x8": None if khz is None or khz.pipeline_alone is None else {
            "alone": {f"{clock}_{q}_frame_fraction": khz.pipeline_alone.p(clock, int(q[1:])) / 1e-3
                      for clock in CLOCKS for q in ("p50", "p99")},
            "interleaved": {f"{clock}_{q}_frame_fraction": khz.pipeline.p(clock, int(q[1:])) / 1e-3
                            for clock in CLOCKS for q in ("p50", "p99")}},
        "replay": {"recorded_s": replay.recorded_s, "frames": replay.frames, "frames_per_s": replay.frames_per_s,
                   "x_real_time": replay.x_real_time, "one_hour_s": replay.one_hour_s,
                   "mismatches": replay.mismatches, "compared": replay.compared,
                   "generate_s": replay.generate_s, "replay_s": replay.replay_s},
        "calibration_fit_ms": {"median": 1e3 * fit_median_s, "min": 1e3 * fit_min_s},
        "elapsed_s": elapsed,
    }
    if options.json_path is not None:
        try:
            options.json_path.write_text(json.dumps(figures, indent=2) + "\n", encoding="utf-8")
        except OSError as exc:
            from circumsense.errors import ConfigError

            raise ConfigError(f"--json {options.json_path}: cannot write the figures ({exc.strerror})") from None
    p("")
    p(f"bench: done in {elapsed:.0f} s ({len(results)} sizes, replay, calibration fit)"
      + (f"; figures written to {options.json_path}" if options.json_path is not None else ""))
    return figures
