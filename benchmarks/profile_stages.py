"""Where a frame's time goes, stage by stage: ``Pipeline.step``'s stages timed on the thread's CPU clock.

    python benchmarks/profile_stages.py [--units 4] [--frames 3000]

Steps a pipeline through the bench's frames (after its warm-up) with a copy of ``Pipeline.step``'s body
that reads ``time.thread_time_ns`` between the stages, and prints each stage's mean CPU time per frame
and its share. Each reading of the clock costs ~2 µs on a virtual machine (a system call), charged to the
stage after it: read shares and differences between versions, not absolute times. Compare two versions
by running both here, one after the other (``PYTHONPATH=other/src``). Figures, not assertions.
"""

from __future__ import annotations

import argparse
import collections
import time

import numpy as np

from circumsense.apps.bench import size_config, synthetic_calibration, synthetic_frames
from circumsense.filtering.fast import median_push
from circumsense.messages import MapUpdate, RawFrame
from circumsense.pipeline import Pipeline


def timed_step(p: Pipeline, frame: RawFrame, acc: dict[str, int]) -> MapUpdate:
    """``Pipeline.step`` (without the LED reference's unknown units), the CPU time of each stage added to ``acc``."""
    last = [time.thread_time_ns()]

    def mark(name: str) -> None:
        now = time.thread_time_ns()
        acc[name] += now - last[0]
        last[0] = now

    raw = p._units(frame.readings_counts)
    valid = np.isfinite(raw)
    probe = None if frame.probe_counts is None else p._units(frame.probe_counts)
    dark = None if frame.dark_counts is None else p._units(frame.dark_counts)
    led = None if frame.led_counts is None else p._units(frame.led_counts)
    p.led_reference.step(led)
    reading = raw if led is None else raw * p.led_reference.scale
    mark("frame to units, LED reference")
    filtered = p.filter.push(reading, valid)
    mark("filter (Tukey fences, moving average)")
    fast = median_push(p.fast, reading, valid)
    near = fast if p.near is None else median_push(p.near, reading, valid)
    mark("fast and near-field medians")
    unhealthy = p.health.check(frame.t_s, frame.seq, raw, fast, valid, probe, dark, led)
    reasons = p.health.reasons()
    mark("health checks")
    T_world_disk, p_world_sensor, o_world_sensor = p._rays(frame.cable_lengths_mm)
    mark("disk poses and sensor rays")
    ranges, gap_min, gap_max = p.ranger.range_interval(frame.t_s, filtered, unhealthy)
    mark("ranging and gap interval")
    zones, why = p.zone_rule.decide(filtered, fast, ranges.status, unhealthy, reasons,
                                    evidence=~p.health.unit_unhealthy, data_gap=p.health.data_gap, near_counts=near)
    mark("zone rule")
    p_obstacle = p.map.observe(frame.t_s, ranges, p_world_sensor, o_world_sensor)
    mark("map")
    p._forget_recovered(unhealthy)
    p.last_ranges, p.last_fast_counts = ranges, fast
    gap_min[p.zone_rule.ambiguous] = 0.0
    update = MapUpdate(t_s=frame.t_s, seq=frame.seq, zones=zones, gap_mm=ranges.gap_mm, gap_min_mm=gap_min,
                       gap_max_mm=gap_max, status=ranges.status, filtered_counts=filtered,
                       p_world_sensor_mm=p_world_sensor, o_world_sensor=o_world_sensor,
                       p_world_obstacle_mm=p_obstacle, T_world_disk=T_world_disk, reasons=why)
    p.map.last = update
    mark("building the update")
    return update


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--units", type=int, default=4, help="a bench size: 4 or a multiple of 8 (default 4)")
    ap.add_argument("--frames", type=int, default=3000, help="frames timed after the warm-up")
    args = ap.parse_args()
    config = size_config(args.units)
    pipeline = Pipeline(config, synthetic_calibration(config))
    frames = synthetic_frames(config, 40 + args.frames)
    for frame in frames[:40]:
        pipeline.step(frame)
    t0 = time.thread_time_ns()
    for frame in frames[40:]:
        pipeline.step(frame)
    plain = (time.thread_time_ns() - t0) / args.frames / 1e3
    acc: dict[str, int] = collections.defaultdict(int)
    timed = Pipeline(config, synthetic_calibration(config))
    for frame in frames[:40]:
        timed.step(frame)
    for frame in frames[40:]:
        timed_step(timed, frame, acc)
    total = sum(acc.values())
    print(f"{args.units} units: Pipeline.step {plain:.1f} us CPU a frame; stage by stage "
          f"{total / args.frames / 1e3:.1f} us (each with its clock reading)")
    for name, ns in sorted(acc.items(), key=lambda kv: -kv[1]):
        print(f"  {name:40s} {ns / args.frames / 1e3:7.1f} us  {100 * ns / total:5.1f} %")


if __name__ == "__main__":
    main()
