"""The disk poses and the sensor rays of a frame, compiled by numba when it is installed (the ``fast`` extra).

:meth:`Robot.T_world_disk <circumsense.kinematics.Robot.T_world_disk>` and
:meth:`SensorLayout.rays_world <circumsense.sensing.SensorLayout.rays_world>` are written in numpy:
some 40 array operations a frame on arrays of one or a few disks, each ~0.5-1 µs whatever it computes,
so at 4 units the poses and rays were ~60 µs of a ~230 µs frame. These are the same formulas as
loops (:func:`pose_step`: each disk's arc through :func:`circumsense.kinematics.pcc._pose_entries`'s
expressions, written out term for term, then the segments' tips chained base to tip as
:func:`~circumsense.kinematics.pcc.compose` does; :func:`ray_step`: each unit's position and direction
through its disk's pose), which numba compiles.

**Bit for bit where numpy's sine is the C library's.** The products are summed in one order in both
(:func:`circumsense.kinematics.pcc.compose` and ``SensorLayout.rays_world`` write numpy's sums out left to
right, as these loops do, rather than leave them to ``matmul``'s BLAS), and the rest is the same
arithmetic term for term. What remains is ``sin``/``cos``: these loops take them from the C library,
numpy from its own loops, which are the C library's on this machine (x86-64 without AVX-512) but may
differ in the last bit elsewhere (numpy's AVX-512 builds use SVML). So
``tests/kinematics/test_pose_kernel.py`` asks every pose entry, position and direction to be the same
bits where numpy's ``sin``/``cos`` agree with the C library's on a sample of angles (here), and to agree
to 1e-12 of its scale otherwise (1 for rotations and directions, the robot's reach for positions);
``tests/pipeline/test_stage_kernels.py`` asks the zones, statuses, reasons, gaps and filtered readings of
whole pipelines to be the same bits either way (they do not depend on the poses).

Without numba (or with ``CIRCUMSENSE_NO_COMPILE=1``) :data:`KERNEL` is None and the numpy code runs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from circumsense.compiled import build_kernel, compile_disabled

_SMALL_THETA_RAD = 1e-4  # circumsense.kinematics.pcc.SMALL_THETA_RAD (frozen into the compiled code)


def pose_step(a: Any, rows: Any, scale: Any, n: int, kmax: int, seg: Any, local: Any, bases: Any, out: Any) -> None:
    """World poses of ``n`` disks (``Robot._poses``'s numpy code, disk by disk), written to ``out`` (n, 4, 4).

    ``a`` (n_segments, 3) are the segments' arcs; entry ``i`` of ``rows``/``scale`` picks and scales the
    arc of pose ``i`` (the ``n`` disks in their segments, then the tips of segments ``0 … kmax - 1``);
    ``seg`` (n,) is each disk's segment. ``local`` (n + kmax, 4, 4) and ``bases`` (kmax + 1, 4, 4) are
    scratch.
    """
    for i in range(rows.shape[0]):
        r = rows[i]
        theta = a[r, 0] * scale[i, 0]
        phi = a[r, 1] * scale[i, 1]
        length = a[r, 2] * scale[i, 2]
        sh = math.sin(0.5 * theta)
        v = 2.0 * sh * sh
        s = math.sin(theta)
        if abs(theta) < _SMALL_THETA_RAD:
            t2 = theta * theta
            f1 = theta * (0.5 - t2 / 24.0)
            f2 = 1.0 - t2 / 6.0 + t2 * t2 / 120.0
        else:
            f1 = v / theta
            f2 = s / theta
        cp = math.cos(phi)
        sp = math.sin(phi)
        vcs = -v * cp * sp
        lf1 = length * f1
        T = local[i]
        T[0, 0] = 1.0 - v * cp * cp
        T[0, 1] = vcs
        T[0, 2] = s * cp
        T[0, 3] = lf1 * cp
        T[1, 0] = vcs
        T[1, 1] = 1.0 - v * sp * sp
        T[1, 2] = s * sp
        T[1, 3] = lf1 * sp
        T[2, 0] = -s * cp
        T[2, 1] = -s * sp
        T[2, 2] = 1.0 - v
        T[2, 3] = length * f2
        T[3, 0] = 0.0
        T[3, 1] = 0.0
        T[3, 2] = 0.0
        T[3, 3] = 1.0
    if kmax == 0:
        out[:, :, :] = local[:n]
        return
    # the tips of the segments below, chained base to tip; then each disk's pose on its segment's base
    # (each entry of a product summed left to right)
    bases[0] = 0.0
    for j in range(4):
        bases[0, j, j] = 1.0
    for k in range(kmax):
        A, B, C = bases[k], local[n + k], bases[k + 1]
        for i in range(4):
            for j in range(4):
                C[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j] + A[i, 3] * B[3, j]
    for d in range(n):
        A, B, C = bases[seg[d]], local[d], out[d]
        for i in range(4):
            for j in range(4):
                C[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j] + A[i, 3] * B[3, j]


def ray_step(T: Any, ring_of_unit: Any, p_disk: Any, o_disk: Any, p: Any, o: Any) -> None:
    """Each unit's position ``R p_disk + t`` and direction ``R o_disk`` through its ring's disk pose ``T``
    (``SensorLayout.rays_world``'s numpy code, unit by unit), written to ``p`` and ``o`` (n_units, 3)."""
    for u in range(ring_of_unit.shape[0]):
        r = ring_of_unit[u]
        for i in range(3):
            p[u, i] = T[r, i, 0] * p_disk[u, 0] + T[r, i, 1] * p_disk[u, 1] + T[r, i, 2] * p_disk[u, 2] + T[r, i, 3]
            o[u, i] = T[r, i, 0] * o_disk[u, 0] + T[r, i, 1] * o_disk[u, 1] + T[r, i, 2] * o_disk[u, 2]


#: :func:`pose_step` and :func:`ray_step` compiled, once :func:`compile_kernels` has run (a ``Robot`` and a
#: ``SensorLayout`` run it when built); None before and without numba (or with ``CIRCUMSENSE_NO_COMPILE``
#: set): the numpy code runs.
POSE_KERNEL: Callable[..., None] | None = None
RAY_KERNEL: Callable[..., None] | None = None
_resolved = False


def build() -> tuple[Callable[..., None] | None, Callable[..., None] | None]:
    """:func:`pose_step` and :func:`ray_step` compiled for the argument types the callers pass (the machine
    code cached on disk), whatever ``CIRCUMSENSE_NO_COMPILE`` says; None without numba, or should it fail,
    with a warning saying why."""
    f3 = np.zeros((1, 3))
    pose = build_kernel(pose_step, "disk poses", f3, np.zeros(2, dtype=np.intp), np.ones((2, 3)), 1, 1,
                        np.zeros(1, dtype=np.intp), np.empty((2, 4, 4)), np.empty((2, 4, 4)), np.empty((1, 4, 4)))
    rays = build_kernel(ray_step, "sensor rays", np.eye(4)[None], np.zeros(1, dtype=np.intp), f3, f3,
                        np.empty((1, 3)), np.empty((1, 3)))
    return pose, rays


def compile_kernels() -> None:
    """Set :data:`POSE_KERNEL` and :data:`RAY_KERNEL` (once a process), unless ``CIRCUMSENSE_NO_COMPILE``
    is set. A process that builds no robot never imports numba."""
    global POSE_KERNEL, RAY_KERNEL, _resolved
    if not _resolved:
        _resolved = True
        if not compile_disabled():
            POSE_KERNEL, RAY_KERNEL = build()
