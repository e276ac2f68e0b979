"""`circumsense replay`: re-run the pipeline on a recording and check the map updates bit for bit."""

from __future__ import annotations

import argparse
import json
from typing import Any

from circumsense.cli.argtypes import path_arg
from circumsense.cli.run import add_accept_fingerprint_option
from circumsense.cli.stream_options import add_stream_options, stream_sinks_from_args, streams_wanted
from circumsense.cli.viewer_options import add_viewer_options, sink_from_args, viewer_wanted


def _replay(args: argparse.Namespace) -> int:
    from circumsense import __version__
    from circumsense.apps.replay import replay_recording
    from circumsense.session import Sink

    if args.summary is not None:  # before the replay: a bad name must not lose the summary at the end
        from circumsense.cli.argtypes import check_output_file

        check_output_file(args.summary, "--summary", "summary", protected=False)
    sinks: list[Sink] = []
    if viewer_wanted(args) or streams_wanted(args):
        from circumsense.io.recording import RecordingReader

        reader = RecordingReader(args.file)
        try:
            viewer = sink_from_args(args, reader.config)
            if viewer is not None:
                sinks.append(viewer)
            sinks += stream_sinks_from_args(args, reader.config, reader.calibration)
        except BaseException:  # the viewer's server must not outlive the error
            for started in sinks:
                getattr(started, "abort", started.close)()
            raise
    from circumsense.apps.status import Progress

    sinks.append(Progress(f"replay {args.file}"))  # at recorded pace a long replay is otherwise silent
    result = replay_recording(args.file, pace="fast" if args.fast else "recorded",
                              evaluate=args.summary is not None, sinks=sinks,
                              accept_fingerprint=args.accept_fingerprint)
    print(f"circumsense: replayed {result.frames} frames; {result.compared} recorded map updates compared, "
          f"{result.mismatches} mismatches"
          + (" (bit-identical)" if result.mismatches == 0 and result.compared == result.frames else "")
          + (f"; the recording ends early (truncated), {result.frames} frames read" if result.truncated
             else ""), flush=True)
    if result.mismatches and result.recorded_by != __version__:
        print(f"circumsense: recorded by circumsense {result.recorded_by or 'before 0.2.0'}, replayed by "
              f"{__version__}: the zone rule has changed since (docs/design.md, \"Changes to the zones\"), so "
              "map updates differ from those recorded; the frames themselves are read as recorded", flush=True)
    if result.mismatches and result.format_version is not None and result.format_version < 3:
        print(f"circumsense: a format-{result.format_version} recording (before 2026-12-18): the pipeline's "
              "arithmetic has changed since in its last bits (filtered readings by <= 1e-13 counts, gaps and "
              "sensor and obstacle positions by <= 1e-15 mm; docs/recording.md), so updates recorded then differ "
              "by that much from today's", flush=True)
    if not result.link_channel and result.mismatches:
        print("circumsense: this recording has no /circumsense/link channel (made before it existed): the CRC "
              "errors and disconnections the live session saw are not replayed, so map updates after them "
              "differ", flush=True)
    if args.summary is not None:
        from circumsense.io.recording import to_jsonable

        doc = to_jsonable(result.summary)
        args.summary.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
        print(f"circumsense: summary written to {args.summary}", flush=True)
    return 0 if result.mismatches == 0 else 1


def add_parser(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "replay", help="re-run the pipeline on a recording; check map updates are bit-identical",
        description="Re-run the pipeline on the recorded raw frames with the recorded config and "
                    "calibration (handing the pipeline the recorded link reports before the frames they "
                    "preceded), compare every map update with the recorded one (exit status 1 on any "
                    "mismatch), and optionally write summary.json against the recorded ground truth.")
    p.add_argument("file", type=path_arg, metavar="FILE.mcap")
    p.add_argument("--fast", action="store_true", help="as fast as possible (default: recorded pace)")
    p.add_argument("--summary", type=path_arg, metavar="OUT.json",
                   help="write the demo's summary.json figures (needs recorded truth, e.g. from sim://)")
    add_accept_fingerprint_option(p)
    add_viewer_options(p)
    add_stream_options(p)
    p.set_defaults(func=_replay)
