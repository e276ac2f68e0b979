"""All units together, the calibration JSON file (v2; v1 still loads) and the points CSV: round trips and
every error path."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from circumsense.calibration import (
    Calibration,
    Fingerprint,
    KnownState,
    LogisticParams,
    calibrate_unit,
    fit_calibration,
    gap_from_reading,
    load_calibration,
    read_points_csv,
    reading_from_gap,
    write_points_csv,
)
from circumsense.calibration.power_law import PowerLawParams
from circumsense.calibration.power_law import reading_from_gap as power_reading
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
    assert doc["format"] == "circumsense.calibration" and doc["version"] == 2
    assert set(doc) == {"format", "version", "reading_unit", "full_scale", "saturation", "provenance", "units"}
    assert set(doc["units"][0]) == {"name", "status", "model", "params", "r2", "covariance", "covariance_params",
                                    "residual_std", "sigma_gap_mm_at_band", "max_sigma_mm", "valid_band",
                                    "floor_reading", "clip_gap_mm", "near_field", "fingerprint", "candidates",
                                    "n_points", "excluded", "points"}
    assert set(doc["units"][0]["fingerprint"]) == {"led_current_counts", "reference_floor_counts", "dark_counts",
                                                   "peak_reading", "peak_gap_mm", "known_state"}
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
    (lambda d: d.update(version=3), r"version = 3: expected 1 or 2"),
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
    (lambda d: d["units"][1].update(name="ring0/u0"), r"units\[1\]\.name = 'ring0/u0': expected distinct unit "
                                                      r"names \(units\[0\] has it too\)"),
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


# --- version 2: every model, failed units, near field, clipping, fingerprint ------------------------

def _mixed() -> Calibration:
    """A logistic4 unit with a near field, a clipped power-law unit, a spline unit and a failed unit."""
    rng = np.random.default_rng(7)
    d0 = np.linspace(0.0, 6.0, 60)
    v0 = reading_from_gap(d0, LogisticParams(800.0, -2.5, 2.0, 30.0))
    v0[d0 < 0.6] = float(reading_from_gap(0.6, LogisticParams(800.0, -2.5, 2.0, 30.0))) * (0.45 + 0.55 * d0[
        d0 < 0.6] / 0.6)
    u0 = calibrate_unit(d0, v0 + rng.normal(0, 1, 60), model="logistic4", name="ring0/u0", full_scale=65535.0)
    d1 = np.linspace(0.0, 15.0, 60)
    v1 = np.minimum(np.round(power_reading(d1, PowerLawParams(9.6e6, -3.0, 4.0, 1000.0)) + rng.normal(0, 5, 60)),
                    65535.0)
    u1 = calibrate_unit(d1, v1, model="power_law", name="ring0/u1", full_scale=65535.0)
    u2 = calibrate_unit(d1, power_reading(d1, PowerLawParams(8e5, -2.5, 3.0, 800.0)) + rng.normal(0, 3, 60),
                        model="monotone_spline", name="ring0/u2", full_scale=65535.0)
    u3 = calibrate_unit(d1, np.full(60, 812.0), name="ring0/u3")
    assert (u0.ok, u1.ok, u2.ok, u3.ok) == (True, True, True, False)
    return Calibration(units=(u0, u1, u2, u3), provenance={"model": "mixed"}, reading_unit="counts",
                       full_scale=65535.0, saturation="clip_near")


@pytest.fixture(scope="module")
def mixed() -> Calibration:
    return _mixed()


def test_v2_round_trip_of_every_model(mixed: Calibration, tmp_path: Path) -> None:
    out = tmp_path / "mixed.json"
    mixed.save(out)
    doc = json.loads(out.read_text())
    assert [u["status"] for u in doc["units"]] == ["ok", "ok", "ok", "failed"]
    assert set(doc["units"][3]) == {"name", "status", "reason", "points"}
    assert doc["units"][1]["params"].keys() == {"a", "b", "delta_mm", "c"}
    assert doc["units"][2]["params"].keys() == {"gap_mm", "reading"} and doc["units"][2]["covariance"] == []
    assert doc["units"][1]["clip_gap_mm"] > 0 and doc["units"][1]["excluded"]["clipped"] > 0
    assert doc["units"][0]["near_field"]["peak_gap_mm"] == pytest.approx(0.6, abs=0.11)
    back = load_calibration(out)
    assert back.full_scale == 65535.0 and back.saturation == "clip_near"
    g = np.array([1.0, 2.0, 3.0])
    for u, b in zip(mixed.units, back.units, strict=True):
        assert (b.name, b.status, b.model, b.reason) == (u.name, u.status, u.model, u.reason)
        np.testing.assert_array_equal(b.reading, u.reading)
        if not u.ok:
            assert not b.ok and np.all(np.isnan(b.reading_from_gap(g)))
            continue
        assert b.band == u.band and b.r2 == u.r2 and b.floor_reading == u.floor_reading
        assert b.clip_gap_mm == u.clip_gap_mm and b.n_clipped == u.n_clipped and b.near_branch == u.near_branch
        assert b.candidates == u.candidates and b.fingerprint == u.fingerprint
        np.testing.assert_array_equal(b.reading_from_gap(g), u.reading_from_gap(g))
        np.testing.assert_array_equal(b.sigma_gap_mm(g), u.sigma_gap_mm(g))
    assert back.units[0].near_field is not None and mixed.units[0].near_field is not None
    np.testing.assert_array_equal(back.units[0].near_field.reading, mixed.units[0].near_field.reading)


def test_fingerprint_is_preserved(mixed: Calibration, tmp_path: Path) -> None:
    """Fields another tool fills in later survive a load and a save."""
    fp = Fingerprint(led_current_counts=412.0, reference_floor_counts=17.5, peak_reading=650.0, peak_gap_mm=0.6,
                     known_state=KnownState(gap_mm=2.0, reading=321.0))
    c = dataclasses.replace(mixed, units=(dataclasses.replace(mixed.units[0], fingerprint=fp), *mixed.units[1:]))
    c.save(tmp_path / "a.json")
    load_calibration(tmp_path / "a.json").save(tmp_path / "b.json")
    assert load_calibration(tmp_path / "b.json").units[0].fingerprint == fp
    assert json.loads((tmp_path / "b.json").read_text())["units"][1]["fingerprint"]["led_current_counts"] is None


def test_arrays_refuses_what_it_cannot_hold(mixed: Calibration) -> None:
    with pytest.raises(CalibrationError, match=r"unit 'ring0/u1' is a power_law unit: arrays\(\) holds logistic"):
        mixed.arrays()
    with pytest.raises(CalibrationError, match=r"unit 'ring0/u3' is failed"):
        mixed.subset(["ring0/u3"]).arrays()
    assert mixed.subset(["ring0/u0"]).arrays().v_max.shape == (1,)


V1_PARAMS = LogisticParams(v_max=800.0, k_per_mm=-2.5, d0_mm=2.0, epsilon=30.0)


def _v1_doc() -> dict[str, Any]:
    """A version-1 file as circumsense 0.1 wrote it (one logistic unit)."""
    v_hi, v_lo = (float(x) for x in reading_from_gap(np.array([0.8, 4.0]), V1_PARAMS))
    return {"format": "circumsense.calibration", "version": 1, "reading_unit": "counts",
            "provenance": {"points_file": "points.csv", "n_points": 5, "model": "logistic4", "max_sigma_mm": 0.1},
            "units": [{"name": "ring0/u0", "model": "logistic4",
                       "params": {"v_max": 800.0, "k_per_mm": -2.5, "d0_mm": 2.0, "epsilon": 30.0},
                       "r2": 0.9999, "covariance": (np.eye(4) * 1e-4).tolist(),
                       "covariance_params": ["v_max", "k_per_mm", "d0_mm", "epsilon"], "residual_std": 1.0,
                       "valid_band": {"v_low": v_lo, "v_high": v_hi, "gap_near_mm": 0.8, "gap_far_mm": 4.0},
                       "n_points": 5, "excluded_near_mm": 0.0,
                       "points": {"distance_mm": [0.8, 1.5, 2.0, 3.0, 4.0], "reading": [790, 600, 430, 100, 40]}}]}


def test_v1_file_loads_with_the_near_branch_unknown(tmp_path: Path) -> None:
    p = _write(tmp_path, _v1_doc())
    c = load_calibration(p)
    u = c.units[0]
    assert c.full_scale is None and c.saturation == "fault"
    assert u.ok and u.model == "logistic4" and u.params == V1_PARAMS
    assert u.near_branch == 2 and not u.near_branch_known and u.near_field is None
    assert u.floor_reading == 30.0 and u.fingerprint == Fingerprint() and u.max_sigma_mm == 0.1
    assert c.curves().near_branch.tolist() == [2]
    # saved again it is a version-2 file that still says the near branch is unknown
    c.save(tmp_path / "v2.json")
    doc = json.loads((tmp_path / "v2.json").read_text())
    assert doc["version"] == 2 and doc["units"][0]["near_field"] == "unknown"
    assert load_calibration(tmp_path / "v2.json").units[0].near_branch == 2


def test_v1_errors_name_the_key(tmp_path: Path) -> None:
    doc = _v1_doc()
    doc["units"][0]["valid_band"]["v_high"] = 900.0  # above the curve's top (830)
    with pytest.raises(CalibrationError, match=r"bad\.json: units\[0\]\.valid_band = .*inside the fitted curve's "
                                               r"range \(readings 30 to 830"):
        load_calibration(_write(tmp_path, doc))


def _mixed_doc(mixed: Calibration) -> dict[str, Any]:
    return json.loads(json.dumps(mixed.to_dict()))


@pytest.mark.parametrize(("mutate", "match"), [
    (lambda d: d.update(full_scale="16 bit"), r"full_scale = '16 bit': expected a finite number or null"),
    (lambda d: d.update(full_scale=-1), r"full_scale = -1: expected null or a reading > 0"),
    (lambda d: d.update(saturation="clip"), r"saturation = 'clip': expected \"fault\" or \"clip_near\""),
    (lambda d: d["units"][0].update(status="maybe"), r"units\[0\]\.status = 'maybe': expected \"ok\" or \"failed\""),
    (lambda d: d["units"][0].update(name=""), r"units\[0\]\.name = '': expected a non-empty unit name"),
    (lambda d: d["units"][3].update(reason=""), r"units\[3\]\.reason = '': expected a non-empty reason"),
    (lambda d: d["units"][3].pop("reason"), r"units\[3\]\.reason: missing key"),
    (lambda d: d["units"][1]["params"].update(b=2.0), r"units\[1\]\.params\.b = 2\.0: expected a number < 0"),
    (lambda d: d["units"][1]["params"].update(delta_mm=0), r"units\[1\]\.params\.delta_mm = 0: expected a number > 0"),
    (lambda d: d["units"][1]["params"].pop("c"), r"units\[1\]\.params\.c: missing key"),
    (lambda d: d["units"][2]["params"]["reading"].reverse(), r"units\[2\]\.valid_band = .*the curve's readings"),
    (lambda d: d["units"][2]["params"]["gap_mm"].reverse(), r"units\[2\]\.params\.gap_mm = .*strictly increasing"),
    (lambda d: d["units"][2]["params"]["reading"].__setitem__(1, 1e9),
     r"units\[2\]\.params\.reading = .*strictly monotone"),
    (lambda d: d["units"][2].update(covariance_params=["a"]), r"units\[2\]\.covariance_params = \['a'\]: exp"),
    (lambda d: d["units"][1].update(covariance_params=["a", "a"]), r"units\[1\]\.covariance_params = .*distinct"),
    (lambda d: d["units"][1]["valid_band"].update(v_low=10.0), r"units\[1\]\.valid_band = .*inside the fitted curve's"),
    (lambda d: d["units"][1]["valid_band"].update(v_high=65535.0),
     r"units\[1\]\.valid_band(\.v_high)? = .*(below full_scale|curve's readings)"),
    (lambda d: d["units"][0]["valid_band"].update(gap_far_mm=5.9), r"units\[0\]\.valid_band = .*curve's readings at"),
    (lambda d: d["units"][0].update(near_field="far"), r"units\[0\]\.near_field = 'far': expected null, \"unknown\""),
    (lambda d: d["units"][0]["near_field"].pop("contact_reading"), r"units\[0\]\.near_field\.contact_reading: missing"),
    (lambda d: d["units"][0]["near_field"]["points"]["reading"].pop(),
     r"units\[0\]\.near_field\.points\.reading = .*as many values as points\.distance_mm"),
    (lambda d: d["units"][0]["fingerprint"].pop("known_state"), r"units\[0\]\.fingerprint\.known_state: missing key"),
    (lambda d: d["units"][0]["fingerprint"].update(led_current_counts="hi"),
     r"units\[0\]\.fingerprint\.led_current_counts = 'hi': expected a finite number or null"),
    (lambda d: d["units"][0]["fingerprint"].update(known_state={"gap_mm": 1.0}),
     r"units\[0\]\.fingerprint\.known_state\.reading: missing key"),
    (lambda d: d["units"][0]["candidates"][0].update(chosen="yes"), r"units\[0\]\.candidates\[0\]\.chosen = 'yes'"),
    (lambda d: d["units"][0]["candidates"][0].update(band_mm=[3, 1]), r"units\[0\]\.candidates\[0\]\.band_mm"),
    (lambda d: d["units"][0]["candidates"][0].update(model="cubic"), r"units\[0\]\.candidates\[0\]\.model = 'cubic'"),
    (lambda d: d["units"][0]["excluded"].update(clipped=-1), r"units\[0\]\.excluded\.clipped = -1: expected an"),
    (lambda d: d["units"][0].pop("excluded"), r"units\[0\]\.excluded: missing key"),
    (lambda d: d["units"][0].update(clip_gap_mm=-0.5), r"units\[0\]\.clip_gap_mm = -0\.5: expected null or a gap"),
    (lambda d: d["units"][0].update(sigma_gap_mm_at_band=None), r"units\[0\]\.sigma_gap_mm_at_band = None"),
    (lambda d: d["units"][0].update(max_sigma_mm=0), r"units\[0\]\.max_sigma_mm = 0: expected null or a number > 0"),
    (lambda d: d["units"][0].update(model="logistic9"), r"units\[0\]\.model = 'logistic9'"),
    (lambda d: d["units"][3].update(name="ring0/u1"), r"units\[3\]\.name = 'ring0/u1': expected distinct"),
])
def test_v2_errors_name_the_key(mixed: Calibration, tmp_path: Path, mutate: Any, match: str) -> None:
    doc = _mixed_doc(mixed)
    mutate(doc)
    with pytest.raises(CalibrationError, match=rf"bad\.json: {match}"):
        load_calibration(_write(tmp_path, doc))


def test_fit_calibration_keeps_going_past_a_failed_unit() -> None:
    """A flat unit between two good ones: the others are fitted, the flat one is kept with its reason."""
    v = _readings()
    v[:, 1] = 512.0
    c = fit_calibration(D, v, NAMES, model="logistic4")
    assert [u.ok for u in c.units] == [True, False, True, True]
    assert c.failed == (c.units[1],) and "flat" in c.units[1].reason
    assert c.provenance["model"] == "logistic4" and c.saturation == "fault"


def test_full_scale_detection_and_refusal() -> None:
    v = _readings()
    assert fit_calibration(D, v, NAMES).full_scale is None  # no plateau of identical maxima: unknown
    v[:4, 2] = 1100.0  # three or more identical maxima (above every other reading): clipping
    c = fit_calibration(D, v, NAMES, model="logistic4")
    assert c.full_scale == 1100.0 and c.provenance["full_scale_source"] == "detected"
    assert c.units[2].n_clipped == 4 and c.saturation == "clip_near"
    assert c.units[2].clip_gap_mm == pytest.approx(D[3])
    with pytest.raises(CalibrationError, match=r"unit 'ring0/u2': reading 1100 at 0\.8 mm is above full_scale = 1000"):
        fit_calibration(D, v, NAMES, full_scale=1000.0)
    with pytest.raises(CalibrationError, match=r"unit name 1 = '': expected a non-empty name"):
        fit_calibration(D, v[:, :2], ["a", ""])


def test_a_file_written_before_dark_levels_were_recorded_still_loads(calib: tuple[Calibration, Path],
                                                                     tmp_path: Path) -> None:
    """fingerprint.dark_counts is written since 2026-12-18; a file without the key is a file from before,
    not a damaged one (a replay of an older recording failed on it: 'missing key')."""
    c, _ = calib
    path = tmp_path / "c.json"
    c.with_dark_fingerprints([9.0, 12.0, 5.0, 14.0]).save(path)
    doc = json.loads(path.read_text())
    assert [u["fingerprint"]["dark_counts"] for u in doc["units"]] == [9.0, 12.0, 5.0, 14.0]
    for u in doc["units"]:
        del u["fingerprint"]["dark_counts"]
    path.write_text(json.dumps(doc))
    assert all(u.fingerprint.dark_counts is None for u in load_calibration(path).units)
