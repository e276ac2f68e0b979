"""Where a replay's time goes: a profile of ``replay_recording`` on a recording of the bench's frames.

    python benchmarks/profile_replay.py [--seconds 30] [--top 30] [--repeat 3]

Records ``--seconds`` of the paper's ring (1 x 4 units, 100 Hz: the frames and the pipeline's map
updates of ``circumsense bench``'s replay figure) through the Recorder into a temporary file, then
replays it ``--repeat`` times without a profiler (the best wall time, as frames/s and times real
time, and the time reading the recording alone takes: every frame and map update decoded, nothing
stepped), then once under cProfile, and prints the functions with the most time including callees.
cProfile's per-call overhead inflates small functions, so read shares, not absolute times. ``--parts``
prints instead each part's CPU time per frame on the thread's clock (which other processes do not move):
the whole replay, mcap's record parser alone, reading (records parsed, frames decoded, updates taken),
reading and comparing the updates, the pipeline alone. Figures, not assertions; compare two versions by
running both here, one after the other.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from mcap.stream_reader import StreamReader

from circumsense.apps.bench import REPLAY_RATE_HZ, synthetic_calibration, synthetic_frames
from circumsense.apps.replay import replay_recording
from circumsense.calibration import Calibration
from circumsense.config import Config, load_config
from circumsense.io.recording import Recorder, RecordingReader, ReplaySource
from circumsense.pipeline import Pipeline


def read_all(path: Path) -> int:
    """Decode every frame and map update of the recording as a replay does; the count."""
    try:
        source = ReplaySource(path, updates=True)
        recorded = source.recorded_update
    except TypeError:  # a version before the one-pass reader: its second pass, to compare the two
        source = ReplaySource(path)
        updates = source.reader.map_updates()
        recorded = lambda: next(updates, None)  # noqa: E731
    n = 0
    for _ in source:
        n += recorded() is not None
    return n


def _parts(path: Path, config: Config, calibration: Calibration, repeat: int) -> None:
    """Each part of a replay, CPU µs per frame on the thread's clock, best of ``repeat``."""
    frames = list(RecordingReader(path).frames())

    def cpu_us(fn: Callable[[], object]) -> float:
        best = float("inf")
        for _ in range(repeat):
            t0 = time.thread_time()
            fn()
            best = min(best, time.thread_time() - t0)
        return 1e6 * best / len(frames)

    def records() -> None:
        with open(path, "rb") as f:
            for _ in StreamReader(f, skip_magic=False).records:
                pass

    def reading() -> None:  # each frame's update is read with it and dropped undecoded at the next frame
        for _ in ReplaySource(path, updates=True):
            pass

    def pipeline_alone() -> None:
        pipe = Pipeline(config, calibration)
        for frame in frames:
            pipe.step(frame)

    pipe = Pipeline(config, calibration)
    updates = [pipe.step(frame) for frame in frames]

    def reading_and_comparing() -> None:
        source = ReplaySource(path, updates=True)
        for update, _ in zip(updates, source, strict=False):
            source.recorded_matches(update)

    print(f"replay of {len(frames)} frames, CPU us a frame (best of {repeat}): whole replay "
          f"{cpu_us(lambda: replay_recording(path)):.0f}; mcap's records alone {cpu_us(records):.0f}; reading "
          f"{cpu_us(reading):.0f}; reading and comparing {cpu_us(reading_and_comparing):.0f}; the pipeline alone "
          f"{cpu_us(pipeline_alone):.0f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="length of the recording, s (default 30)")
    ap.add_argument("--top", type=int, default=30, help="rows of the table")
    ap.add_argument("--repeat", type=int, default=3, help="unprofiled replays timed (the best is printed)")
    ap.add_argument("--parts", action="store_true", help="CPU time per frame of each part, no profile")
    args = ap.parse_args()
    config = load_config()
    calibration = synthetic_calibration(config)
    pipeline = Pipeline(config, calibration)
    with tempfile.TemporaryDirectory(prefix="circumsense-profile-") as tmp:
        path = Path(tmp) / "replay.mcap"
        with Recorder(path, config, calibration) as recorder:
            for frame in synthetic_frames(config, max(1, round(args.seconds * REPLAY_RATE_HZ)), seed=7):
                recorder.write_frame(frame)
                recorder.write_update(pipeline.step(frame))
        if args.parts:
            _parts(path, config, calibration, max(1, args.repeat))
            return
        n = result_frames = 0
        best = best_read = float("inf")
        for _ in range(max(1, args.repeat)):
            t0 = time.perf_counter()
            result_frames = replay_recording(path).frames
            best = min(best, time.perf_counter() - t0)
            t0 = time.perf_counter()
            n = read_all(path)
            best_read = min(best_read, time.perf_counter() - t0)
        print(f"replay: {result_frames} frames in {best:.3f} s (best of {args.repeat}): "
              f"{result_frames / best:.0f} frames/s, {result_frames / best / REPLAY_RATE_HZ:.1f}x real time; "
              f"reading alone ({n} frames and updates decoded): {best_read:.3f} s")
        profile = cProfile.Profile()
        t0 = time.perf_counter()
        profile.enable()
        result = replay_recording(path)
        profile.disable()
        print(f"replayed {result.frames} frames in {time.perf_counter() - t0:.2f} s under cProfile, "
              f"{result.mismatches} mismatches")
    pstats.Stats(profile).sort_stats("cumulative").print_stats(args.top)


if __name__ == "__main__":
    main()
