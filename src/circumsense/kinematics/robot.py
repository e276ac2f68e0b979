"""A multi-segment PCC robot: cable lengths → disk poses in the world frame (docs/design.md, "Kinematics").

Conventions
-----------
``world`` is the base frame of segment 0 (z along the straight backbone, x
toward segment 0's cable 1 when its first cable azimuth is 0). Segment ``k``'s
base frame is segment ``k − 1``'s tip frame. Cable lengths of all segments are
concatenated segment by segment into one array of shape ``(n_cables_total,)``
(the layout of :attr:`circumsense.messages.RawFrame.cable_lengths_mm`). A disk
is named by ``(segment, g)`` with ``g ∈ 1 … n_disks`` (``g = 0`` is the
segment's base, ``g = n_disks`` its tip).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from circumsense.config import Config, SegmentConfig
from circumsense.errors import ConfigError
from circumsense.kinematics import pose_kernel
from circumsense.kinematics.cables import (
    arc_from_lengths_fast,
    cable_azimuths_rad,
    cable_lengths_from_arc,
)
from circumsense.kinematics.errors import KinematicsError
from circumsense.kinematics.pcc import compose, transforms_of_arrays

FloatArray = NDArray[np.float64]
IntpArray = NDArray[np.intp]


@dataclass(frozen=True)
class _Segment:
    """A segment's layout, precomputed once for the hot path."""

    cfg: SegmentConfig
    start: int
    stop: int
    cos_alpha: tuple[float, ...]
    sin_alpha: tuple[float, ...]
    paper_form: bool
    chord_disks: int | None


@dataclass(frozen=True)
class _DiskSet:
    """Disks to pose, resolved once: disk ``i`` lies at fraction ``frac[i]`` of segment ``seg[i]``.

    ``arc_rows`` and ``arc_scale`` pick the arcs the poses need from the segments' (n_segments, 3)
    arcs in one gather and one product: each disk's own ``(frac θ, φ, frac L)``, then the full arcs of
    segments ``0 … kmax - 1`` (the bases the disks' segments sit on).
    """

    seg: IntpArray
    frac: FloatArray
    kmax: int
    arc_rows: IntpArray
    arc_scale: FloatArray

    @property
    def n(self) -> int:
        return int(self.seg.shape[0])

    @classmethod
    def of(cls, seg: IntpArray, frac: FloatArray, kmax: int) -> _DiskSet:
        rows = np.concatenate([seg, np.arange(kmax, dtype=np.intp)])
        f = np.concatenate([frac, np.ones(kmax)])
        return cls(seg, frac, kmax, rows, np.stack([f, np.ones_like(f), f], axis=1))


def _check_segment(i: int, s: SegmentConfig) -> None:
    where = f"segments[{i}]"
    if not (math.isfinite(s.length_mm) and s.length_mm > 0):
        raise ConfigError(f"{where}.length_mm = {s.length_mm!r}: expected a finite number > 0 mm")
    if not (math.isfinite(s.cable_radius_mm) and s.cable_radius_mm > 0):
        raise ConfigError(f"{where}.cable_radius_mm = {s.cable_radius_mm!r}: expected a finite number > 0 mm")
    if isinstance(s.n_cables, bool) or not isinstance(s.n_cables, int) or s.n_cables < 3:
        raise ConfigError(f"{where}.n_cables = {s.n_cables!r}: expected an integer >= 3")
    if isinstance(s.n_disks, bool) or not isinstance(s.n_disks, int) or s.n_disks < 1:
        raise ConfigError(f"{where}.n_disks = {s.n_disks!r}: expected an integer >= 1")
    if not math.isfinite(s.first_cable_azimuth_rad):
        raise ConfigError(f"{where}.first_cable_azimuth_rad = {s.first_cable_azimuth_rad!r}: "
                          "expected a finite number")
    if s.cable_numbering not in ("clockwise", "counterclockwise"):
        raise ConfigError(f"{where}.cable_numbering = {s.cable_numbering!r}: expected \"clockwise\" or "
                          "\"counterclockwise\"")
    if s.cable_model not in ("arc", "chord"):
        raise ConfigError(f"{where}.cable_model = {s.cable_model!r}: expected \"arc\" or \"chord\"")


class Robot:
    """Forward kinematics of a chain of PCC segments driven by cables.

    Parameters
    ----------
    segments : sequence of SegmentConfig
        Base to tip.

    Raises
    ------
    ConfigError
        A segment has no segments, or a value out of range.

    Examples
    --------
    >>> robot = Robot((SegmentConfig(length_mm=60.0, n_disks=10),))
    >>> robot.T_world_disk(robot.straight_cable_lengths(), [(0, 5)])[0, :3, 3].tolist()
    [0.0, 0.0, 30.0]
    """

    def __init__(self, segments: Sequence[SegmentConfig]) -> None:
        if len(segments) == 0:
            raise ConfigError("segments = []: expected at least one segment")
        built = []
        start = 0
        for i, s in enumerate(segments):
            _check_segment(i, s)
            clockwise = s.cable_numbering == "clockwise"
            alpha = cable_azimuths_rad(s.n_cables, s.first_cable_azimuth_rad, clockwise)
            built.append(_Segment(
                cfg=s, start=start, stop=start + s.n_cables,
                cos_alpha=tuple(np.cos(alpha).tolist()), sin_alpha=tuple(np.sin(alpha).tolist()),
                paper_form=s.n_cables == 3 and clockwise and s.first_cable_azimuth_rad == 0.0,
                chord_disks=s.n_disks if s.cable_model == "chord" else None,
            ))
            start += s.n_cables
        self.segments: tuple[SegmentConfig, ...] = tuple(segments)
        self._segs = tuple(built)
        self.n_cables_total = start
        self._disk_cache: dict[Any, _DiskSet] = {}
        pose_kernel.compile_kernels()  # now (or the cached machine code loaded), not at the first frame

    @classmethod
    def from_config(cls, config: Config) -> Robot:
        """The robot of a loaded configuration."""
        return cls(config.segments)

    @property
    def n_segments(self) -> int:
        return len(self._segs)

    @property
    def n_disks_total(self) -> int:
        return sum(s.n_disks for s in self.segments)

    # -- cable lengths ↔ arcs -------------------------------------------------------------------------

    def _lengths(self, cable_lengths_mm: ArrayLike) -> list[float]:
        q = np.asarray(cable_lengths_mm, dtype=float)
        if q.shape != (self.n_cables_total,):
            raise KinematicsError(f"cable_lengths_mm has shape {q.shape}: expected ({self.n_cables_total},), "
                                  "the cables of every segment, segment by segment")
        qs = q.tolist()
        if not math.isfinite(math.fsum(qs)):
            bad = int(np.flatnonzero(~np.isfinite(q))[0])
            raise KinematicsError(f"cable_lengths_mm[{bad}] = {q[bad]!r}: expected a finite length in mm")
        return qs

    def _arcs(self, qs: list[float], n_segments: int) -> list[tuple[float, float, float]]:
        return [
            arc_from_lengths_fast(qs[s.start:s.stop], s.cfg.cable_radius_mm, s.cos_alpha, s.sin_alpha,
                                  s.paper_form, s.chord_disks)
            for s in self._segs[:n_segments]
        ]

    def arcs(self, cable_lengths_mm: ArrayLike) -> FloatArray:
        """Arc parameters of every segment.

        Parameters
        ----------
        cable_lengths_mm : array_like, shape (n_cables_total,)

        Returns
        -------
        arcs : ndarray, shape (n_segments, 3)
            Rows ``[theta_rad, phi_rad, length_mm]``, each segment with its own
            layout and cable model.
        """
        return np.array(self._arcs(self._lengths(cable_lengths_mm), self.n_segments))

    def cable_lengths_from_arcs(self, arcs: ArrayLike) -> FloatArray:
        """Forward map for commanding: arcs ``(n_segments, 3)`` → cable lengths ``(n_cables_total,)``, mm."""
        a = np.asarray(arcs, dtype=float)
        if a.shape != (self.n_segments, 3):
            raise KinematicsError(f"arcs has shape {a.shape}: expected ({self.n_segments}, 3) rows of "
                                  "[theta_rad, phi_rad, length_mm]")
        return np.concatenate([
            cable_lengths_from_arc(
                float(t), float(p), float(L), s.cable_radius_mm, s.n_cables,
                first_cable_azimuth_rad=s.first_cable_azimuth_rad,
                clockwise=s.cable_numbering == "clockwise", n_disks=s.n_disks, model=s.cable_model,
            )
            for s, (t, p, L) in zip(self.segments, a, strict=True)
        ])

    def straight_cable_lengths(self) -> FloatArray:
        """Cable lengths of the straight robot at its nominal segment lengths, shape (n_cables_total,), mm."""
        return np.concatenate([np.full(s.n_cables, s.length_mm) for s in self.segments])

    # -- poses ------------------------------------------------------------------------------------------

    def _resolve(self, disks: Sequence[tuple[int, int]]) -> _DiskSet:
        """Validate ``(segment, g)`` pairs once; later calls with equal pairs hit a small cache."""
        try:
            key: Any = tuple(disks)
            hit = self._disk_cache.get(key)
        except TypeError:  # unhashable pairs (lists): validated and converted below
            key, hit = None, None
        if hit is not None:
            return hit
        pairs = []
        for pair in disks:
            try:
                k, g = pair
            except (TypeError, ValueError):
                raise KinematicsError(f"disks entry {pair!r}: expected a (segment, g) pair") from None
            if not (isinstance(k, int | np.integer) and isinstance(g, int | np.integer)) \
                    or isinstance(k, bool) or isinstance(g, bool):
                raise KinematicsError(f"disks entry {pair!r}: expected a pair of integers (segment, g)")
            if not 0 <= k < self.n_segments:
                raise KinematicsError(f"disk (segment={k}, g={g}): segment must be in "
                                      f"0..{self.n_segments - 1}")
            if not 0 <= g <= self.segments[k].n_disks:
                raise KinematicsError(f"disk (segment={k}, g={g}): g must be in "
                                      f"0..{self.segments[k].n_disks} for segment {k}")
            pairs.append((int(k), int(g)))
        if not pairs:
            raise KinematicsError("disks = []: expected at least one (segment, disk) pair")
        seg = np.array([k for k, _ in pairs], dtype=np.intp)
        frac = np.array([g / self.segments[k].n_disks for k, g in pairs])
        resolved = _DiskSet.of(seg, frac, int(seg.max()))
        if key is not None and len(self._disk_cache) < 64:
            self._disk_cache[key] = resolved
        return resolved

    def _poses(self, qs: list[float], disks: _DiskSet) -> FloatArray:
        """World poses of the disks of ``disks``; shape (n, 4, 4)."""
        a = np.array(self._arcs(qs, disks.kmax + 1))
        n, kmax, seg = disks.n, disks.kmax, disks.seg
        kernel = pose_kernel.POSE_KERNEL
        if kernel is not None:  # the same poses compiled, disk by disk (circumsense.kinematics.pose_kernel)
            out = np.empty((n, 4, 4))
            kernel(a, disks.arc_rows, disks.arc_scale, n, kmax, seg, np.empty((n + kmax, 4, 4)),
                   np.empty((kmax + 1, 4, 4)), out)
            return out
        # Each disk's arc, (frac θ, φ, frac L) of its segment's, and the tips of the segments below the
        # last one (θ, φ, L: a factor 1) in one call: one pass of the pose arithmetic for both.
        arcs = a[disks.arc_rows] * disks.arc_scale
        T = transforms_of_arrays(arcs[:, 0], arcs[:, 1], arcs[:, 2])
        if kmax == 0:
            return T
        local, tips = T[:n], T[n:]
        bases = np.empty((kmax + 1, 4, 4))
        bases[0] = np.eye(4)
        for k in range(kmax):
            bases[k + 1] = compose(bases[k], tips[k])
        return compose(bases[seg], local)

    def T_world_disk(self, cable_lengths_mm: ArrayLike, disks: Sequence[tuple[int, int]]) -> FloatArray:
        """World poses of the given disks (the per-frame hot path).

        Parameters
        ----------
        cable_lengths_mm : array_like, shape (n_cables_total,)
            Current actuation, mm.
        disks : sequence of (int, int)
            ``(segment, g)`` pairs, ``g ∈ 0 … n_disks`` of that segment.

        Returns
        -------
        T_world_disk : ndarray, shape (len(disks), 4, 4)

        Raises
        ------
        KinematicsError
            Wrong shape or non-finite lengths, or a disk that does not exist.
        """
        return self._poses(self._lengths(cable_lengths_mm), self._resolve(disks))

    def all_disk_poses(self, cable_lengths_mm: ArrayLike) -> FloatArray:
        """World poses of disks 1 … η of every segment, segment by segment, shape (n_disks_total, 4, 4)."""
        disks = [(k, g) for k, s in enumerate(self.segments) for g in range(1, s.n_disks + 1)]
        return self.T_world_disk(cable_lengths_mm, disks)

    def backbone_points(self, cable_lengths_mm: ArrayLike, n_per_segment: int = 20) -> FloatArray:
        """Points along the backbone, base to tip, in the world frame.

        Returns
        -------
        p_world_backbone_mm : ndarray, shape (1 + n_segments * n_per_segment, 3)
            The world origin, then ``n_per_segment`` points per segment at arc
            fractions ``j / n_per_segment``, ``j = 1 … n_per_segment``.
        """
        if isinstance(n_per_segment, bool) or not isinstance(n_per_segment, int) or n_per_segment < 1:
            raise KinematicsError(f"n_per_segment = {n_per_segment!r}: expected an integer >= 1")
        qs = self._lengths(cable_lengths_mm)
        frac1 = np.arange(1, n_per_segment + 1) / n_per_segment
        seg = np.repeat(np.arange(self.n_segments, dtype=np.intp), n_per_segment)
        frac = np.tile(frac1, self.n_segments)
        poses = self._poses(qs, _DiskSet.of(seg, frac, self.n_segments - 1))
        return np.vstack([np.zeros((1, 3)), poses[:, :3, 3]])

    def jacobian_disk_position(self, cable_lengths_mm: ArrayLike, segment: int, disk: int,
                               eps: float = 1e-6) -> FloatArray:
        """∂p_world_disk / ∂q by central differences over the cable lengths.

        Parameters
        ----------
        cable_lengths_mm : array_like, shape (n_cables_total,)
        segment, disk : int
            The disk ``(segment, g)``.
        eps : float
            Step in every cable length, mm.

        Returns
        -------
        J : ndarray, shape (3, n_cables_total)
            Column ``j`` is the disk origin's velocity (mm per mm) for cable
            ``j`` alone lengthening. Cables of segments beyond ``segment`` give
            zero columns.
        """
        if not (math.isfinite(eps) and eps > 0):
            raise KinematicsError(f"eps = {eps!r}: expected a finite step > 0 mm")
        q = np.asarray(self._lengths(cable_lengths_mm))
        disks = self._resolve([(segment, disk)])
        J = np.empty((3, self.n_cables_total))
        for j in range(self.n_cables_total):
            dq = np.zeros_like(q)
            dq[j] = eps
            p_plus = self._poses((q + dq).tolist(), disks)[0, :3, 3]
            p_minus = self._poses((q - dq).tolist(), disks)[0, :3, 3]
            J[:, j] = (p_plus - p_minus) / (2.0 * eps)
        return J
