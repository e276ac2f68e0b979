"""All units together, the calibration JSON file and the points CSV: round trips and every error path."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from circumsense.calibration import (
    Calibration,
    LogisticParams,
    fit_calibration,
    gap_from_reading,
    load_calibration,
    read_points_csv,
    reading_from_gap,
    write_points_csv,
)
from circumsense.errors import CalibrationError

NAMES = ("ring0/u0", "ring0/u1", "ring0/u2", "ring0/u3")
D = np.linspace(0.8, 5.0, 60)


def _readings(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    cols = [reading_from_gap(D, LogisticParams(600.0 + 150 * i, -2.0 - 0.3 * i, 1.8 + 0.1 * i, 25.0 + i))
            for i in range(4)]
    return np.stack(cols, axis=1) + rng.normal(0, 1.0, (D.size, 4))


@pytest.fixture(scope="module")
def calib(tmp_path_factory: pytest.TempPathFactory) -> tuple[Calibration, Path]:
    pts = tmp_path_factory.mktemp("c") / "points.csv"
    write_points_csv(pts, D, _readings(), NAMES, comment="sim displacement stage, seed 0")
    d, v, names = read_points_csv(pts)
    return fit_calibration(d, v, names, model="logistic4", points_file=pts, source="sim seed 0"), pts


def test_points_csv_round_trip(tmp_path: Path) -> None:
    v = _readings()
    p = tmp_path / "p.csv"
    write_points_csv(p, D, v, NAMES, comment="two\nlines")
    d2, v2, names = read_points_csv(p)
    assert names == NAMES
    np.testing.assert_array_equal(d2, D)
    np.testing.assert_array_equal(v2, v)


def test_provenance_and_lookup(calib: tuple[Calibration, Path]) -> None:
    c, pts = calib
    assert c.names == NAMES
    prov = c.provenance
    assert prov["points_sha256"] == hashlib.sha256(pts.read_bytes()).hexdigest()
    assert prov["n_points"] == 60 and prov["model"] == "logistic4" and prov["source"] == "sim seed 0"
    assert prov["points_file"] == str(pts) and prov["circumsense_version"]
    assert c["ring0/u2"] is c.units[2]
    sub = c.subset(["ring0/u3", "ring0/u0"])
    assert sub.names == ("ring0/u3", "ring0/u0")
    with pytest.raises(CalibrationError, match=r"no unit 'ring9/u0'.*ring0/u0"):
        c.unit("ring9/u0")


def test_arrays_drive_a_whole_frame(calib: tuple[Calibration, Path]) -> None:
    """arrays() gives (n_units,) columns; one broadcast call inverts a frame like per-unit calls do."""
    c, _ = calib
    a = c.arrays()
    assert a.v_max.shape == a.gap_far_mm.shape == (4,)
    frame = np.array([400.0, 500.0, 300.0, 700.0])
    per_unit = [float(u.gap_from_reading(x)) for u, x in zip(c.units, frame, strict=True)]
    np.testing.assert_allclose(gap_from_reading(frame, a.params), per_unit)
    np.testing.assert_array_equal(a.v_low, [u.band.v_low for u in c.units])


def test_json_round_trip(calib: tuple[Calibration, Path], tmp_path: Path) -> None:
    c, _ = calib
    out = tmp_path / "calib.json"
    c.save(out)
    doc = json.loads(out.read_text())
    assert doc["format"] == "circumsense.calibration" and doc["version"] == 1
    assert set(doc["units"][0]) >= {"name", "model", "params", "r2", "covariance", "covariance_params",
                                    "residual_std", "valid_band", "n_points", "excluded_near_mm", "points"}
    c2 = load_calibration(out)
    assert c2.names == c.names and c2.provenance == c.provenance and c2.reading_unit == "counts"
    for u, u2 in zip(c.units, c2.units, strict=True):
        assert u2.params == u.params and u2.band == u.band and u2.r2 == u.r2
        np.testing.assert_array_equal(u2.covariance, u.covariance)
        np.testing.assert_array_equal(u2.reading, u.reading)
        assert u2.covariance_params == u.covariance_params
        assert float(u2.sigma_gap_mm(2.0)) == float(u.sigma_gap_mm(2.0))


def _saved(calib: tuple[Calibration, Path], tmp_path: Path) -> dict[str, Any]:
    out = tmp_path / "calib.json"
    calib[0].save(out)
    doc: dict[str, Any] = json.loads(out.read_text())
    return doc


def _write(tmp_path: Path, doc: Any) -> Path:
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(doc))
    return p


@pytest.mark.parametrize(("mutate", "match"), [
    (lambda d: d.update(format="other"), r"format = 'other': expected \"circumsense.calibration\""),
    (lambda d: d.update(version=2), r"version = 2: expected 1"),
    (lambda d: d.pop("units"), r"units: missing key"),
    (lambda d: d.update(units=[]), r"units = \[\]: expected a non-empty list"),
    (lambda d: d["units"][2]["params"].update(k_per_mm="fast"), r"units\[2\]\.params\.k_per_mm = 'fast'"),
    (lambda d: d["units"][1]["params"].pop("d0_mm"), r"units\[1\]\.params\.d0_mm: missing key"),
    (lambda d: d["units"][0].update(covariance=[[1.0]]), r"units\[0\]\.covariance = .*4 x 4 matrix"),
    (lambda d: d["units"][0].update(covariance_params=["zeta"]), r"units\[0\]\.covariance_params"),
    (lambda d: d["units"][3]["valid_band"].update(v_low=1e9), r"units\[3\]\.valid_band = .*v_low < v_high"),
    (lambda d: d["units"][0].update(model="cubic"), r"units\[0\]\.model = 'cubic'"),
    (lambda d: d["units"][0].update(n_points=1.5), r"units\[0\]\.n_points = 1.5: expected an integer"),
    (lambda d: d["units"][0]["points"]["reading"].pop(), r"units\[0\]\.points\.reading"),
    (lambda d: d["units"][1].update(name="ring0/u0"), r"units\[\*\]\.name = .*distinct"),
    (lambda d: d.update(provenance=3), r"provenance = 3: expected an object"),
])
def test_json_errors_name_the_key(calib: tuple[Calibration, Path], tmp_path: Path, mutate: Any,
                                  match: str) -> None:
    doc = _saved(calib, tmp_path)
    mutate(doc)
    p = _write(tmp_path, doc)
    with pytest.raises(CalibrationError, match=rf"bad\.json: {match}"):
        load_calibration(p)


def test_json_missing_file_and_syntax(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match="no such calibration file"):
        load_calibration(tmp_path / "nope.json")
    p = tmp_path / "broken.json"
    p.write_text('{\n "format": "circumsense.calibration",\n "version": 1,,\n}\n')
    with pytest.raises(CalibrationError, match=r"broken\.json: line 3, column 15: not valid JSON"):
        load_calibration(p)
    p.write_text("[1, 2]")
    with pytest.raises(CalibrationError, match="expected a JSON object"):
        load_calibration(p)


@pytest.mark.parametrize(("text", "match"), [
    ("", r"empty"),
    ("# only a comment\n", r"empty"),
    ("gap,u0\n1,2\n", r"line 1: no 'distance_mm' column: found columns \['gap', 'u0'\]"),
    ("distance_mm\n1\n2\n3\n4\n", r"line 1: only .distance_mm.: expected at least one unit column"),
    ("distance_mm,u0,u0\n1,2,3\n", r"line 1: column names .*expected distinct"),
    ("distance_mm,u0\n1,2\n2,3\n", r"2 data row\(s\): expected at least 4"),
    ("distance_mm,u0\n1,2\n2,3\n3,abc\n4,5\n", r"line 4, column 'u0': 'abc': expected a finite number"),
    ("distance_mm,u0\n1,2\n2,nan\n3,4\n4,5\n", r"line 3, column 'u0': 'nan'"),
    ("distance_mm,u0\n1,2\n2,\n3,4\n4,5\n", r"line 3, column 'u0': ''"),
    ("distance_mm,u0\n1,2\n2,3,4\n3,4\n4,5\n", r"line 3: 3 field\(s\): expected 2"),
])
def test_points_csv_errors(tmp_path: Path, text: str, match: str) -> None:
    p = tmp_path / "pts.csv"
    p.write_text(text)
    with pytest.raises(CalibrationError, match=rf"pts\.csv: {match}"):
        read_points_csv(p)


def test_points_csv_missing_file(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match="no such calibration points file"):
        read_points_csv(tmp_path / "none.csv")


def test_fit_calibration_shape_errors() -> None:
    with pytest.raises(CalibrationError, match=r"expected \(n_points, n_units\) = \(60, 3\)"):
        fit_calibration(D, _readings(), NAMES[:3])
    with pytest.raises(CalibrationError, match="distinct"):
        fit_calibration(D, _readings()[:, :2], ["a", "a"])
