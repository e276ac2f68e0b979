"""The sensing ring: sensor poses in the disk frame and rays in the world frame (docs/design.md, "Ring geometry").

Conventions
-----------
Unit ``i`` (0-based) of a ring sits at azimuth ``α_i = α_0 + i Δα`` in its
disk's frame, ``Δα = 2 L_s / D_o`` rad (the paper's ``ϑ_s = L_s/(π D_o)`` is
``Δα / 2π``, a fraction of a turn), at position
``(D_o/2)[cos α_i, sin α_i, 0] + [0, 0, axial_offset]`` mm, looking radially
outward along ``o = [cos α_i, sin α_i, 0]``.

The sensor frame ``sensor_i``: origin at the unit, **z** along the outward
sensing direction ``o``, **x** along the disk's axial direction (disk +z), and
**y = z × x** ``= [sin α_i, −cos α_i, 0]`` (right-handed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from circumsense.config import Config, RingConfig
from circumsense.errors import ConfigError
from circumsense.kinematics import pose_kernel
from circumsense.kinematics.errors import KinematicsError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RingGeometry:
    """Where the units of one ring sit on their disk.

    Attributes
    ----------
    n_units : int
        Sensing units on the ring (paper: 4).
    sleeve_diameter_mm : float
        Outer sleeve diameter D_o, mm.
    unit_spacing_mm : float
        Centre-to-centre arc spacing L_s on the sleeve, mm.
    first_azimuth_rad : float
        α_0, azimuth of unit 0 in the disk frame, rad.
    axial_offset_mm : float
        Offset of the units along the disk's z axis, mm.

    Examples
    --------
    >>> ring = RingGeometry(4, 11.0, 5.76, -math.pi / 2)
    >>> [round(math.degrees(a), 1) for a in ring.unit_azimuths_rad()]
    [-90.0, -30.0, 30.0, 90.0]
    """

    n_units: int
    sleeve_diameter_mm: float
    unit_spacing_mm: float
    first_azimuth_rad: float = 0.0
    axial_offset_mm: float = 0.0

    def __post_init__(self) -> None:
        if isinstance(self.n_units, bool) or not isinstance(self.n_units, int) or self.n_units < 1:
            raise ConfigError(f"ring.n_units = {self.n_units!r}: expected an integer >= 1")
        for name in ("sleeve_diameter_mm", "unit_spacing_mm"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"ring.{name} = {value!r}: expected a finite number > 0 mm")
        for name in ("first_azimuth_rad", "axial_offset_mm"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ConfigError(f"ring.{name} = {value!r}: expected a finite number")

    @classmethod
    def from_config(cls, ring: RingConfig) -> RingGeometry:
        """The geometry part of a ring's configuration."""
        return cls(n_units=ring.n_units, sleeve_diameter_mm=ring.sleeve_diameter_mm,
                   unit_spacing_mm=ring.unit_spacing_mm, first_azimuth_rad=ring.first_azimuth_rad,
                   axial_offset_mm=ring.axial_offset_mm)

    @property
    def unit_pitch_rad(self) -> float:
        """Δα = 2 L_s / D_o, rad."""
        return 2.0 * self.unit_spacing_mm / self.sleeve_diameter_mm

    def unit_azimuths_rad(self) -> FloatArray:
        """α_i = α_0 + i Δα, shape (n_units,), rad."""
        return np.asarray(self.first_azimuth_rad + self.unit_pitch_rad * np.arange(self.n_units),
                          dtype=np.float64)

    def o_disk_sensor(self) -> FloatArray:
        """Outward unit sensing directions in the disk frame, shape (n_units, 3)."""
        a = self.unit_azimuths_rad()
        return np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=-1)

    def p_disk_sensor_mm(self) -> FloatArray:
        """Unit positions in the disk frame, shape (n_units, 3), mm."""
        p = 0.5 * self.sleeve_diameter_mm * self.o_disk_sensor()
        p[:, 2] = self.axial_offset_mm
        return p

    def T_disk_sensor(self) -> FloatArray:
        """Sensor frames in the disk frame, shape (n_units, 4, 4) (module docstring for the axes)."""
        o = self.o_disk_sensor()
        T = np.zeros((self.n_units, 4, 4))
        T[:, 2, 0] = 1.0  # x: disk axial
        T[:, 0, 1] = o[:, 1]  # y = z × x = [sin α, −cos α, 0]
        T[:, 1, 1] = -o[:, 0]
        T[:, :3, 2] = o  # z: outward
        T[:, :3, 3] = self.p_disk_sensor_mm()
        T[:, 3, 3] = 1.0
        return T


@dataclass(frozen=True, eq=False)
class SensorLayout:
    """Every unit of every ring, ready to map to the world frame in one operation.

    Attributes
    ----------
    disks : tuple of (int, int)
        ``(segment, disk)`` of each ring, ring order (pass to
        :meth:`circumsense.kinematics.Robot.T_world_disk`).
    rings : tuple of RingGeometry
    ring_of_unit : ndarray of intp, shape (n_units,)
        Index of each unit's ring; units are ordered ring by ring.
    p_disk_sensor_mm, o_disk_sensor : ndarray, shape (n_units, 3)
        Concatenated local positions (mm) and outward directions, each in its
        own ring's disk frame.
    """

    disks: tuple[tuple[int, int], ...]
    rings: tuple[RingGeometry, ...]
    ring_of_unit: NDArray[np.intp]
    p_disk_sensor_mm: FloatArray
    o_disk_sensor: FloatArray

    def __post_init__(self) -> None:
        object.__setattr__(self, "_T_shape", (len(self.rings), 4, 4))  # checked every frame: precomputed
        pose_kernel.compile_kernels()  # now (or the cached machine code loaded), not at the first frame

    @classmethod
    def from_rings(cls, rings: tuple[tuple[int, int, RingGeometry], ...]) -> SensorLayout:
        """Layout from ``(segment, disk, geometry)`` triples, ring order."""
        if not rings:
            raise ConfigError("rings = []: expected at least one ring")
        geoms = tuple(g for _, _, g in rings)
        return cls(
            disks=tuple((int(s), int(d)) for s, d, _ in rings),
            rings=geoms,
            ring_of_unit=np.repeat(np.arange(len(geoms), dtype=np.intp), [g.n_units for g in geoms]),
            p_disk_sensor_mm=np.concatenate([g.p_disk_sensor_mm() for g in geoms]),
            o_disk_sensor=np.concatenate([g.o_disk_sensor() for g in geoms]),
        )

    @classmethod
    def from_config(cls, config: Config) -> SensorLayout:
        """Layout of a loaded configuration's rings."""
        return cls.from_rings(tuple((r.segment, r.disk, RingGeometry.from_config(r)) for r in config.rings))

    @property
    def n_rings(self) -> int:
        return len(self.rings)

    @property
    def n_units(self) -> int:
        return int(self.ring_of_unit.shape[0])

    def rays_world(self, T_world_disk: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Sensor positions and outward directions in the world frame.

        Parameters
        ----------
        T_world_disk : array_like, shape (n_rings, 4, 4)
            Pose of each ring's disk, ring order.

        Returns
        -------
        p_world_sensor_mm : ndarray, shape (n_units, 3)
        o_world_sensor : ndarray, shape (n_units, 3)
            Unit vectors; units ordered ring by ring.
        """
        T = np.asarray(T_world_disk, dtype=float)
        if T.shape != self._T_shape:  # type: ignore[attr-defined]
            raise KinematicsError(f"T_world_disk has shape {T.shape}: expected ({self.n_rings}, 4, 4)")
        kernel = pose_kernel.RAY_KERNEL
        if kernel is not None:  # the same rays compiled, unit by unit (circumsense.kinematics.pose_kernel)
            n = self.ring_of_unit.shape[0]
            p_out, o_out = np.empty((n, 3)), np.empty((n, 3))
            kernel(np.ascontiguousarray(T), self.ring_of_unit, self.p_disk_sensor_mm, self.o_disk_sensor, p_out, o_out)
            return p_out, o_out
        # R p + t and R o, each entry summed left to right (the compiled rays' order, exactly)
        Tu = T[self.ring_of_unit]
        p_d, o_d = self.p_disk_sensor_mm, self.o_disk_sensor
        p = (Tu[:, :3, 0] * p_d[:, 0, None] + Tu[:, :3, 1] * p_d[:, 1, None] + Tu[:, :3, 2] * p_d[:, 2, None]
             + Tu[:, :3, 3])
        o = Tu[:, :3, 0] * o_d[:, 0, None] + Tu[:, :3, 1] * o_d[:, 1, None] + Tu[:, :3, 2] * o_d[:, 2, None]
        return p, o
