"""Experiment section ``avoidance``: closed-loop obstacle avoidance on the map (issue 7).

For each scenario of :mod:`circumsense.sim.avoidance_scenarios` (curved lumen,
peristaltic bulge, pushed plate) and each run ``i``: the scenario is drawn with
seed ``seed · 1000 + i`` and run twice on the multi-ring robot, with the
controller on and off (off = the command within the actuation limits), with
the same sensors and calibration (the off run reads the sensors too but ignores them: its command
does not read them). Figures per scenario: runs with a contact
(true body clearance <= 0), total time in intrusion (true clearance <= the
intrusion distance, summed over runs), minimum true clearance, tip tracking
error of the commanded motion, controller compute time per frame.

The same again on the darkest tissue of the default ``[tissue]`` range (albedo 0.2,
``avoidance_darkest_tissue``), where the point estimate the controller's remembered points
come from errs far (its ray free space reads the gap interval where it reaches contact).
Quick: 1 run per scenario and tissue (the whole quick run of every section must stay < 1 min);
full: 50, and 20 on the darkest tissue. Runs are spread over up to two worker processes; each
run depends only on its own seed, so the figures do not depend on the
scheduling.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from circumsense.apps.closed_loop import RunResult, calibrate_source, run_closed_loop, summarise
from circumsense.apps.experiments.base import ExperimentContext, SectionResult
from circumsense.kinematics import Robot
from circumsense.sim.avoidance_scenarios import SCENARIOS, make_scenario, multi_ring_config
from circumsense.sim.motion import Motion, StraightTrajectory
from circumsense.sim.source import SimSource
from circumsense.sim.world import World

FULL_RUNS = 50
QUICK_RUNS = 1
#: Runs per scenario on the darkest tissue of the default ``[tissue]`` range (full; quick: QUICK_RUNS).
DARK_RUNS = 20
DARK_ALBEDO = 0.2
DURATION_S = 4.0


def one_run(name: str, run_seed: int, duration_s: float = DURATION_S, albedo: float | None = None
            ) -> tuple[RunResult, RunResult]:
    """Scenario ``name`` drawn with ``run_seed``, with avoidance on and off (same sensors, same calibration);
    ``albedo`` the tissue's (default: the calibration target's)."""
    config = multi_ring_config()
    robot = Robot(config.segments)
    probe = SimSource(config, World(), Motion(robot, StraightTrajectory(tuple(s.length_mm for s in config.segments))),
                      run_seed, mocap=None)
    calib = calibrate_source(probe, config)
    def scenario() -> Any:
        drawn = make_scenario(name, config, run_seed, duration_s)
        if albedo is not None:
            drawn.scene.albedo = albedo
        return drawn

    on = run_closed_loop(config, scenario(), avoidance=True, seed=run_seed, calibration=calib)
    off = run_closed_loop(config, scenario(), avoidance=False, seed=run_seed, calibration=calib)
    return on, off


def _one_run_args(args: tuple[str, int, float, float | None]) -> tuple[RunResult, RunResult]:
    return one_run(*args)


def run_avoidance(runs: int, seed: int, duration_s: float = DURATION_S, workers: int = 1,
                  progress: Any = None, albedo: float | None = None) -> dict[str, Any]:
    """The section's figures: ``{scenario: {...}}`` (see the module docstring); ``albedo`` the tissue's."""
    jobs = [(name, seed * 1000 + i, duration_s, albedo) for name in SCENARIOS for i in range(runs)]
    results: list[tuple[RunResult, RunResult]] = []
    if workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for k, r in enumerate(pool.map(_one_run_args, jobs)):
                results.append(r)
                if progress is not None:
                    progress("avoidance", (k + 1) / len(jobs))
    else:
        for k, job in enumerate(jobs):
            results.append(_one_run_args(job))
            if progress is not None:
                progress("avoidance", (k + 1) / len(jobs))
    out: dict[str, Any] = {}
    for s_i, name in enumerate(SCENARIOS):
        chunk = results[s_i * runs:(s_i + 1) * runs]
        on = summarise([r[0] for r in chunk])
        off = summarise([r[1] for r in chunk])
        out[name] = {
            "runs": runs,
            "collision_free_by_design": True,
            "contacts_on": on["contacts"], "contacts_off": off["contacts"],
            "intrusion_time_s_on": on["intrusion_time_s"], "intrusion_time_s_off": off["intrusion_time_s"],
            "runs_with_intrusion_on": on["runs_with_intrusion"], "runs_with_intrusion_off": off["runs_with_intrusion"],
            "warning_time_s_on": on["warning_time_s"], "warning_time_s_off": off["warning_time_s"],
            "min_clearance_mm_on": on["min_clearance_mm"], "min_clearance_mm_off": off["min_clearance_mm"],
            "median_min_clearance_mm_on": on["median_min_clearance_mm"],
            "median_min_clearance_mm_off": off["median_min_clearance_mm"],
            "tracking_rmse_mm_on": on["tracking_rmse_mm"], "tracking_rmse_mm_off": off["tracking_rmse_mm"],
            "controller_compute_ms_p50": on["compute_ms_p50"], "controller_compute_ms_p99": on["compute_ms_p99"],
            "controller_compute_ms_max": on["compute_ms_max"],
            "duration_s_per_run": duration_s,
        }
    return out


def report_table(res: dict[str, Any]) -> str:
    """The markdown table of :func:`run_avoidance`'s figures."""
    lines = [
        "| scenario | runs | contacts on / off | runs in intrusion on / off | intrusion time on / off (s, total) "
        "| min clearance on / off (mm) | tip tracking RMSE on / off (mm) | controller p50 / p99 (ms) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, r in res.items():
        lines.append(
            f"| {name} | {r['runs']} | {r['contacts_on']} / {r['contacts_off']} | {r['runs_with_intrusion_on']} / "
            f"{r['runs_with_intrusion_off']} | {r['intrusion_time_s_on']:.2f} / {r['intrusion_time_s_off']:.2f} | "
            f"{r['min_clearance_mm_on']:.2f} / {r['min_clearance_mm_off']:.2f} | {r['tracking_rmse_mm_on']:.2f} / "
            f"{r['tracking_rmse_mm_off']:.2f} | {r['controller_compute_ms_p50']:.2f} / "
            f"{r['controller_compute_ms_p99']:.2f} |")
    return "\n".join(lines)


def run(ctx: ExperimentContext) -> SectionResult:
    """Section entry point (see :mod:`circumsense.apps.experiments.base`)."""
    runs = QUICK_RUNS if ctx.quick else FULL_RUNS
    workers = max(1, min(2, os.cpu_count() or 1))
    res = run_avoidance(runs, ctx.seed, workers=workers, progress=lambda n, f: ctx.progress(n, 0.8 * f))
    dark = run_avoidance(QUICK_RUNS if ctx.quick else DARK_RUNS, ctx.seed, workers=workers, albedo=DARK_ALBEDO,
                         progress=lambda n, f: ctx.progress(n, 0.8 + 0.2 * f))
    cfg = multi_ring_config()
    md = "\n".join([
        "## Avoidance: closed loop on the map (issue 7)",
        "",
        f"Robot: 2 segments × 30 mm, {len(cfg.rings)} rings × 8 units ({cfg.n_units} units; "
        "`examples/multi_ring.toml`), 100 Hz. Each run: "
        f"{DURATION_S:g} s, drawn per seed, once with the velocity-damper QP controller (on) and once with the "
        "command executed within the cable limits (off), same sensors and calibration. Contact: true body "
        "clearance <= 0; intrusion: <= 1 mm (summed over runs). Every scenario is designed so that a "
        "collision-free motion exists. No paper figure: the paper stops at the map.",
        "",
        report_table(res),
        "",
        f"### On the darkest tissue of `[tissue]` (albedo {DARK_ALBEDO:g}; the calibration target is 0.35)",
        "",
        "The same scenarios and seeds. The controller's remembered points and its free space along a ray come "
        "from the point estimate `gap_mm`, which errs far on dark tissue, except that a ray whose gap interval "
        "reaches contact gives no free space, and beyond the band its near end for a second after "
        "(docs/avoidance.md).",
        "",
        report_table(dark),
        "",
        f"Controller compute per frame is host time on this machine ({os.cpu_count()} cores, shared).",
    ])
    return SectionResult(results={"avoidance": res, "avoidance_darkest_tissue": dark}, report_md=md + "\n")


__all__ = ["FULL_RUNS", "QUICK_RUNS", "one_run", "report_table", "run", "run_avoidance"]
