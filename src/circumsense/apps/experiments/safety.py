"""Experiments section ``safety``: the false-safe audit (docs/experiments.md, "Safety").

The map's promise is that a unit never says ``SAFE`` where the tissue is inside the warning
distance. This section sweeps the cases where that promise is hardest to keep and counts unit-frames
against the simulator's truth:

- true gap 0-3 mm, contact included (0, 0.1, 0.2, 0.3, 0.5 mm ...): the near branch, where the
  reading falls again toward contact;
- reflectance across the configuration's ``[tissue]`` range (albedo 0.2-0.6 against the 0.35
  calibration target by default) and tilt 0, 30 and 45 degrees: tissue unlike the calibration target;
- a plate held still from the first frame (start-up against tissue), approaching from 4 mm (after
  0.5 s there, past the ring's start) and retreating to 4 mm at 1 and 20 mm/s, on two seeds
  (different units: gains, dark levels, noise).

Each run puts one plate in front of one unit (the others see nothing) and calibrates the units on
their own simulated stage (from contact, as ``circumsense demo`` does). Counted for the plated unit,
frame by frame against its true gap at that frame:

- ``false_safe_frames``: truth within the warning distance, reported ``SAFE`` (the target: 0 in
  every cell);
- ``under_severity_frames``: truth within the intrusion distance, reported ``WARNING``;
- ``unknown_frames``: truth within the intrusion distance, reported ``UNKNOWN`` (not false-safe:
  the unit said it cannot tell);
- the price, ``false_warning_fraction``: of the frames whose truth is beyond the warning distance,
  the share reported ``WARNING`` or ``INTRUSION`` (per reflectance).

``--quick`` runs every gap, the two ends of the reflectance range, 0 and 45 degrees, one seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cache
from typing import Any

import numpy as np

from circumsense import session
from circumsense.apps.experiments import faults
from circumsense.apps.experiments.base import ExperimentContext, SectionResult, md_table
from circumsense.calibration import Calibration
from circumsense.config import Config, ZoneConfig
from circumsense.kinematics import Robot
from circumsense.messages import Zone
from circumsense.pipeline import Pipeline
from circumsense.sensing import SensorLayout
from circumsense.session import Step
from circumsense.sim.motion import Motion, StraightTrajectory
from circumsense.sim.scenario import tilted_normal
from circumsense.sim.source import SimFrameSource, SimSource
from circumsense.sim.world import TISSUE_ALBEDO, MovingPlate, World

GAPS_MM = (0.0, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.3, 1.6, 2.0, 2.5, 3.0)
TILTS_DEG = (0.0, 30.0, 45.0)
FAR_MM = 4.0  #: where approaches start and retreats end
HOLD_S = 1.0  #: static runs, and the hold at the end of an approach / the start of a retreat
#: An approach starts after the plate has waited this long at FAR_MM: the ring has passed its start
#: (the 16-frame fingerprint check, full filters) and the approach meets a unit that reports. (Started
#: at the first frame, a 20 mm/s approach crossed the warning distance at 0.1 s, while every unit was
#: still unknown, and the audit's fast approaches tested the start-up, not the approach.)
LEAD_S = 0.5
#: The faults the audit runs too (the optical and connector faults of a unit that lies).
AUDITED_FAULTS = (*faults.SENSOR_KINDS, *faults.HOST_KINDS)
#: Approach speeds of the speed-limit runs, mm/s, and where their price's slow approaches start, mm.
SPEEDS_MM_S = (20.0, 35.0, 50.0, 100.0)
SPEED_GAPS_MM = (0.1, 0.5)  #: where those approaches end: at contact (past the peak) and just past it
PRICE_FROM_MM = 6.0
MOTIONS: tuple[tuple[str, float], ...] = (("static", 0.0), ("approaching", 1.0), ("approaching", 20.0),
                                         ("retreating", 1.0), ("retreating", 20.0))


def albedos(config: Config, quick: bool) -> tuple[float, ...]:
    """Absolute albedos across ``[tissue]``'s reflectance range (the calibration target's is 0.35)."""
    lo = config.tissue.reflectance_min_rel * TISSUE_ALBEDO
    hi = config.tissue.reflectance_max_rel * TISSUE_ALBEDO
    if quick:
        return (round(lo, 4), round(hi, 4))
    return tuple(round(a, 4) for a in (lo, TISSUE_ALBEDO, hi))


def tilts(config: Config, quick: bool) -> tuple[float, ...]:
    top = config.tissue.max_tilt_deg
    return tuple(t for t in ((0.0, 45.0) if quick else TILTS_DEG) if t <= top + 1e-9)


@dataclass(frozen=True)
class Cell:
    gap_mm: float
    albedo: float
    tilt_deg: float
    motion: str
    speed_mm_s: float
    seed: int
    far_mm: float = FAR_MM  #: where an approach starts and a retreat ends

    def standoff(self, t_s: float) -> float:
        """The plate's true distance from its unit at ``t_s``, mm."""
        if self.motion == "static":
            return self.gap_mm
        if self.motion == "approaching":
            return max(self.gap_mm, self.far_mm - self.speed_mm_s * max(0.0, t_s - LEAD_S))
        return min(self.far_mm, self.gap_mm + self.speed_mm_s * max(0.0, t_s - HOLD_S))

    @property
    def duration_s(self) -> float:
        if self.motion == "static":
            return HOLD_S
        lead = LEAD_S if self.motion == "approaching" else 0.0
        return lead + abs(self.far_mm - self.gap_mm) / self.speed_mm_s + HOLD_S


class _Counter:
    """Counts one unit's frames by truth and reported zone (the module docstring's counts)."""

    wants_truth = True

    def __init__(self, unit: int, intrusion_mm: float, warning_mm: float) -> None:
        self.unit, self.intrusion_mm, self.warning_mm = unit, intrusion_mm, warning_mm
        self.frames = self.false_safe = self.under_severity = self.unknown = self.safe_in_intrusion = 0
        self.beyond_warning = self.false_warning = self.beyond_not_safe = 0
        self.safe_down_to_mm = math.inf  # the smallest true gap the unit was reported safe at

    def on_step(self, step: Step) -> None:
        if step.frame is None or step.update is None or step.truth is None:
            return
        truth = float(step.truth.gap_mm[self.unit])
        zone = int(step.update.zones[self.unit])
        self.frames += 1
        if zone == Zone.SAFE:
            self.safe_down_to_mm = min(self.safe_down_to_mm, truth)
        if truth <= self.warning_mm:
            self.false_safe += zone == Zone.SAFE
        else:
            self.beyond_warning += 1
            self.false_warning += zone in (Zone.WARNING, Zone.INTRUSION)
            self.beyond_not_safe += zone != Zone.SAFE
        if truth <= self.intrusion_mm:
            self.safe_in_intrusion += zone == Zone.SAFE
            self.under_severity += zone == Zone.WARNING
            self.unknown += zone == Zone.UNKNOWN

    def close(self) -> None:
        return None


@cache
def _calibration(config: Config, seed: int) -> Calibration:
    return _sim(config, World(), seed).stage_calibration()[1]


def _sim(config: Config, world: World, seed: int) -> SimSource:
    robot = Robot(config.segments)
    motion = Motion(robot, StraightTrajectory(tuple(s.length_mm for s in config.segments)))
    return SimSource(config, world, motion, seed, mocap=None)


def run_cell(config: Config, cell: Cell, unit: int = 0) -> dict[str, Any]:
    """One run: a plate in front of ``unit`` moving as ``cell`` says; the counts of that unit."""
    robot = Robot(config.segments)
    layout = SensorLayout.from_config(config)
    T = robot.T_world_disk(robot.straight_cable_lengths(), layout.disks)
    p, o = layout.rays_world(T)
    normal = tilted_normal(o[unit], T[layout.ring_of_unit[unit], :3, 2], math.radians(cell.tilt_deg))
    plate = MovingPlate(p[unit], normal, cell.standoff, radius_mm=3.0, albedo=cell.albedo, direction=o[unit])
    sim = _sim(config, World((plate,)), cell.seed)
    counter = _Counter(unit, config.zones.intrusion_mm, config.zones.warning_mm)
    session.run(SimFrameSource(sim, frames=round(cell.duration_s * config.rate_hz)),
                Pipeline(config, _calibration(replace(config, zones=ZoneConfig()), cell.seed)), [counter])
    return {"gap_mm": cell.gap_mm, "albedo": cell.albedo, "tilt_deg": cell.tilt_deg, "motion": cell.motion,
            "speed_mm_s": cell.speed_mm_s, "seed": cell.seed, "unit": unit, "frames": counter.frames,
            "false_safe_frames": counter.false_safe, "under_severity_frames": counter.under_severity,
            "unknown_frames": counter.unknown, "beyond_warning_frames": counter.beyond_warning,
            "false_warning_frames": counter.false_warning, "safe_in_intrusion_frames": counter.safe_in_intrusion,
            "beyond_warning_not_safe_frames": counter.beyond_not_safe,
            "safe_down_to_mm": counter.safe_down_to_mm if math.isfinite(counter.safe_down_to_mm) else None}


def speed_limits(config: Config, quick: bool, seed: int) -> dict[str, Any]:
    """How fast an approach the zones keep up with: the darkest, most tilted tissue of ``[tissue]`` (where
    the thresholds sit at their own distances, with no margin) approaching to contact at each of
    :data:`SPEEDS_MM_S`, with ``zones.max_approach_mm_s`` as configured and set to that speed; and what
    the setting costs: the smallest true gap a unit still reports safe at on a slow (1 mm/s) approach from
    6 mm, of calibration tissue and of the darkest tissue (median over the ring's units; None: never safe,
    where the lead takes the warning distance past the end of the calibrated band)."""
    seeds = (seed,) if quick else (seed, seed + 1)
    dark, tilt = albedos(config, quick=True)[0], tilts(config, quick=True)[-1]
    rows = []
    for speed in SPEEDS_MM_S:
        for setting in dict.fromkeys((config.zones.max_approach_mm_s, speed)):
            cfg = replace(config, zones=replace(config.zones, max_approach_mm_s=setting))
            for gap in SPEED_GAPS_MM:
                runs = [run_cell(cfg, Cell(gap, dark, tilt, "approaching", speed, s), unit=u)
                        for s in seeds for u in range(config.n_units)]
                rows.append({"speed_mm_s": speed, "gap_mm": gap, "max_approach_mm_s": setting,
                             "lead_mm": cfg.zones.lead_mm(cfg.filter.fast_window, cfg.rate_hz), "runs": len(runs),
                             **{k: sum(r[k] for r in runs) for k in ("false_safe_frames", "safe_in_intrusion_frames",
                                                                     "under_severity_frames", "unknown_frames")}})
    price = []
    for setting in dict.fromkeys((config.zones.max_approach_mm_s, *SPEEDS_MM_S)):
        cfg = replace(config, zones=replace(config.zones, max_approach_mm_s=setting))
        row: dict[str, Any] = {"max_approach_mm_s": setting,
                               "lead_mm": cfg.zones.lead_mm(cfg.filter.fast_window, cfg.rate_hz)}
        for name, albedo, tilt_deg in (("calibration_tissue", TISSUE_ALBEDO, 0.0), ("darkest_tissue", dark, tilt)):
            runs = [run_cell(cfg, Cell(0.5, albedo, tilt_deg, "approaching", 1.0, seed, far_mm=PRICE_FROM_MM),
                             unit=u) for u in range(config.n_units)]
            safe_to = [math.inf if r["safe_down_to_mm"] is None else r["safe_down_to_mm"] for r in runs]
            median = float(np.median(safe_to))
            row[f"{name}_safe_down_to_mm"] = median if math.isfinite(median) else None  # None: never safe
        price.append(row)
    return {"approaches": rows, "warning_distance": price, "albedo": dark, "tilt_deg": tilt}


def cells(config: Config, quick: bool, seed: int) -> list[Cell]:
    seeds = (seed,) if quick else (seed, seed + 1)
    return [Cell(g, a, t, m, v, s) for s in seeds for a in albedos(config, quick) for t in tilts(config, quick)
            for g in GAPS_MM for m, v in MOTIONS]


def audit(config: Config, quick: bool, seed: int, progress: Any = None) -> dict[str, Any]:
    """The ``safety`` results: totals, the price per reflectance and every cell with its conditions."""
    todo = cells(config, quick, seed)
    rows = []
    for i, cell in enumerate(todo):
        rows.append(run_cell(config, cell, unit=i % config.n_units))
        if progress is not None and i % 20 == 0:
            progress(i / len(todo))
    total = {k: sum(r[k] for r in rows) for k in ("frames", "false_safe_frames", "under_severity_frames",
                                                  "unknown_frames")}
    # The lying units of the faults section (chosen without the detectors in mind), with nothing in
    # view and with calibration tissue held inside the warning distance: their false safes count too.
    fault_rows = [{"kind": kind, "scene": scene, "seed": seed,
                   "false_safe_frames": faults.run_fault(config, kind, seed, scene)["false_safe_frames"]}
                  for kind in AUDITED_FAULTS for scene in faults.SCENES]
    total["false_safe_frames"] += sum(r["false_safe_frames"] for r in fault_rows)
    price = {}
    for a in albedos(config, quick):
        mine = [r for r in rows if r["albedo"] == a]
        beyond = sum(r["beyond_warning_frames"] for r in mine)
        price[f"{a:g}"] = sum(r["false_warning_frames"] for r in mine) / beyond if beyond else math.nan
    return {**total, "false_warning_fraction": price, "cells": rows, "faults": fault_rows,
            "speed": speed_limits(config, quick, seed),
            "cells_with_false_safe": sum(r["false_safe_frames"] > 0 for r in rows),
            "tissue": {"reflectance_min_rel": config.tissue.reflectance_min_rel,
                       "reflectance_max_rel": config.tissue.reflectance_max_rel,
                       "max_tilt_deg": config.tissue.max_tilt_deg}}


def _mm(value: float | None) -> str:
    return "never" if value is None else f"{value:.2f}"


def run(ctx: ExperimentContext) -> SectionResult:
    """The ``safety`` section of ``circumsense experiments``."""
    res = audit(ctx.config, ctx.quick, ctx.seed, lambda f: ctx.progress("safety", f))
    ctx.progress("safety", 1.0)
    rows = [[a, f] for a, f in res["false_warning_fraction"].items()]
    md = ["## Safety: the false-safe audit", "",
          f"{len(res['cells'])} runs (gap 0-3 mm x reflectance x tilt x static / approaching / retreating at 1 and "
          f"20 mm/s), {res['frames']} unit-frames, default zones (warning {ctx.config.zones.warning_mm:g} mm, "
          f"intrusion {ctx.config.zones.intrusion_mm:g} mm), `[tissue]` reflectance "
          f"{res['tissue']['reflectance_min_rel']:.3g}-{res['tissue']['reflectance_max_rel']:.3g} x the target's, "
          f"tilt up to {res['tissue']['max_tilt_deg']:g} deg.", "",
          md_table(["figure", "unit-frames"], [
              ["false safe (truth within warning, reported safe)", res["false_safe_frames"]],
              ["cells with a false safe", res["cells_with_false_safe"]],
              ["false safe during the faults " + ", ".join(AUDITED_FAULTS)
               + " (nothing in view, tissue within warning)",
               sum(r["false_safe_frames"] for r in res["faults"])],
              ["under severity (truth within intrusion, reported warning)", res["under_severity_frames"]],
              ["unknown (truth within intrusion)", res["unknown_frames"]],
              ["frames", res["frames"]]]),
          "The price: of the frames whose true gap is beyond the warning distance, the share reported "
          "warning or intrusion, per albedo:", "", md_table(["albedo", "false warning fraction"], rows),
          "", f"How fast: the darkest tissue (albedo {res['speed']['albedo']:g}, {res['speed']['tilt_deg']:g} deg) "
          "approaching to 0.1 and 0.5 mm, with `zones.max_approach_mm_s` as configured and set to the speed:", "",
          md_table(["speed mm/s", "to mm", "max_approach_mm_s", "lead mm", "runs", "false safe",
                    "safe within intrusion", "under severity"],
                   [[r["speed_mm_s"], r["gap_mm"], r["max_approach_mm_s"], f"{r['lead_mm']:.2f}", r["runs"],
                     r["false_safe_frames"],
                     r["safe_in_intrusion_frames"], r["under_severity_frames"]] for r in res["speed"]["approaches"]]),
          "", "Its price: on a 1 mm/s approach from 6 mm, the smallest true gap still reported safe (median of "
          "the units; never: the warning distance plus the lead lies beyond the calibrated band):",
          "", md_table(["max_approach_mm_s", "lead mm", "calibration tissue safe down to mm",
                        "darkest tissue safe down to mm"],
                       [[r["max_approach_mm_s"], f"{r['lead_mm']:.2f}", _mm(r["calibration_tissue_safe_down_to_mm"]),
                         _mm(r["darkest_tissue_safe_down_to_mm"])] for r in res["speed"]["warning_distance"]])]
    return SectionResult(results={"safety": res}, report_md="\n".join(md) + "\n")
