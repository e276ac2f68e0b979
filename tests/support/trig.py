"""Whether numpy's float64 sine and cosine are the C library's here (the compiled poses use the C library's)."""

from __future__ import annotations

import math

import numpy as np


def numpy_trig_is_libm() -> bool:
    """numpy's float64 sin and cos give the C library's bits on a sample of angles (no SVML loops)."""
    x = np.random.default_rng(0).uniform(-7.0, 7.0, 20000)
    return bool(np.array_equal(np.sin(x), [math.sin(v) for v in x])
                and np.array_equal(np.cos(x), [math.cos(v) for v in x]))
