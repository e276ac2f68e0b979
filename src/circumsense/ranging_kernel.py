"""The ranging's band logic unit by unit, compiled by numba when it is installed (the ``fast`` extra).

:meth:`Ranger.range_interval <circumsense.ranging.Ranger.range_interval>` is written in numpy: around
the curves' inverse (one call, :meth:`~circumsense.calibration.curves.Curves.gap_from_reading`) some 25
array operations a frame on (3, n_units) arrays, each ~0.5-1 µs at a few units whatever it computes.
These are the same operations as two loops over the units, which numba compiles: :func:`band_step`
before the inverse (the darkest and brightest tissue's readings of the gap, the band's edges, the
clip), :func:`gap_step` after it (contact and out of range beyond the edges, the missing readings,
the statuses). The inverse itself stays numpy's, whatever the curve family. Only comparisons,
subtractions, additions and one division each, in the numpy code's order: nothing rounds differently,
and ``tests/pipeline/test_stage_kernels.py`` checks both give the same bits on every output.

Without numba (or with ``CIRCUMSENSE_NO_COMPILE=1``) :data:`BAND_KERNEL` and :data:`GAP_KERNEL` are None
and the numpy code runs.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from circumsense.compiled import build_kernel, compile_disabled
from circumsense.messages import RangeStatus

# plain ints, frozen into the compiled code
_INVALID, _IN_RANGE = int(RangeStatus.INVALID), int(RangeStatus.IN_RANGE)
_OUT_OF_RANGE, _CONTACT = int(RangeStatus.OUT_OF_RANGE), int(RangeStatus.CONTACT)


def band_step(filtered: Any, floor: Any, scale: Any, sign: Any, near_limit: Any, far_limit: Any, v_low: Any,
              v_high: Any, clipped: Any, near: Any, far: Any) -> None:
    """Row 0 the reading, rows 1-2 the readings of its gap for the darkest and the brightest tissue
    (``floor + (V - floor) / s``), each clipped into the band (``clipped``, (3, n_units)), and where each
    lies beyond the band's near edge (``near``) and its far edge (``far``); a NaN is neither."""
    for u in range(filtered.shape[0]):
        f = filtered[u]
        fl = floor[u]
        for r in range(3):
            v = f if r == 0 else fl + (f - fl) / scale[r - 1, 0]
            signed = v * sign[u]
            near[r, u] = signed > near_limit[u]
            far[r, u] = signed < far_limit[u]
            # np.minimum(np.maximum(v, v_low), v_high): a NaN on either side comes out
            lo = v_low[u]
            c = v if (v >= lo or v != v) else lo
            hi = v_high[u]
            clipped[r, u] = c if (c <= hi or c != c) else hi


def gap_step(gap: Any, near: Any, far: Any, beyond_near: Any, beyond_far: Any, filtered: Any, failed: Any,
             unhealthy: Any, out: Any, status: Any) -> None:
    """The gaps (3, n_units) beyond the band's edges taken from ``beyond_near``/``beyond_far``, NaN where
    there is no reading, no curve or no belief, written to ``out``; and row 0's status."""
    n = filtered.shape[0]
    for u in range(n):
        f = filtered[u]
        missing = f != f or failed[u] or unhealthy[u]
        for r in range(3):
            if missing:
                out[r, u] = np.nan
            elif near[r, u]:
                out[r, u] = beyond_near[r, u]
            elif far[r, u]:
                out[r, u] = beyond_far[r, u]
            else:
                out[r, u] = gap[r, u]
        if missing:
            status[u] = _INVALID
        else:
            status[u] = near[0, u] * (_CONTACT - _IN_RANGE) + far[0, u] * (_OUT_OF_RANGE - _IN_RANGE) + _IN_RANGE


#: :func:`band_step` and :func:`gap_step` compiled, once :func:`compile_kernels` has run (a ``Ranger`` runs it
#: when built); None before and without numba (or with ``CIRCUMSENSE_NO_COMPILE`` set): the numpy code runs.
BAND_KERNEL: Callable[..., None] | None = None
GAP_KERNEL: Callable[..., None] | None = None
_resolved = False


def build() -> tuple[Callable[..., None] | None, Callable[..., None] | None]:
    """:func:`band_step` and :func:`gap_step` compiled for the argument types ``range_interval`` passes (the
    machine code cached on disk), whatever ``CIRCUMSENSE_NO_COMPILE`` says; None without numba, or should it
    fail, with a warning saying why."""
    f, b, f3, b3 = np.zeros(1), np.zeros(1, dtype=bool), np.zeros((3, 1)), np.zeros((3, 1), dtype=bool)
    band = build_kernel(band_step, "ranging", f, f, np.ones((2, 1)), f, f, f, f, f, f3.copy(), b3.copy(), b3.copy())
    gap = build_kernel(gap_step, "ranging", f3, b3, b3, f3, f3, f, b, b, f3.copy(), np.zeros(1, dtype=np.int8))
    return band, gap


def compile_kernels() -> None:
    """Set :data:`BAND_KERNEL` and :data:`GAP_KERNEL` (once a process), unless ``CIRCUMSENSE_NO_COMPILE`` is
    set. A process that builds no ranger never imports numba."""
    global BAND_KERNEL, GAP_KERNEL, _resolved
    if not _resolved:
        _resolved = True
        if not compile_disabled():
            BAND_KERNEL, GAP_KERNEL = build()
