"""`circumsense calibrate record`: log calibration points from a displacement-stage session.

For each stage position the user moves the stage, then types the distance
(or presses Enter to accept the prompted one); the host discards frames that
arrived before the confirmation, averages the next ``k_frames`` frames per
unit and appends one row. The result is the points CSV that
``circumsense calibrate fit`` reads (``distance_mm`` then one column per unit,
unit names from the configuration).

With a motorised stage the host can drive (a :class:`Stage`: on ``sim://`` the simulated
port's ``scene=stage``, reached through ``SerialSource.device.stage``), the typed distance
moves the stage there; the live reading is shown while it travels, and the frames are averaged
once it has arrived.

Input, one line per point on ``stdin`` (so a stage script can pipe it):

- with a prompted grid (``distances``): an empty line accepts the prompted
  distance, a number replaces it (the stage's actual reading), ``q`` stops;
- without a grid: each line is the distance in mm; an empty line, ``q`` or
  end of input stops.

A line that is not a distance (a typo, a negative number) is refused with one line and the
same point is prompted again: a session is never lost to a typo. Ctrl-C stops the session and
keeps the points recorded so far (``RecordedPoints.interrupted``); the CLI writes them.
"""

from __future__ import annotations

import argparse
import math
import os
import select
import sys
import time
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, TextIO

import numpy as np

from circumsense.cli.argtypes import baud, int_range, nonempty, path_arg
from circumsense.errors import CalibrationError
from circumsense.io.source import Source


class Stage(Protocol):
    """A displacement stage the host drives (:class:`circumsense.sim.scenes.SimStage`)."""

    def move_to(self, distance_mm: float) -> int:
        """Start moving; returns the first frame ``seq`` taken at the target."""
        ...

    def arrived(self, seq: int) -> bool:
        """True when frame ``seq`` was taken with the stage at its target."""
        ...

    def position_mm(self, seq: int) -> float:
        """Where the stage was when frame ``seq`` was taken, mm."""
        ...


@dataclass(frozen=True)
class RecordedPoints:
    """Points of one session: ``distance_mm (n,)``, ``readings_counts (n, n_units)``, frames used ``(n,)``;
    ``interrupted``: the session ended by Ctrl-C (the points are those recorded before it)."""

    distance_mm: np.ndarray
    readings_counts: np.ndarray
    n_frames: np.ndarray
    interrupted: bool = False
    led_current_counts: np.ndarray | None = None  #: each unit's median LED current over the session (v3 frames)
    dark_counts: np.ndarray | None = None  #: each unit's median LED-off conversion over the session (v3 frames)


def average_frames(source: Source, k_frames: int, channels: Sequence[int], timeout_s: float = 2.0,
                   led_rows: list[np.ndarray] | None = None, dark_rows: list[np.ndarray] | None = None
                   ) -> tuple[np.ndarray, int]:
    """Mean reading per unit over the next ``k_frames`` frames (NaN readings skipped); each frame's LED
    currents and LED-off conversions (wire protocol v3) are appended to ``led_rows`` and ``dark_rows``
    when they are given.

    Returns
    -------
    mean_counts : ndarray, shape (n_units,)
    n : int
        Frames actually averaged (fewer than ``k_frames`` if the source went silent
        for ``timeout_s``).
    """
    ch = np.asarray(channels, dtype=np.intp)
    rows: list[np.ndarray] = []
    while len(rows) < k_frames:
        frame = source.read(timeout_s)
        if frame is None:
            break
        rows.append(_unit_values(frame, ch))
        if led_rows is not None and frame.led_counts is not None:
            led_rows.append(np.asarray(frame.led_counts, dtype=np.float64)[ch])
        if dark_rows is not None and frame.dark_counts is not None:
            dark_rows.append(np.asarray(frame.dark_counts, dtype=np.float64)[ch])
    if not rows:
        return np.full(ch.shape[0], np.nan), 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a unit with no reading at all: NaN
        return np.nanmean(np.vstack(rows), axis=0), len(rows)


def _discard_pending(source: Source) -> None:
    while source.read(0.0) is not None:
        pass


def _lines(stream: TextIO, poll_s: float = 0.2) -> Iterator[str]:
    """The stream's lines without the newline, never blocked in one read for more than ``poll_s``.

    A Ctrl-C can land on another thread (the serial reader, numpy's workers); Python then runs its
    handler only when the main thread next executes, which a read blocked on a silent stdin never
    does. So a real file descriptor is polled with ``select`` and read with ``os.read``; a stream
    without one (a ``StringIO`` in tests) is iterated.
    """
    try:
        fd = stream.fileno()
    except (AttributeError, OSError, ValueError):
        for line in stream:
            yield line.rstrip("\r\n")
        return
    pending = b""
    while True:
        ready, _, _ = select.select([fd], [], [], poll_s)
        if not ready:
            continue
        chunk = os.read(fd, 4096)
        if not chunk:
            if pending:
                yield pending.decode("utf-8", errors="replace").rstrip("\r")
            return
        pending += chunk
        *complete, pending = pending.split(b"\n")
        for raw in complete:
            yield raw.decode("utf-8", errors="replace").rstrip("\r")


def _unit_values(frame: Any, ch: np.ndarray) -> np.ndarray:
    r = np.asarray(frame.readings_counts, dtype=np.float64)
    row = np.full(ch.shape[0], np.nan)
    ok = ch < r.shape[0]
    row[ok] = r[ch[ok]]
    return row


def follow_stage(source: Source, stage: Stage, channels: Sequence[int], out: TextIO, *,
                 timeout_s: float = 2.0, show_every_s: float = 0.1) -> bool:
    """Read frames until one is taken with the stage at its target, showing the live reading.

    Returns
    -------
    bool
        False if the source went silent for ``timeout_s`` first.
    """
    ch = np.asarray(channels, dtype=np.intp)
    shown = -math.inf
    while True:
        frame = source.read(timeout_s)
        if frame is None:
            return False
        now = time.monotonic()
        arrived = stage.arrived(frame.seq)
        if arrived or now - shown >= show_every_s:
            values = _unit_values(frame, ch)
            out.write(f"\r  stage {stage.position_mm(frame.seq):6.3f} mm: "
                      + " ".join(f"{v:7.1f}" for v in values) + ("\n" if arrived else ""))
            out.flush()
            shown = now
        if arrived:
            return True


def _parse_distance(text: str) -> float | None:
    """A typed distance, mm, or None if it is not a finite number >= 0."""
    try:
        d = float(text)
    except ValueError:
        return None
    return d if math.isfinite(d) and d >= 0 else None


def record_points(source: Source, channels: Sequence[int], *, k_frames: int = 20,
                  distances_mm: Sequence[float] | None = None, stdin: TextIO, out: TextIO,
                  stage: Stage | None = None) -> RecordedPoints:
    """Run a stage session (see the module docstring).

    Parameters
    ----------
    source : Source
    channels : sequence of int
        The channel of each unit.
    k_frames : int
        Frames averaged per point.
    distances_mm : sequence of float, optional
        The prompted grid, mm.
    stdin, out : text streams
    stage : Stage, optional
        A stage to drive to each typed distance (without one the user moves the stage).

    Raises
    ------
    CalibrationError
        ``k_frames`` < 1, or a point with no frames.
    """
    if k_frames < 1:
        raise CalibrationError(f"k_frames = {k_frames}: expected an integer >= 1")
    dist: list[float] = []
    reads: list[np.ndarray] = []
    counts: list[int] = []
    led_rows: list[np.ndarray] = []
    dark_rows: list[np.ndarray] = []
    lines = _lines(stdin)
    grid = list(distances_mm) if distances_mm is not None else None
    what = "the stage goes there" if stage is not None else "move the stage there"
    i = 0
    interrupted = False
    try:
        while True:
            if grid is not None:
                if i >= len(grid):
                    break
                verb = "the stage goes to" if stage is not None else "move the stage to"
                out.write(f"point {i + 1}/{len(grid)}: {verb} {grid[i]:.3f} mm on Enter "
                          "(or type the actual distance, q to stop): ")
            else:
                out.write(f"point {i + 1}: distance in mm, {what} (empty or q to stop): ")
            out.flush()
            line = next(lines, None)
            if line is None or line.strip().lower() == "q":
                break
            text = line.strip()
            if not text:
                if grid is None:
                    break
                d: float | None = float(grid[i])
            else:
                d = _parse_distance(text)
            if d is None:
                enter = ", Enter for the prompted one" if grid is not None else ""
                out.write(f"  {text!r}: expected a distance in mm (a number >= 0){enter} or q to stop; "
                          f"point {i + 1} again\n")
                continue
            if stage is not None:
                stage.move_to(d)
                if not follow_stage(source, stage, channels, out):
                    raise CalibrationError(f"point {i + 1} at {d} mm: no frames from the source within 2 s "
                                           "while the stage moved")
            else:
                _discard_pending(source)
            mean, n = average_frames(source, k_frames, channels, led_rows=led_rows, dark_rows=dark_rows)
            if n == 0:
                raise CalibrationError(f"point {i + 1} at {d} mm: no frames from the source within 2 s; "
                                       "is the ring connected (circumsense run --port ...)?")
            dist.append(d)
            reads.append(mean)
            counts.append(n)
            out.write(f"  {d:.3f} mm: " + " ".join(f"{v:7.1f}" for v in mean) + f"  ({n} frames)\n")
            i += 1
    except KeyboardInterrupt:
        interrupted = True
        out.write(f"\ninterrupted: keeping the {len(dist)} point(s) recorded\n")
        out.flush()
    n_units = len(channels)
    led = None if not led_rows else np.median(np.vstack(led_rows), axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a unit with no dark conversion at all: NaN
        dark = None if not dark_rows else np.nanmedian(np.vstack(dark_rows), axis=0)
    return RecordedPoints(np.asarray(dist, dtype=np.float64),
                          np.asarray(reads, dtype=np.float64).reshape(-1, n_units),
                          np.asarray(counts, dtype=np.int64), interrupted, led, dark)


def _parse_grid(text: str) -> list[float]:
    """``"START:STOP:N"`` (N evenly spaced, mm) or ``"d1,d2,..."``."""
    expected = "expected START:STOP:N (N >= 2 points) or d1,d2,... in mm, finite and >= 0, at most 10000 points"
    try:
        if ":" in text:
            a, b, n = text.split(":")
            count, start, stop = int(n), float(a), float(b)
            if not (2 <= count <= 10_000 and math.isfinite(start) and math.isfinite(stop)):
                raise ValueError(n)
            grid = [float(x) for x in np.linspace(start, stop, count)]
        else:
            parts = text.split(",")
            if any(not p.strip() for p in parts) or len(parts) > 10_000:
                raise ValueError(text)
            grid = [float(x) for x in parts]
    except ValueError:
        raise CalibrationError(f"--distances {text!r}: {expected}") from None
    if not grid or not all(math.isfinite(d) and d >= 0 for d in grid):
        raise CalibrationError(f"--distances {text!r}: {expected}")
    return grid


def stage_url(url: str, config_path: Path | None = None) -> str:
    """The ``sim://`` URL a stage session opens: ``scene=stage`` unless the URL names a scene (which
    must then be ``stage``), and ``config=`` the session's configuration so the simulated ring
    is the configured one. Other URLs are returned as they are.

    Raises
    ------
    CalibrationError
        A ``sim://`` URL with another scene: the typed distances would not move anything.
    """
    if not url.startswith("sim://"):
        return url
    from circumsense.sim.device import parse_sim_url

    options = parse_sim_url(url)
    extra = []
    if "scene=" not in url.split("?", 1)[-1]:
        extra.append("scene=stage")
    elif options.scene.kind != "stage":
        raise CalibrationError(f"--port {url}: calibrate record on sim:// drives the simulated displacement "
                               f"stage: expected scene=stage (the default here), not scene={options.scene.kind}")
    if config_path is not None and options.config_path is None:
        import urllib.parse

        extra.append(f"config={urllib.parse.quote(str(config_path))}")
    if not extra:
        return url
    sep = "&" if "?" in url else "?"
    return url + sep + "&".join(extra)


def _run_record(args: argparse.Namespace) -> int:
    from circumsense.calibration import write_points_csv
    from circumsense.cli.argtypes import check_output_file
    from circumsense.config import load_config
    from circumsense.io.serial_source import SerialSource

    check_output_file(args.out, "--out", "points file", force=args.force, error=CalibrationError)
    config = load_config(args.config)
    grid = _parse_grid(args.distances) if args.distances else None
    if args.frames < 1:
        raise CalibrationError(f"--frames {args.frames}: expected an integer >= 1")
    url = stage_url(args.port, args.config)
    if url.startswith("sim://"):
        from circumsense.sim.device import check_sim_url

        check_sim_url(url, config)
    source = SerialSource(url, config, baud=args.baud)
    try:
        stage = getattr(source.device, "stage", None)
        if stage is not None:
            print(f"circumsense: the simulated stage follows the distances typed ({url})", flush=True)
        pts = record_points(source, config.unit_channels, k_frames=args.frames,
                            distances_mm=grid, stdin=sys.stdin, out=sys.stdout, stage=stage)
    finally:
        source.close()
    if pts.distance_mm.shape[0] == 0:
        raise CalibrationError("no points recorded; nothing written")
    out = args.out
    write_points_csv(out, pts.distance_mm, pts.readings_counts, config.unit_names(),
                     comment=f"circumsense calibrate record --port {args.port}, "
                             f"{args.frames} frames averaged per point"
                             + (", interrupted" if pts.interrupted else ""),
                     led_current_counts=None if pts.led_current_counts is None else pts.led_current_counts.tolist(),
                     dark_counts=None if pts.dark_counts is None or not np.isfinite(pts.dark_counts).all()
                     else pts.dark_counts.tolist())
    print(f"circumsense: wrote {pts.distance_mm.shape[0]} points to {out}; next: "
          f"circumsense calibrate fit {out} --out calibration.json", flush=True)
    return 130 if pts.interrupted else 0


def add_record_parser(calsub: Any) -> None:
    """Register ``calibrate record`` on the ``calibrate`` sub-parsers."""
    rec: argparse.ArgumentParser = calsub.add_parser(
        "record", help="log (distance, reading) points from a displacement-stage session",
        description="Move a displacement stage point by point; at each point type the distance (or "
                    "press Enter to accept the prompted one); the host averages --frames frames per "
                    "unit and writes the POINTS.csv that `calibrate fit` reads. Lines come from stdin, "
                    "so a stage script can pipe them (docs/hardware.md). A typo is refused and the "
                    "point prompted again; Ctrl-C keeps the points recorded so far (exit status 130). "
                    "On sim:// the simulated stage (scene=stage) moves to each distance typed.")
    rec.add_argument("--port", required=True, metavar="URL", type=nonempty,
                     help="pyserial URL of the ring, or sim:// (a simulated ring on a simulated stage)")
    rec.add_argument("--out", type=path_arg, required=True, metavar="POINTS.csv",
                     help="points file to write (an existing one needs --force)")
    rec.add_argument("--force", action="store_true", help="overwrite an existing POINTS.csv")
    rec.add_argument("--config", type=path_arg, metavar="FILE", help="configuration TOML (default: shipped)")
    rec.add_argument("--distances", metavar="START:STOP:N|d1,d2,...", type=nonempty,
                     help="prompted grid in mm, e.g. 0:6:60 (default: type each distance)")
    rec.add_argument("--frames", type=int_range(1, 100_000, "a frame count"), default=20,
                     help="frames averaged per point (default: 20)")
    rec.add_argument("--baud", type=baud, default=250000)
    rec.set_defaults(func=_run_record)
