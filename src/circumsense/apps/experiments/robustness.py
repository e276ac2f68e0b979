"""Robustness sweep: the ranging error and the zones a user would really see when the surface or the
light differs from the calibration.

Calibration: once, on the simulated stage, at normal incidence on the default target (tissue, albedo
0.35, wet film 0.5, dark, no crosstalk) — what a user does once per ring. Then each condition changes
one thing: surface tilt 0-45°, albedo 0.2-0.6, a dry surface, steady ambient light, lamp flicker
(100 Hz mains harmonic, which aliases to a constant at 100 Hz sampling, and 120 Hz, which aliases to
20 Hz), neighbour crosstalk. The robot is straight; every unit faces its own 4 mm-radius plate, which
comes in from 6 mm and steps nearer across the calibrated band (0.15 s ramps, held 0.6 s per step; the
last 0.3 s of each step are scored, so the filter has settled). Error = the pipeline's gap minus the
true gap along the ray, over frames the unit reports ``IN_RANGE``; ``in_range`` is the share of
scored frames that do (a tilted or dark
surface reads as farther and can drop out of the band). Zones:
``false_safe_frames`` (true gap within ``zones.warning_mm``, reported ``SAFE``: the target is 0 for
every condition inside ``[tissue]``) and the share of frames per zone at each gap.

The ring switches its LEDs one at a time (wire protocol v3), so lit - dark cancels steady ambient
light and no neighbour's LED is on during a unit's conversion: the ambient rows show what is left
(flicker between the dark and the lit conversion), and crosstalk needs a ring whose LEDs share one
line (``make LED_SHARED=1``) or a ring whose LEDs are always on (protocol v2, the rows marked v2:
that ring is calibrated as it runs, LEDs on).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from circumsense import session
from circumsense.apps.experiments.base import ExperimentContext, SectionResult, md_table, pyplot, save_figure
from circumsense.calibration import Calibration
from circumsense.config import Config
from circumsense.kinematics import Robot
from circumsense.messages import RangeStatus, Zone
from circumsense.pipeline import Pipeline
from circumsense.sensing import SensorLayout
from circumsense.session import Step
from circumsense.sim.electronics import ElectronicsParams
from circumsense.sim.motion import Motion, StraightTrajectory
from circumsense.sim.optics import RadiometricResponse
from circumsense.sim.scenario import tilted_normal
from circumsense.sim.source import SimFrameSource, SimSource
from circumsense.sim.world import TISSUE_ALBEDO, MovingPlate, World

HOLD_S = 0.6
SCORE_S = 0.3
RAMP_S = 0.15
LEAD_IN_MM = 6.0


@dataclass(frozen=True)
class Condition:
    """One row of the sweep: what differs from the calibration."""

    group: str
    label: str
    tilt_deg: float = 0.0
    albedo: float = TISSUE_ALBEDO
    wetness: float = 0.5
    electronics: dict[str, float] = field(default_factory=dict)
    leds: bool = True  #: LEDs switched one at a time (protocol v3); False: all on, as protocol v2 rings


def conditions() -> list[Condition]:
    rows = [Condition("tilt", f"{t:g}°", tilt_deg=t) for t in (0.0, 15.0, 30.0, 45.0)]
    rows += [Condition("albedo", f"{a:g}", albedo=a) for a in (0.2, 0.5, 0.6)]
    rows += [Condition("surface", "dry (no specular film)", wetness=0.0)]
    rows += [Condition("ambient", "steady 0.05 V", electronics={"ambient_v": 0.05}),
             Condition("ambient", "steady 0.2 V", electronics={"ambient_v": 0.2}),
             Condition("ambient", "flicker 0.2 V p-p at 100 Hz", electronics={"flicker_v": 0.2, "flicker_hz": 100.0}),
             Condition("ambient", "flicker 0.2 V p-p at 120 Hz", electronics={"flicker_v": 0.2, "flicker_hz": 120.0})]
    rows += [Condition("ambient", "steady 0.2 V, LEDs always on (v2)", electronics={"ambient_v": 0.2}, leds=False)]
    rows += [Condition("crosstalk", "5%, one LED at a time", electronics={"crosstalk": 0.05})]
    rows += [Condition("crosstalk", f"{c:.0%}, LEDs always on (v2)", electronics={"crosstalk": c}, leds=False)
             for c in (0.02, 0.05)]
    return rows


def _world(config: Config, gaps_mm: np.ndarray, tilt_rad: float, albedo: float) -> World:
    robot = Robot(config.segments)
    layout = SensorLayout.from_config(config)
    T = robot.T_world_disk(robot.straight_cable_lengths(), list(layout.disks))
    p, o = layout.rays_world(T)

    def standoff(t_s: float) -> float:
        # Ramps of RAMP_S between levels: a real stage moves, and simultaneous jumps on every unit
        # are what the pipeline's fault detector (rightly) treats as implausible.
        i = min(int(t_s / HOLD_S), gaps_mm.size - 1)
        w = min((t_s - i * HOLD_S) / RAMP_S, 1.0)
        return float(gaps_mm[i] if i == 0 else gaps_mm[i - 1] + w * (gaps_mm[i] - gaps_mm[i - 1]))

    plates = tuple(MovingPlate(anchor_mm=p[u], normal=tilted_normal(o[u], T[layout.ring_of_unit[u], :3, 2], tilt_rad),
                               standoff_mm=standoff, radius_mm=4.0, albedo=albedo, direction=o[u])
                   for u in range(layout.n_units))
    return World(plates)


class _StepScorer:
    """Gap errors and zones of the settled frames of each held gap step (the last ``scored`` of ``per_step``)."""

    wants_truth = True

    def __init__(self, n_steps: int, per_step: int, scored: int, warning_mm: float) -> None:
        self.per_step, self.scored, self.warning_mm = per_step, scored, warning_mm
        self.errs: list[list[float]] = [[] for _ in range(n_steps)]
        self.n_scored = np.zeros(n_steps, dtype=np.int64)
        self.zones = np.zeros((n_steps, 4), dtype=np.int64)  # unit-frames per zone (by Zone value)
        self.false_safe = 0

    def on_step(self, step: Step) -> None:
        update, truth = step.update, step.truth
        if step.frame is None or update is None:
            return
        # a false safe counts on every frame, the ramps too
        self.false_safe += int(((truth.gap_mm <= self.warning_mm) & (update.zones == Zone.SAFE)).sum())
        k, pos = divmod(step.index, self.per_step)
        if pos < self.per_step - self.scored:
            return
        self.n_scored[k] += update.n_units
        ok = update.status == RangeStatus.IN_RANGE
        self.errs[k].extend((update.gap_mm[ok] - truth.gap_mm[ok]).tolist())
        self.zones[k] += np.bincount(update.zones, minlength=4)

    def close(self) -> None:
        return None


def measure(config: Config, calib: Calibration, cond: Condition, gaps_mm: np.ndarray, seed: int
            ) -> dict[str, Any]:
    """Run one condition; errors per gap step and overall figures."""
    motion = Motion(Robot(config.segments), StraightTrajectory(tuple(s.length_mm for s in config.segments)))
    overrides: dict[str, Any] = dict(cond.electronics)
    params = replace(ElectronicsParams(), **overrides)
    # the plates come in from LEAD_IN_MM first (a unit cannot tell which side of its response's peak tissue
    # it starts against is), then step nearer gap by gap
    world = _world(config, np.concatenate([[LEAD_IN_MM], gaps_mm]), math.radians(cond.tilt_deg), cond.albedo)
    source = SimSource(config, world, motion, seed, response=RadiometricResponse(wetness=cond.wetness),
                       electronics=params, mocap=None, leds=cond.leds)
    pipe = Pipeline(config, calib)
    per_step = round(HOLD_S * config.rate_hz)
    scored = round(SCORE_S * config.rate_hz)
    scorer = _StepScorer(gaps_mm.size + 1, per_step, scored, config.zones.warning_mm)
    session.run(SimFrameSource(source, frames=per_step * (gaps_mm.size + 1)), pipe, [scorer])
    scorer.errs, scorer.n_scored, scorer.zones = scorer.errs[1:], scorer.n_scored[1:], scorer.zones[1:]
    errs, n_scored = scorer.errs, scorer.n_scored
    flat = np.array([e for row in errs for e in row])
    n_all = int(n_scored.sum())
    return {
        "group": cond.group, "label": cond.label,
        "rmse_mm": float(np.sqrt(np.mean(flat ** 2))) if flat.size else math.nan,
        "bias_mm": float(flat.mean()) if flat.size else math.nan,
        "in_range": flat.size / n_all if n_all else math.nan,
        "bias_mm_per_gap": [float(np.mean(e)) if e else math.nan for e in errs],
        "in_range_per_gap": [len(e) / n if n else math.nan for e, n in zip(errs, n_scored, strict=True)],
        "false_safe_frames": scorer.false_safe,
        "zone_fraction_per_gap": {Zone(z).name.lower(): [float(scorer.zones[k, z] / max(n_scored[k], 1))
                                                         for k in range(gaps_mm.size)] for z in range(4)},
    }


def run(ctx: ExperimentContext) -> SectionResult:
    cfg = ctx.config
    gaps = np.array([2.4, 1.8, 1.2, 0.8]) if ctx.quick else np.round(np.linspace(2.6, 0.8, 10), 3)
    motion = Motion(Robot(cfg.segments), StraightTrajectory(tuple(s.length_mm for s in cfg.segments)))
    seed = ctx.seed + 7
    calib = {leds: SimSource(cfg, World(), motion, seed, mocap=None, leds=leds).stage_calibration()[1]
             for leds in (True, False)}
    rows = []
    conds = conditions()
    for i, cond in enumerate(conds):
        rows.append(measure(cfg, calib[cond.leds], cond, gaps, seed))
        ctx.progress("robustness", (i + 1) / (len(conds) + 1))
    results: dict[str, Any] = {"robustness": {
        "gaps_mm": gaps.tolist(), "conditions": rows,
        "calibration": "simulated stage, normal incidence, albedo 0.35, wet film 0.5, dark, no crosstalk",
        "reference": "true gap along each unit's ray", "hold_s": HOLD_S, "scored_s": SCORE_S,
    }}
    plt = pyplot()
    groups = ["tilt", "albedo", "ambient", "crosstalk"]
    fig, axes = plt.subplots(1, len(groups), figsize=(12, 3.2), sharey=True)
    base = rows[0]
    for ax, g in zip(axes, groups, strict=True):
        ax.plot(gaps, base["bias_mm_per_gap"], "k--", lw=1, label="reference (0°, 0.35)")
        for r in rows:
            if r["group"] == g and r is not base:
                ax.plot(gaps, r["bias_mm_per_gap"], "o-", ms=3, lw=1, label=r["label"])
        ax.axhline(0.0, color="0.7", lw=0.5)
        ax.set_title(g)
        ax.set_xlabel("true gap, mm")
        ax.legend(fontsize=6)
    axes[0].set_ylabel("bias (estimated - true), mm")
    fig.suptitle("Robustness: calibrated at normal incidence on the default target")
    path = save_figure(fig, ctx.out_dir / "robustness.png")
    def zones_cell(r: dict[str, Any]) -> str:
        """The most frequent zone at each gap, e.g. ``I I W S``."""
        fr = r["zone_fraction_per_gap"]
        return " ".join(max(fr, key=lambda z: fr[z][k])[0].upper() for k in range(gaps.size))

    md = ("## Robustness — the error and the zones a user would see away from the calibration conditions\n\n"
          + md_table(["what changed", "condition", "RMSE, mm", "bias, mm", "in range", "zones by gap",
                      "false-safe frames"],
                     [[r["group"], r["label"], r["rmse_mm"], r["bias_mm"], f"{100 * r['in_range']:.0f} %",
                       zones_cell(r), r["false_safe_frames"]] for r in rows])
          + f"\nGaps {', '.join(f'{g:g}' for g in gaps)} mm, every unit, scored on settled frames against the "
          "true gap (zones: the most frequent at each gap, S safe, W warning, I intrusion, U unknown). The paper "
          "reports no such sweep. A tilted or darker surface returns less light and reads as farther (positive "
          "bias; how much depends on the gap, see the figure); a brighter one as nearer. The zones do not inherit "
          "these biases inside `[tissue]` (default: albedo 0.2-0.6, tilt up to 45°): they are decided for the "
          "darkest, most tilted tissue of the range, so no condition of the range reads safe inside the warning "
          "distance, and calibration tissue reads warning and intrusion farther out than 2 and 1 mm (the price, "
          "docs/design.md). Lit - dark cancels steady ambient light; what flicker leaves is the change between the "
          "dark and the lit conversion; a ring whose LEDs are always on (v2) reads ambient light as nearer. "
          "Crosstalk needs LEDs lit together (v2, or a shared LED line): a neighbour that also sees a wall then "
          "reads as nearer.\n\n"
          "![robustness](robustness.png)\n")
    return SectionResult(results=results, report_md=md, figures=[path])
