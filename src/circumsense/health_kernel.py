"""The health checks' frame step unit by unit, compiled by numba when it is installed (the ``fast`` extra).

:meth:`HealthMonitor.check <circumsense.health.HealthMonitor.check>`'s per-unit checks (rails, the
pull-up probe, repetition, band, jumps) are written in numpy, some 60 array operations a frame; at a
few units each costs ~1 µs whatever it computes. This is the same arithmetic as loops over the units
(subtractions, one product and comparisons, in the numpy code's order: nothing rounds differently),
which numba compiles to machine code. The reasons in words stay in Python (the monitor builds them
only for units that are or were unhealthy). ``tests/health/test_health_kernel.py`` runs both on the
same faulty streams and compares every output and every state array after every frame.

Without numba (or with ``CIRCUMSENSE_NO_COMPILE=1``) :data:`KERNEL` is None and the numpy code runs;
:func:`circumsense.compiled.jit` decides, for both kernels.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from circumsense.compiled import build_kernel, compile_disabled


def health_step(raw: Any, fast: Any, valid: Any, conversion: Any, reference: Any, probe: Any, has_probe: bool,
                do_jumps: bool, t_s: float, frame: int, extra_bad: Any,
                rail_low: float, rail_high_counts: float, rail_samples: int, rail_high_samples: int,
                stuck_samples: int, probe_max: float, probe_silent: float, probe_mask: int, probe_frames: int,
                probe_open_frac: float, popcount: Any, band_mid: Any, band_half: Any, jump_counts: float,
                jump_hold_s: float, median_frames: int, ring_of_unit: Any, jump_need: Any,
                up_count: Any, down_count: Any,
                prev_raw: Any, prev_conversion: Any, prev_reference: Any, last_change: Any, rail_run: Any,
                rail_high: Any, probe_hist: Any, probe_frozen: Any, probe_open: Any, probe_bad: Any,
                jump_active: Any, jump_base: Any, jump_t: Any, jump_frames: Any,
                bad: Any, rail: Any, repeated: Any, band: Any) -> None:
    """One frame of the per-unit health checks (``HealthMonitor.check``'s numpy code, unit by unit).

    State arrays (``prev_raw`` ... ``jump_frames``) are updated in place; ``bad`` (before the link's
    verdict; ``extra_bad``, the LED and dark checks, included), ``rail``, ``repeated`` and ``band`` are
    written. ``up_count`` and ``down_count`` (n_rings,) are scratch.
    """
    n = raw.shape[0]
    up_count[:] = 0
    down_count[:] = 0
    any_step = False
    full = rail_high_counts
    for u in range(n):
        if abs(conversion[u] - prev_conversion[u]) > 0.0:  # NaN compares False
            last_change[u] = frame
        ref = reference[u]
        if has_probe:
            p = probe[u]
            shift = p - ref
            in_range = ref <= probe_max
            quiet = in_range and abs(shift) <= probe_silent
            hist = ((probe_hist[u] << 1) | (1 if quiet else 0)) & probe_mask
            probe_hist[u] = hist
            c = conversion[u]
            repeats = c == ref and c == prev_conversion[u]
            pr = prev_reference[u]
            frozen = quiet and p == ref and (repeats or ref <= rail_low or pr != pr)
            opened = (in_range and shift >= probe_open_frac * (full - ref)) or (p >= full and ref < full)
            probe_frozen[u] = frozen
            probe_open[u] = opened
            probe_bad[u] = frozen or opened or popcount[hist] >= probe_frames
        else:  # no probe evidence: its runs start again
            probe_hist[u] = 0
            probe_frozen[u] = False
            probe_open[u] = False
            probe_bad[u] = False
        high = conversion[u] >= rail_high_counts
        rail_high[u] = high
        rail_run[u] = rail_run[u] + 1 if (conversion[u] <= rail_low or high) else 0
        band[u] = abs(fast[u] - band_mid[u]) > band_half[u]  # NaN: False
        if do_jumps:
            if jump_active[u]:
                jump_frames[u] += 1
                # the median needs fast_window + 1 frames to show the new level and to drop a short flash
                back = jump_frames[u] > median_frames and abs(fast[u] - jump_base[u]) <= 0.5 * jump_counts
                expired = (t_s - jump_t[u]) > jump_hold_s
                jump_active[u] = not (back or expired)
            step = raw[u] - prev_raw[u]  # NaN where either sample is missing
            if step >= jump_counts:
                up_count[ring_of_unit[u]] += 1
                any_step = True
            elif step <= -jump_counts:
                down_count[ring_of_unit[u]] += 1
                any_step = True
    for u in range(n):
        if any_step:
            r = ring_of_unit[u]
            step = raw[u] - prev_raw[u]
            new_up = step >= jump_counts and up_count[r] >= jump_need[r] and not jump_active[u]
            if new_up:
                jump_active[u] = True
            new_down = step <= -jump_counts and down_count[r] >= jump_need[r] and not jump_active[u]
            if new_down:
                jump_active[u] = True
            if new_up or new_down:
                jump_base[u] = prev_raw[u]
                jump_t[u] = t_s
                jump_frames[u] = 0
        if valid[u]:
            prev_raw[u] = raw[u]
            prev_conversion[u] = conversion[u]
            prev_reference[u] = reference[u]
        rl = rail_run[u] >= rail_samples or (rail_high[u] and rail_run[u] >= rail_high_samples)
        rp = (frame - last_change[u]) >= stuck_samples - 1
        rail[u] = rl
        repeated[u] = rp
        bad[u] = rl or rp or probe_bad[u] or band[u] or jump_active[u] or extra_bad[u]


#: :func:`health_step` compiled, once :func:`compile_kernel` has run (a ``HealthMonitor`` runs it); None
#: before and without numba: the numpy code runs.
KERNEL: Callable[..., None] | None = None
_resolved = False


def build(monitor: Any) -> Callable[..., None] | None:
    """:func:`health_step` compiled for the argument types ``monitor`` (a
    :class:`~circumsense.health.HealthMonitor`) passes, tried on scratch copies of its state (the machine
    code is cached on disk), whatever ``CIRCUMSENSE_NO_COMPILE`` says; None without numba, or should it
    fail, with a warning saying why."""
    n = monitor.n_units
    f, b = np.full(n, np.nan), np.zeros(n, dtype=bool)
    i64 = np.zeros(n, dtype=np.int64)
    state = (monitor._up_count, monitor._down_count, f, f, f, i64, i64, b, i64, b, b, b, b, f, f, i64, b, b, b, b)
    return build_kernel(health_step, "health checks", f, f, b, f, f, f, True, True, 0.0, 1, b,
                        *monitor._kernel_constants, *(a.copy() for a in state))


def compile_kernel(monitor: Any) -> None:
    """Set :data:`KERNEL` (once a process: a ``HealthMonitor`` calls this when built): :func:`build`'s,
    unless ``CIRCUMSENSE_NO_COMPILE`` is set."""
    global KERNEL, _resolved
    if not _resolved:
        _resolved = True
        KERNEL = None if compile_disabled() else build(monitor)
