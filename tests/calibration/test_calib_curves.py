"""Calibration.curves(): every unit's far-branch curve as arrays, grouped by family, for the ranging."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from circumsense.calibration import Calibration, LogisticParams, UnitCalibration, calibrate_unit, reading_from_gap
from circumsense.calibration.power_law import PowerLawParams
from circumsense.calibration.power_law import reading_from_gap as power_reading


def _peaked(v: np.ndarray, d: np.ndarray, peak_mm: float = 0.6) -> np.ndarray:
    v = v.copy()
    near = d < peak_mm
    v[near] = v[~near][0] * (0.45 + 0.55 * d[near] / peak_mm)
    return v


def _units() -> dict[str, list[UnitCalibration]]:
    """Per family, a rising unit and an inverting one (the reading falls as the gap closes)."""
    rng = np.random.default_rng(3)
    d = np.linspace(0.0, 6.0, 60)
    lg = reading_from_gap(d, LogisticParams(800.0, -2.5, 2.0, 30.0))
    d15 = np.linspace(0.0, 15.0, 60)
    pl = power_reading(d15, PowerLawParams(3.2e6, -3.0, 4.0, 900.0))
    out: dict[str, list[UnitCalibration]] = {"logistic": [], "power_law": [], "monotone_spline": []}
    for sign, base in ((1.0, 0.0), (-1.0, 1023.0)):
        out["logistic"].append(calibrate_unit(d, base + sign * (_peaked(lg, d) + rng.normal(0, 1, 60)),
                                              model="logistic4", name=f"lg{int(sign)}"))
        out["power_law"].append(calibrate_unit(d15, 70000.0 * (sign < 0) + sign * (pl + rng.normal(0, 3, 60)),
                                               model="power_law", name=f"pl{int(sign)}"))
        out["monotone_spline"].append(calibrate_unit(d, base + sign * (_peaked(lg, d) + rng.normal(0, 1, 60)),
                                                     model="monotone_spline", name=f"sp{int(sign)}"))
    for fam, us in out.items():
        assert all(u.ok for u in us), (fam, [u.reason for u in us])
        assert [u.rising for u in us] == [True, False]
    return out


UNITS = _units()
FAILED = calibrate_unit(np.linspace(0, 5, 20), np.full(20, 300.0), name="stuck")
MIXED = Calibration(units=(UNITS["monotone_spline"][0], UNITS["logistic"][0], FAILED,
                           UNITS["power_law"][1], UNITS["logistic"][1], UNITS["power_law"][0],
                           UNITS["monotone_spline"][1]), full_scale=None)
BY_FAMILY = {fam: Calibration(units=tuple(us)) for fam, us in UNITS.items()}
CALIBRATIONS = {**BY_FAMILY, "mixed": MIXED}


@pytest.mark.parametrize("which", list(CALIBRATIONS))
def test_curves_match_each_units_own_curve(which: str) -> None:
    """Analytic families agree with the unit's curve to rounding; the spline's table departs from its PCHIP
    by less than 1e-5 of the reading span (2049 samples over the knots)."""
    c = CALIBRATIONS[which]
    cv = c.curves()
    ok = [u.ok for u in c.units]
    near = np.where(ok, cv.gap_near_mm, 0.0)
    far = np.where(ok, cv.gap_far_mm, 1.0)
    gaps = near + np.linspace(0.0, 1.0, 7)[:, None] * (far - near)  # (7, n_units)
    got = cv.reading_from_gap(gaps)
    assert got.shape == gaps.shape
    for j, u in enumerate(c.units):
        if not u.ok:
            assert np.all(np.isnan(got[:, j]))
            continue
        want = u.reading_from_gap(gaps[:, j])
        span = u.band.v_high - u.band.v_low
        tol = 1e-5 * span if u.model == "monotone_spline" else 1e-12 * span
        np.testing.assert_allclose(got[:, j], want, rtol=0, atol=tol)
        back = cv.gap_from_reading(got[3])
        assert back[j] == pytest.approx(gaps[3, j], abs=1e-9 * (far[j] - near[j]))


@pytest.mark.parametrize("which", list(CALIBRATIONS))
def test_gap_from_reading_of_several_rows_is_each_rows(which: str) -> None:
    """(k, n_units) readings (the ranging inverts three rows a frame): each row's gaps are that row's own,
    bit for bit, whichever family each unit has (the mixed calibration: four groups, gathered by column)."""
    cv = CALIBRATIONS[which].curves()
    lo, hi = np.where(cv.ok, cv.v_low, 0.0), np.where(cv.ok, cv.v_high, 1.0)
    rows = lo + np.array([[0.1], [0.5], [0.93]]) * (hi - lo)
    got = cv.gap_from_reading(rows)
    assert got.shape == rows.shape
    for k in range(rows.shape[0]):
        assert got[k].tobytes() == cv.gap_from_reading(rows[k].copy()).tobytes()
    assert np.all(np.isnan(got[:, ~cv.ok])) and np.all(np.isfinite(got[:, cv.ok]))


def _band_readings(cv: object, u: list[float]) -> np.ndarray:
    lo, hi = cv.v_low, cv.v_high  # type: ignore[attr-defined]
    return np.where(np.isfinite(lo), lo + np.asarray(u) * (hi - lo), 0.0)


@pytest.mark.parametrize("which", list(CALIBRATIONS))
@given(data=st.data())
def test_round_trip_inside_the_band(which: str, data: st.DataObject) -> None:
    """reading_from_gap(gap_from_reading(v)) == v for any reading in each unit's band, every family
    (the spline's inverse is exact for its own table); NaN for the failed unit; the gap lies in the band."""
    c = CALIBRATIONS[which]
    cv = c.curves()
    u = data.draw(st.lists(st.floats(0.0, 1.0), min_size=cv.n_units, max_size=cv.n_units))
    v = _band_readings(cv, u)
    gap = cv.gap_from_reading(v)
    back = cv.reading_from_gap(gap)
    span = cv.v_high - cv.v_low
    ok = cv.ok
    np.testing.assert_allclose(back[ok], v[ok], rtol=0, atol=1e-9 * float(np.max(span[ok])))
    # in the band (up to the spline table's departure from its PCHIP: < 1e-5 of the band)
    tol = 1e-5 * (cv.gap_far_mm[ok] - cv.gap_near_mm[ok])
    assert np.all(gap[ok] >= cv.gap_near_mm[ok] - tol) and np.all(gap[ok] <= cv.gap_far_mm[ok] + tol)
    assert np.all(np.isnan(gap[~ok])) and np.all(np.isnan(back[~ok]))


def test_arrays_of_the_mixed_calibration() -> None:
    cv = MIXED.curves()
    assert cv.ok.tolist() == [True, True, False, True, True, True, True]
    assert cv.rising.tolist() == [True, True, False, False, False, True, False]
    assert cv.near_branch.dtype == np.int8
    # the logistic and spline units saw the peak at 0.6 mm; the power law rises to contact; failed: unknown
    assert cv.near_branch.tolist() == [1, 1, 2, 0, 1, 0, 1]
    assert np.all(np.abs(cv.peak_gap_mm[[0, 1, 4, 6]] - 0.6) < 0.11)
    assert np.all(np.isnan(cv.peak_gap_mm[[2, 3, 5]])) and np.all(np.isnan(cv.contact_reading[[2, 3, 5]]))
    assert np.all(np.isnan(cv.full_scale)) and np.all(np.isnan(cv.clip_gap_mm))
    for j, u in enumerate(MIXED.units):
        if u.ok:
            assert cv.floor_reading[j] == u.floor_reading and cv.v_low[j] == u.band.v_low
        else:
            assert np.isnan(cv.v_low[j]) and np.isnan(cv.floor_reading[j])
    assert len(cv.groups) == 4  # spline, logistic, failed, power law


def test_one_family_is_one_group() -> None:
    assert len(BY_FAMILY["logistic"].curves().groups) == 1


def test_full_scale_and_clip_gap_reach_the_arrays() -> None:
    d = np.linspace(0.0, 15.0, 60)
    v = np.minimum(np.round(power_reading(d, PowerLawParams(9.6e6, -3.0, 4.0, 1000.0))), 65535.0)
    u = calibrate_unit(d, v, model="power_law", full_scale=65535.0)
    cv = Calibration(units=(u, dataclasses.replace(u, name="b", clip_gap_mm=None)), full_scale=65535.0,
                     saturation="clip_near").curves()
    assert cv.full_scale.tolist() == [65535.0, 65535.0]
    assert cv.clip_gap_mm[0] == u.clip_gap_mm and np.isnan(cv.clip_gap_mm[1])
    assert np.all(cv.v_high < 65535.0)
