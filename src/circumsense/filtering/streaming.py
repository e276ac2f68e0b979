"""The per-channel preprocessing stage of Algorithm 1: moving average + Tukey rejection (docs/filtering.md).

Two orders, chosen by ``FilterConfig.order``:

``"reject_first"``
    Tukey fences on the raw stream (rejected samples replaced by the window median), then the
    moving average of the result. A spike is removed before it can be smeared over N samples.
``"average_first"``
    The paper's order: moving average of the raw stream, then Tukey fences on the averaged
    stream (rejected outputs replaced by the last accepted output).

Both are one pure-in-spirit step, :func:`filter_step`, over a :class:`FilterState`;
:class:`StreamingFilter` is a thin shell whose ``process`` loops that same step. Measured
trade-offs between the orders are in docs/filtering.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from circumsense.config import FilterConfig
from circumsense.errors import ConfigError, FrameError
from circumsense.filtering import filter_kernel
from circumsense.filtering.moving_average import (
    MovingAverageState,
    ma_init,
    ma_push,
    ma_reset_channels,
)
from circumsense.filtering.tukey import (
    Replacement,
    TukeyState,
    tukey_init,
    tukey_push,
    tukey_reset_channels,
)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

ORDERS = ("reject_first", "average_first")


@dataclass
class FilterState:
    """State of :func:`filter_step`: the two stages and the order they run in."""

    order: str
    average: MovingAverageState
    reject: TukeyState

    def copy(self) -> FilterState:
        return FilterState(self.order, self.average.copy(), self.reject.copy())

    def nbytes(self) -> int:
        """Bytes held by the state's arrays: O((ma_window + iqr_window) × n_channels)."""
        return self.average.nbytes() + self.reject.nbytes()


def filter_init(n_channels: int, config: FilterConfig) -> FilterState:
    """Empty state for ``n_channels`` channels.

    Raises
    ------
    ConfigError
        For an unknown order or out-of-range window, k or floor (naming the ``filter.*`` key).
    """
    if config.order not in ORDERS:
        raise ConfigError(f"filter.order = {config.order!r}: expected one of "
                          + ", ".join(f'"{o}"' for o in ORDERS))
    replacement: Replacement = "median" if config.order == "reject_first" else "hold"
    return FilterState(
        order=config.order,
        average=ma_init(n_channels, config.ma_window),
        reject=tukey_init(n_channels, config.iqr_window, config.iqr_k, config.iqr_floor_counts,
                          replacement),
    )


def filter_step(state: FilterState, x: FloatArray) -> tuple[FilterState, FloatArray, BoolArray]:
    """Filter one frame.

    Parameters
    ----------
    state : FilterState
        Updated in place and returned.
    x : ndarray, shape (n_channels,), float
        Raw readings (ADC counts); non-finite = missing.

    Returns
    -------
    state : FilterState
    y : ndarray, shape (n_channels,), float64
        Filtered readings (counts); NaN where ``x`` is missing.
    rejected : ndarray, shape (n_channels,), bool
        Where the Tukey stage rejected its input (raw sample or averaged sample, by order).
    """
    x = np.asarray(x, dtype=np.float64)
    # both stages see the same missing samples: compute the mask once
    return (state, *filter_push(state, x, np.isfinite(x)))


def filter_push(state: FilterState, x: FloatArray, valid: BoolArray) -> tuple[FloatArray, BoolArray]:
    """:func:`filter_step`'s body for float64 ``x`` given its mask ``isfinite(x)``; returns (y, rejected).

    For a caller that already holds the mask (the pipeline also feeds it to the fast path).
    """
    kernel = filter_kernel.KERNEL
    if kernel is not None:  # the same step compiled, channel by channel (circumsense.filtering.filter_kernel)
        return _push_compiled(kernel, state, x, valid)
    if state.order == "reject_first":
        cleaned, rejected = tukey_push(state.reject, x, valid)
        y = ma_push(state.average, cleaned, valid)
    else:
        averaged = ma_push(state.average, x, valid)
        y, rejected = tukey_push(state.reject, averaged, valid)
    return y, rejected


def _push_compiled(kernel: Any, state: FilterState, x: FloatArray, valid: BoolArray) -> tuple[FloatArray, BoolArray]:
    """:func:`filter_push` by :data:`circumsense.filtering.filter_kernel.KERNEL` (the state updated in place)."""
    ma, tk = state.average, state.reject
    n = x.shape[0]
    y, rejected = np.empty(n), np.empty(n, dtype=bool)
    ma.head, ma.steps_since_recompute, ma.count_min, tk.head, tk.all_full = kernel(
        state.order == "reject_first", np.ascontiguousarray(x), np.ascontiguousarray(valid),
        ma.buffer, ma.head, ma.count, ma.total, ma.steps_since_recompute, ma.count_min,
        tk.buffer, tk.head, tk.count, tk.all_full, tk.last, tk.q_lo, tk.q_hi, tk.q_t, tk.k, tk.iqr_floor,
        tk.replacement == "hold",
        np.empty(tk.window), np.empty(n), y, rejected)
    return y, rejected


class StreamingFilter:
    """Streaming MA + Tukey preprocessing of ``n_channels`` channels.

    Parameters
    ----------
    n_channels : int
    config : FilterConfig, optional
        Order, windows, k and IQR floor; the defaults of :class:`~circumsense.config.FilterConfig`.

    Attributes
    ----------
    last_rejected : ndarray, shape (n_channels,), bool
        Rejection mask of the last :meth:`step`.

    Examples
    --------
    >>> import numpy as np
    >>> from circumsense.config import FilterConfig
    >>> f = StreamingFilter(2, FilterConfig(order="reject_first", ma_window=4, iqr_window=8))
    >>> y = f.process(np.tile([500.0, 300.0], (12, 1)))
    >>> y[-1].tolist()
    [500.0, 300.0]
    """

    def __init__(self, n_channels: int, config: FilterConfig | None = None) -> None:
        self.config = config if config is not None else FilterConfig()
        self.n_channels = int(n_channels)
        self.state = filter_init(self.n_channels, self.config)
        self.last_rejected: BoolArray = np.zeros(self.n_channels, dtype=bool)
        filter_kernel.compile_kernel()  # now (or the cached machine code loaded), not at the first frame

    def step(self, x: FloatArray) -> FloatArray:
        """Filter one frame: ``x`` shape (n_channels,) counts -> shape (n_channels,) counts.

        Raises
        ------
        FrameError
            If ``x`` does not have shape (n_channels,).
        """
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (self.n_channels,):
            raise FrameError(f"StreamingFilter.step: frame shape {x.shape}: expected ({self.n_channels},)")
        self.state, y, self.last_rejected = filter_step(self.state, x)
        return y

    def push(self, x: FloatArray, valid: BoolArray) -> FloatArray:
        """:meth:`step` for a float64 frame of shape (n_channels,) already checked by the caller, with
        its mask ``isfinite(x)`` (the pipeline shares it with the fast path and the health checks)."""
        y, self.last_rejected = filter_push(self.state, x, valid)
        return y

    def process_with_mask(self, chunk: FloatArray) -> tuple[FloatArray, BoolArray]:
        """Filter a chunk ``(m, n_channels)``; returns outputs and rejection masks, both (m, n_channels).

        Loops :meth:`step`: chunked processing equals frame-by-frame processing exactly.
        """
        chunk = np.asarray(chunk, dtype=np.float64)
        if chunk.ndim != 2 or chunk.shape[1] != self.n_channels:
            raise FrameError(f"StreamingFilter.process: chunk shape {chunk.shape}: "
                             f"expected (n_samples, {self.n_channels})")
        y = np.empty_like(chunk)
        rejected = np.zeros(chunk.shape, dtype=bool)
        for i in range(chunk.shape[0]):
            y[i] = self.step(chunk[i])
            rejected[i] = self.last_rejected
        return y, rejected

    def process(self, chunk: FloatArray) -> FloatArray:
        """Filter a chunk: shape (m, n_channels) counts -> (m, n_channels) counts."""
        return self.process_with_mask(chunk)[0]

    def reset(self) -> None:
        """Forget all history (as if newly built)."""
        self.state = filter_init(self.n_channels, self.config)
        self.last_rejected = np.zeros(self.n_channels, dtype=bool)

    def reset_channels(self, mask: BoolArray) -> None:
        """Forget the history of the channels where ``mask`` (shape (n_channels,), bool) is True.

        For a reconnected or re-plugged unit: its old window must not vote on its new readings.
        """
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (self.n_channels,):
            raise FrameError(f"StreamingFilter.reset_channels: mask shape {mask.shape}: "
                             f"expected ({self.n_channels},)")
        ma_reset_channels(self.state.average, mask)
        tukey_reset_channels(self.state.reject, mask)
        self.last_rejected[mask] = False
