"""A live session: source → pipeline → (recorder, status line), used by ``run`` and ``record``.

The loop reads frames with a short timeout so that a silent link still
refreshes the status (the map ages units to UNKNOWN via ``Pipeline.poll``);
polled updates are shown but never recorded, so a recording holds exactly one
map update per raw frame and replays bit-identically.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TextIO

from circumsense.io.recording import Recorder
from circumsense.io.source import Source
from circumsense.messages import MapUpdate, Zone

_SHORT = {"seq_gaps": "gaps", "frames_lost": "lost", "crc_errors": "crc", "frames_dropped": "dropped"}


@dataclass
class SessionStats:
    """What a session did."""

    frames: int = 0
    duration_s: float = 0.0
    truths: int = 0
    last_update: MapUpdate | None = None
    health: Any = None
    zone_counts: dict[str, int] = field(default_factory=dict)


def status_line(update: MapUpdate | None, health: Any, names: list[str], elapsed_s: float) -> str:
    """One terminal line: zones and gaps per unit, then the link."""
    parts = [f"{elapsed_s:7.1f}s"]
    if update is None:
        parts.append("no frames yet")
    else:
        for i, name in enumerate(names[: update.n_units]):
            z = Zone(int(update.zones[i])).name
            g = update.gap_mm[i]
            parts.append(f"{name} {z:<9} {'  -  ' if math.isnan(g) else f'{g:5.2f}'}mm")
    h = health
    if h is not None:
        link = [f"{getattr(h, 'frames_per_s', math.nan):6.1f} Hz"]
        for key in ("seq_gaps", "frames_lost", "crc_errors", "frames_dropped"):
            if hasattr(h, key):
                link.append(f"{_SHORT[key]} {getattr(h, key)}")
        link.append(str(getattr(h, "mode", "")))
        link.append("connected" if getattr(h, "connected", True) else "DISCONNECTED")
        age = getattr(h, "last_frame_age_s", 0.0)
        if age > 0.2 and math.isfinite(age):
            link.append(f"silent {age:.1f}s")
        parts.append(" ".join(link))
    return " | ".join(parts)


def sim_truth_queue(source: Source) -> Any:
    """The simulated device's truth deque behind a ``sim://`` SerialSource, or None."""
    port = getattr(source, "_port", None)
    device = getattr(port, "device", None)
    return getattr(device, "truth", None)


def run_session(source: Source, pipeline: Any, *, seconds: float | None = None,
                recorder: Recorder | None = None, status: TextIO | None = sys.stderr,
                status_interval_s: float = 0.25, should_stop: Callable[[], bool] | None = None) -> SessionStats:
    """Run the pipeline on a source until ``seconds`` pass, the source ends, or ``should_stop()``.

    Parameters
    ----------
    source : Source
    pipeline : Pipeline
        ``step(frame) -> MapUpdate``, ``poll(t_s)``, ``last_ranges``, ``config``.
    seconds : float, optional
        Host seconds to run; forever if omitted (stop with Ctrl-C).
    recorder : Recorder, optional
        Gets every frame, its update and ranges, and the simulator's truth when
        the source is a ``sim://`` port.
    status : text stream or None
        Where the status line goes (``\\r``-refreshed); None for quiet.
    """
    names = pipeline.config.unit_names()
    stats = SessionStats()
    truth_q = sim_truth_queue(source) if recorder is not None else None
    t0 = time.monotonic()
    last_status = -math.inf
    last_update: MapUpdate | None = None
    try:
        while True:
            now = time.monotonic()
            if seconds is not None and now - t0 >= seconds:
                break
            if should_stop is not None and should_stop():
                break
            frame = source.read(0.02)
            if frame is None:
                if getattr(source, "exhausted", False):  # a replay that has ended
                    break
                polled = pipeline.poll(time.monotonic())
                if polled is not None:
                    last_update = polled
            else:
                update = pipeline.step(frame)
                last_update = update
                stats.frames += 1
                if recorder is not None:
                    recorder.write_frame(frame)
                    recorder.write_update(update, pipeline.last_ranges)
                    if truth_q is not None:
                        while truth_q and truth_q[0][0] <= frame.seq:
                            seq, truth = truth_q.popleft()
                            if seq == frame.seq:
                                recorder.write_truth(frame.t_s, truth, seq=seq)
                                stats.truths += 1
            if status is not None and now - last_status >= status_interval_s:
                last_status = now
                status.write("\r" + status_line(last_update, source.health(), names, now - t0) + "\x1b[K")
                status.flush()
    finally:
        stats.duration_s = time.monotonic() - t0
        stats.last_update = last_update
        stats.health = source.health()
        if status is not None:
            status.write("\n")
            status.flush()
    return stats
