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
updates them in place and returns the state. The median and quartiles are ``np.percentile``'s
linear rule, evaluated as ``np.percentile`` does (its neighbours and fraction, :func:`quantile_positions`,
and its interpolation formula, :func:`lerp`): they are ``np.percentile``'s values bit for bit, and each
is a fixed sequence of float operations, which the compiled step
(:mod:`circumsense.filtering.filter_kernel`) repeats exactly.
"""

from __future__ import annotations

import math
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
    q_lo, q_hi : ndarray of intp, shape (window + 1, 3)
    q_t : ndarray, shape (window + 1, 3)
        :func:`quantile_positions` (constant).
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
    q_lo: IntArray
    q_hi: IntArray
    q_t: FloatArray

    @property
    def n_channels(self) -> int:
        return int(self.buffer.shape[0])

    def copy(self) -> TukeyState:
        """An independent copy (the step mutates arrays in place)."""
        return TukeyState(self.window, self.k, self.iqr_floor, self.replacement, self.buffer.copy(),
                          self.head, self.count.copy(), self.all_full, self.last.copy(), self.q_lo, self.q_hi,
                          self.q_t)

    def nbytes(self) -> int:
        """Bytes held by the state's arrays (bounded: O(window × n_channels))."""
        return int(self.buffer.nbytes + self.count.nbytes + self.last.nbytes + self.q_lo.nbytes + self.q_hi.nbytes
                   + self.q_t.nbytes)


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
    q_lo, q_hi, q_t = quantile_positions(int(window))
    return TukeyState(
        window=int(window), k=float(k), iqr_floor=float(iqr_floor), replacement=replacement,
        buffer=np.full((n_channels, window), _UNFILLED),
        head=0,
        count=np.zeros(n_channels, dtype=np.intp),
        all_full=False,
        last=np.full(n_channels, np.nan),
        q_lo=q_lo, q_hi=q_hi, q_t=q_t,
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


def quantile_positions(window: int) -> tuple[IntArray, IntArray, FloatArray]:
    """Where the median, Q1 and Q3 lie in a sorted window, for every fill count.

    Row ``c`` is a row sorted ascending whose first ``c`` entries are its samples: percentile ``q``
    (0.5, 0.25, 0.75, in that order) sits at position ``q (c - 1)``, between the neighbours ``lo`` and
    ``hi`` at the fraction ``t`` (``np.percentile``'s linear rule, its arithmetic). Row 0 (no sample)
    points at the first slot.

    Returns
    -------
    lo, hi : ndarray of intp, shape (window + 1, 3)
    t : ndarray, shape (window + 1, 3)
    """
    lo = np.zeros((window + 1, 3), dtype=np.intp)
    hi = np.zeros((window + 1, 3), dtype=np.intp)
    t = np.zeros((window + 1, 3))
    for c in range(1, window + 1):
        for j, q in enumerate((0.5, 0.25, 0.75)):
            pos = (c - 1) * q
            below = math.floor(pos)
            lo[c, j], hi[c, j], t[c, j] = below, min(below + 1, c - 1), pos - below
    return lo, hi, t


def lerp(a: FloatArray, b: FloatArray, t: FloatArray) -> FloatArray:
    """``np.percentile``'s interpolation between neighbours ``a`` and ``b`` at fraction ``t``: from ``a`` below
    one half, from ``b`` from one half on (so that ``t = 1`` gives ``b`` exactly)."""
    d = b - a
    return np.asarray(np.where(t >= 0.5, b - d * (1 - t), a + d * t), dtype=np.float64)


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
    if state.all_full:  # the steady state: the same positions in every row
        w = state.window
        a, b, t = sorted_rows[:, state.q_lo[w]], sorted_rows[:, state.q_hi[w]], state.q_t[w]
    else:
        lo, hi, t = state.q_lo[state.count], state.q_hi[state.count], state.q_t[state.count]
        a, b = np.take_along_axis(sorted_rows, lo, axis=1), np.take_along_axis(sorted_rows, hi, axis=1)
    median, q1, q3 = lerp(a, b, t).T
    # x < Q1 - k·max(IQR, floor)  or  x > Q3 + k·max(IQR, floor), written around the fences' midpoint
    iqr = q3 - q1
    mid = q1 + 0.5 * iqr
    threshold = np.maximum(state.k * iqr, state.k * state.iqr_floor) + 0.5 * iqr
    rejected = valid & (np.abs(x - mid) > threshold)
    if not state.all_full:  # full windows hold enough samples for fences
        rejected &= state.count >= MIN_SAMPLES_FOR_FENCES
    replacement = median if state.replacement == "median" else state.last
    y = np.where(rejected, replacement, x)
    y[~valid] = np.nan
    if state.replacement == "hold":
        state.last = np.where(valid, y, state.last)
    # -0.0 enters the window as 0.0: a sort may order -0.0 and 0.0 either way (they are equal), and the
    # quartiles would carry the sign of whichever came first; the compiled step sorts otherwise.
    state.head = push(state.buffer, state.head, x + 0.0, valid)
    if not state.all_full:
        state.count[valid] = np.minimum(state.count[valid] + 1, state.window)
        state.all_full = bool((state.count == state.window).all())
    return y, rejected
