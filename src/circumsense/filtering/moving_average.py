"""Streaming moving average over the last N valid samples of each channel.

Conventions
-----------
A frame is one sample per channel, shape ``(n_channels,)``, in ADC counts (any unit works; the
output has the unit of the input). A non-finite sample (NaN, ±inf) is *missing*: its channel
outputs NaN for that step and keeps its history unchanged, so each channel's window holds its
own last N valid samples. During warm-up (fewer than N valid samples) the output is the mean of
the samples there are.

The state is a :class:`MovingAverageState` of small arrays (a ring buffer of shape
``(n_channels, window)`` with a shared write slot, see :mod:`circumsense.filtering.window`, the
per-channel fill count and a running sum). :func:`ma_step` updates those arrays in place and
returns the state (``scipy.signal.lfilter``'s ``zi``/``zf`` style, without the copy): branch
with :meth:`MovingAverageState.copy`.

The running sum is recomputed from the buffer every ``window`` steps, so the rounding error of
the incremental update cannot accumulate over hours: whatever a sample leaves behind when it
leaves the window is gone within one more window.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from circumsense.errors import ConfigError
from circumsense.filtering.window import push

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]


@dataclass
class MovingAverageState:
    """State of :func:`ma_step` for ``n_channels`` channels.

    Attributes
    ----------
    window : int
        N, samples averaged.
    buffer : ndarray, shape (n_channels, window), float64
        Last ``window`` valid samples per channel, ring-ordered from ``head``; unfilled slots are 0.
    head : int
        Next slot to write (shared by all channels).
    count : ndarray, shape (n_channels,), intp
        Valid samples in the window (0 … window), per channel.
    total : ndarray, shape (n_channels,), float64
        Sum of the window, per channel.
    steps_since_recompute : int
        Steps since ``total`` was last recomputed from ``buffer``.
    """

    window: int
    buffer: FloatArray
    head: int
    count: IntArray
    total: FloatArray
    steps_since_recompute: int = 0
    count_min: int = 0  #: the fewest samples any window holds (the steady state: ``window``)

    @property
    def n_channels(self) -> int:
        return int(self.buffer.shape[0])

    def copy(self) -> MovingAverageState:
        """An independent copy (the step mutates arrays in place)."""
        return MovingAverageState(self.window, self.buffer.copy(), self.head, self.count.copy(),
                                  self.total.copy(), self.steps_since_recompute, self.count_min)

    def nbytes(self) -> int:
        """Bytes held by the state's arrays (bounded: O(window × n_channels))."""
        return int(self.buffer.nbytes + self.count.nbytes + self.total.nbytes)


def ma_init(n_channels: int, window: int) -> MovingAverageState:
    """Empty state for ``n_channels`` channels and a window of ``window`` samples.

    Raises
    ------
    ConfigError
        If ``n_channels < 1`` or ``window < 1``.
    """
    if n_channels < 1:
        raise ConfigError(f"moving average: n_channels = {n_channels!r}: expected an integer >= 1")
    if window < 1:
        raise ConfigError(f"filter.ma_window = {window!r}: expected an integer >= 1")
    return MovingAverageState(
        window=int(window),
        buffer=np.zeros((n_channels, window)),
        head=0,
        count=np.zeros(n_channels, dtype=np.intp),
        total=np.zeros(n_channels),
    )


def ma_reset_channels(state: MovingAverageState, mask: BoolArray) -> MovingAverageState:
    """Forget the history of the channels where ``mask`` (shape (n_channels,), bool) is True."""
    mask = np.asarray(mask, dtype=bool)
    state.buffer[mask] = 0.0
    state.count[mask] = 0
    state.total[mask] = 0.0
    state.count_min = int(state.count.min())
    return state


def ma_step(state: MovingAverageState, x: FloatArray) -> tuple[MovingAverageState, FloatArray, BoolArray]:
    """Push one frame and return the average of each channel's window.

    Parameters
    ----------
    state : MovingAverageState
        Updated in place and returned.
    x : ndarray, shape (n_channels,), float
        One sample per channel; non-finite = missing.

    Returns
    -------
    state : MovingAverageState
    y : ndarray, shape (n_channels,), float64
        Mean of the last ``min(count, window)`` valid samples; NaN where ``x`` is missing.
    valid : ndarray, shape (n_channels,), bool
        Where ``x`` was finite (and so entered the window).

    Examples
    --------
    >>> import numpy as np
    >>> s = ma_init(1, 2)
    >>> [float(ma_step(s, np.array([v]))[1][0]) for v in (2.0, 4.0, np.nan, 8.0)]
    [2.0, 3.0, nan, 6.0]
    """
    x = np.asarray(x, dtype=np.float64)
    valid = np.isfinite(x)
    return state, ma_push(state, x, valid), valid


def ma_push(state: MovingAverageState, x: FloatArray, valid: BoolArray) -> FloatArray:
    """:func:`ma_step`'s body, given the validity mask ``isfinite(x)``. Returns y, shape (n_channels,)."""
    head = state.head
    state.total += np.where(valid, x - state.buffer[:, head], 0.0)
    state.head = push(state.buffer, head, x, valid)
    state.steps_since_recompute += 1
    if state.steps_since_recompute >= state.window:
        # summed left to right (an accumulation's last column): one order of the additions, which the compiled
        # step (circumsense.filtering.filter_kernel) repeats exactly
        state.total = np.add.accumulate(state.buffer, axis=1)[:, -1]
        state.steps_since_recompute = 0
    if state.count_min < state.window:  # warm-up: some window is not full yet
        state.count = np.where(valid, np.minimum(state.count + 1, state.window), state.count)
        state.count_min = int(state.count.min())
    if state.count_min:  # every window holds a sample
        y = np.divide(state.total, state.count)
        y[~valid] = np.nan
    else:
        y = np.divide(state.total, np.maximum(state.count, 1))  # a channel with no sample yet is NaN below
        y[~valid | (state.count == 0)] = np.nan
    return y
