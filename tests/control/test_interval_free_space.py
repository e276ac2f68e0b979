"""The free space along each unit's ray: none where the gap *interval* reaches contact, its near end beyond the
band for a moment after, the point estimate elsewhere.

Every map here comes from the simulator's rings through Pipeline.step with the shipped ``[tissue]``
range (albedo 0.2-0.6 against the 0.35 calibration target, tilt up to 45°) and the near field the
stage calibration measured (``simring.CONFIGS["multi"]``): the intervals, zones and near-field
evidence are those a session hands the controller. The point estimate ``gap_mm`` is the gap on
calibration-like tissue; on the darkest tissue it reads far (1.4 mm reads ~2.0 mm, 2.2 mm reads
beyond the band: the max distance).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from functools import cache

import numpy as np
import pytest

from circumsense.control.avoidance import AvoidanceController, AvoidanceParams, MotionCommand, ray_free_space_mm
from circumsense.errors import ConfigError
from circumsense.mapping import ObstacleMap
from circumsense.messages import MapUpdate, RangeStatus, Zone
from circumsense.pipeline import Pipeline
from circumsense.sim import MovingPlate, World
from support import simring

CONFIG = simring.CONFIGS["multi"]
DT = 0.01
SEED = 0
TIP_UNIT = CONFIG.n_units - 8  # ring d6 (the tip ring), unit 0
DARKEST = 0.2


def _near_then_back(near_mm: float, back_mm: float) -> Callable[[float], float]:
    """A gap that comes from 6 mm at 20 mm/s to ``near_mm``, holds until 0.6 s, then backs off at 5 mm/s
    to ``back_mm`` and holds."""
    def gap(t_s: float) -> float:
        if t_s < 0.6:
            return max(near_mm, 6.0 - 20.0 * t_s)
        return min(back_mm, near_mm + 5.0 * (t_s - 0.6))
    return gap


@cache
def _map(scene: str) -> tuple[ObstacleMap, MapUpdate]:
    """The pipeline's map (and its last update) of a straight robot after 2 s.

    "nothing": nothing in view. "dark_backed_off": the darkest tissue came to 1.4 mm in front of the
    tip ring's unit 0 and backed off to 2.2 mm (1.4 s before the end: its remembered points have aged
    out of the controller's 0.5 s).
    """
    if scene == "nothing":
        world = World()
    else:
        _, p, o = simring.straight_rays(CONFIG)
        world = World((MovingPlate(p[TIP_UNIT], -o[TIP_UNIT], _near_then_back(1.4, 2.2), radius_mm=2.0,
                                   albedo=DARKEST, direction=o[TIP_UNIT]),))
    pipe, updates, truths = simring.run("multi", world, SEED, 2.0)
    if scene != "nothing":
        assert truths[-1].gap_mm[TIP_UNIT] == pytest.approx(2.2)
    return pipe.map, updates[-1]


def _toward(o: np.ndarray, angle_rad: float = 0.0) -> MotionCommand:
    """Bend both segments by 0.5 rad toward the azimuth of ``o`` turned by ``angle_rad``."""
    phi = math.atan2(o[1], o[0]) + angle_rad
    return MotionCommand(np.array([[0.5 * math.cos(phi), 0.5 * math.sin(phi)]] * 2))


def _tip_ring_motion(m: ObstacleMap, t_s: float, cmd: MotionCommand, steps: int,
                     ctrl: AvoidanceController | None = None) -> np.ndarray:
    """Displacement of the tip ring's disk (world frame, mm) after ``steps`` control steps on a map held still
    (by ``ctrl``, default a fresh controller)."""
    ctrl = AvoidanceController(CONFIG) if ctrl is None else ctrl
    q0 = q = ctrl.robot.straight_cable_lengths()
    for _ in range(steps):
        q = ctrl.step(t_s, DT, q, 0.0, cmd, m).cable_lengths_mm
    disk = [ctrl.layout.disks[int(ctrl.layout.ring_of_unit[TIP_UNIT])]]
    return np.asarray(ctrl.robot.T_world_disk(q, disk)[0, :3, 3] - ctrl.robot.T_world_disk(q0, disk)[0, :3, 3])


def test_does_not_approach_dark_tissue_the_point_estimate_has_lost() -> None:
    """The darkest tissue backed off from 1.4 to 2.2 mm: the point estimate reads beyond the band (the max
    distance, no obstacle point) while the interval cannot exclude contact (the near field saw the reading
    fall back from its peak: INTRUSION, gap_min 0). A command bending toward it moves the tip ring 1.5 mm
    toward a ray that sees nothing; toward this one it moves not at all. (Taking the point estimate as the
    free space, as the controller did, allowed ~0.1 mm per step toward it: the contact in the bulge runs.)"""
    m, u = _map("dark_backed_off")
    assert u.zones[TIP_UNIT] == Zone.INTRUSION and u.status[TIP_UNIT] == RangeStatus.OUT_OF_RANGE
    assert u.gap_mm[TIP_UNIT] == CONFIG.ranging.max_distance_mm and u.gap_min_mm[TIP_UNIT] == 0.0
    assert m.obstacle_points(u.t_s, max_age_s=0.5)[0].shape[0] == 0  # nothing remembered to stop it
    o = AvoidanceController(CONFIG).layout.o_disk_sensor[TIP_UNIT]  # straight robot: disk frame = world
    free_m, free_u = _map("nothing")
    assert _tip_ring_motion(free_m, free_u.t_s, _toward(o), 50) @ o > 1.5  # the command goes there
    assert _tip_ring_motion(m, u.t_s, _toward(o), 50) @ o < 1e-6
    assert ray_free_space_mm(u, CONFIG.n_units)[TIP_UNIT] == 0.0


@pytest.mark.parametrize("angle_deg", [90.0, 180.0])
def test_a_unit_whose_interval_reaches_contact_forbids_only_its_own_ray(angle_deg: float) -> None:
    """The same unit (interval down to contact), the command bending across its ray or away from it: the
    tip ring moves as far as with nothing in view (the unit vetoes no motion but the approach along its
    own ray), and not toward the unit."""
    m, u = _map("dark_backed_off")
    free_m, free_u = _map("nothing")
    o = AvoidanceController(CONFIG).layout.o_disk_sensor[TIP_UNIT]
    cmd = _toward(o, math.radians(angle_deg))
    with_unit = _tip_ring_motion(m, u.t_s, cmd, 50)
    nothing = _tip_ring_motion(free_m, free_u.t_s, cmd, 50)
    assert np.linalg.norm(nothing) > 1.0
    assert np.linalg.norm(with_unit) > 0.9 * np.linalg.norm(nothing)
    assert with_unit @ o < 1e-6


def test_a_ray_that_sees_nothing_is_not_throttled_to_its_near_end() -> None:
    """Nothing in view: beyond the band the interval's near end is only the band's far edge (~2.8 mm,
    what the darkest tissue could be), for every unit whatever it faces. Taken as the free space it
    would let the tip ring approach by at most γ (gap_min − d_stop) per step toward any ray; the
    controller takes the max distance there (the escape from tissue moving in is toward such rays), and
    moves several times farther in one step."""
    m, u = _map("nothing")
    assert (u.zones == Zone.SAFE).all() and (u.status == RangeStatus.OUT_OF_RANGE).all()
    ctrl = AvoidanceController(CONFIG)
    lo = float(u.gap_min_mm[TIP_UNIT])
    assert ctrl.intrusion_mm < lo < CONFIG.ranging.max_distance_mm - 1.0
    o = ctrl.layout.o_disk_sensor[TIP_UNIT]
    gamma = ctrl.params.free_space_gain_per_s * DT
    assert _tip_ring_motion(m, u.t_s, _toward(o), 1) @ o > 2.0 * gamma * (lo - ctrl.intrusion_mm)


def test_squeezed_ring_retreats_toward_tissue_whose_near_end_is_inside_the_stop_distance() -> None:
    """Calibration tissue 1.2 mm in front of the tip ring's unit 0 (INTRUSION) and 2.6 mm in front of the
    opposite unit 4 (WARNING, inside the band), held straight: the ring retreats from the near side toward
    the far one. The far unit's interval reaches down to ~1.35 mm, inside the stop distance (1.75 mm):
    taken as its free space it forbids exactly that retreat (the bulge runs spent more time in intrusion
    so); the point estimate, 2.6 mm, allows it."""
    far_unit = TIP_UNIT + 4
    gaps: list[float | None] = [None] * CONFIG.n_units
    gaps[TIP_UNIT], gaps[far_unit] = 1.2, 2.6
    pipe, updates, _ = simring.run("multi", simring.plates(CONFIG, gaps), SEED, 1.5)
    u = updates[-1]
    ctrl = AvoidanceController(CONFIG)
    assert u.zones[TIP_UNIT] == Zone.INTRUSION and u.zones[far_unit] == Zone.WARNING
    assert u.status[far_unit] == RangeStatus.IN_RANGE
    assert u.gap_min_mm[far_unit] < ctrl.intrusion_mm < u.gap_mm[far_unit]
    o = ctrl.layout.o_disk_sensor[TIP_UNIT]
    assert ctrl.layout.o_disk_sensor[far_unit] @ o == pytest.approx(-1.0)
    assert _tip_ring_motion(pipe.map, u.t_s, MotionCommand(np.zeros((2, 2))), 30) @ o < -0.2


def test_dark_tissue_whose_interval_left_contact_a_moment_ago_is_approached_slowly() -> None:
    """The darkest tissue came to 1.4 mm and backed off to 3.2 mm, where its reading proves the far side
    (the interval leaves contact, the zone turns SAFE) but reads beyond the band. The controller, having
    followed the map frame by frame, lets the tip ring approach along that ray within ``contact_memory_s``
    only by the damper on the interval's near end (~2.4 mm), not on the max distance: a fresh controller on
    the same map (no memory) moves more than twice as far in one step, and so does this one once the
    memory has lapsed. (In a bulge run the ring rushed back at ~9 mm/s into dark tissue 2.7 mm away that
    way, faster than the filtered reading followed, and touched.)"""
    _, p, o_world = simring.straight_rays(CONFIG)
    world = World((MovingPlate(p[TIP_UNIT], -o_world[TIP_UNIT], _near_then_back(1.4, 3.2), radius_mm=2.0,
                               albedo=DARKEST, direction=o_world[TIP_UNIT]),))
    sim = simring.source("multi", world, SEED)
    pipe = Pipeline(CONFIG, simring.calibration("multi", SEED))
    ctrl = AvoidanceController(CONFIG)
    q = ctrl.robot.straight_cable_lengths()
    o = ctrl.layout.o_disk_sensor[TIP_UNIT]
    gamma = ctrl.params.free_space_gain_per_s * DT
    last_contact_s = math.nan  # the last frame whose interval reached contact
    checked: list[float] = []
    for frame, _ in sim.frames(2.6):
        u = pipe.step(frame)
        ctrl.step(u.t_s, DT, q, 0.0, MotionCommand(np.zeros((2, 2))), pipe.map)  # it follows the map
        if u.gap_min_mm[TIP_UNIT] <= 0.0:
            last_contact_s = u.t_s
            continue
        due = (0.4, ctrl.params.contact_memory_s + 0.2)
        if len(checked) == 2 or not u.t_s >= last_contact_s + due[len(checked)]:
            continue
        within = not checked
        assert u.zones[TIP_UNIT] == Zone.SAFE and u.status[TIP_UNIT] == RangeStatus.OUT_OF_RANGE
        lo = float(u.gap_min_mm[TIP_UNIT])
        assert ctrl.intrusion_mm < lo < CONFIG.ranging.max_distance_mm - 2.0
        assert pipe.map.obstacle_points(u.t_s, max_age_s=0.5)[0].shape[0] == 0
        bound = gamma * (lo - ctrl.intrusion_mm)
        step = _tip_ring_motion(pipe.map, u.t_s, _toward(o), 1, copy.deepcopy(ctrl)) @ o
        fresh = _tip_ring_motion(pipe.map, u.t_s, _toward(o), 1) @ o
        assert fresh > 2.0 * bound
        if within:
            assert step < 1.2 * bound + 1e-6
        else:
            assert step > 2.0 * bound
        checked.append(u.t_s)
    assert 0.8 < last_contact_s < 1.2 and len(checked) == 2


@pytest.mark.parametrize("value", [-0.1, math.nan, math.inf])
def test_contact_memory_must_be_a_finite_time(value: float) -> None:
    with pytest.raises(ConfigError, match=r"AvoidanceParams\.contact_memory_s = .*expected a finite number >= 0 s"):
        AvoidanceParams(contact_memory_s=value)
