"""A flickering lamp against the ring: false-safe and unknown frames, with the flicker check and without.

    python benchmarks/flicker_grid.py [--seeds 1,2,3,4] [--frames 500] [--gap-mm 1.9] [--albedo 0.2]
                                      [--led-line per_unit|shared] [--healthy-s S]

A plate of the given albedo approaches unit 0 from 5 mm at 4 mm/s and holds at ``--gap-mm`` (default: the
darkest tissue ``[tissue]`` allows, inside the 2 mm warning distance); the simulator's lamp flickers
(``ElectronicsParams.flicker_v`` peak to peak at the output, ``flicker_hz``), each unit converted in its own
slot of the frame. For each lamp, every seed's run after its first second, unit 0: frames reported ``safe``
while the truth is within the warning distance, and frames ``unknown``, with the shipped
``health.flicker_max_counts`` and with the check off (the limit at full scale). ``--healthy-s S``: instead,
each seed's healthy ring with nothing in view and no lamp for ``S`` seconds, and the frames the flicker check
made it unknown (its false alarms). Figures, not assertions
(``tests/health/test_ambient_flicker.py`` asserts the cases that matter); docs/safety.md, "Flickering light".
"""

from __future__ import annotations

import argparse
import dataclasses
import logging

from circumsense.config import Config, load_config
from circumsense.kinematics import Robot
from circumsense.messages import Zone
from circumsense.pipeline import Pipeline
from circumsense.sim.electronics import ElectronicsParams
from circumsense.sim.motion import Motion, StraightTrajectory
from circumsense.sim.scenes import SceneSpec, build_scene
from circumsense.sim.source import SimSource
from circumsense.sim.world import World

#: (peak to peak at the output, V; Hz): mains, PWM-dimmed lights near multiples of the 100 Hz frame rate and
#: not, the frequencies where one of the ring's own samplings is blind (1 / 578 µs slots, 1 / 107 µs), and near
#: 17 300 Hz (blind to the slots and in step with the frames) with a slow beat: the check's known weak spot
LAMPS = ((0.1, 120.0), (0.2, 120.0), (1.0, 100.0), (0.3, 500.3), (0.3, 1000.0), (0.3, 1000.2), (0.1, 1000.2),
         (1.0, 1000.2), (0.3, 2000.4), (0.6, 1250.0), (1.0, 1387.0), (1.0, 1729.5), (0.3, 9346.0),
         (0.3, 17302.0), (1.0, 17302.0), (0.3, 17300.2), (0.5, 17300.5), (0.3, 17300.05))


def run(config: Config, flicker_v: float, flicker_hz: float, seeds: list[int], frames: int, gap_mm: float,
        albedo: float) -> tuple[int, int, int]:
    """(false-safe frames, unknown frames, frames scored) of unit 0 over the seeds."""
    spec = SceneSpec("plate", unit=0, gap_mm=gap_mm, from_mm=5.0, speed_mm_s=4.0, albedo=albedo)
    false_safe = unknown = scored = 0
    for seed in seeds:
        built = build_scene(config, spec, seed)
        calibration = SimSource(config, built.world, built.motion, seed, mocap=None).stage_calibration(seed=seed)[1]
        built = build_scene(config, spec, seed)
        sim = SimSource(config, built.world, built.motion, seed, mocap=None,
                        electronics=ElectronicsParams(flicker_v=flicker_v, flicker_hz=flicker_hz))
        pipe = Pipeline(config, calibration)
        for _ in range(frames):
            frame, truth = sim.next_frame()
            update = pipe.step(frame)
            if update is None or frame.t_s < 1.0:
                continue
            scored += 1
            false_safe += int(update.zones[0] == Zone.SAFE and truth.gap_mm[0] <= config.zones.warning_mm)
            unknown += int(update.zones[0] == Zone.UNKNOWN)
    return false_safe, unknown, scored


def false_alarms(config: Config, seeds: list[int], seconds: float) -> tuple[int, int]:
    """(frames a healthy ring was unknown for a flicker, frames run) over the seeds, nothing in view."""
    flagged = frames = 0
    for seed in seeds:
        motion = Motion(Robot(config.segments), StraightTrajectory(tuple(s.length_mm for s in config.segments)))
        sim = SimSource(config, World(), motion, seed, mocap=None)
        pipe = Pipeline(config, sim.stage_calibration(seed=seed)[1])
        for _ in range(round(seconds * config.rate_hz)):
            pipe.step(sim.next_frame()[0])
            flagged += any(r.startswith("ambient light flickering") for r in pipe.health.reasons())
            frames += 1
    return flagged, frames


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2,3,4", help="simulator seeds, comma-separated (default 1,2,3,4)")
    ap.add_argument("--frames", type=int, default=500, help="frames per run at 100 Hz (default 500)")
    ap.add_argument("--gap-mm", type=float, default=1.9, help="where the plate holds, mm (default 1.9)")
    ap.add_argument("--albedo", type=float, default=0.2, help="the plate's albedo (default 0.2: the darkest)")
    ap.add_argument("--healthy-s", type=float, default=0.0,
                    help="run each seed's healthy ring this long instead and count the flicker check's false alarms")
    ap.add_argument("--led-line", choices=("per_unit", "shared"), default="per_unit",
                    help="sampling.led_line: one pin per LED (default) or one line for the ring (LED_SHARED=1)")
    args = ap.parse_args()
    logging.disable(logging.WARNING)
    seeds = [int(s) for s in args.seeds.split(",")]
    shipped = dataclasses.replace(load_config(), led_line=args.led_line)
    if args.healthy_s > 0:
        flagged, frames = false_alarms(shipped, seeds, args.healthy_s)
        print(f"healthy ring, nothing in view, led_line {args.led_line}, seeds {args.seeds}: unknown for a flicker on "
              f"{flagged} of {frames} frames ({frames / shipped.rate_hz / 3600:.2f} ring-hours)")
        return
    off = dataclasses.replace(shipped, health=dataclasses.replace(shipped.health, flicker_max_counts=1023.0))
    print(f"unit 0, plate at {args.gap_mm} mm, albedo {args.albedo}, seeds {args.seeds}, {args.frames} frames each, "
          f"led_line {args.led_line}")
    print("| lamp (V p-p, Hz) | false safe, check off | unknown, check off | false safe | unknown |")
    print("|---|---|---|---|---|")
    for flicker_v, flicker_hz in LAMPS:
        fs_off, unk_off, n = run(off, flicker_v, flicker_hz, seeds, args.frames, args.gap_mm, args.albedo)
        fs_on, unk_on, _ = run(shipped, flicker_v, flicker_hz, seeds, args.frames, args.gap_mm, args.albedo)
        print(f"| {flicker_v:g} V, {flicker_hz:.10g} Hz | {fs_off} of {n} | {unk_off} | {fs_on} | {unk_on} |")


if __name__ == "__main__":
    main()
