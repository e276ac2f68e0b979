"""The preprocessing stage's frame step channel by channel, compiled by numba when it is installed (the
``fast`` extra).

:func:`~circumsense.filtering.streaming.filter_push` (Tukey fences and the moving average, in either
order) is written in numpy: a sort and some 30 array operations a frame, each ~0.5-1 µs at a few
channels whatever it computes (~35 µs a frame at 4 units). This is the same step as one loop over the
channels, which numba compiles: each window sorted, its median and quartiles interpolated, the fences
tested, the windows pushed (a missing sample keeps its channel's window, as
:func:`circumsense.filtering.window.push` does), the moving average's running sum updated and, every
``window`` steps, recomputed.

It computes exactly what the numpy code computes: the same float operations in the same order (the
quartiles by ``np.percentile``'s interpolation, :func:`circumsense.filtering.tukey.lerp`; the running sum
recomputed left to right, as ``np.add.accumulate``; otherwise subtractions, additions, one division and
comparisons), so nothing can round differently. ``tests/filtering/test_filter_kernel.py`` steps both
through the same streams (integer and non-integer readings, missing samples, warm-up and channel resets,
both orders) and compares every output and every state array after every frame.

Without numba (or with ``CIRCUMSENSE_NO_COMPILE=1``) :data:`KERNEL` is None and the numpy code runs.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numpy as np

from circumsense.compiled import build_kernel, compile_disabled, jit

log = logging.getLogger("circumsense")

_MIN_SAMPLES_FOR_FENCES = 4  # circumsense.filtering.tukey.MIN_SAMPLES_FOR_FENCES


def filter_step(reject_first: bool, x: Any, valid: Any,
                ma_buffer: Any, ma_head: int, ma_count: Any, ma_total: Any, ma_steps: int, ma_count_min: int,
                tk_buffer: Any, tk_head: int, tk_count: Any, tk_all_full: bool, tk_last: Any, q_lo: Any, q_hi: Any,
                q_t: Any, k: float, iqr_floor: float, hold: bool, scratch: Any, averaged: Any, y: Any, rejected: Any
                ) -> tuple[int, int, int, int, bool]:
    """One frame of ``filter_push`` for every channel; the state arrays updated in place, ``y`` and
    ``rejected`` written (``averaged`` and ``scratch`` (window,) are scratch). Returns the new scalars
    ``(ma_head, ma_steps, ma_count_min, tk_head, tk_all_full)``."""
    n = x.shape[0]
    if reject_first:
        tk_head, tk_all_full = _tukey(x, valid, tk_buffer, tk_head, tk_count, tk_all_full, tk_last,
                                      q_lo, q_hi, q_t, k, iqr_floor, hold, scratch, averaged, rejected)
        ma_head, ma_steps, ma_count_min = _average(averaged, valid, ma_buffer, ma_head, ma_count,
                                                   ma_total, ma_steps, ma_count_min, y)
    else:
        ma_head, ma_steps, ma_count_min = _average(x, valid, ma_buffer, ma_head, ma_count, ma_total,
                                                   ma_steps, ma_count_min, averaged)
        tk_head, tk_all_full = _tukey(averaged, valid, tk_buffer, tk_head, tk_count, tk_all_full,
                                      tk_last, q_lo, q_hi, q_t, k, iqr_floor, hold, scratch, y, rejected)
    for u in range(n):
        if not valid[u]:
            y[u] = np.nan
    return ma_head, ma_steps, ma_count_min, tk_head, tk_all_full


def _push(buffer: Any, head: int, x: Any, valid: Any, plus_zero: bool) -> int:
    """:func:`circumsense.filtering.window.push`: ``x`` at ``head`` of every valid row (``x + 0.0`` with
    ``plus_zero``: -0.0 as 0.0), a missing row rotated right by one; the next head."""
    w = buffer.shape[1]
    for u in range(buffer.shape[0]):
        if valid[u]:
            buffer[u, head] = x[u] + 0.0 if plus_zero else x[u]
        else:
            last = buffer[u, w - 1]
            for j in range(w - 1, 0, -1):
                buffer[u, j] = buffer[u, j - 1]
            buffer[u, 0] = last
    head += 1
    return 0 if head == w else head


def _tukey(x: Any, valid: Any, buffer: Any, head: int, count: Any, all_full: bool, last: Any, q_lo: Any, q_hi: Any,
           q_t: Any, k: float, iqr_floor: float, hold: bool, s: Any, y: Any, rejected: Any) -> tuple[int, bool]:
    """:func:`circumsense.filtering.tukey.tukey_push`, channel by channel (``y`` NaN where missing)."""
    n, w = buffer.shape
    floor_k = k * iqr_floor
    for u in range(n):
        for j in range(w):  # the window sorted ascending (insertion sort: 20 samples)
            v = buffer[u, j]
            i = j
            while i > 0 and s[i - 1] > v:
                s[i] = s[i - 1]
                i -= 1
            s[i] = v
        c = w if all_full else count[u]
        # median, Q1, Q3: circumsense.filtering.tukey.lerp of the neighbours at quantile_positions
        median = _lerp(s[q_lo[c, 0]], s[q_hi[c, 0]], q_t[c, 0])
        q1 = _lerp(s[q_lo[c, 1]], s[q_hi[c, 1]], q_t[c, 1])
        q3 = _lerp(s[q_lo[c, 2]], s[q_hi[c, 2]], q_t[c, 2])
        iqr = q3 - q1
        mid = q1 + 0.5 * iqr
        # np.maximum(k iqr, k floor) + iqr / 2 (no NaN here: only samples enter the window)
        k_iqr = k * iqr
        threshold = (k_iqr if k_iqr >= floor_k else floor_k) + 0.5 * iqr
        xu = x[u]
        rej = valid[u] and abs(xu - mid) > threshold
        if not all_full:
            rej = rej and count[u] >= _MIN_SAMPLES_FOR_FENCES
        rejected[u] = rej
        out = (last[u] if hold else median) if rej else xu
        if not valid[u]:
            out = np.nan
        y[u] = out
        if hold and valid[u]:
            last[u] = out
    head = _push(buffer, head, x, valid, True)  # as tukey_push: -0.0 enters as 0.0
    if not all_full:
        full = True
        for u in range(n):
            if valid[u]:
                count[u] = min(count[u] + 1, w)
            full = full and count[u] == w
        all_full = full
    return head, all_full


def _lerp(a: float, b: float, t: float) -> float:
    """:func:`circumsense.filtering.tukey.lerp` of one value."""
    d = b - a
    return b - d * (1 - t) if t >= 0.5 else a + d * t


def _average(x: Any, valid: Any, buffer: Any, head: int, count: Any, total: Any, steps: int,
             count_min: int, y: Any) -> tuple[int, int, int]:
    """:func:`circumsense.filtering.moving_average.ma_push`, channel by channel."""
    n, w = buffer.shape
    for u in range(n):
        total[u] = total[u] + (x[u] - buffer[u, head] if valid[u] else 0.0)
    head = _push(buffer, head, x, valid, False)
    steps += 1
    if steps >= w:  # the running sum recomputed from the window, left to right (np.add.accumulate's order)
        for u in range(n):
            t = buffer[u, 0]
            for j in range(1, w):
                t += buffer[u, j]
            total[u] = t
        steps = 0
    if count_min < w:  # warm-up: some window is not full yet
        m = w
        for u in range(n):
            if valid[u]:
                count[u] = min(count[u] + 1, w)
            m = min(m, count[u])
        count_min = m
    for u in range(n):
        if not valid[u] or count[u] == 0:
            y[u] = np.nan
        else:
            y[u] = total[u] / count[u]
    return head, steps, count_min


#: :func:`filter_step` compiled, once :func:`compile_kernel` has run (a ``StreamingFilter`` runs it when
#: built); None before and without numba (or with ``CIRCUMSENSE_NO_COMPILE`` set): the numpy code runs.
KERNEL: Callable[..., Any] | None = None
_resolved = False


def build() -> Callable[..., Any] | None:
    """:func:`filter_step` compiled for the argument types ``filter_push`` passes (the machine code cached on
    disk), whatever ``CIRCUMSENSE_NO_COMPILE`` says; None without numba, or should it fail, with a warning
    saying why."""
    # filter_step calls the three steps below it: numba compiles a call to a global only if that global is
    # itself compiled, so they are replaced by their compiled selves first (they compute the same).
    g = globals()
    for name in ("_push", "_lerp", "_tukey", "_average"):
        try:  # (a second build compiles them from their Python selves again)
            helper = jit(getattr(g[name], "py_func", g[name]))
        except Exception as exc:  # as build_kernel: no cache directory, say
            log.warning("the compiled filter is off (numba: %s); the numpy code runs", exc)
            return None
        if helper is None:
            return None
        g[name] = helper
    f, b, i = np.zeros(1), np.ones(1, dtype=bool), np.zeros(1, dtype=np.intp)
    q = np.zeros((5, 3), dtype=np.intp)
    return build_kernel(filter_step, "filter", True, f, b, np.zeros((1, 4)), 0, i.copy(), f.copy(), 0, 0,
                        np.zeros((1, 4)), 0, i.copy(), False, f.copy(), q, q.copy(), np.zeros((5, 3)), 1.5, 0.0, False,
                        np.zeros(4), f.copy(), f.copy(), b.copy())


def compile_kernel() -> None:
    """Set :data:`KERNEL` (once a process), unless ``CIRCUMSENSE_NO_COMPILE`` is set."""
    global KERNEL, _resolved
    if not _resolved:
        _resolved = True
        if not compile_disabled():
            KERNEL = build()
