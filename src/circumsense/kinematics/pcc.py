"""Piecewise-constant-curvature segment poses (paper eqs. 1 and 5; docs/design.md, "A segment's pose").

Conventions
-----------
A segment of arc length ``L`` (mm) bends by ``θ ∈ [0, π]`` (rad) toward the
direction ``φ ∈ (−π, π]`` (rad), measured counter-clockwise from the base
frame's +x axis. The pose of its tip in its base frame is ``T_base_tip``::

    p = (L/θ) [(1 − cos θ) cos φ, (1 − cos θ) sin φ, sin θ]
    R = Rz(φ) Ry(θ) Rz(−φ)         (a rotation by θ about (−sin φ, cos φ, 0))

Below ``θ = 1e-4`` the factors ``(1 − cos θ)/θ`` and ``sin θ / θ`` are taken
from their series, so ``θ = 0`` is an ordinary input. ``1 − cos θ`` is always
evaluated as ``2 sin²(θ/2)``, which does not cancel.

The arithmetic lives once, in :func:`_series_factors` and :func:`_pose_entries`,
which use only ``+ - * /`` and therefore work on Python floats (the scalar hot
path) and on numpy arrays (the vectorised path) alike.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from circumsense.kinematics.errors import KinematicsError

FloatArray = NDArray[np.float64]

#: Below this bend angle (rad) the series forms are used (module docstring).
SMALL_THETA_RAD = 1e-4

_BOTTOM_ROW = (0.0, 0.0, 0.0, 1.0)
_BOTTOM_ROW_ARRAY = np.array(_BOTTOM_ROW)


def _series_factors(theta: Any) -> tuple[Any, Any]:
    """``(1 − cos θ)/θ`` and ``sin θ/θ`` by their series; error < θ⁵/700 for θ < 1e-4."""
    t2 = theta * theta
    return theta * (0.5 - t2 / 24.0), 1.0 - t2 / 6.0 + t2 * t2 / 120.0


def _pose_entries(v: Any, c: Any, s: Any, cp: Any, sp: Any, f1: Any, f2: Any, length: Any) -> tuple[Any, ...]:
    """The 12 non-constant entries of ``T_base_tip``, row-major ``R | p``.

    ``v = 1 − cos θ``, ``c = cos θ``, ``s = sin θ``, ``cp, sp = cos φ, sin φ``,
    ``f1 = (1 − cos θ)/θ``, ``f2 = sin θ/θ`` (Rodrigues' formula for the axis
    ``(−sin φ, cos φ, 0)``).
    """
    vcs = -v * cp * sp
    lf1 = length * f1
    return (1.0 - v * cp * cp, vcs, s * cp, lf1 * cp,
            vcs, 1.0 - v * sp * sp, s * sp, lf1 * sp,
            -s * cp, -s * sp, c, length * f2)


def segment_pose_entries(theta_rad: float, phi_rad: float, length_mm: float) -> tuple[float, ...]:
    """Scalar ``T_base_tip`` as 12 Python floats (row-major ``R | p``), no numpy.

    This is the per-frame hot path's building block; :func:`segment_transform`
    wraps it in a 4 × 4 array.
    """
    half = 0.5 * theta_rad
    sh = math.sin(half)
    v = 2.0 * sh * sh
    s = math.sin(theta_rad)
    if abs(theta_rad) < SMALL_THETA_RAD:
        f1, f2 = _series_factors(theta_rad)
    else:
        f1, f2 = v / theta_rad, s / theta_rad
    return _pose_entries(v, 1.0 - v, s, math.cos(phi_rad), math.sin(phi_rad), f1, f2, length_mm)


def matrix_from_entries(e: tuple[float, ...]) -> FloatArray:
    """4 × 4 homogeneous matrix from the 12 entries of :func:`segment_pose_entries`."""
    return np.array(e + _BOTTOM_ROW).reshape(4, 4)


def segment_transform(theta_rad: float, phi_rad: float, length_mm: float) -> FloatArray:
    """Pose of a PCC segment's tip in its base frame.

    Parameters
    ----------
    theta_rad : float
        Bend angle θ, rad (0 … π).
    phi_rad : float
        Bending direction φ, rad, counter-clockwise from the base +x axis.
    length_mm : float
        Arc length L of the backbone, mm.

    Returns
    -------
    T_base_tip : ndarray, shape (4, 4)
        Homogeneous transform, translation in mm.

    See Also
    --------
    segment_transforms : the same for arrays of segments.

    Notes
    -----
    docs/design.md, "A segment's pose"; paper eq. 1.

    Examples
    --------
    >>> import math
    >>> T = segment_transform(math.pi / 2, 0.0, 100.0)
    >>> [round(float(x), 6) for x in T[:3, 3]]
    [63.661977, 0.0, 63.661977]
    """
    return matrix_from_entries(segment_pose_entries(float(theta_rad), float(phi_rad), float(length_mm)))


def segment_transforms(theta_rad: ArrayLike, phi_rad: ArrayLike, length_mm: ArrayLike) -> FloatArray:
    """Vectorised :func:`segment_transform`.

    Parameters
    ----------
    theta_rad, phi_rad, length_mm : array_like, shape (n,)
        Bend angles (rad), directions (rad) and arc lengths (mm); broadcast
        against each other.

    Returns
    -------
    T_base_tip : ndarray, shape (n, 4, 4)
    """
    theta, phi, length = np.broadcast_arrays(np.asarray(theta_rad, dtype=float).reshape(-1),
                                             np.asarray(phi_rad, dtype=float).reshape(-1),
                                             np.asarray(length_mm, dtype=float).reshape(-1))
    return transforms_of_arrays(theta, phi, length)


def transforms_of_arrays(theta: FloatArray, phi: FloatArray, length: FloatArray) -> FloatArray:
    """:func:`segment_transforms` of three float64 arrays of one shape (n,), unchecked (the per-frame path)."""
    n = theta.shape[0]
    sh = np.sin(0.5 * theta)
    v = 2.0 * sh * sh
    s = np.sin(theta)
    small = np.abs(theta) < SMALL_THETA_RAD
    if np.count_nonzero(small):
        safe = np.where(small, 1.0, theta)
        f1s, f2s = _series_factors(theta)
        f1 = np.where(small, f1s, v / safe)
        f2 = np.where(small, f2s, s / safe)
    else:
        f1, f2 = v / theta, s / theta
    out = np.empty((n, 4, 4))
    # rows of entries (12, n), written transposed into the poses' [R | p] block in one assignment
    out[:, :3, :] = np.array(_pose_entries(v, 1.0 - v, s, np.cos(phi), np.sin(phi), f1, f2, length)).T.reshape(n, 3, 4)
    out[:, 3, :] = _BOTTOM_ROW_ARRAY
    return out


def compose(A: FloatArray, B: FloatArray) -> FloatArray:
    """``A @ B`` for (stacks of) 4 x 4 poses, shape (..., 4, 4), each entry ``Σ_k A[i, k] B[k, j]`` summed in
    order k = 0 … 3, one rounding per operation (``matmul`` leaves the order and fused multiply-adds to the
    BLAS; the compiled poses, :mod:`circumsense.kinematics.pose_kernel`, repeat this order exactly)."""
    out: FloatArray = (A[..., :, 0, None] * B[..., None, 0, :] + A[..., :, 1, None] * B[..., None, 1, :]
                       + A[..., :, 2, None] * B[..., None, 2, :] + A[..., :, 3, None] * B[..., None, 3, :])
    return out


def disk_transforms(theta_rad: float, phi_rad: float, length_mm: float, n_disks: int) -> FloatArray:
    """Poses of the η disks of one segment in its base frame (paper eq. 5).

    Parameters
    ----------
    theta_rad, phi_rad, length_mm : float
        The segment's arc parameters (rad, rad, mm).
    n_disks : int
        η, the number of equally spaced disks; disk η is the tip.

    Returns
    -------
    T_base_disk : ndarray, shape (n_disks, 4, 4)
        Row ``g − 1`` is disk ``g``: the segment pose of ``(gθ/η, φ, gL/η)``.
    """
    if isinstance(n_disks, bool) or not isinstance(n_disks, int | np.integer) or n_disks < 1:
        raise KinematicsError(f"n_disks = {n_disks!r}: expected an integer >= 1")
    frac = np.arange(1, n_disks + 1) / n_disks
    return segment_transforms(frac * theta_rad, phi_rad, frac * length_mm)
