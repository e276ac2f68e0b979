"""Per-channel sample windows with one shared write slot: the ring buffer the filter stages use.

The buffer has shape ``(n_channels, window)``. All channels share one write slot ``head``, so a
frame costs one column write. A channel whose sample is missing keeps its window unchanged: its
row is rotated right by one, which keeps the row's oldest-to-newest order aligned with the shared
head as it advances (the rotation is a no-op on frames without a missing sample).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def push(buffer: FloatArray, head: int, x: FloatArray, valid: BoolArray) -> int:
    """Write ``x`` at slot ``head`` of every valid row; keep missing rows' windows intact.

    Parameters
    ----------
    buffer : ndarray, shape (n_channels, window)
        Updated in place.
    head : int
        Slot to write (the oldest sample of each row).
    x : ndarray, shape (n_channels,)
    valid : ndarray, shape (n_channels,), bool
        Where ``x`` holds a sample (finite).

    Returns
    -------
    int
        The next head.

    Examples
    --------
    >>> import numpy as np
    >>> b = np.zeros((2, 3))
    >>> h = push(b, 0, np.array([1.0, 2.0]), np.array([True, False]))
    >>> b.tolist(), h
    ([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]], 1)
    """
    if np.count_nonzero(valid) < valid.shape[0]:  # rare: most frames have every sample
        missing = ~valid
        buffer[missing] = np.roll(buffer[missing], 1, axis=1)
        buffer[valid, head] = x[valid]
    else:
        buffer[:, head] = x
    head += 1
    return 0 if head == buffer.shape[1] else head
