"""The calibration points CSV: one ``distance_mm`` column and one column per unit.

Layout::

    # optional comment lines (provenance, stage settings)
    distance_mm,ring0/u0,ring0/u1,...
    0.50,812,790,...

Each row is one stage position; the unit columns hold that position's
reading (ADC counts, volts, ...), and their header names become the unit
names. Readings are returned as ``(n_points, n_units)``.

``calibrate record`` on a ring that sends LED currents (wire protocol v3) adds
two comment lines, in the unit columns' order: each unit's median LED current
over the session (its fingerprint, :mod:`circumsense.fingerprint`) and its median
conversion with the LED off (its dark level, where the dark-level check starts)::

    # led_current_counts: 59.41,60.12,58.40,59.83
    # dark_counts: 9.00,12.00,5.00,14.00
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from circumsense.calibration.model import FloatArray
from circumsense.errors import CalibrationError, read_user_file

DISTANCE_COLUMN = "distance_mm"
LED_COMMENT = "led_current_counts:"
DARK_COMMENT = "dark_counts:"
#: Fewest rows a points file must have (the smallest model needs 4 distances).
MIN_ROWS = 4


def read_points_csv(path: str | Path) -> tuple[FloatArray, FloatArray, tuple[str, ...]]:
    """Read calibration points.

    Parameters
    ----------
    path : str or Path
        CSV file; lines starting with ``#`` and blank lines are skipped.

    Returns
    -------
    distance_mm : ndarray, shape (n,)
    readings : ndarray, shape (n, n_units)
    unit_names : tuple of str, length n_units

    Raises
    ------
    CalibrationError
        Missing file, no ``distance_mm`` column (the message lists the columns
        found), no unit column, duplicate column names, a cell that is not a
        finite number (the message names line and column), a short row, or
        fewer than 4 rows.
    """
    p = Path(path)
    text = read_user_file(p, "calibration points", CalibrationError, encoding="utf-8-sig")  # a BOM from Excel
    rows = [(i + 1, r) for i, r in enumerate(csv.reader(text.splitlines()))
            if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    if not rows:
        raise CalibrationError(f"{p}: empty: expected a header line '{DISTANCE_COLUMN},<unit>,...' and rows")
    header_line, header = rows[0]
    header = [h.strip() for h in header]
    if DISTANCE_COLUMN not in header:
        raise CalibrationError(f"{p}: line {header_line}: no '{DISTANCE_COLUMN}' column: found columns "
                               f"{header!r}")
    if len(set(header)) != len(header) or "" in header:
        raise CalibrationError(f"{p}: line {header_line}: column names {header!r}: expected distinct, "
                               "non-empty names")
    if len(header) < 2:
        raise CalibrationError(f"{p}: line {header_line}: only '{DISTANCE_COLUMN}': expected at least one "
                               "unit column after it")
    data = rows[1:]
    if len(data) < MIN_ROWS:
        raise CalibrationError(f"{p}: {len(data)} data row(s): expected at least {MIN_ROWS}")
    values = np.empty((len(data), len(header)), dtype=np.float64)
    for r, (line, row) in enumerate(data):
        if len(row) != len(header):
            raise CalibrationError(f"{p}: line {line}: {len(row)} field(s): expected {len(header)} "
                                   f"(columns {header!r})")
        for c, cell in enumerate(row):
            try:
                x = float(cell)
            except ValueError:
                x = math.nan
            if not math.isfinite(x):
                raise CalibrationError(f"{p}: line {line}, column '{header[c]}': {cell.strip()!r}: "
                                       "expected a finite number")
            values[r, c] = x
    di = header.index(DISTANCE_COLUMN)
    unit_cols = [c for c in range(len(header)) if c != di]
    return values[:, di].copy(), values[:, unit_cols].copy(), tuple(header[c] for c in unit_cols)


def read_led_fingerprints(path: str | Path, n_units: int) -> list[float] | None:
    """The ``# led_current_counts:`` line of a points file (None: no such line).

    Raises
    ------
    CalibrationError
        A line that is not ``n_units`` finite numbers, naming the line.
    """
    return _read_unit_line(path, n_units, LED_COMMENT, "LED currents")


def read_dark_fingerprints(path: str | Path, n_units: int) -> list[float] | None:
    """The ``# dark_counts:`` line of a points file (None: no such line): each unit's LED-off level.

    Raises
    ------
    CalibrationError
        A line that is not ``n_units`` finite numbers, naming the line.
    """
    return _read_unit_line(path, n_units, DARK_COMMENT, "dark levels")


def _read_unit_line(path: str | Path, n_units: int, key: str, what: str) -> list[float] | None:
    p = Path(path)
    text = read_user_file(p, "calibration points", CalibrationError, encoding="utf-8-sig")
    for i, line in enumerate(text.splitlines(), start=1):
        body = line.lstrip().lstrip("#").strip()
        if not line.lstrip().startswith("#") or not body.startswith(key):
            continue
        cells = [c.strip() for c in body[len(key):].split(",")]
        try:
            values = [float(c) for c in cells]
        except ValueError:
            values = []
        if len(values) != n_units or not all(math.isfinite(v) and v >= 0 for v in values):
            raise CalibrationError(f"{p}: line {i}: {line.strip()!r}: expected '# {key} ' and {n_units} "
                                   f"{what} >= 0, comma-separated, one per unit column")
        return values
    return None


def write_points_csv(path: str | Path, distance_mm: ArrayLike, readings: ArrayLike,
                     names: Sequence[str], *, comment: str = "",
                     led_current_counts: Sequence[float] | None = None,
                     dark_counts: Sequence[float] | None = None) -> None:
    """Write calibration points in the layout :func:`read_points_csv` reads.

    Parameters
    ----------
    path : str or Path
    distance_mm : array_like, shape (n,)
    readings : array_like, shape (n, n_units)
    names : sequence of str, length n_units
    comment : str
        Written first as ``#`` lines (e.g. the source of the points).
    led_current_counts : sequence of float, optional
        Each unit's LED current over the session (the fingerprint line).
    dark_counts : sequence of float, optional
        Each unit's LED-off conversion over the session (its dark level).
    """
    d = np.asarray(distance_mm, dtype=np.float64)
    v = np.asarray(readings, dtype=np.float64)
    if v.ndim == 1:
        v = v[:, None]
    if d.ndim != 1 or v.shape != (d.size, len(names)):
        raise CalibrationError(f"{path}: readings of shape {v.shape}: expected ({d.size}, {len(names)}) "
                               "for the distances and unit names given")
    with Path(path).open("w", encoding="utf-8", newline="") as f:
        for line in comment.splitlines():
            f.write(f"# {line}\n")
        if led_current_counts is not None:
            f.write(f"# {LED_COMMENT} " + ",".join(f"{float(c):.3f}" for c in led_current_counts) + "\n")
        if dark_counts is not None:
            f.write(f"# {DARK_COMMENT} " + ",".join(f"{float(c):.3f}" for c in dark_counts) + "\n")
        w = csv.writer(f, lineterminator="\n")
        w.writerow([DISTANCE_COLUMN, *names])
        for di, row in zip(d, v, strict=True):
            w.writerow([repr(float(di)), *(repr(float(x)) for x in row)])
