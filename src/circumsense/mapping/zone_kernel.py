"""The zone rule's frame step unit by unit, compiled by numba when it is installed (the ``fast`` extra).

:meth:`ZoneRule.decide <circumsense.mapping.zones.ZoneRule.decide>` is written in numpy, some 80 array
operations a frame; at a few units each costs ~1 µs whatever it computes, so the rule took ~85 µs of a
~400 µs frame at 4 units. This is the same rule as one loop over the units, which numba compiles to
machine code: ``decide`` then takes ~15 µs at 4 units and at 512 (the call's ~30 arguments and the
reasons in Python are most of it). It does exactly what the numpy code does, operation for operation
(comparisons, ``±1`` products and one subtraction: no rounding can differ), and
``tests/mapping/test_zone_kernel.py`` steps both through the same streams and checks every output
and every state array after every frame.

Without numba (or with ``CIRCUMSENSE_NO_COMPILE=1`` in the environment) :data:`KERNEL` stays None and
the numpy code runs. :class:`~circumsense.mapping.zones.ZoneRule` compiles it when built, so no frame
waits for it: 3.9 s for both kernels the first time, then (the machine code cached on disk) 0.6-0.7 s a
process, importing numba included (docs/performance.md).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from circumsense.compiled import build_kernel, compile_disabled
from circumsense.messages import RangeStatus, Zone

_NEG_INF = -np.inf
# plain ints, frozen into the compiled code
_INVALID = int(RangeStatus.INVALID)
_WARNING, _INTRUSION = int(Zone.WARNING), int(Zone.INTRUSION)


def zone_step(filtered: Any, fast: Any, near_in: Any, has_near: bool, status: Any, unhealthy: Any, evidence: Any,
              has_evidence: bool, sign: Any, no_band_status: Any, thr: Any, near_proof: Any, near_cross: Any,
              near_fall: Any, near_possible: Any, uncalibrated: Any, hold_frames: int, release_samples: int,
              zone_by_held: Any, reason_of_cause: Any, no_data_run: Any, top: Any, latched: Any, far_known: Any,
              held: Any, release_run: Any, zone: Any, ambiguous: Any, code: Any) -> None:
    """One frame of the zone rule for every unit (``ZoneRule.decide``'s numpy code, unit by unit).

    The state arrays (``no_data_run`` ... ``release_run``) are updated in place; ``zone``, ``ambiguous``
    and ``code`` (the reason code of each unit) are written. ``near_in`` and ``evidence`` are read only
    where ``has_near`` / ``has_evidence``.
    """
    for u in range(filtered.shape[0]):
        s = sign[u]
        a = filtered[u] * s
        b = fast[u] * s
        # np.fmax: the larger, ignoring a NaN one
        signed = b if a != a else (a if b != b else (a if a >= b else b))
        invalid = status[u] == _INVALID
        no_band = status[u] == no_band_status[u]
        sick = unhealthy[u]
        unknown = invalid or no_band or sick
        no_data = ((not evidence[u]) or invalid) if has_evidence else unknown
        run = no_data_run[u] + 1 if no_data else 0
        no_data_run[u] = run
        lost = no_data and run > hold_frames
        hold = no_data and not lost
        proof = signed < near_proof[u]
        near = near_in[u] * s if has_near else signed
        if not hold:
            t = top[u]
            reached = near >= near_cross[u] or t > _NEG_INF
            if lost or proof or not reached:
                t = _NEG_INF
            else:
                t = near if t != t else (t if near != near else (t if t >= near else near))
            top[u] = t
            fell = t >= near_cross[u] and near < t - near_fall[u]
            lat = (not lost) and (not proof) and (latched[u] or fell)
            latched[u] = lat
            far_known[u] = (not lost) and ((far_known[u] and not lat) or proof)
        amb = near_possible[u] and not (unknown or far_known[u])
        ambiguous[u] = amb
        is_latched = amb and latched[u]
        unresolved = amb and not latched[u]
        if is_latched:
            entry = 3
            exit_ = 3
        else:
            entry = (1 if signed >= thr[0, 0, u] else 0) + (2 if signed >= thr[1, 0, u] else 0)
            exit_ = (1 if signed >= thr[0, 1, u] else 0) + (2 if signed >= thr[1, 1, u] else 0)
        h = held[u]
        escalate = entry >= h
        releasing = (not escalate) and exit_ < h
        rrun = release_run[u] + 1 if releasing else 0
        release_now = releasing and rrun >= release_samples
        new = entry if escalate else (exit_ if release_now else h)
        out = unknown or unresolved
        if out:
            new = 2 if (sick or unresolved) else -1
        if release_now or out:
            rrun = 0
        release_run[u] = rrun
        held[u] = new
        z = zone_by_held[new]
        zone[u] = z
        # the first cause that applies, in ZoneRule.decide's order
        if sick:
            cause = 0
        elif uncalibrated[u]:
            cause = 1
        elif invalid:
            cause = 2
        elif no_band:
            cause = 3
        elif unresolved:
            cause = 4
        elif is_latched:
            cause = 5
        elif new == 2:
            cause = 6
        elif new > entry:
            cause = 7
        elif z == _INTRUSION:
            cause = 8
        elif z == _WARNING:
            cause = 9
        else:
            cause = 10
        code[u] = reason_of_cause[cause]


#: :func:`zone_step` compiled, once :func:`compile_kernel` has run (a ``ZoneRule`` runs it); None before
#: and without numba (or with ``CIRCUMSENSE_NO_COMPILE`` set): the numpy code runs.
KERNEL: Callable[..., None] | None = None
_resolved = False


def build() -> Callable[..., None] | None:
    """:func:`zone_step` compiled for the argument types :meth:`ZoneRule.decide` passes (the machine code is
    cached on disk: a later process loads it), whatever ``CIRCUMSENSE_NO_COMPILE`` says; None without
    numba, or should it fail to compile (or to find a cache directory), with a warning saying why."""
    f, b, i8 = np.zeros(1), np.zeros(1, dtype=bool), np.zeros(1, dtype=np.int8)
    return build_kernel(zone_step, "zone rule", f, f, f, False, i8, b, b, False, f, i8, np.zeros((2, 2, 1)), f, f,
                        f, b, b, 1, 1, np.zeros(5, dtype=np.int8), np.zeros(11, dtype=np.intp),
                        np.zeros(1, dtype=np.int64), f.copy(), b.copy(), b.copy(), i8.copy(),
                        np.zeros(1, dtype=np.int64), i8.copy(), b.copy(), np.zeros(1, dtype=np.intp))


def compile_kernel() -> None:
    """Set :data:`KERNEL` (once a process: a ``ZoneRule`` calls this when built, so that no frame waits for
    the compiler): :func:`build`'s, unless ``CIRCUMSENSE_NO_COMPILE`` is set. A process that builds no
    zone rule never imports numba."""
    global KERNEL, _resolved
    if not _resolved:
        _resolved = True
        KERNEL = None if compile_disabled() else build()
