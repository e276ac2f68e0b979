"""Per-channel ring buffers with one shared write position (the layout both filter stages use).

The buffer has shape ``(n_channels, window)``. All channels share one write slot ``head``
(a Python int), so the common frame — every channel valid — costs one column write. A channel
whose sample is missing must keep its window unchanged: its row is rotated right by one, which
keeps the row's oldest-to-newest order aligned with the shared head as it advances (O(window)
per missing channel, only on frames with missing samples).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def push(buffer: FloatArray, head: int, x: FloatArray, valid: BoolArray | None) -> int:
    """Write ``x`` at slot ``head`` of every valid row; keep missing rows' windows intact.

    Parameters
    ----------
    buffer : ndarray, shape (n_channels, window)
        Updated in place.
    head : int
        Slot to write (the oldest sample of each row).
    x : ndarray, shape (n_channels,)
    valid : ndarray, shape (n_channels,), bool, or None
        None: every channel is valid (the fast path).

    Returns
    -------
    int
        The next head.
    """
    if valid is None:
        buffer[:, head] = x
    else:
        missing = ~valid
        buffer[missing] = np.roll(buffer[missing], 1, axis=1)
        buffer[valid, head] = x[valid]
    head += 1
    return 0 if head == buffer.shape[1] else head


def split_valid(x: FloatArray) -> BoolArray | None:
    """``None`` if every sample of ``x`` (shape (n,)) is finite, else the finite mask (n,)."""
    valid = np.isfinite(x)
    return None if all_true(valid) else valid


#: Up to this many elements, a per-frame reduction is cheaper through a Python list than through
#: a numpy reduction (~0.2-0.5 µs vs ~2 µs for 4 elements: numpy's per-call overhead dominates).
SMALL = 64


def any_true(mask: BoolArray) -> bool:
    """``mask.any()`` for a 1-D bool array, fast for the few units of one frame."""
    if mask.shape[0] <= SMALL:
        return True in mask.tolist()
    return bool(mask.any())


def all_true(mask: BoolArray) -> bool:
    """``mask.all()`` for a 1-D bool array, fast for the few units of one frame."""
    if mask.shape[0] <= SMALL:
        return False not in mask.tolist()
    return bool(mask.all())


def finite_max(x: FloatArray) -> float:
    """Largest finite-or-inf value of a 1-D array, NaN ignored (-inf if none), fast for a few units."""
    if x.shape[0] <= SMALL:
        vals = [v for v in x.tolist() if v == v]
        return max(vals) if vals else -float("inf")
    return float(np.fmax.reduce(x, initial=-np.inf))


def finite_min(x: FloatArray) -> float:
    """Smallest value of a 1-D array, NaN ignored (inf if none), fast for a few units."""
    if x.shape[0] <= SMALL:
        vals = [v for v in x.tolist() if v == v]
        return min(vals) if vals else float("inf")
    return float(np.fmin.reduce(x, initial=np.inf))


def int_min(x: NDArray[np.intp]) -> int:
    """Smallest entry of a non-empty 1-D integer array (the filters' fill counts), fast for a few units."""
    if x.shape[0] <= SMALL:
        return min(x.tolist())
    return int(x.min())
