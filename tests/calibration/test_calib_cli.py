"""`circumsense calibrate fit` through the real boundary: a subprocess, files on disk."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from circumsense.calibration import LogisticParams, load_calibration, reading_from_gap, write_points_csv


def run(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "circumsense", "calibrate", *map(str, args)],
                          capture_output=True, text=True, timeout=120, check=False)


@pytest.fixture(scope="module")
def points(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = np.linspace(0.0, 5.0, 60)
    rng = np.random.default_rng(1)
    cols = []
    for i in range(4):
        v = reading_from_gap(d, LogisticParams(700.0 + 60 * i, -2.4, 1.9 + 0.05 * i, 28.0))
        if i == 3:  # a near-field peak at 0.6 mm on the last unit
            near = d < 0.6
            v[near] = v[~near][0] * (0.5 + 0.5 * d[near] / 0.6)
        cols.append(v + rng.normal(0, 1.0, d.size))
    p = tmp_path_factory.mktemp("cli") / "points.csv"
    write_points_csv(p, d, np.stack(cols, axis=1), [f"ring0/u{i}" for i in range(4)])
    return p


def test_fit_writes_file_table_and_plot(points: Path, tmp_path: Path) -> None:
    out, png = tmp_path / "calib.json", tmp_path / "fit.png"
    r = run("fit", points, "--model", "logistic4", "--out", out, "--plot", png, "--max-sigma-mm", "0.05",
            "--source", "sim stage seed 1")
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].split()[:2] == ["unit", "V_max"]
    for i in range(4):
        assert any(line.startswith(f"ring0/u{i} ") for line in lines)
    assert "near-field branch below" in r.stdout
    c = load_calibration(out)
    assert c.names == tuple(f"ring0/u{i}" for i in range(4))
    assert c.provenance["source"] == "sim stage seed 1" and c.provenance["model"] == "logistic4"
    assert c.units[3].excluded_near_mm > 0.4 and c.units[0].excluded_near_mm == 0.0
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(("text", "match"), [
    ("gap,u0\n1,2\n2,3\n3,4\n4,5\n", "no 'distance_mm' column"),
    ("distance_mm,u0\n1,2\n2,x\n3,4\n4,5\n", "line 3, column 'u0'"),
    ("distance_mm,u0\n1,5\n2,5\n3,5\n4,5\n5,5\n", "flat"),
])
def test_bad_csv_exits_2_with_one_line(tmp_path: Path, text: str, match: str) -> None:
    p = tmp_path / "bad.csv"
    p.write_text(text)
    r = run("fit", p, "--out", tmp_path / "c.json")
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert r.stderr.startswith("circumsense: error: ") and match in r.stderr and "bad.csv" in r.stderr
    assert not (tmp_path / "c.json").exists()


def test_missing_points_file(tmp_path: Path) -> None:
    r = run("fit", tmp_path / "none.csv", "--out", tmp_path / "c.json")
    assert r.returncode == 2 and "no such calibration points file" in r.stderr and "Traceback" not in r.stderr


def test_bare_calibrate_prints_help() -> None:
    r = run()
    assert r.returncode == 2 and "fit" in r.stdout
