"""``circumsense demo``: the whole system on the simulator, no hardware."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from circumsense.viz.viewer_cli import add_viewer_options, sink_from_args


def add_parser(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "demo", help="run the whole system on the simulator (no hardware needed)",
        description="Calibrate a simulated ring on a simulated displacement stage, then run Algorithm 1 while "
        "obstacles approach the ring from several directions and the robot bends. Shows a live status and "
        "writes summary.json, map.png and timeseries.png into --out.")
    p.add_argument("--seconds", type=float, default=20.0, help="simulated duration, s (default 20)")
    p.add_argument("--fast", action="store_true", help="run as fast as possible instead of in real time")
    p.add_argument("--seed", type=int, default=0, help="seed of the scenario and of every noise source")
    p.add_argument("--config", type=Path, default=None, help="configuration TOML (default: the paper's robot)")
    p.add_argument("--out", type=Path, default=Path("demo-out"), help="output folder (default demo-out)")
    p.add_argument("--model", choices=("logistic3", "logistic4"), default="logistic4",
                   help="calibration model fitted on the stage (default logistic4)")
    p.add_argument("--quiet", action="store_true", help="no live status")
    add_viewer_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from circumsense.config import load_config
    from circumsense.demo import run_demo
    from circumsense.errors import ConfigError
    from circumsense.status import TerminalStatus

    if args.seconds <= 0:
        raise ConfigError(f"--seconds = {args.seconds}: expected a duration > 0 s")
    config = load_config(args.config)
    sink = sink_from_args(args, config)
    status = TerminalStatus(config.unit_names(), enabled=not args.quiet)
    print(f"circumsense demo: {config.source}, {config.n_units} units, {args.seconds:g} s "
          f"{'as fast as possible' if args.fast else 'in real time'}, seed {args.seed}")
    print("calibrating each unit on the simulated displacement stage (60 points) ...")
    try:
        result = run_demo(config, seconds=args.seconds, fast=args.fast, seed=args.seed, out_dir=args.out,
                          model=args.model, on_update=status.update, on_step=None if sink is None else sink.on_step)
    finally:
        if sink is not None:
            sink.close(wait=args.viewer == "web")
    s = result.summary
    rmse = s["rmse_mm"]["overall"]
    lat = s["intrusion_latency_ms"]
    intr = s["intrusions"]
    fc = s["frame_compute_ms"]
    print()
    print(f"ranging RMSE vs motion capture: {rmse:.3f} mm over {s['rmse_mm']['n_samples']} in-range samples")
    print(f"intrusions: {intr['detected']} of {intr['true']} detected, {intr['missed']} missed; "
          f"false intrusion onsets: {s['false_intrusion_onsets']}")
    if lat["n"]:
        print(f"intrusion latency: p50 {lat['p50']:.1f} ms, p95 {lat['p95']:.1f} ms (paper: 185 ± 22 ms)")
    print(f"pipeline compute per frame: p50 {fc['p50']:.3f} ms, p99 {fc['p99']:.3f} ms")
    print("wrote " + ", ".join(str(p) for p in result.files.values()))
    sys.stdout.flush()
    return 0
