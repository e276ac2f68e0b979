"""`circumsense calibrate`: fit calibration points and save the calibration file.

Sub-subcommands: ``fit`` (here). ``record`` (drive a stage and log points) and ``check`` (the
in-situ check in a tube of known bore, :mod:`circumsense.apps.calibrate_check`) are added at the
marked place in :func:`add_parser`.

``calibrate fit`` exit status: 0 every unit fitted; 3 some units failed (the file is written,
with the failed units in it: they read ``unknown`` at run time); 2 a user error, or no unit
fitted (nothing written).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from circumsense.cli.argtypes import path_arg

#: ``calibrate fit`` exit status when some units failed but the file was written.
EXIT_SOME_FAILED = 3
#: The Arduino UNO's 10-bit ADC: the default full scale for readings in counts.
UNO_FULL_SCALE = 1023.0

_EPILOG = """exit status: 0 every unit fitted; 3 some units failed (file written, failed units read unknown
at run time); 2 user error or no unit fitted (nothing written). docs/calibration.md has the models."""


def _full_scale_arg(text: str) -> float | str | None:
    t = text.strip().lower()
    if t == "auto":
        return "auto"
    if t == "none":
        return None
    try:
        x = float(text)
    except ValueError:
        x = math.nan
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a reading > 0, 'auto' or 'none'")
    return x


def _epsilon_arg(text: str) -> float | str:
    if text.strip().lower() == "floor":
        return "floor"
    try:
        x = float(text)
    except ValueError:
        x = math.nan
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a reading (e.g. 0) or 'floor'")
    return x


def _positive_arg(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        x = math.nan
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number > 0")
    return x


def add_parser(sub: Any) -> None:
    from circumsense.calibration.fit import DEFAULT_MAX_SIGMA_MM, MODEL_CHOICES

    p: argparse.ArgumentParser = sub.add_parser(
        "calibrate", help="fit per-unit calibration curves from (distance, reading) points",
        description="Calibrate the sensing units: fit each unit's curve (the paper's logistic, a power-law "
        "tail or a monotone smoothing, or let the data choose) and save a calibration file "
        "(docs/calibration.md).")

    def _no_action(_args: argparse.Namespace) -> int:
        p.print_help()
        return 2

    p.set_defaults(func=_no_action)
    calsub = p.add_subparsers(dest="calibrate_command", metavar="ACTION")

    fit = calsub.add_parser(
        "fit", help="fit POINTS.csv and write the calibration JSON", epilog=_EPILOG,
        description="Fit each unit column of POINTS.csv (columns: distance_mm, then one per unit) and write "
        "the calibration file with every unit, fitted or failed. Prints a table of every unit.")
    fit.add_argument("points", type=path_arg, metavar="POINTS.csv", help="calibration points CSV")
    fit.add_argument("--model", choices=MODEL_CHOICES, default="logistic3",
                     help="logistic3: the paper's (epsilon fixed, see --epsilon); logistic4: epsilon fitted; "
                     "power_law: V = a (d + delta)^b + c; monotone_spline: a monotone smoothing; auto: every "
                     "model, the lowest held-out error wins per unit (default: %(default)s)")
    fit.add_argument("--epsilon", type=_epsilon_arg, default="floor", metavar="VALUE|floor",
                     help="logistic3's fixed epsilon: a reading (0: the paper's eq. 6 exactly) or 'floor', the "
                     "median of the 5 farthest samples (default: %(default)s)")
    fit.add_argument("--out", type=path_arg, required=True, metavar="CALIB.json",
                     help="calibration file to write (an existing one needs --force)")
    fit.add_argument("--force", action="store_true", help="overwrite an existing calibration file")
    fit.add_argument("--plot", type=path_arg, metavar="FIT.png", help="also save a figure of points, curves, bands")
    fit.add_argument("--max-sigma-mm", type=_positive_arg, default=DEFAULT_MAX_SIGMA_MM, metavar="MM",
                     help="valid band: where the implied distance uncertainty is <= this, mm "
                     "(default: %(default)s)")
    fit.add_argument("--full-scale", type=_full_scale_arg, default=argparse.SUPPRESS, metavar="N|auto|none",
                     help="largest reading the sensor can output: readings at it are clipped and left out, "
                     "the band stays below it; 'auto': a plateau of identical maxima, if any (default: 1023, "
                     "the Arduino UNO, for --reading-unit counts; auto otherwise)")
    fit.add_argument("--unit", action="append", metavar="NAME", dest="units",
                     help="fit only this unit column (repeatable; default: every column)")
    fit.add_argument("--reading-unit", default="counts", help="unit of the readings (default: %(default)s)")
    fit.add_argument("--source", default="", help="free-text provenance, e.g. 'bench stage, 2026-05-01'")
    fit.set_defaults(func=_run_fit)

    # --- `calibrate record` goes here (another engineer): -------------------------------
    from circumsense.apps.calibrate_record import add_record_parser

    add_record_parser(calsub)  # writes a POINTS.csv that `fit` reads
    from circumsense.apps.calibrate_check import add_check_parser

    add_check_parser(calsub)  # checks (and corrects) a calibration in a tube of known bore
    # -------------------------------------------------------------------------------------


def _g(x: float | None, fmt: str = ".4g") -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, fmt)


def _params_text(u: Any) -> str:
    p = u.curve.params_dict()
    if u.model == "monotone_spline":
        g = p["gap_mm"]
        return f"{len(g)} knots, {g[0]:.3g}-{g[-1]:.3g} mm"
    return " ".join(f"{k}={v:.5g}" for k, v in p.items())


def format_table(calibration: Any) -> str:
    """One line per unit (fitted or failed), then its parameters; with ``--model auto`` a second table
    of every unit's candidate models side by side."""
    import numpy as np

    unit = calibration.reading_unit
    w = max(12, *(len(u.name) + 1 for u in calibration.units))
    head = (f"{'unit':<{w}} {'status':<6} {'model':<15} {'R2':>8} {'band mm':>13} {'band ' + unit:>19} "
            f"{'sd best-edge':>13}  notes")
    lines = [head]
    for u in calibration.units:
        if not u.ok:
            lines.append(f"{u.name:<{w}} {'failed':<6} {'-':<15} {'-':>8} {'-':>13} {'-':>19} {'-':>13}  {u.reason}")
            continue
        b = u.band
        grid = np.linspace(b.gap_near_mm, b.gap_far_mm, 201)
        best = float(np.nanmin(u.sigma_gap_mm(grid)))
        notes = []
        if u.near_field is not None:
            nf = u.near_field
            notes.append(f"near field: peak {nf.peak_gap_mm:.3g} mm ({nf.peak_reading:.4g}), contact "
                         f"{nf.contact_reading:.4g}; fitted beyond {u.excluded_near_mm:.3g} mm")
        elif u.near_branch == 2:
            notes.append("near branch unknown")
        if u.n_clipped:
            clip = f" (clip to {u.clip_gap_mm:.3g} mm)" if u.clip_gap_mm is not None else ""
            notes.append(f"{u.n_clipped} clipped point(s) left out{clip}")
        lines.append(
            f"{u.name:<{w}} {'ok':<6} {u.model:<15} {u.r2:>8.5f} {b.gap_near_mm:>6.3g}-{b.gap_far_mm:<6.3g} "
            f"{b.v_low:>9.5g}-{b.v_high:<9.5g} {best:>6.2g}-{u.sigma_gap_mm_at_band:<6.2g}  {'; '.join(notes)}")
        lines.append(f"{'':<{w}} {_params_text(u)}")
    if any(len(u.candidates) > 1 for u in calibration.units):
        lines += ["", _candidates_table(calibration, w)]
    return "\n".join(lines)


def _candidates_table(calibration: Any, w: int) -> str:
    from circumsense.calibration.fit import CV_FOLDS, MODELS

    cell = 30
    lines = [f"candidates: held-out {CV_FOLDS}-fold error in mm (R2, band mm); * chosen",
             f"{'unit':<{w}} " + " ".join(f"{m:<{cell}}" for m in MODELS)]
    why = []
    for u in calibration.units:
        if not u.candidates:
            continue
        by_model = {c.model: c for c in u.candidates}
        cells = []
        for m in MODELS:
            c = by_model.get(m)
            if c is None:
                text = "-"
            elif c.band_mm is None:
                text = "no band" if c.r2 is not None else "failed"
            else:
                text = (f"{'*' if c.chosen else ''}{_g(c.cv_rmse_mm, '.3g')} ({_g(c.r2, '.5f')}, "
                        f"{c.band_mm[0]:.3g}-{c.band_mm[1]:.3g})")
            cells.append(f"{text:<{cell}}")
        lines.append(f"{u.name:<{w}} " + " ".join(cells))
        chosen = [c for c in u.candidates if c.chosen]
        if chosen:
            why.append(f"{u.name}: {chosen[0].model}: {chosen[0].reason}")
        failed = [f"{c.model}: {c.reason}" for c in u.candidates if c.band_mm is None]
        why += [f"{u.name}:   {f}" for f in failed]
    return "\n".join(lines + why)


def save_plot(calibration: Any, path: Path) -> None:
    """Points, fitted curve and valid band, one subplot per unit (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from circumsense.errors import CalibrationError

    n = len(calibration.units)
    cols = min(n, 4)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.0 * rows), squeeze=False)
    for ax, u in zip(axes.flat, calibration.units, strict=False):
        ax.plot(u.distance_mm, u.reading, ".", ms=4, color="0.3", label="points")
        if u.ok:
            d = np.linspace(float(u.distance_mm.min()), float(u.distance_mm.max()), 400)
            ax.axvspan(u.band.gap_near_mm, u.band.gap_far_mm, color="tab:green", alpha=0.12, label="valid band")
            far = d >= u.excluded_near_mm
            ax.plot(d[far], u.reading_from_gap(d[far]), "-", color="tab:blue", label=f"{u.model}, R²={u.r2:.4f}")
            if u.excluded_near_mm > 0:
                ax.axvline(u.excluded_near_mm, color="tab:red", ls=":", label="near-field peak")
            if calibration.full_scale is not None and u.n_clipped:
                ax.axhline(calibration.full_scale, color="tab:orange", ls="--", lw=0.8, label="full scale")
            ax.set_title(u.name, fontsize=9)
        else:
            ax.set_title(f"{u.name}: failed", fontsize=9, color="tab:red")
        ax.set_xlabel("gap, mm")
        ax.set_ylabel(f"reading, {calibration.reading_unit}")
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=110)
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot write the plot ({exc})") from None
    finally:
        plt.close(fig)


def _run_fit(args: argparse.Namespace) -> int:
    import sys
    import time

    import numpy as np

    from circumsense.calibration import fit_calibration, read_dark_fingerprints, read_led_fingerprints, read_points_csv
    from circumsense.cli.argtypes import check_output_file
    from circumsense.errors import CalibrationError

    check_output_file(args.out, "--out", "calibration file", force=args.force, error=CalibrationError)
    if args.plot is not None:
        check_output_file(args.plot, "--plot", "figure", protected=False, error=CalibrationError)
    if args.epsilon != "floor" and args.model not in ("logistic3", "auto"):
        raise CalibrationError(f"--epsilon {args.epsilon:g} applies to --model logistic3 (and auto's logistic3 "
                               f"candidate), not --model {args.model}")
    distance_mm, readings, names = read_points_csv(args.points)
    led = read_led_fingerprints(args.points, len(names))
    dark = read_dark_fingerprints(args.points, len(names))
    if args.units:
        unknown = [n for n in args.units if n not in names]
        if unknown:
            raise CalibrationError(f"{args.points}: --unit {unknown[0]!r}: no such column (units: {', '.join(names)})")
        if len(set(args.units)) != len(args.units):
            raise CalibrationError(f"--unit {args.units!r}: expected each unit once")
        cols = [names.index(n) for n in args.units]
        readings, names = readings[:, cols], tuple(args.units)
        led = None if led is None else [led[c] for c in cols]
        dark = None if dark is None else [dark[c] for c in cols]
    full_scale = getattr(args, "full_scale", UNO_FULL_SCALE if args.reading_unit == "counts" else "auto")
    t0 = time.perf_counter()
    if sys.stderr.isatty():  # a progress line for a person waiting; logs get the end line's time
        print(f"circumsense: fitting {len(names)} unit(s) x {len(distance_mm)} points (--model {args.model}) ...",
              file=sys.stderr, flush=True)
    try:
        calibration = fit_calibration(distance_mm, np.asarray(readings), names, model=args.model,
                                      max_sigma_mm=args.max_sigma_mm, reading_unit=args.reading_unit,
                                      points_file=args.points, source=args.source, full_scale=full_scale,
                                      epsilon=args.epsilon)
    except CalibrationError as exc:
        hint = " (the default full scale for counts is the UNO's 1023)" if "above full_scale" in str(exc) and \
            not hasattr(args, "full_scale") else ""
        raise CalibrationError(f"{args.points}: {exc}{hint}") from None
    if led is not None:
        calibration = calibration.with_led_fingerprints(led)
    if dark is not None:
        calibration = calibration.with_dark_fingerprints(dark)
    fit_s = time.perf_counter() - t0
    print(format_table(calibration))
    failed = calibration.failed
    if len(failed) == len(calibration):
        raise CalibrationError(f"{args.points}: no unit could be calibrated ({len(failed)} failed, reasons in the "
                               "table above): nothing written")
    calibration.save(args.out)
    fs = "unknown" if calibration.full_scale is None else f"{calibration.full_scale:g}"
    print(f"wrote {args.out} ({len(calibration) - len(failed)} of {len(calibration)} units fitted in {fit_s:.2f} s, "
          f"--model {args.model}; full scale {fs}, saturation {calibration.saturation})")
    if args.plot is not None:
        save_plot(calibration, args.plot)
        print(f"wrote {args.plot}")
    if failed:
        print(f"circumsense: {len(failed)} unit(s) failed and will read unknown: "
              f"{', '.join(u.name for u in failed)}", file=sys.stderr)
        return EXIT_SOME_FAILED
    return 0
