"""What a ``sim://`` port simulates: one scene grammar (the ``scene=`` URL option and its options).

=========  ==============================================================================================
``demo``   (the default) the demo's plates approaching every unit in turn while the robot bends
           slowly (:func:`~circumsense.sim.scenario.demo_scenario`)
``plate``  a plate facing one unit, held at a gap (or approaching it, then held); the robot straight
``tube``   the robot straight on the axis of a tube (a lumen) of inner diameter ``bore_mm``: every
           unit sees ``bore_mm / 2 -`` its sleeve radius
``stage``  a displacement stage: a flat target at normal incidence in front of every unit (or of
           one), moved by the application to the distances it asks for (:class:`SimStage`)
=========  ==============================================================================================

Scene options (each only with the scenes named; units are 0-based, in configuration order)::

    unit=U          plate, stage   the unit the plate faces (plate default 0); stage: only that unit
                                   has a target (default: every unit)
    gap_mm=G        plate, stage   plate: the gap it holds, mm (required); stage: where the stage
                                   starts, mm (default 0: at contact)
    albedo=A        all but demo   the surface's absolute diffuse albedo at 900 nm, 0 < A <= 1
                                   (default 0.35, the calibration target's)
    tilt_deg=T      plate          tilt of the plate about the axis perpendicular to the unit's ray
                                   and to the ring's axis, 0 <= T <= 80 (default 0: normal incidence);
                                   the gap along the ray stays G
    from_mm=F       plate          start at F mm and move to G at ``speed_mm_s``, then hold
    speed_mm_s=V    plate, stage   plate: approach speed (required with from_mm); stage: travel
                                   speed (default 5 mm/s)
    bore_mm=D       tube           inner diameter, mm (required; at least every ring's sleeve diameter)

Geometry: the plate and the tube are fixed in the world where the straight robot puts them at
t = 0, so a robot moved by cable commands (:class:`CableCommands`) sees the gaps change; the
stage's targets follow their units (a bench clamps the robot to the stage). The plate is a disc
of :data:`PLATE_RADIUS_MM` centred on its unit's ray: with the default ring no other unit's ray
meets it.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from circumsense.config import Config
from circumsense.errors import ConfigError
from circumsense.kinematics import Robot
from circumsense.messages import FloatArray
from circumsense.sensing import SensorLayout
from circumsense.sim.motion import Motion, StraightTrajectory
from circumsense.sim.scenario import demo_scenario, tilted_normal
from circumsense.sim.world import TISSUE_ALBEDO, MovingPlate, World, cast_plane

SCENES = ("demo", "plate", "tube", "stage")
#: Which scene options each scene takes.
SCENE_OPTIONS: dict[str, tuple[str, ...]] = {
    "demo": (),
    "plate": ("unit", "gap_mm", "albedo", "tilt_deg", "from_mm", "speed_mm_s"),
    "tube": ("bore_mm", "albedo"),
    "stage": ("unit", "gap_mm", "albedo", "speed_mm_s"),
}
#: Every scene option (the URL keys).
SCENE_KEYS = ("unit", "gap_mm", "albedo", "tilt_deg", "from_mm", "speed_mm_s", "bore_mm")
#: Radius of the plate of ``scene=plate``, mm (the demo's plates are 4 mm; smaller keeps it off the
#: neighbours' rays at any tilt up to 80° on small rings).
PLATE_RADIUS_MM = 3.0
#: Default travel speed of the simulated stage, mm/s (a small motorised linear stage).
STAGE_SPEED_MM_S = 5.0
_MAX_TILT_DEG = 80.0
_MAX_GAP_MM = 1000.0
MAX_BORE_MM = 1000.0  #: the widest simulated tube, mm


@dataclass(frozen=True)
class SceneSpec:
    """A parsed scene (see the module docstring); None: the option was not given."""

    kind: str = "demo"
    unit: int | None = None
    gap_mm: float | None = None
    albedo: float | None = None
    tilt_deg: float | None = None
    from_mm: float | None = None
    speed_mm_s: float | None = None
    bore_mm: float | None = None

    def given(self) -> tuple[str, ...]:
        """The scene options set (URL keys)."""
        return tuple(f.name for f in fields(self) if f.name != "kind" and getattr(self, f.name) is not None)


def _bad(key: str, value: str, expected: str) -> ConfigError:
    return ConfigError(f"sim:// option {key}={value!r}: expected {expected}")


def _number(key: str, value: str, expected: str, ok: Callable[[float], bool]) -> float:
    try:
        x = float(value)
    except ValueError:
        raise _bad(key, value, expected) from None
    if not (math.isfinite(x) and ok(x)):
        raise _bad(key, value, expected)
    return x


def parse_scene_option(key: str, value: str) -> Any:
    """The value of one scene option ``key=value`` (a URL key of :data:`SCENE_KEYS` or ``scene``).

    Raises
    ------
    ConfigError
        One line naming the option, the value and what was expected.
    """
    if key == "scene":
        if value not in SCENES:
            raise _bad(key, value, " or ".join(f'"{s}"' for s in SCENES))
        return value
    if key == "unit":
        if not value.isdigit():
            raise _bad(key, value, "a unit index, an integer >= 0 (0-based, configuration order)")
        return int(value)
    if key == "gap_mm":
        return _number(key, value, f"a gap in mm, 0 <= G <= {_MAX_GAP_MM:g}", lambda x: 0 <= x <= _MAX_GAP_MM)
    if key == "from_mm":
        return _number(key, value, f"a start gap in mm, 0 <= F <= {_MAX_GAP_MM:g}",
                       lambda x: 0 <= x <= _MAX_GAP_MM)
    if key == "albedo":
        return _number(key, value, "an absolute diffuse albedo, 0 < A <= 1 (the calibration target: 0.35)",
                       lambda x: 0 < x <= 1)
    if key == "tilt_deg":
        return _number(key, value, f"a tilt in degrees, 0 <= T <= {_MAX_TILT_DEG:g}",
                       lambda x: 0 <= x <= _MAX_TILT_DEG)
    if key == "speed_mm_s":
        return _number(key, value, "a speed in mm/s, 0 < V <= 1000", lambda x: 0 < x <= 1000)
    if key == "bore_mm":
        return _number(key, value, f"an inner diameter in mm, 0 < D <= {MAX_BORE_MM:g}",
                       lambda x: 0 < x <= MAX_BORE_MM)
    raise ConfigError(f"sim:// option {key!r}: not a scene option (known: scene, {', '.join(SCENE_KEYS)})")


def check_scene(spec: SceneSpec) -> None:
    """Options that belong to the scene, and the ones it needs (before any configuration is known)."""
    allowed = SCENE_OPTIONS[spec.kind]
    for key in spec.given():
        if key not in allowed:
            takes = [s for s in SCENES if key in SCENE_OPTIONS[s]]
            value = getattr(spec, key)
            raise ConfigError(f"sim:// option {key}={value:g} applies to scene="
                              f"{' or scene='.join(takes)}, not scene={spec.kind}")
    if spec.kind == "plate":
        if spec.gap_mm is None:
            raise ConfigError("sim:// scene=plate: expected gap_mm=G, the gap the plate holds (mm)")
        if (spec.from_mm is None) != (spec.speed_mm_s is None):
            given, missing = ("from_mm", "speed_mm_s") if spec.from_mm is not None else ("speed_mm_s", "from_mm")
            raise ConfigError(f"sim:// scene=plate: {given} given without {missing}: an approach needs both "
                              "(from_mm=F&speed_mm_s=V)")
    if spec.kind == "tube" and spec.bore_mm is None:
        raise ConfigError("sim:// scene=tube: expected bore_mm=D, the tube's inner diameter (mm)")


def check_scene_against(spec: SceneSpec, config: Config) -> None:
    """What only the configuration can tell: the unit exists, the robot fits in the tube."""
    if spec.unit is not None and spec.unit >= config.n_units:
        raise ConfigError(f"sim:// option unit={spec.unit}: expected a unit index 0..{config.n_units - 1} "
                          f"({config.n_units} units in {config.source})")
    if spec.kind == "tube" and spec.bore_mm is not None:
        widest = max(r.sleeve_diameter_mm for r in config.rings)
        if spec.bore_mm < widest:
            raise ConfigError(f"sim:// option bore_mm={spec.bore_mm:g}: expected at least the widest sleeve "
                              f"diameter, {widest:g} mm ({config.source}): the robot must fit in the tube")


class CableCommands:
    """Where the simulated robot's cable lengths come from when something commands them.

    ``follow(read)`` makes the robot take, at every frame, the cable lengths ``read()`` returns
    (a perfect actuator: the robot has exactly the commanded cables); ``follow(None)`` hands the
    robot back to its scene's trajectory. Thread-safe: a UDP thread may feed it.
    """

    def __init__(self, n_cables: int) -> None:
        self.n_cables = n_cables
        self._lock = threading.Lock()
        self._read: Callable[[], FloatArray] | None = None

    def follow(self, read: Callable[[], Any] | None) -> None:
        with self._lock:
            self._read = read

    @property
    def active(self) -> bool:
        return self._read is not None

    def current(self) -> FloatArray | None:
        """The commanded cable lengths now, mm, shape (n_cables,), or None (not commanded / unusable)."""
        with self._lock:
            read = self._read
        if read is None:
            return None
        q = np.asarray(read(), dtype=np.float64).reshape(-1)
        if q.shape != (self.n_cables,) or not np.all(np.isfinite(q)):
            return None  # the actuation input validates; a bad value keeps the scene's trajectory
        return q


@dataclass(frozen=True)
class CommandedMotion(Motion):
    """A :class:`Motion` whose true cables are the commanded ones while :attr:`commands` is active."""

    commands: CableCommands = field(default_factory=lambda: CableCommands(0))

    def true_cable_lengths(self, t_s: float) -> FloatArray:
        q = self.commands.current()
        return super().true_cable_lengths(t_s) if q is None else q


class SimStage:
    """A simulated motorised displacement stage: :meth:`move_to` a distance, the target travels there.

    The stage's clock is the simulated device's (frame ``seq`` is at ``seq / rate_hz`` s). A move
    starts at the next frame the device will produce and travels at ``speed_mm_s``; frames already
    produced keep the position they were taken at.

    Parameters
    ----------
    start_mm : float
        Initial distance, mm.
    speed_mm_s : float
        Travel speed, mm/s.
    rate_hz : float
        Frame rate of the device, Hz.
    next_seq : callable
        The sequence number of the next frame the device will produce.
    """

    def __init__(self, start_mm: float, speed_mm_s: float, rate_hz: float, next_seq: Callable[[], int]) -> None:
        self.speed_mm_s = float(speed_mm_s)
        self.rate_hz = float(rate_hz)
        self._next_seq = next_seq
        # Moves (t_start_s, from_mm, to_mm), oldest first; a new move is appended whole (the device's
        # thread reads while the application's thread commands), the oldest dropped past a few.
        self._moves: tuple[tuple[float, float, float], ...] = ((-math.inf, float(start_mm), float(start_mm)),)
        self._arrival_seq = 0

    def position_at(self, t_s: float) -> float:
        """The stage's distance at simulated time ``t_s``, mm."""
        moves = self._moves
        t0, a, b = moves[0]
        for m in moves[1:]:
            if m[0] > t_s:
                break
            t0, a, b = m
        step = self.speed_mm_s * (t_s - t0)
        return b if step >= abs(b - a) - 1e-6 else a + math.copysign(step, b - a)

    def position_mm(self, seq: int) -> float:
        """The stage's distance when frame ``seq`` was (or will be) taken, mm."""
        return self.position_at(seq / self.rate_hz)

    @property
    def target_mm(self) -> float:
        """Where the stage is going (or stands), mm."""
        return self._moves[-1][2]

    def move_to(self, distance_mm: float) -> int:
        """Start moving to ``distance_mm`` from the next frame on; returns the first frame ``seq``
        taken with the stage at the target.

        Raises
        ------
        ConfigError
            A distance that is not a finite number 0..1000 mm.
        """
        d = float(distance_mm)
        if not (math.isfinite(d) and 0.0 <= d <= _MAX_GAP_MM):
            raise ConfigError(f"stage distance = {distance_mm!r}: expected a finite number 0..{_MAX_GAP_MM:g} mm")
        seq = self._next_seq()
        t0 = seq / self.rate_hz
        here = self.position_at(t0)
        self._moves = (*self._moves[-7:], (t0, here, d))
        self._arrival_seq = seq + max(0, math.ceil(abs(d - here) / self.speed_mm_s * self.rate_hz - 1e-9))
        return self._arrival_seq

    def arrived(self, seq: int) -> bool:
        """True when frame ``seq`` was taken with the stage at its (latest) target."""
        return seq >= self._arrival_seq


@dataclass(frozen=True)
class StageTargets:
    """The stage's flat targets: one at normal incidence on each of ``units``' rays at the stage's
    distance, following its unit (a :class:`~circumsense.sim.world.Surface`; the rays passed to
    :meth:`intersect` must be every unit's, in order)."""

    stage: SimStage
    units: tuple[int, ...]
    albedo: float = TISSUE_ALBEDO
    radius_mm: float = PLATE_RADIUS_MM

    def intersect(self, t_s: float, p_world: FloatArray, o_world: FloatArray
                  ) -> tuple[FloatArray, FloatArray, FloatArray]:
        n = p_world.shape[0]
        s = self.stage.position_at(t_s)
        gap, cos_inc = np.full(n, np.inf), np.zeros(n)
        for u in self.units:
            d, c = cast_plane(p_world[u] + s * o_world[u], -o_world[u], p_world, o_world, self.radius_mm)
            nearer = d < gap
            gap = np.where(nearer, d, gap)
            cos_inc = np.where(nearer, c, cos_inc)
        return gap, cos_inc, np.full(n, self.albedo)


@dataclass(frozen=True)
class Scene:
    """A built scene: the world and motion a :class:`~circumsense.sim.source.SimSource` runs, the
    commands that can move the robot, and the stage (``scene=stage`` only)."""

    spec: SceneSpec
    world: World
    motion: CommandedMotion
    commands: CableCommands
    stage: SimStage | None = None


def _approach(from_mm: float, gap_mm: float, speed_mm_s: float) -> Callable[[float], float]:
    """Gap of a plate moving from ``from_mm`` to ``gap_mm`` at ``speed_mm_s``, then holding, mm."""
    travel_s = abs(gap_mm - from_mm) / speed_mm_s

    def standoff(t_s: float) -> float:
        if t_s >= travel_s:
            return gap_mm
        return from_mm + math.copysign(speed_mm_s * max(t_s, 0.0), gap_mm - from_mm)

    return standoff


def _straight_motion(config: Config, commands: CableCommands) -> CommandedMotion:
    robot = Robot(config.segments)
    return CommandedMotion(robot, StraightTrajectory(tuple(s.length_mm for s in config.segments)),
                           commands=commands)


def build_scene(config: Config, spec: SceneSpec, seed: int, *, rate_hz: float | None = None,
                next_seq: Callable[[], int] | None = None) -> Scene:
    """The world and motion of ``spec`` for ``config``'s robot.

    Parameters
    ----------
    config : Config
    spec : SceneSpec
    seed : int
        The demo's draws (approach gaps and speeds).
    rate_hz : float, optional
        Frame rate (the stage's clock); default ``config.rate_hz``.
    next_seq : callable, optional
        The next frame's sequence number (the stage's clock); required for ``scene=stage``.

    Raises
    ------
    ConfigError
        An option the configuration contradicts (:func:`check_scene_against`).
    """
    check_scene(spec)
    check_scene_against(spec, config)
    commands = CableCommands(config.n_cables_total)
    albedo = TISSUE_ALBEDO if spec.albedo is None else spec.albedo
    if spec.kind == "demo":
        world, motion, _schedule = demo_scenario(config, seed)
        commanded = CommandedMotion(motion.robot, motion.trajectory, motion.encoder_noise_mm, commands=commands)
        return Scene(spec, world, commanded, commands)
    motion = _straight_motion(config, commands)
    layout = SensorLayout.from_config(config)
    T0 = motion.robot.T_world_disk(motion.robot.straight_cable_lengths(), list(layout.disks))
    p0, o0 = layout.rays_world(T0)
    if spec.kind == "plate":
        u = 0 if spec.unit is None else spec.unit
        gap = float(spec.gap_mm) if spec.gap_mm is not None else 0.0
        if spec.from_mm is not None and spec.speed_mm_s is not None:
            standoff = _approach(spec.from_mm, gap, spec.speed_mm_s)
        else:
            def standoff(t_s: float) -> float:
                return gap
        z_disk = T0[layout.ring_of_unit[u], :3, 2]
        normal = tilted_normal(o0[u], z_disk, math.radians(spec.tilt_deg or 0.0))
        plate = MovingPlate(anchor_mm=p0[u], normal=normal, standoff_mm=standoff, radius_mm=PLATE_RADIUS_MM,
                            albedo=albedo, direction=o0[u])
        return Scene(spec, World((plate,)), motion, commands)
    if spec.kind == "tube":
        from circumsense.sim.lumens import Tube

        assert spec.bore_mm is not None  # check_scene
        # the straight robot's backbone is the world z axis: the tube is coaxial with it
        tube = Tube((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 0.5 * spec.bore_mm, albedo=albedo)
        return Scene(spec, World((tube,)), motion, commands)
    # stage
    if next_seq is None:
        raise ConfigError("scene=stage needs the device's frame counter (build_scene(next_seq=...))")
    stage = SimStage(0.0 if spec.gap_mm is None else spec.gap_mm,
                     STAGE_SPEED_MM_S if spec.speed_mm_s is None else spec.speed_mm_s,
                     config.rate_hz if rate_hz is None else rate_hz, next_seq)
    units: Sequence[int] = range(layout.n_units) if spec.unit is None else (spec.unit,)
    return Scene(spec, World((StageTargets(stage, tuple(units), albedo),)), motion, commands, stage)
