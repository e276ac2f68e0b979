"""A simulated ring in front of plates, calibrated on its own simulated stage, through the real pipeline.

The readings come from the simulator's radiometric optics and electronics (noise, spikes, the
pull-up probe), never from the curve the calibration fits, so every test built on these helpers
sees the model mismatch a user sees: a four-parameter logistic fitted to a radiometric response.

A plate is a disc facing a unit along its ray that comes from ``APPROACH_FROM_MM`` (where the unit
reads nothing near) at ``APPROACH_MM_S`` and then holds its gap (``MovingPlate`` with its anchor at
the unit), optionally tilted about an axis across the ray and of any albedo. It approaches rather
than stands there from the first frame because a unit cannot tell, from one reading, whether tissue
it starts against is on the near or the far side of its response's peak (docs/design.md: it reads
UNKNOWN until it has evidence); tests of that start-up case build their plates with ``from_mm=None``.
The calibration of a seed depends only on the units the seed draws, not on the
world, so it is fitted once per (configuration, seed) and reused.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import cache

import numpy as np

from circumsense.calibration import Calibration
from circumsense.config import Config, load_config
from circumsense.kinematics import Robot
from circumsense.messages import MapUpdate, Truth
from circumsense.pipeline import Pipeline
from circumsense.sensing import SensorLayout
from circumsense.sim import ElectronicsParams, Motion, MovingPlate, SimSource, StraightTrajectory, World
from circumsense.sim.avoidance_scenarios import multi_ring_config
from circumsense.sim.scenario import tilted_normal
from circumsense.sim.world import TISSUE_ALBEDO
from support.configs import mechanism_config

CONFIGS: dict[str, Config] = {"default": load_config(), "multi": multi_ring_config()}
#: The multi-ring robot calibrated on the tissue itself (``[tissue]`` the calibration target) with its
#: sensors recessed (no near branch): the ring a controller test wants, where SAFE tissue inside the
#: calibrated band leaves obstacle points (with the shipped ``[tissue]`` range a unit is SAFE only
#: beyond its band).
CONFIGS["multi_tissue"] = mechanism_config(CONFIGS["multi"])


def straight_rays(config: Config) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cable lengths of the straight robot and every unit's ray origin (n_units, 3) and direction (n_units, 3)."""
    robot = Robot(config.segments)
    layout = SensorLayout.from_config(config)
    q = robot.straight_cable_lengths()
    p, o = layout.rays_world(robot.T_world_disk(q, layout.disks))
    return q, p, o


#: The disks' axis of the straight robot, world frame: a plate leans along it.
Z_STRAIGHT = np.array([0.0, 0.0, 1.0])
APPROACH_FROM_MM = 6.0
APPROACH_MM_S = 20.0


def arrival_s(gaps_mm: Sequence[float | None], from_mm: float | None = APPROACH_FROM_MM,
              speed_mm_s: float = APPROACH_MM_S) -> float:
    """When the last plate reaches its gap, s."""
    if from_mm is None:
        return 0.0
    return max([(from_mm - g) / speed_mm_s for g in gaps_mm if g is not None and g < from_mm], default=0.0)


def plates(config: Config, gaps_mm: Sequence[float | None], *, albedo: float = TISSUE_ALBEDO,
           tilt_deg: float = 0.0, radius_mm: float = 2.0, from_mm: float | None = APPROACH_FROM_MM,
           speed_mm_s: float = APPROACH_MM_S) -> World:
    """One plate per unit with a gap (None: nothing in front of that unit): from ``from_mm`` at
    ``speed_mm_s`` to the unit's gap along its ray, then held (``from_mm`` None: at the gap from the start)."""
    _, p, o = straight_rays(config)
    surfaces = []
    for u, g in enumerate(gaps_mm):
        if g is None:
            continue
        start = float(g) if from_mm is None else max(float(from_mm), float(g))
        surfaces.append(MovingPlate(p[u], tilted_normal(o[u], Z_STRAIGHT, math.radians(tilt_deg)),
                                    (lambda t, g=float(g), s=start: max(g, s - speed_mm_s * t)),
                                    radius_mm=radius_mm, albedo=albedo, direction=o[u]))
    return World(tuple(surfaces))


def source(config_name: str, world: World, seed: int, electronics: ElectronicsParams | None = None) -> SimSource:
    """A straight robot's simulated ring (probe on, no motion capture) in ``world``.

    ``electronics`` changes the noise (spike rate, ...), not the units: their gains are drawn from the
    seed with the default gain parameters either way, so :func:`calibration` still fits them.
    """
    config = CONFIGS[config_name]
    robot = Robot(config.segments)
    motion = Motion(robot, StraightTrajectory(tuple(s.length_mm for s in config.segments)))
    return SimSource(config, world, motion, seed=seed, mocap=None, electronics=electronics)


@cache
def calibration(config_name: str, seed: int) -> Calibration:
    """The stage calibration of seed ``seed``'s units (the one a simulated session uses)."""
    return source(config_name, World(), seed).stage_calibration()[1]


def run(config_name: str, world: World, seed: int, seconds: float, electronics: ElectronicsParams | None = None
        ) -> tuple[Pipeline, list[MapUpdate], list[Truth]]:
    """``seconds`` of frames from the simulated ring through a pipeline calibrated on its own stage."""
    sim = source(config_name, world, seed, electronics)
    pipe = Pipeline(CONFIGS[config_name], calibration(config_name, seed))
    updates, truths = [], []
    for frame, truth in sim.frames(seconds):
        updates.append(pipe.step(frame))
        truths.append(truth)
    return pipe, updates, truths


def warm_up_frames(config: Config) -> int:
    """Frames after which every window of the pipeline holds only readings of the scene: the Tukey
    window, then the moving average over its outputs, then the exit dwell of the zone decision."""
    f = config.filter
    return f.iqr_window + f.ma_window + config.zones.release_samples


def settled_zones(config_name: str, gaps_mm: Sequence[float | None], seed: int, seconds: float = 1.0,
                  electronics: ElectronicsParams | None = None, **plate_kw: float | None) -> np.ndarray:
    """Zones (n_frames, n_units) reported over ``seconds`` after the plates arrived at ``gaps_mm`` and the
    warm-up, the plates held there.

    Checks first that the simulator really put each unit at its gap (so a test's premise holds).
    """
    config = CONFIGS[config_name]
    kw = {k: v for k, v in plate_kw.items() if k in ("from_mm", "speed_mm_s")}
    warm = round(arrival_s(gaps_mm, **kw) * config.rate_hz) + warm_up_frames(config)
    _, updates, truths = run(config_name, plates(config, gaps_mm, **plate_kw), seed,
                             seconds + warm / config.rate_hz, electronics)
    want = np.array([np.inf if g is None else g for g in gaps_mm])
    np.testing.assert_allclose(truths[warm].gap_mm, want, atol=1e-9)
    return np.array([u.zones for u in updates[warm:]])
