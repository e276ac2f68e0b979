"""Reactive obstacle avoidance on the map: a velocity-level QP over the PCC Jacobian (issue 7).

Formulation (docs/avoidance.md)
-------------------------------
Per control step of ``dt`` seconds the decision is ``x = [du_0, …, du_{n−1}, ds]``:
the change of every segment's bend vector (rad, :mod:`circumsense.control.body`)
and of the insertion (mm). The controller solves

    minimise   ½ (x − x_cmd)ᵀ W (x − x_cmd) + ½ λ |x|² + ½ w Σ_soft max(0, g_k x − h_k)²
    subject to g_k x ≤ max(γ (d_k − d_intrusion), 0)     every body–obstacle pair k   (hard)
               o_jᵀ J_ring(j) x ≤ max(γ_f (f_j − d_intrusion), 0)   every unit j's ray
               o_bᵀ J_ring(b) x ≤ 0                       every blind direction b
               |Δq_i(x)| ≤ q̇_max dt                      every cable i
               θ_k ≤ θ_max (inscribed polygon)            every segment k
               ds between 0 and the commanded insertion step

with, for body section point ``c`` closest to a remembered obstacle point ``p``
(clearance ``d = |p − c| − R``, unit ``n = (p − c)/|p − c|``), the approach
rate ``g = nᵀ J_c`` (mm of approach per unit of ``x``). This is the classic
*velocity damper* of Faverjon & Tournassoud (1987) as used in QP-based
reactive control (Kanoun et al. 2011): the distance may shrink by at most a
fraction ``γ = k dt`` of its margin per step, so it approaches the stop distance
exponentially and never crosses it. The hard damper stops at the intrusion
distance ("never drive into an intrusion"); the *soft* one, with target the
warning distance, is a penalty: the body leaves or avoids the warning zone
where the other constraints allow it. ``f_j`` is the free space unit ``j``'s ray has
shown (:func:`ray_free_space_mm`): its gap, none where its gap *interval*
reaches contact (on dark tissue the point estimate may by then read beyond the
band), and beyond the band the interval's near end for ``contact_memory_s``
after that. ``x = 0`` satisfies every hard row, so
the problem is always feasible and the fallback when blocked is to stop.

The QP (diagonal Hessian, soft rows as slacks) is solved exactly as a
least-distance program by non-negative least squares (Lawson & Hanson 1974,
ch. 23, :func:`scipy.optimize.nnls`); when the command scaled into the
actuation limits in closed form already keeps every margin, no solver runs. A solver result that violates a hard row is
pulled back toward 0 along the segment (the feasible set is convex and holds 0).
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.optimize import nnls

from circumsense.config import Config
from circumsense.control.body import BodyModel, arcs_from_bend_vectors, bend_vectors_from_arcs
from circumsense.errors import ConfigError
from circumsense.kinematics import Robot
from circumsense.mapping.clearance import default_body_radius_mm, point_chord_distances
from circumsense.mapping.obstacle_map import ObstacleMap
from circumsense.messages import BoolArray, FloatArray, MapUpdate, RangeStatus, Zone
from circumsense.sensing import SensorLayout


@dataclass(frozen=True)
class AvoidanceParams:
    """Tuning and limits of :class:`AvoidanceController`.

    Attributes
    ----------
    enabled : bool
        False: follow the command within the actuation limits, ignore the map.
    body_radius_mm : float or None
        Radius of the body tube, mm; None: the widest ring sleeve's radius.
    cable_rate_mm_s : float
        Largest cable-length rate, mm/s (every cable).
    insertion_rate_mm_s : float
        Largest insertion rate, mm/s.
    theta_max_rad : float
        Largest bend of any segment, rad (θ range ``[0, θ_max]``).
    approach_gain_per_s : float
        Velocity-damper gain k, 1/s: a clearance margin shrinks at most by ``k dt`` of itself per step.
    free_space_gain_per_s : float
        The same for the free space a unit's ray has shown (:func:`ray_free_space_mm`), 1/s.
    influence_mm : float
        Obstacle points farther than ``warning_mm + influence_mm`` from the body are ignored, mm.
    warning_weight : float
        Weight w of the soft warning rows (per mm², relative to W).
    max_body_speed_mm_s : float
        Largest speed of any ring disk across the world x and y axes, mm/s (each
        component): what the rings can watch, since they see only sideways.
    margin_mm : float
        Added to both the intrusion and the warning distance of the body rows, mm:
        the remembered points sample a surface only along the units' rays, so
        the closest tissue between two rays is nearer than any point seen.
    damping : float
        λ, the damped-least-squares term (per mm²).
    unit_half_fov_rad : float
        Half-width of a unit's field of view about its ray, rad; directions of a
        ring farther than this from every unit are *blind* and treated as unknown.
    max_point_age_s : float or None
        Forget remembered points older than this, s (None: the map's ``max_age_s``).
    contact_memory_s : float
        For this long after a unit's gap interval last reached contact, its ray's free space beyond
        the band is the interval's near end, not the max distance, s (:func:`ray_free_space_mm`).
    azimuth_bins : int
        Per body section, the closest point in each of this many azimuth sectors becomes a constraint.
    theta_facets : int
        Sides of the polygon inscribed in the circle ``θ = θ_max``.
    """

    enabled: bool = True
    body_radius_mm: float | None = None
    cable_rate_mm_s: float = 4.0
    insertion_rate_mm_s: float = 10.0
    theta_max_rad: float = math.pi / 2
    approach_gain_per_s: float = 6.0
    free_space_gain_per_s: float = 3.0
    influence_mm: float = 2.5
    warning_weight: float = 1000.0
    margin_mm: float = 0.75
    max_body_speed_mm_s: float = 10.0
    damping: float = 1e-3
    unit_half_fov_rad: float = math.radians(30.0)
    max_point_age_s: float | None = 0.5
    contact_memory_s: float = 1.0
    azimuth_bins: int = 6
    theta_facets: int = 16

    def __post_init__(self) -> None:
        for name in ("cable_rate_mm_s", "insertion_rate_mm_s", "approach_gain_per_s", "influence_mm",
                     "warning_weight", "max_body_speed_mm_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"AvoidanceParams.{name} = {v!r}: expected a finite number > 0")
        if not 0 < self.theta_max_rad <= math.pi:
            raise ConfigError(f"AvoidanceParams.theta_max_rad = {self.theta_max_rad!r}: expected 0 < θ_max <= π rad")
        if self.body_radius_mm is not None and not (math.isfinite(self.body_radius_mm) and self.body_radius_mm > 0):
            raise ConfigError(f"AvoidanceParams.body_radius_mm = {self.body_radius_mm!r}: expected a radius > 0 mm")
        if not (math.isfinite(self.contact_memory_s) and self.contact_memory_s >= 0):
            raise ConfigError(f"AvoidanceParams.contact_memory_s = {self.contact_memory_s!r}: expected a finite "
                              "number >= 0 s")
        if not (math.isfinite(self.margin_mm) and self.margin_mm >= 0):
            raise ConfigError(f"AvoidanceParams.margin_mm = {self.margin_mm!r}: expected a finite number >= 0 mm")
        if self.azimuth_bins < 1 or self.theta_facets < 3:
            raise ConfigError(f"AvoidanceParams: azimuth_bins = {self.azimuth_bins}, theta_facets = "
                              f"{self.theta_facets}: expected >= 1 and >= 3")


@dataclass(frozen=True)
class MotionCommand:
    """What the operator (or a planner) asks for.

    Attributes
    ----------
    bend_target_rad : ndarray, shape (n_segments, 2)
        Target bend vector ``θ [cos φ, sin φ]`` of every segment, rad.
    insertion_rate_mm_s : float
        Commanded insertion speed along the base's +z, mm/s (>= 0 advances).
    tip_velocity_mm_s : ndarray, shape (3,), optional
        A tip velocity in the world frame, mm/s, instead of the bend target: the
        bend part of the command is then its damped-least-squares solution
        ``du = Jᵀ (J Jᵀ + μ² I)⁻¹ v dt`` over the tip Jacobian (the insertion
        part stays ``insertion_rate_mm_s``).
    """

    bend_target_rad: FloatArray
    insertion_rate_mm_s: float = 0.0
    tip_velocity_mm_s: FloatArray | None = None

    @classmethod
    def from_arcs(cls, arcs: FloatArray, insertion_rate_mm_s: float = 0.0) -> MotionCommand:
        """From target arcs ``(n_segments, 2 or 3)`` rows ``[θ, φ, (L)]``."""
        return cls(bend_vectors_from_arcs(np.asarray(arcs, dtype=float)), float(insertion_rate_mm_s))


@dataclass(frozen=True)
class ControlStep:
    """One step's output.

    Attributes
    ----------
    bend_rad : ndarray, shape (n_segments, 2)
        New bend vectors, rad.
    arcs : ndarray, shape (n_segments, 3)
        The same as ``[θ, φ, L]`` rows.
    cable_lengths_mm : ndarray, shape (n_cables_total,)
        The cable-length command, mm.
    insertion_mm : float
        The insertion command, mm.
    map_clearance_mm : float
        Body clearance to the remembered points before the step, mm (+inf if none).
    n_constraints : int
        Map rows (obstacle + unknown) the step was solved under.
    modified : bool
        True when the map changed the command (the step differs from the limited command).
    compute_s : float
        Host time of the step, s.
    """

    bend_rad: FloatArray
    arcs: FloatArray
    cable_lengths_mm: FloatArray
    insertion_mm: float
    map_clearance_mm: float
    n_constraints: int
    modified: bool
    compute_s: float


def ray_free_space_mm(update: MapUpdate | None, n_units: int, recent_contact: BoolArray | None = None
                      ) -> FloatArray:
    """The free space each unit's ray has shown, mm: how far a ring may approach along that ray.

    A reading gives a gap *interval* ``gap_min_mm .. gap_max_mm`` (the same reading from the darkest,
    most tilted and from the brightest tissue ``[tissue]`` admits) and the point estimate ``gap_mm``
    (calibration-like tissue), which errs far on dark tissue. Per unit:

    - **no free space (0)** where the unit is ``UNKNOWN``, has no estimate, or its interval reaches
      contact (``gap_min_mm == 0``): the near field cannot exclude that the reading comes from tissue
      past the sensor's peak (a reading that rose to the darkest tissue's peak and fell back), or
      even the darkest tissue would be nearer than the band. Dark tissue that came near and backed
      off reads so, while its point estimate already says "beyond the band" (the max distance, no
      obstacle point). Such a unit forbids motion *along its ray* only; the ring may still move
      sideways or away from it;
    - **the interval's near end** where the reading is beyond the band and the unit is in
      ``recent_contact`` (its interval reached contact a moment ago): the tissue that was there may
      be dark tissue just beyond the band's edge, and the max distance would let the ring rush back
      at it faster than the filtered reading follows;
    - **the point estimate** elsewhere (the max distance beyond the band). The near end is not taken
      there: beyond the band it is about the band's far edge (~2.8 mm on the shipped units) whatever
      is in view, and inside it calibration tissue at 2.6 mm has its near end at ~1.35 mm, so either
      would forbid or throttle the escape of a ring that tissue moving in pushes toward such rays
      (measured in docs/avoidance.md: more time in intrusion, no fewer contacts).

    Parameters
    ----------
    update : MapUpdate or None
        The map as of now (:meth:`ObstacleMap.at`); None (no frame yet): no free space anywhere.
    n_units : int
        Units of the layout (the length of the result when ``update`` is None).
    recent_contact : ndarray of bool, shape (n_units,), optional
        Units whose interval reached contact recently (the controller keeps this for
        ``AvoidanceParams.contact_memory_s``); default none.

    Returns
    -------
    ndarray, shape (n_units,)
        Free space per unit along its outward ray, mm (>= 0, finite).

    Examples
    --------
    >>> import numpy as np
    >>> from circumsense.messages import MapUpdate, RangeStatus, Zone
    >>> n = 5
    >>> zones = np.array([Zone.WARNING, Zone.INTRUSION, Zone.SAFE, Zone.SAFE, Zone.UNKNOWN], np.int8)
    >>> status = np.array([RangeStatus.IN_RANGE] + [RangeStatus.OUT_OF_RANGE] * 3 + [RangeStatus.INVALID], np.int8)
    >>> u = MapUpdate(t_s=0.0, seq=0, zones=zones, gap_mm=np.array([2.14, 5.0, 5.0, 5.0, np.nan]),
    ...               gap_min_mm=np.array([1.5, 0.0, 2.8, 2.2, np.nan]),
    ...               gap_max_mm=np.array([3.1, np.inf, np.inf, np.inf, np.nan]), status=status,
    ...               filtered_counts=np.zeros(n), p_world_sensor_mm=np.zeros((n, 3)), o_world_sensor=np.zeros((n, 3)),
    ...               p_world_obstacle_mm=np.zeros((n, 3)), T_world_disk=np.zeros((1, 4, 4)))
    >>> ray_free_space_mm(u, n).tolist()
    [2.14, 0.0, 5.0, 5.0, 0.0]
    >>> ray_free_space_mm(u, n, recent_contact=np.array([False, True, False, True, False])).tolist()
    [2.14, 0.0, 5.0, 2.2, 0.0]
    """
    if update is None:
        return np.zeros(n_units)
    free = update.gap_mm
    if recent_contact is not None:
        beyond = update.status == RangeStatus.OUT_OF_RANGE
        free = np.where(recent_contact & beyond, np.fmin(update.gap_min_mm, free), free)
    # NaN compares False: a unit without an interval is caught by the finiteness test
    no_free = (update.zones == Zone.UNKNOWN) | (update.gap_min_mm <= 0.0) | ~np.isfinite(free)
    return np.where(no_free, 0.0, np.maximum(free, 0.0))


def _blind_directions(layout: SensorLayout, half_fov_rad: float, step_rad: float = math.radians(15.0)
                      ) -> list[FloatArray]:
    """Per ring, disk-frame outward directions (k, 3) that no unit's field of view covers."""
    out = []
    az_all = np.arange(0.0, 2 * math.pi, step_rad)
    start = 0
    for ring in layout.rings:
        alpha = ring.unit_azimuths_rad()
        start += ring.n_units
        diff = np.abs((az_all[:, None] - alpha[None, :] + math.pi) % (2 * math.pi) - math.pi)
        blind = az_all[diff.min(axis=1) > half_fov_rad + 1e-9]
        out.append(np.stack([np.cos(blind), np.sin(blind), np.zeros_like(blind)], axis=-1))
    return out


class AvoidanceController:
    """Cable-length (and insertion) commands that follow a motion command and keep the body clear.

    Parameters
    ----------
    config : Config
        Robot, rings and zone thresholds (``zones.intrusion_mm``, ``zones.warning_mm``).
    params : AvoidanceParams, optional

    Examples
    --------
    >>> from circumsense.config import load_config
    >>> ctrl = AvoidanceController(load_config())
    >>> ctrl.params.cable_rate_mm_s
    4.0
    """

    def __init__(self, config: Config, params: AvoidanceParams | None = None) -> None:
        self.config = config
        self.params = params if params is not None else AvoidanceParams()
        self.robot = Robot(config.segments)
        self.body = BodyModel(self.robot)
        self.layout = SensorLayout.from_config(config)
        self.radius_mm = (self.params.body_radius_mm if self.params.body_radius_mm is not None
                          else default_body_radius_mm([r.sleeve_diameter_mm for r in config.rings]))
        self.intrusion_mm = config.zones.intrusion_mm + self.params.margin_mm
        self.warning_mm = config.zones.warning_mm + self.params.margin_mm
        self._ring_point = np.array([self.body.point_index(s, d) for s, d in self.layout.disks], dtype=np.intp)
        self._ring_disk_row = self._ring_point - 1
        self._blind = _blind_directions(self.layout, self.params.unit_half_fov_rad)
        self._rate_rows = self.body.cable_rate_rows()
        m = self.params.theta_facets
        ang = 2 * math.pi * np.arange(m) / m
        self._facets = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        self._apothem = self.params.theta_max_rad * math.cos(math.pi / m)
        n = self.body.n_vars
        w = np.empty(n)
        w[:-1] = np.repeat(self.body.lengths_mm ** 2, 2)  # rad → mm of tip-ish motion
        w[-1] = 1.0
        self._W = w
        self._dt = 1.0 / config.rate_hz
        self._ins_t: deque[float] = deque()
        self._ins_s: deque[float] = deque()
        #: Per unit, when its gap interval last reached contact (s, the map's clock; -inf: never).
        self._contact_t_s = np.full(self.layout.n_units, -math.inf)

    # -- limits ------------------------------------------------------------------------------------
    def _limit_rows(self, u: FloatArray, dt_s: float) -> tuple[FloatArray, FloatArray]:
        """Hard actuation rows ``G x <= h``: cable rates (both signs) and the θ polygon."""
        rate = self.params.cable_rate_mm_s * dt_s
        R = self._rate_rows
        ns = self.body.n_segments
        n = self.body.n_vars
        F = np.zeros((ns * self._facets.shape[0], n))
        hf = np.empty(ns * self._facets.shape[0])
        m = self._facets.shape[0]
        for k in range(ns):
            F[k * m:(k + 1) * m, 2 * k:2 * k + 2] = self._facets
            hf[k * m:(k + 1) * m] = np.maximum(self._apothem - self._facets @ u[k], 0.0)
        G = np.vstack([R, -R, F])
        h = np.concatenate([np.full(2 * R.shape[0], rate), hf])
        return G, h

    @staticmethod
    def _scale_into(G: FloatArray, h: FloatArray, x: FloatArray) -> FloatArray:
        """The largest ``a x``, ``a ∈ [0, 1]``, with ``G (a x) <= h`` (h >= 0)."""
        gx = G @ x
        over = gx > h
        if not over.any():
            return x
        a = float(np.min(h[over] / gx[over]))
        return x * max(min(a, 1.0), 0.0)

    # -- insertion history (remembered points are in the base frame of their time) -----------------
    def _remember_insertion(self, t_s: float, s_mm: float) -> None:
        horizon = self.params.max_point_age_s or self.config.zones.max_age_s
        self._ins_t.append(t_s)
        self._ins_s.append(s_mm)
        while len(self._ins_t) > 2 and self._ins_t[1] < t_s - horizon - 0.1:
            self._ins_t.popleft()
            self._ins_s.popleft()

    def reset(self) -> None:
        """Forget the insertion history and when each unit's interval last reached contact (a new run)."""
        self._ins_t.clear()
        self._ins_s.clear()
        self._contact_t_s[:] = -math.inf

    def _points(self, obstacle_map: ObstacleMap, t_now_s: float, s_mm: float) -> FloatArray:
        pts, age, _ = obstacle_map.obstacle_points(t_now_s, max_age_s=self.params.max_point_age_s)
        if pts.shape[0] and len(self._ins_t) > 1:
            s_then = np.interp(t_now_s - age, np.asarray(self._ins_t), np.asarray(self._ins_s))
            pts = pts.copy()
            pts[:, 2] -= s_mm - s_then
        return pts[np.isfinite(pts).all(axis=1)]

    # -- map rows --------------------------------------------------------------------------------------
    def _obstacle_rows(self, pts: FloatArray, P: FloatArray, J: FloatArray, T_disks: FloatArray
                       ) -> tuple[FloatArray, FloatArray, float]:
        """Per (section, azimuth sector): the closest point → (g (k, n), d (k,)); and the body clearance."""
        n = self.body.n_vars
        if pts.shape[0] == 0:
            return np.zeros((0, n)), np.zeros(0), math.inf
        dist, t = point_chord_distances(pts, P[:-1], P[1:])
        d = dist - self.radius_mm
        body_min = float(d.min())
        near_i, near_j = np.nonzero(d < self.warning_mm + self.params.influence_mm)
        if near_i.size == 0:
            return np.zeros((0, n)), np.zeros(0), body_min
        tt = t[near_i, near_j]
        c = P[near_j] + tt[:, None] * (P[near_j + 1] - P[near_j])
        v = pts[near_i] - c
        norm = np.linalg.norm(v, axis=1)
        nvec = v / np.where(norm > 1e-12, norm, 1.0)[:, None]
        R = T_disks[near_j, :3, :3]  # frame of the disk ending the section
        ax = np.einsum("ki,ki->k", nvec, R[:, :, 0])
        ay = np.einsum("ki,ki->k", nvec, R[:, :, 1])
        nb = self.params.azimuth_bins
        sector = np.floor((np.arctan2(ay, ax) + math.pi) / (2 * math.pi) * nb).astype(np.intp) % nb
        key = near_j * nb + sector
        dn = d[near_i, near_j]
        order = np.lexsort((dn, key))
        _, first = np.unique(key[order], return_index=True)
        sel = order[first]
        j = near_j[sel]
        Jc = (1 - tt[sel])[:, None, None] * J[j] + tt[sel][:, None, None] * J[j + 1]
        g = np.einsum("ki,kin->kn", nvec[sel], Jc)
        return g, dn[sel], body_min

    def _ray_rows(self, obstacle_map: ObstacleMap, t_now_s: float, J: FloatArray, T_disks: FloatArray
                  ) -> tuple[FloatArray, FloatArray]:
        """Free-space rows along every unit's ray and every blind direction: ``oᵀ J_ring x <= h``.

        A unit's reading is evidence of free space along its ray (:func:`ray_free_space_mm`: its
        gap, the max distance beyond the band, none where the interval reaches contact or the unit
        is ``UNKNOWN``, the interval's near end beyond the band for ``contact_memory_s`` after it
        last reached contact); the ring's disk may approach along the ray by a
        velocity damper on that evidence, and not at all where there is none or no unit looks
        (blind directions). ``o`` is the unit's outward ray in the world frame, ``J_ring`` the
        ring disk origin's Jacobian (mm per unit of ``x``).
        """
        update = obstacle_map.at(t_now_s)
        recent = None
        if update is not None:
            at_contact = (update.gap_min_mm <= 0.0) & (update.zones != Zone.UNKNOWN)
            self._contact_t_s[at_contact] = update.t_s
            recent = (update.t_s - self._contact_t_s) <= self.params.contact_memory_s
        free = ray_free_space_mm(update, obstacle_map.n_units, recent)
        T_ring = T_disks[self._ring_disk_row]
        ring = self.layout.ring_of_unit
        o = np.einsum("kij,kj->ki", T_ring[ring, :3, :3], self.layout.o_disk_sensor)
        rows = [np.einsum("ki,kin->kn", o, J[self._ring_point[ring]])]
        gamma = min(self.params.free_space_gain_per_s * self._dt, 1.0)
        h = [np.maximum(gamma * (free - self.intrusion_mm), 0.0)]
        for r, dirs in enumerate(self._blind):
            if dirs.shape[0]:
                rows.append((dirs @ T_ring[r, :3, :3].T) @ J[self._ring_point[r]])
                h.append(np.zeros(dirs.shape[0]))
        return np.vstack(rows), np.concatenate(h)

    def _speed_rows(self, J: FloatArray, dt_s: float) -> tuple[FloatArray, FloatArray]:
        """``|J_x x|, |J_y x| <= v_max dt`` at every ring disk and the tip."""
        pts = np.unique(np.append(self._ring_point, J.shape[0] - 1))
        Jl = J[pts, :2, :].reshape(-1, J.shape[2])
        v = self.params.max_body_speed_mm_s * dt_s
        return np.vstack([Jl, -Jl]), np.full(2 * Jl.shape[0], v)

    # -- the step -----------------------------------------------------------------------------------------
    def step(self, t_now_s: float, dt_s: float, cable_lengths_mm: FloatArray, insertion_mm: float,
             command: MotionCommand, obstacle_map: ObstacleMap | None) -> ControlStep:
        """One control step.

        Parameters
        ----------
        t_now_s : float
            The present, s (the map's clock).
        dt_s : float
            Step length, s (> 0).
        cable_lengths_mm : ndarray, shape (n_cables_total,)
            Measured (known) cable lengths, mm.
        insertion_mm : float
            Current insertion, mm.
        command : MotionCommand
        obstacle_map : ObstacleMap or None
            The map; None is only allowed with ``params.enabled = False``.

        Returns
        -------
        ControlStep
        """
        t0 = time.perf_counter()
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise ConfigError(f"dt_s = {dt_s!r}: expected a control step > 0 s")
        u = self.body.bend_vectors(cable_lengths_mm)
        ns = self.body.n_segments
        target = np.asarray(command.bend_target_rad, dtype=float)
        if target.shape != (ns, 2):
            raise ConfigError(f"MotionCommand.bend_target_rad has shape {target.shape}: expected ({ns}, 2)")
        ds_cmd = command.insertion_rate_mm_s * dt_s
        ds_cap = math.copysign(min(abs(ds_cmd), self.params.insertion_rate_mm_s * dt_s), ds_cmd)
        if command.tip_velocity_mm_s is None:
            du_cmd = (target - u).ravel()
        else:
            du_cmd = self._tip_dls(u, np.asarray(command.tip_velocity_mm_s, dtype=float), dt_s, ds_cap)
        x_cmd = np.concatenate([du_cmd, [ds_cap]])
        G, h = self._limit_rows(u, dt_s)
        x_lim = self._scale_into(G, h, x_cmd)
        self._remember_insertion(t_now_s, insertion_mm)
        n_rows, clearance, modified = 0, math.inf, False
        x = x_lim
        if self.params.enabled:
            if obstacle_map is None:
                raise ConfigError("AvoidanceController.step: obstacle_map = None with avoidance enabled")
            P, J, T_disks = self.body.points_and_jacobian(u)
            pts = self._points(obstacle_map, t_now_s, insertion_mm)
            g_obs, d_obs, clearance = self._obstacle_rows(pts, P, J, T_disks)
            self._dt = dt_s
            g_ray, h_ray = self._ray_rows(obstacle_map, t_now_s, J, T_disks)
            g_v, h_v = self._speed_rows(J, dt_s)
            n_rows = g_obs.shape[0] + g_ray.shape[0]
            x = self._solve(x_cmd, np.vstack([G, g_v]), np.concatenate([h, h_v]), g_obs, d_obs,
                            g_ray, h_ray, dt_s, ds_cap)
            modified = bool(np.abs(x - x_lim).max() > 1e-9)
        u_new = u + x[:-1].reshape(ns, 2)
        arcs = arcs_from_bend_vectors(u_new, self.body.lengths_mm)
        q = self.robot.cable_lengths_from_arcs(arcs)
        return ControlStep(bend_rad=u_new, arcs=arcs, cable_lengths_mm=q, insertion_mm=insertion_mm + float(x[-1]),
                           map_clearance_mm=clearance, n_constraints=n_rows, modified=modified,
                           compute_s=time.perf_counter() - t0)

    def _tip_dls(self, u: FloatArray, v_mm_s: FloatArray, dt_s: float, ds: float) -> FloatArray:
        """Bend change for a tip velocity (damped least squares, μ = 1 mm/rad), the insertion's share removed."""
        if v_mm_s.shape != (3,) or not np.isfinite(v_mm_s).all():
            raise ConfigError(f"MotionCommand.tip_velocity_mm_s = {v_mm_s.tolist()}: expected a finite 3-vector, mm/s")
        _, J, _ = self.body.points_and_jacobian(u)
        Jt = J[-1, :, :-1]  # tip, bend columns
        want = v_mm_s * dt_s - J[-1, :, -1] * ds
        return np.asarray(Jt.T @ np.linalg.solve(Jt @ Jt.T + np.eye(3), want))

    def _solve(self, x_cmd: FloatArray, G: FloatArray, h: FloatArray, g_obs: FloatArray,
               d_obs: FloatArray, g_ray: FloatArray, h_ray: FloatArray, dt_s: float, ds_cap: float) -> FloatArray:
        gamma = min(self.params.approach_gain_per_s * dt_s, 1.0)
        h_hard = np.maximum(gamma * (d_obs - self.intrusion_mm), 0.0)
        h_soft = gamma * (d_obs - self.warning_mm)
        n = x_cmd.shape[0]
        lo, hi = min(0.0, ds_cap), max(0.0, ds_cap)
        e_ds = np.zeros((2, n))
        e_ds[0, -1], e_ds[1, -1] = 1.0, -1.0
        G_all = np.vstack([G, g_obs, g_ray, e_ds])
        h_all = np.concatenate([h, h_hard, h_ray, [hi, -lo]])
        if not (G_all @ x_cmd > h_all + 1e-12).any() and not (g_obs @ x_cmd > h_soft).any():
            return x_cmd  # the command already keeps every limit and margin: nothing to change
        x = _qp_with_soft_rows(self._W + self.params.damping, self._W * x_cmd, G_all, h_all, g_obs, h_soft,
                               self.params.warning_weight)
        if x is None or not np.isfinite(x).all():
            return np.zeros_like(x_cmd)
        # pull back into the hard set along 0 → x (convex, holds 0): never trust a solver's tolerance
        gx = G_all @ x
        over = gx > h_all + 1e-12
        if over.any():
            a = float(np.min(np.maximum(h_all[over], 0.0) / gx[over]))
            x = x * max(min(a, 1.0), 0.0)
        return x


def _qp_with_soft_rows(H_diag: FloatArray, c: FloatArray, A: FloatArray, b: FloatArray, S: FloatArray,
                       s: FloatArray, w: float) -> FloatArray | None:
    """``min ½ xᵀ diag(H) x − cᵀ x + ½ w |max(0, S x − s)|²  s.t.  A x <= b``, exactly.

    The soft rows get slacks σ >= 0 (``S x − σ <= s``, cost ½ w σ²), which makes a
    strictly convex QP with a diagonal Hessian; it is solved as a least-distance
    program through non-negative least squares (Lawson & Hanson, *Solving Least
    Squares Problems*, 1974, ch. 23; :func:`scipy.optimize.nnls`). Returns None
    if the hard rows are infeasible.
    """
    n, m = H_diag.shape[0], S.shape[0]
    hd = np.concatenate([H_diag, np.full(m, w)])
    cc = np.concatenate([c, np.zeros(m)])
    A_full = np.vstack([
        np.hstack([A, np.zeros((A.shape[0], m))]),
        np.hstack([S, -np.eye(m)]),
        np.hstack([np.zeros((m, n)), -np.eye(m)]),
    ])
    b_full = np.concatenate([b, s, np.zeros(m)])
    # y = [x, σ]; z = H^½ y − H^-½ c  ⇒  min |z|  s.t.  −A H^-½ z >= −(b − A H^-1 c)
    hs = np.sqrt(hd)
    Gz = -A_full / hs[None, :]
    hz = -(b_full - A_full @ (cc / hd))
    E = np.vstack([Gz.T, hz[None, :]])
    f = np.zeros(E.shape[0])
    f[-1] = 1.0
    mu, _ = nnls(E, f, maxiter=50 * E.shape[1])
    r = E @ mu - f
    if abs(r[-1]) < 1e-12:
        return None
    z = -r[:-1] / r[-1]
    y = (z + cc / hs) / hs
    return np.asarray(y[:n])
