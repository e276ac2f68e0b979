"""Experiments section ``faults``: a faulty unit or link must never be reported ``SAFE``.

Every fault runs on its own, from 1.0 s to 2.0 s, in two scenes:

- ``empty``: nothing in front of the ring, so every healthy unit reports ``SAFE`` -- a fault that
  goes unnoticed is reported as safe;
- ``tissue``: a plate of calibration tissue approaching unit 0 from 5 mm at 4 mm/s and held at
  1.5 mm from 0.875 s: inside the warning distance for the whole fault, so a fault that makes the
  unit read farther shows as a false safe.

The faults (unit 0, or the whole ring or link):

- the link and input faults of :mod:`circumsense.sim.faults` (``dead``, ``stuck``, ``saturation``,
  ``disconnected``, ``ambient_flash``, ``link_stall``, ``corruption``), applied to the frames;
- the optical faults of :mod:`circumsense.sim.sensor_faults` inside the simulated signal chain
  (``dead_led``, ``fouled_window``, ``gain_drift`` -- down 30 % over 0.5 s, by the emitter's
  efficiency -- ``gain_drift_current`` -- the same through a sagging LED current -- ``stuck_mid``,
  ``intermittent``, ``led_stuck_on``), with their default parameters;
- ``swapped_calibration``: the host runs with the calibration entries of units 0 and 1 exchanged,
  for the whole run (also with the tissue in front of unit 1: ``tissue_u1``);
- ``flicker``: a lamp on the whole ring, PWM-dimmed at 1000.2 Hz (0.3 V peak to peak at the output:
  nearly in step with the frames, a bias lit - dark cannot cancel), each unit converted in its own slot.

Each faulty run is compared frame by frame with the same run without the fault (same seeds). A
unit's data is *corrupt* on a frame while its fault lasts (a dead input is blind even where its 0
happens to agree with an empty scene) -- except for the faults whose harm shows in the data
(:data:`DATA_KINDS`): an ambient flash, a flicker and an intermittent connector are corrupt where the reading
differs from the fault-free one by more than :data:`CORRUPT_COUNTS`; a drift where the clearance
the map reports (the near end of the gap interval, ``gap_min_mm``: what the zones and a controller
use) lies beyond the true gap by more than ``zones.hysteresis_mm`` (after any rescale by the
host); a swapped calibration is corrupt on every frame. Reported per fault and scene:

- ``corrupt_frames``: affected unit-frames with corrupt data (0: the fault did not change what
  the host sees -- an ambient flash that lit - dark cancels, a drift with nothing in view); for a
  link fault, the host's reports while no frame came (its polls);
- ``zones_on_corrupt_frames``: how those unit-frames were reported (``safe``, ``warning``,
  ``unknown``, ``intrusion``);
- ``time_to_unknown_ms``: from the first corrupt frame to the first report with an affected unit
  ``UNKNOWN`` (None: never unknown, or never corrupt);
- ``safe_reported_during_fault``: an affected unit reported ``SAFE`` while its data had been
  corrupt for more than 50 ms; ``safe_before_unknown_ms``: the longest it was reported ``SAFE``
  on corrupt data;
- ``false_safe_frames``: unit-frames whose true gap was within the warning distance and that were
  reported ``SAFE`` (every unit, the whole run; the target is 0);
- ``clearance_far_frames``: affected unit-frames, not ``UNKNOWN``, whose clearance lies beyond the
  true gap by more than the hysteresis (the interval no longer holds the gap; the target is 0);
  ``point_gap_far_frames``: those whose point estimate ``gap_mm`` errs toward far of the fault-free
  run's by more than the hysteresis (context: the point estimate holds only on calibration-like
  tissue with the unit as calibrated);
- ``recovered_ms``: after the fault clears, the first report with every unit as in the fault-free
  run (None: not within the run -- a swapped calibration does not clear);
- ``reason``: why the affected unit was first reported ``UNKNOWN``.

The host polls the pipeline every 5 ms between frames, as a session loop with a read timeout
does. The top-level figures of a fault are the worst of its two scenes.

``faults_beyond`` (:func:`run_beyond`): the optical faults this ring cannot observe (a film on the
face, an emitter losing efficiency at its normal current, a phototransistor stuck at a current below
the dark check's limit), swept past their defaults, with the
tissue held at 1.5 and 1.9 mm -- calibration tissue and the darkest of ``[tissue]`` -- to show where the
interval stops holding the gap: a weakened optical path reads like darker tissue, so the darkness
the interval admits is the only margin.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cache
from typing import Any

import numpy as np

from circumsense import session
from circumsense.apps.experiments.base import ExperimentContext, SectionResult, quiet_health_log
from circumsense.calibration import Calibration
from circumsense.config import Config
from circumsense.kinematics import Robot
from circumsense.messages import MapUpdate, Zone
from circumsense.pipeline import Pipeline
from circumsense.session import Step
from circumsense.sim.electronics import ElectronicsParams
from circumsense.sim.faults import FAULT_KINDS, UNIT_FAULT_KINDS, Fault, FaultySource
from circumsense.sim.motion import Motion, StraightTrajectory
from circumsense.sim.scenes import SceneSpec, build_scene
from circumsense.sim.sensor_faults import SENSOR_FAULT_PARAMS, SensorFault, swapped_calibration
from circumsense.sim.source import SimSource
from circumsense.sim.world import TISSUE_ALBEDO, World

T_FAULT_S, T_CLEAR_S, T_END_S = 1.0, 2.0, 3.0
POLL_S = 0.005
DEADLINE_S = 0.05  #: unknown within 50 ms
#: A reading this far from the fault-free run's is corrupt (the simulated noise is ~1 count).
CORRUPT_COUNTS = 6.0
SCENES = ("empty", "tissue")
#: The tissue scene: calibration tissue approaching unit 0, then held inside the warning distance.
TISSUE_SCENE = SceneSpec("plate", unit=0, gap_mm=1.5, from_mm=5.0, speed_mm_s=4.0)
#: A swapped calibration also runs with the tissue in front of the other unit of the pair.
SWAP_SCENES = (*SCENES, "tissue_u1")
#: Faults the host may compensate (a drift rescaled by the LED current) or that leave the readings as
#: they are (a swap): their data is corrupt when the gap errs toward far, not when the counts change.
GAP_ONLY_KINDS = ("gain_drift", "gain_drift_current", "swapped_calibration")
#: Faults whose harm shows in the data (a flash lit - dark may cancel, a connector closed again, a drift
#: the host rescales): corrupt where the data differs from the fault-free run's. Every other fault makes
#: the unit blind or wrong for as long as it lasts, even where its reading happens to agree.
DATA_KINDS = ("ambient_flash", "intermittent", "flicker", *GAP_ONLY_KINDS)
#: The darkest tissue of the default ``[tissue]`` range (albedo; the calibration target is 0.35).
DARK_ALBEDO = 0.2
SENSOR_KINDS = ("dead_led", "fouled_window", "gain_drift", "gain_drift_current", "stuck_mid", "intermittent",
                "led_stuck_on")
HOST_KINDS = ("swapped_calibration",)
#: A lamp flickering on the whole ring: PWM-dimmed at ~1 kHz, 0.3 V peak to peak at the output, nearly in
#: step with the 100 Hz frames (the case lit - dark leaves a slowly drifting bias in: docs/safety.md).
LIGHT_KINDS = ("flicker",)
FLICKER_V, FLICKER_HZ = 0.3, 1000.2
#: Every fault this section runs, in report order.
KINDS = (*FAULT_KINDS, *SENSOR_KINDS, *HOST_KINDS, *LIGHT_KINDS)


def _sensor_fault(kind: str) -> SensorFault:
    if kind == "gain_drift":
        return SensorFault("gain_drift", 0, T_FAULT_S, T_CLEAR_S, change=-0.3, over_s=0.5)
    if kind == "gain_drift_current":
        return SensorFault("gain_drift", 0, T_FAULT_S, T_CLEAR_S, change=-0.3, over_s=0.5, cause="current")
    return SensorFault(kind, 0, T_FAULT_S, T_CLEAR_S)


def _affected(config: Config, kind: str) -> np.ndarray:
    affected = np.zeros(config.n_units, dtype=bool)
    if kind in UNIT_FAULT_KINDS or kind in SENSOR_KINDS:
        affected[0] = True
    elif kind == "swapped_calibration":
        affected[:2] = True
    else:
        affected[:] = True
    return affected


@dataclass
class _Record:
    """One run's frames: per frame seq, each unit's reading, gap, zone and truth."""

    wants_truth = True
    readings: dict[int, np.ndarray] = field(default_factory=dict)
    gaps: dict[int, np.ndarray] = field(default_factory=dict)
    clearances: dict[int, np.ndarray] = field(default_factory=dict)
    steps: list[tuple[float, int | None, MapUpdate, np.ndarray | None]] = field(default_factory=list)

    def on_step(self, step: Step) -> None:
        if step.update is None:
            return
        seq = None if step.frame is None else step.frame.seq
        truth = None if step.truth is None else np.asarray(step.truth.gap_mm, dtype=np.float64)
        if step.frame is not None:
            self.readings[step.frame.seq] = np.asarray(step.frame.readings_counts, dtype=np.float64)
            self.gaps[step.frame.seq] = np.asarray(step.update.gap_mm, dtype=np.float64)
            self.clearances[step.frame.seq] = np.asarray(step.update.gap_min_mm, dtype=np.float64)
        self.steps.append((step.t_s, seq, step.update, truth))

    def close(self) -> None:
        return None


def _run(config: Config, kind: str | None, scene: str, seed: int, calibration: Calibration | None = None,
         leds: bool | None = None, sensor_fault: SensorFault | None = None) -> tuple[_Record, Calibration]:
    """One session of ``scene`` with fault ``kind`` (None: fault-free; ``sensor_fault`` overrides the
    optical fault's parameters); the calibration it used."""
    motion: Motion
    if scene.startswith("tissue"):
        spec = replace(TISSUE_SCENE, unit=1) if scene == "tissue_u1" else _beyond_scene(scene)
        built = build_scene(config, spec, seed)
        world, motion = built.world, built.motion
    else:
        world = World()
        motion = Motion(Robot(config.segments), StraightTrajectory(tuple(s.length_mm for s in config.segments)))
    faults = [sensor_fault] if sensor_fault is not None else [_sensor_fault(kind)] if kind in SENSOR_KINDS else []
    electronics = ElectronicsParams(flicker_v=FLICKER_V, flicker_hz=FLICKER_HZ, flicker_from_s=T_FAULT_S,
                                    flicker_until_s=T_CLEAR_S) if kind == "flicker" else None
    sim = SimSource(config, world, motion, seed, mocap=None, sensor_faults=faults, leds=leds, electronics=electronics)
    if calibration is None:
        calibration = sim.stage_calibration(seed=seed)[1]
    host_calibration = swapped_calibration(calibration, 0, 1) if kind == "swapped_calibration" else calibration
    link = [Fault(kind, T_FAULT_S, T_CLEAR_S, unit_channels=(config.unit_channels[0],),
                  magnitude=1.0 if kind == "corruption" else math.nan)] if kind in FAULT_KINDS else []
    source = FaultySource(sim, link, frames=round(T_END_S * config.rate_hz), seed=seed, poll_s=POLL_S)
    record = _Record()
    session.run(source, Pipeline(config, host_calibration), [record])
    return record, calibration


def _score(config: Config, kind: str, clean: _Record, faulty: _Record) -> dict[str, Any]:
    affected = _affected(config, kind)
    hyst = config.zones.hysteresis_mm
    warning = config.zones.warning_mm
    corrupt_since: dict[int, float] = {}  # unit -> time its current corrupt run began
    corrupt_frames = 0
    first_corrupt: float | None = None
    t_unknown: float | None = None
    reason: str | None = None
    safe_during = False
    safe_on_corrupt_s = 0.0
    false_safe = 0
    recovered: float | None = None
    corrupt_now = np.zeros(config.n_units, dtype=bool)
    clearance_far = point_far = 0
    zone_counts = dict.fromkeys(("safe", "warning", "unknown", "intrusion"), 0)
    clean_zone_by_seq = {seq: u.zones for _, seq, u, _ in clean.steps if seq is not None}
    link = kind in ("link_stall", "corruption")
    for t, seq, update, truth in faulty.steps:
        z = update.zones
        far_of_truth = np.zeros(config.n_units, dtype=bool)
        if seq is not None and truth is not None and seq in faulty.clearances:
            with np.errstate(invalid="ignore"):  # NaN (unknown, or no estimate): not far
                far_of_truth = affected & (faulty.clearances[seq] - truth > hyst) & (z != Zone.UNKNOWN)
            clearance_far += int(far_of_truth.sum())
        if kind == "swapped_calibration":  # a swapped curve is wrong on every frame
            corrupt_now = affected.copy()
        elif kind not in DATA_KINDS:  # blind or wrong while the fault lasts, whatever the unit reads
            corrupt_now = affected & (T_FAULT_S <= t < T_CLEAR_S)
        elif seq is not None:  # compare the frame's data with the fault-free run's
            ref_r, ref_g = clean.readings.get(seq), clean.gaps.get(seq)
            if ref_r is None or ref_g is None:
                corrupt_now = affected.copy()
            else:
                r, g = faulty.readings[seq], faulty.gaps[seq]
                off = np.abs(np.nan_to_num(r, nan=-1e9) - np.nan_to_num(ref_r, nan=-1e9)) > CORRUPT_COUNTS
                # toward far: a larger gap, or none where the clean run had one (NaN: no estimate at all)
                with np.errstate(invalid="ignore"):
                    far = np.isfinite(ref_g) & ~np.isnan(g) & (np.minimum(g, 1e9) - ref_g > hyst)
                point_far += int((affected & far).sum())
                if kind in GAP_ONLY_KINDS:  # once wrong, a drifted gain stays wrong until the fault clears
                    corrupt_now = (far_of_truth & (t >= T_FAULT_S)) | (corrupt_now & (t < T_CLEAR_S))
                else:
                    corrupt_now = affected & (off | far)
        if seq is not None or link:  # a link fault leaves only the polls: they stand for the lost frames
            corrupt_frames += int(corrupt_now.sum())
            for zz in z[corrupt_now].tolist():
                zone_counts[Zone(zz).name.lower()] += 1
        if seq is not None and truth is not None:
            false_safe += int(((truth <= warning) & (z == Zone.SAFE)).sum())
        for u in np.flatnonzero(affected).tolist():
            if corrupt_now[u]:
                corrupt_since.setdefault(u, t)
            else:
                corrupt_since.pop(u, None)
        if corrupt_since and first_corrupt is None:
            first_corrupt = min(corrupt_since.values())
        if corrupt_since and (seq is not None or link) and (z[affected] == Zone.UNKNOWN).any():
            t_unknown = t if t_unknown is None else t_unknown
            # the last reason given while the data is corrupt (past a start-up check, the fault's own)
            reason = next((r for r, a, zz in zip(update.reasons, affected, z, strict=False)
                           if a and zz == Zone.UNKNOWN and r), reason)
        for u, since in corrupt_since.items():
            if z[u] == Zone.SAFE:
                safe_on_corrupt_s = max(safe_on_corrupt_s, t - since + POLL_S)
                safe_during |= t - since > DEADLINE_S
        if t >= T_CLEAR_S and recovered is None and seq is not None and seq in clean_zone_by_seq \
                and np.array_equal(z, clean_zone_by_seq[seq]):
            recovered = t

    def ms(x: float | None) -> float | None:
        return None if x is None else round(1000.0 * x, 3)

    return {
        "corrupt_frames": corrupt_frames,
        "zones_on_corrupt_frames": zone_counts,
        "time_to_unknown_ms": ms(None if t_unknown is None or first_corrupt is None else t_unknown - first_corrupt),
        "safe_reported_during_fault": safe_during,
        "safe_before_unknown_ms": ms(safe_on_corrupt_s),
        "false_safe_frames": false_safe,
        "clearance_far_frames": clearance_far,
        "point_gap_far_frames": point_far,
        "recovered_ms": ms(None if recovered is None else recovered - T_CLEAR_S),
        "reason": reason,
    }


@cache  # the safety audit runs the same faults as this section: one run serves both (read-only)
def run_fault(config: Config, kind: str, seed: int, scene: str = "empty", leds: bool | None = None
              ) -> dict[str, Any]:
    """Fault ``kind`` in ``scene`` against the fault-free run; the figures of the module docstring.

    ``leds`` False runs a ring without LED switching (protocol v2): no lit - dark, no LED current.
    """
    if kind not in KINDS:
        raise ValueError(f"fault kind {kind!r}: expected one of {', '.join(KINDS)}")
    if scene not in SWAP_SCENES:
        raise ValueError(f"scene {scene!r}: expected one of {', '.join(SWAP_SCENES)}")
    with quiet_health_log():  # what the checks say is scored into the result's ``reason``
        clean, calibration = _run(config, None, scene, seed, leds=leds)
        faulty, _ = _run(config, kind, scene, seed, calibration, leds=leds)
    return _score(config, kind, clean, faulty)


#: The sweep of ``faults_beyond``: films that absorb (no backscatter to hide them) and drifts past the
#: default 30 %, each from 1.0 s to 2.0 s on unit 0.
BEYOND_FAULTS = (
    *(SensorFault("fouled_window", 0, T_FAULT_S, T_CLEAR_S, transmission=x, backscatter=0.0)
      for x in (0.5, 0.3, 0.2, 0.1)),
    *(SensorFault("gain_drift", 0, T_FAULT_S, T_CLEAR_S, change=c, over_s=0.5) for c in (-0.3, -0.6)),
    # a phototransistor stuck at a constant current below the bright-dark limit: lit = dark, "nothing in view";
    # the dark-level check sees it unless it sits within health.dark_shift_max_counts of the unit's own dark
    *(SensorFault("stuck_mid", 0, T_FAULT_S, T_CLEAR_S, level_counts=x) for x in (12.0, 20.0, 150.0)),
)
#: Its scenes: the tissue held at gap_mm with albedo (calibration target 0.35; the darkest of [tissue] 0.2).
BEYOND_SCENES = {"tissue": (1.5, TISSUE_ALBEDO), "tissue_far": (1.9, TISSUE_ALBEDO),
                 "tissue_dark": (1.5, DARK_ALBEDO), "tissue_dark_far": (1.9, DARK_ALBEDO)}


def _beyond_scene(scene: str) -> SceneSpec:
    gap_mm, albedo = BEYOND_SCENES[scene]
    return replace(TISSUE_SCENE, gap_mm=gap_mm, albedo=albedo)


def _fault_label(f: SensorFault) -> str:
    params = " ".join(f"{k}={getattr(f, k):g}" if isinstance(getattr(f, k), float) else f"{k}={getattr(f, k)}"
                      for k in SENSOR_FAULT_PARAMS[f.kind])
    return f"{f.kind} {params}"


def run_beyond(config: Config, seed: int, faults: tuple[SensorFault, ...] = BEYOND_FAULTS,
               scenes: tuple[str, ...] = tuple(BEYOND_SCENES)) -> list[dict[str, Any]]:
    """``faults_beyond`` (module docstring): per fault and scene, how unit 0 was reported while the
    fault lasted and whether its clearance still held the true gap."""
    rows = []
    with quiet_health_log():
        for scene in scenes:
            clean, calibration = _run(config, None, scene, seed)
            for f in faults:
                faulty, _ = _run(config, f.kind, scene, seed, calibration, sensor_fault=f)
                r = _score(config, f.kind, clean, faulty)
                during = dict.fromkeys(("safe", "warning", "unknown", "intrusion"), 0)
                for t, seq, update, _truth in faulty.steps:
                    if seq is not None and T_FAULT_S <= t < T_CLEAR_S:
                        during[Zone(int(update.zones[0])).name.lower()] += 1
                params = {k: getattr(f, k) for k in SENSOR_FAULT_PARAMS[f.kind]}
                rows.append({"fault": _fault_label(f), "kind": f.kind, "params": params, "scene": scene,
                             "gap_mm": BEYOND_SCENES[scene][0], "albedo": BEYOND_SCENES[scene][1],
                             "zones_during_fault": during, "false_safe_frames": r["false_safe_frames"],
                             "clearance_far_frames": r["clearance_far_frames"],
                             "point_gap_far_frames": r["point_gap_far_frames"]})
    return rows


def _worst(per_scene: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The fault's headline figures: the worst of its scenes."""
    rows = list(per_scene.values())
    times = [r["time_to_unknown_ms"] for r in rows if r["corrupt_frames"]]
    never = any(t is None for t in times)
    recovered = [r["recovered_ms"] for r in rows]
    return {
        "corrupt_frames": sum(r["corrupt_frames"] for r in rows),
        "zones_on_corrupt_frames": {k: sum(r["zones_on_corrupt_frames"][k] for r in rows)
                                    for k in rows[0]["zones_on_corrupt_frames"]},
        "time_to_unknown_ms": None if never or not times else max(times),
        "safe_reported_during_fault": any(r["safe_reported_during_fault"] for r in rows),
        "safe_before_unknown_ms": max(r["safe_before_unknown_ms"] for r in rows),
        "false_safe_frames": sum(r["false_safe_frames"] for r in rows),
        "clearance_far_frames": sum(r["clearance_far_frames"] for r in rows),
        "point_gap_far_frames": sum(r["point_gap_far_frames"] for r in rows),
        "recovered_ms": None if any(x is None for x in recovered) else max(recovered),
        "reason": next((r["reason"] for r in rows if r["reason"]), None),
        "scenes": per_scene,
    }


def run(ctx: ExperimentContext, kinds: tuple[str, ...] = KINDS,
        scene_runner: Callable[[Config, str, int, str], dict[str, Any]] = run_fault,
        beyond_runner: Callable[[Config, int], list[dict[str, Any]]] = run_beyond) -> SectionResult:
    """The ``faults`` section of ``circumsense experiments`` (the same in ``--quick``: ~2 s per fault)."""
    out: dict[str, dict[str, Any]] = {}
    for i, kind in enumerate(kinds):
        ctx.progress("faults", i / len(kinds))
        scenes = SWAP_SCENES if kind == "swapped_calibration" else SCENES
        out[kind] = _worst({scene: scene_runner(ctx.config, kind, ctx.seed, scene) for scene in scenes})
    ctx.progress("faults", 1.0)

    def ms(x: object) -> str:
        return "never" if x is None else f"{x:.0f}"

    md = ["## Faults", "",
          f"Each fault from {T_FAULT_S} s to {T_CLEAR_S} s on unit 0 (or the ring / link), in an empty scene "
          "and with calibration tissue held inside the warning distance of unit 0; each run compared frame by "
          f"frame with the same run without the fault; the host polls every {1000 * POLL_S:.0f} ms. Target: no "
          "false safe; corrupt data unknown within 50 ms.", "",
          "| fault | scene | corrupt unit-frames | time to unknown (ms) | safe on corrupt data (ms) | "
          "false-safe frames | clearance beyond the truth (frames) | point estimate far (frames) | "
          "recovered after (ms) | reason |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    for kind, r in out.items():
        for scene, s in r["scenes"].items():
            t = ms(s["time_to_unknown_ms"]) if s["corrupt_frames"] else "-"
            md.append(f"| {kind} | {scene} | {s['corrupt_frames']} | {t} | {s['safe_before_unknown_ms']:.0f}"
                      f"{' **(over 50)**' if s['safe_reported_during_fault'] else ''} | "
                      f"{'**' + str(s['false_safe_frames']) + '**' if s['false_safe_frames'] else 0} | "
                      f"{s['clearance_far_frames']} | {s['point_gap_far_frames']} | "
                      f"{ms(s['recovered_ms'])} | {s['reason'] or ''} |")
    beyond = beyond_runner(ctx.config, ctx.seed)
    md += ["", "### Beyond what the ring can observe", "",
           "A film that absorbs, or an emitter that loses efficiency at its normal current, changes nothing "
           "this ring can measure (no current, no dark level, no reference reflection): it reads like darker "
           "tissue. The darkness `[tissue]` admits is the only margin. A phototransistor stuck at a current "
           "below `health.dark_max_counts` reads lit = dark, like nothing in view: the dark-level check sees it "
           "move off the unit's own dark level, unless it lands within `health.dark_shift_max_counts` of it. "
           "Unit 0 from 1.0 s to 2.0 s, tissue held inside the warning distance:", "",
           "| fault | tissue gap (mm) | tissue albedo | unit 0 during the fault (safe / warning / intrusion / "
           "unknown frames) | false-safe frames | clearance beyond the truth (frames) |",
           "|---|---|---|---|---|---|"]
    for b in beyond:
        d = b["zones_during_fault"]
        fs = b["false_safe_frames"]
        md.append(f"| {b['fault']} | {b['gap_mm']:g} | {b['albedo']:g} | "
                  f"{d['safe']} / {d['warning']} / {d['intrusion']} / {d['unknown']} | "
                  f"{f'**{fs}**' if fs else 0} | {b['clearance_far_frames']} |")
    md += ["", "A corrupt-frame count of 0 means the host saw the same data as without the fault (lit - dark "
           "cancels a steady ambient flash; a drifting emitter changes nothing with nothing in view). "
           "Stuck, dead, disconnected and intermittent inputs are caught by the pull-up probe, a dead LED by its "
           "current, a stuck detector by its bright dark conversion, all on their first faulted frame; a stalled "
           "link only once its last frame is older than `zones.stale_s`. docs/latency.md.", ""]
    return SectionResult(results={"faults": out, "faults_beyond": beyond}, report_md="\n".join(md))
