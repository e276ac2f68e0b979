"""The optional compiled kernels (the ``fast`` extra: numba): one way to compile and try them.

A kernel is a plain Python function over numpy arrays that numba compiles to machine code (cached on
disk, so a later process loads it). Without numba, with ``CIRCUMSENSE_NO_COMPILE`` set, or should
numba fail anywhere, the caller's numpy code runs instead; a failure says why in one warning.
Used by :mod:`circumsense.mapping.zone_kernel`, :mod:`circumsense.health_kernel`,
:mod:`circumsense.ranging_kernel`, :mod:`circumsense.filtering.filter_kernel` and
:mod:`circumsense.kinematics.pose_kernel`.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from typing import Any

log = logging.getLogger("circumsense")


def compile_disabled() -> bool:
    """``CIRCUMSENSE_NO_COMPILE`` is set (to anything but "" or "0"): the numpy code runs."""
    return os.environ.get("CIRCUMSENSE_NO_COMPILE", "") not in ("", "0")


def jit(fn: Callable[..., Any]) -> Callable[..., Any] | None:
    """``fn`` compiled lazily by numba (the machine code cached on disk), or None without numba."""
    try:
        import numba
    except ImportError:
        return None
    compiled: Callable[..., Any] = numba.njit(cache=True, nogil=True)(fn)
    return compiled


def build_kernel(fn: Callable[..., Any], what: str, *warm_up: Any) -> Callable[..., Any] | None:
    """``fn`` compiled and run once on ``warm_up`` (scratch arrays of the types the caller passes), so
    that the compiler runs now and not on a frame; None without numba, or should numba fail (no
    writable cache directory, a compile error), with a warning naming ``what``."""
    try:  # numba picks its cache directory here: none writable is an error
        kernel = jit(fn)
    except Exception as exc:
        log.warning("the compiled %s is off (numba: %s); the numpy code runs", what, exc)
        return None
    if kernel is None:
        return None
    try:
        kernel(*warm_up)
    except Exception as exc:  # numba's errors have no common base; any of them leaves the numpy code
        log.warning("the compiled %s is off (numba: %s); the numpy code runs", what, exc)
        return None
    return kernel
