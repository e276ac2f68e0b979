"""Replay a recording through the pipeline and compare with what was recorded.

The pipeline is rebuilt from the recording's own config and calibration; each
raw frame (with its pull-up probe readings, when it has them: the health check
uses them) is stepped, after the link reports the live session handed to the
pipeline before it (``/circumsense/link``: CRC errors and a closed port turn
every unit UNKNOWN), and the update compared with the update recorded with that
frame by :func:`~circumsense.io.recording.update_matches` (bit-identical,
NaN equal to NaN, ``compute_s`` ignored; in a recording of format 3 by the bytes
first). A recording made before the link
channel existed replays without link reports, as it always did: map updates
after a CRC error the live session saw then differ. With recorded truth (a ``sim://``
session) the run is also scored by :class:`circumsense.apps.evaluation.Evaluator`
against the true gap at each frame.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from circumsense.errors import RecordingError
from circumsense.io.recording import PREFIX, ReplaySource
from circumsense.messages import MapUpdate
from circumsense.session import Sink, Step, run


@dataclass
class ReplayResult:
    """Outcome of :func:`replay_recording`."""

    frames: int = 0
    compared: int = 0
    mismatches: int = 0
    first_mismatch_seq: int | None = None
    truncated: bool = False
    truths: int = 0
    probe_frames: int = 0  #: frames that carried pull-up probe readings (wire protocol v2)
    link_reports: int = 0  #: recorded link reports handed to the pipeline
    link_channel: bool = True  #: the recording has /circumsense/link (False: made before it existed)
    recorded_by: str | None = None  #: the circumsense version that recorded it (None: before 0.2.0)
    format_version: int | None = None  #: the recording's format (docs/recording.md)
    summary: dict[str, Any] = field(default_factory=dict)


class ReplayComparator:
    """A session sink comparing every re-computed map update with the one recorded with its frame.

    ``matches(update)`` says whether ``update`` is that recorded update, or None if there is none
    (:meth:`ReplaySource.recorded_matches <circumsense.io.recording.ReplaySource.recorded_matches>`).
    """

    def __init__(self, matches: Callable[[MapUpdate], bool | None], result: ReplayResult,
                 count_truth: bool = False) -> None:
        self.matches = matches
        self.result = result
        self.wants_truth = count_truth

    def on_step(self, step: Step) -> None:
        if step.frame is None or step.update is None:
            return
        r = self.result
        r.frames += 1
        r.probe_frames += step.frame.probe_counts is not None
        r.link_reports += len(step.link_reports)
        r.truths += step.truth is not None
        same = self.matches(step.update)
        if same is None:
            return
        r.compared += 1
        if not same:
            r.mismatches += 1
            if r.first_mismatch_seq is None:
                r.first_mismatch_seq = step.frame.seq

    def close(self) -> None:
        return None


def replay_recording(path: str | Path, pace: str = "fast", evaluate: bool = False,
                     sinks: Sequence[Sink] = (), accept_fingerprint: bool = False) -> ReplayResult:
    """Re-run the pipeline on a recording: one session of the recording, the pipeline and the comparator.

    Parameters
    ----------
    path : str or Path
    pace : {"fast", "recorded"}
    evaluate : bool
        Also build the summary.json figures (``result.summary``) from the recorded truth, scored
        as the live session would have been (:class:`~circumsense.apps.evaluation.Evaluator`).
    sinks : sequence of Sink
        More sinks of the session (the viewer).
    accept_fingerprint : bool
        Replay with the start-up identity check off (``--accept-fingerprint``).

    Raises
    ------
    RecordingError
        No calibration in the recording.
    """
    from circumsense.pipeline import Pipeline

    source = ReplaySource(path, pace=pace, updates=True)
    reader = source.reader
    if source.calibration is None:
        raise RecordingError(f"{path}: /circumsense/calibration: no calibration recorded; cannot replay")
    config = source.config
    if accept_fingerprint:
        from dataclasses import replace

        config = config.with_overrides(health=replace(config.health, fingerprint_check=False))
    pipeline = Pipeline(config, source.calibration)
    result = ReplayResult(link_channel=PREFIX + "link" in reader.topics, recorded_by=reader.recorded_by,
                          format_version=reader.format_version)
    all_sinks: list[Sink] = [ReplayComparator(source.recorded_matches, result, count_truth=evaluate)]
    evaluator = None
    if evaluate:
        from circumsense.apps.evaluation import Evaluator

        evaluator = Evaluator(source.config)
        all_sinks.append(evaluator)
    try:
        run(source, pipeline, [*all_sinks, *sinks], poll_s=0.0)
    finally:
        source.close()
    result.truncated = reader.truncated
    if evaluator is not None:
        result.summary = evaluator.summary() if evaluator.frames else {"frames": 0}
        result.summary["replay"] = {"file": str(path), "frames": result.frames, "compared": result.compared,
                                    "mismatches": result.mismatches, "truth_frames": result.truths,
                                    "link_reports": result.link_reports, "link_channel": result.link_channel,
                                    "truncated": result.truncated}
    return result
