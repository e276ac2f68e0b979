"""Streaming outlier rejection with Tukey fences over a rolling window (docs/filtering.md).

For each channel and each new sample x, the fences come from the *previous*
``window`` valid samples of that channel (the current sample is not part of its
own reference):

    Q1, Q3 = 25th / 75th percentiles (linear interpolation, ``np.percentile``'s default)
    IQR'   = max(Q3 − Q1, iqr_floor)
    x is rejected  ⇔  x < Q1 − k·IQR'  or  x > Q3 + k·IQR'

The floor matters on integer ADC data: with about one count of noise the raw IQR
is 0–2 counts, and unfloored fences would reject ordinary noise (docs/design.md, "Preprocessing").
Fences need at least 4 samples in the window; until then every sample is accepted.

Every valid sample — accepted *or rejected* — enters the window. This is what
lets a true step through: once about a quarter of the window sits at the new
level, Q3 moves there and the new level is inside the fences (see
docs/filtering.md for the sample counts). A rejected sample is replaced by

- ``"median"``: the median of the previous window (used when rejecting the raw stream), or
- ``"hold"``: the last accepted output of this channel (used on an averaged stream).

Missing (non-finite) samples output NaN, are not flagged as rejected and do not
enter the window. The state holds arrays of shape ``(n_channels, window)`` and
``(n_channels,)`` (ring layout of :mod:`circumsense.filtering.window`); :func:`tukey_step`
updates them in place and returns the state. Quartiles use ``np.percentile``'s linear
interpolation rule, as fixed weights on the sorted window (:func:`quantile_weights`), so the
offline ``np.percentile`` reference in the tests matches bit for bit on integer data.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from circumsense.errors import ConfigError
from circumsense.filtering.window import push

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

Replacement = Literal["median", "hold"]
MIN_SAMPLES_FOR_FENCES = 4


# Unfilled slots: sort after every sample (non-finite samples never enter) and vanish under a
# zero weight (inf would give inf * 0 = NaN).
_UNFILLED = float(np.finfo(np.float64).max)


@dataclass
class TukeyState:
    """State of :func:`tukey_step`.

    Attributes
    ----------
    window, k, iqr_floor, replacement
        Parameters: W samples, fence factor k, IQR floor (input units), replacement rule.
    buffer : ndarray, shape (n_channels, window), float64
        Last W valid samples per channel (ring order from ``head``); unfilled slots hold the largest float.
    head : int
        Next slot to write (shared by all channels).
    count : ndarray, shape (n_channels,), intp
        Valid samples held (0 … W).
    all_full : bool
        Every window is full (``count`` is then not updated).
    last : ndarray, shape (n_channels,), float64
        Last accepted sample per channel (NaN before the first); the ``"hold"`` replacement.
    weights : ndarray, shape (window + 1, window, 4)
        :func:`quantile_weights` (constant).
    """

    window: int
    k: float
    iqr_floor: float
    replacement: Replacement
    buffer: FloatArray
    head: int
    count: IntArray
    all_full: bool
    last: FloatArray
    weights: FloatArray

    @property
    def n_channels(self) -> int:
        return int(self.buffer.shape[0])

    def copy(self) -> TukeyState:
        """An independent copy (the step mutates arrays in place)."""
        return TukeyState(self.window, self.k, self.iqr_floor, self.replacement, self.buffer.copy(),
                          self.head, self.count.copy(), self.all_full, self.last.copy(), self.weights)

    def nbytes(self) -> int:
        """Bytes held by the state's arrays (bounded: O(window × n_channels))."""
        return int(self.buffer.nbytes + self.count.nbytes + self.last.nbytes + self.weights.nbytes)


def tukey_init(n_channels: int, window: int, k: float = 1.5, iqr_floor: float = 0.0,
               replacement: Replacement = "median") -> TukeyState:
    """Empty state.

    Parameters
    ----------
    n_channels : int
    window : int
        W >= 4 samples.
    k : float
        Fence factor (> 0), Tukey's 1.5 by default.
    iqr_floor : float
        Lower bound on the IQR used for the fences, in input units (counts), >= 0.
    replacement : {"median", "hold"}

    Raises
    ------
    ConfigError
        For any parameter out of range.
    """
    if n_channels < 1:
        raise ConfigError(f"outlier rejection: n_channels = {n_channels!r}: expected an integer >= 1")
    if window < MIN_SAMPLES_FOR_FENCES:
        raise ConfigError(f"filter.iqr_window = {window!r}: expected an integer >= {MIN_SAMPLES_FOR_FENCES}")
    if not np.isfinite(k) or k <= 0:
        raise ConfigError(f"filter.iqr_k = {k!r}: expected a finite number > 0")
    if not np.isfinite(iqr_floor) or iqr_floor < 0:
        raise ConfigError(f"filter.iqr_floor_counts = {iqr_floor!r}: expected a finite number >= 0")
    if replacement not in ("median", "hold"):
        raise ConfigError(f"outlier rejection: replacement = {replacement!r}: "
                          'expected "median" or "hold"')
    weights = quantile_weights(int(window), float(k))
    return TukeyState(
        window=int(window), k=float(k), iqr_floor=float(iqr_floor), replacement=replacement,
        buffer=np.full((n_channels, window), _UNFILLED),
        head=0,
        count=np.zeros(n_channels, dtype=np.intp),
        all_full=False,
        last=np.full(n_channels, np.nan),
        weights=weights,
    )


def tukey_reset_channels(state: TukeyState, mask: BoolArray) -> TukeyState:
    """Forget the history of the channels where ``mask`` (shape (n_channels,), bool) is True."""
    mask = np.asarray(mask, dtype=bool)
    state.buffer[mask] = _UNFILLED
    state.count[mask] = 0
    state.last[mask] = np.nan
    if mask.any():
        state.all_full = False
    return state


def quantile_weights(window: int, k: float) -> FloatArray:
    """Weights turning a sorted window into the fence statistics, for every fill count.

    ``weights[c]`` (shape (window, 4)) applied to a row sorted ascending whose first ``c`` entries
    are its samples gives ``[median, (Q1 + Q3)/2, k·IQR, IQR/2]`` with ``np.percentile``'s linear
    rule: percentile q sits at position q·(c − 1) between its two neighbours.

    Returns
    -------
    ndarray, shape (window + 1, window, 4)
    """
    table = np.zeros((window + 1, window, 4))
    for c in range(1, window + 1):
        per_q = []
        for q in (0.5, 0.25, 0.75):
            w = np.zeros(window)
            pos = q * (c - 1)
            lo = int(pos)
            hi = min(lo + 1, c - 1)
            w[lo] += 1.0 - (pos - lo)
            w[hi] += pos - lo
            per_q.append(w)
        w50, w25, w75 = per_q
        table[c] = np.stack([w50, 0.5 * (w25 + w75), k * (w75 - w25), 0.5 * (w75 - w25)], axis=1)
    return table


def tukey_step(state: TukeyState, x: FloatArray) -> tuple[TukeyState, FloatArray, BoolArray]:
    """Test one frame against each channel's fences, then push it into the window.

    Parameters
    ----------
    state : TukeyState
        Updated in place and returned.
    x : ndarray, shape (n_channels,), float
        One sample per channel (counts); non-finite = missing.

    Returns
    -------
    state : TukeyState
    y : ndarray, shape (n_channels,), float64
        ``x`` where accepted, the replacement where rejected, NaN where missing.
    rejected : ndarray, shape (n_channels,), bool
        True where ``x`` fell outside the fences.

    Examples
    --------
    >>> import numpy as np
    >>> s = tukey_init(1, window=8, k=1.5, iqr_floor=2.0)
    >>> for v in (10, 11, 10, 9, 10, 11):
    ...     s, y, rej = tukey_step(s, np.array([v], dtype=float))
    >>> s, y, rej = tukey_step(s, np.array([60.0]))
    >>> float(y[0]), bool(rej[0])
    (10.0, True)
    """
    x = np.asarray(x, dtype=np.float64)
    y, rejected = tukey_push(state, x, np.isfinite(x))
    return state, y, rejected


def tukey_push(state: TukeyState, x: FloatArray, valid: BoolArray) -> tuple[FloatArray, BoolArray]:
    """:func:`tukey_step`'s body, given the validity mask ``isfinite(x)``. Returns (y, rejected)."""
    sorted_rows = np.sort(state.buffer, axis=1)
    if state.all_full:  # the steady state: one set of weights for every channel
        stats = sorted_rows @ state.weights[state.window]
    else:
        stats = np.einsum("nw,nwk->nk", sorted_rows, state.weights[state.count])
    median, mid, k_iqr, half_iqr = stats.T
    # x < Q1 - k·max(IQR, floor)  or  x > Q3 + k·max(IQR, floor), written around the fences' midpoint
    threshold = np.maximum(k_iqr, state.k * state.iqr_floor) + half_iqr
    rejected = valid & (np.abs(x - mid) > threshold)
    if not state.all_full:  # full windows hold enough samples for fences
        rejected &= state.count >= MIN_SAMPLES_FOR_FENCES
    replacement = median if state.replacement == "median" else state.last
    y = np.where(rejected, replacement, x)
    y[~valid] = np.nan
    if state.replacement == "hold":
        state.last = np.where(valid, y, state.last)
    state.head = push(state.buffer, state.head, x, valid)
    if not state.all_full:
        state.count[valid] = np.minimum(state.count[valid] + 1, state.window)
        state.all_full = bool((state.count == state.window).all())
    return y, rejected
