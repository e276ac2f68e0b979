"""ADC, soft saturation, noise statistics (paper E1) and seed determinism."""

from __future__ import annotations

import numpy as np
import pytest

from circumsense.errors import ConfigError
from circumsense.sim.electronics import (
    Electronics,
    ElectronicsParams,
    NoiseProcess,
    UnitGains,
    counts_from_volts,
    probe_volts,
    volts_from_response,
)
from circumsense.sim.optics import ReflectiveResponse
from circumsense.sim.stage import stability_test


def test_adc_quantises_and_clips() -> None:
    """5 V / 1024 codes: 1.0 V -> 204.8 -> 205; -1 V -> 0; 6 V -> 1023."""
    p = ElectronicsParams()
    out = counts_from_volts(np.array([1.0, -1.0, 6.0]), np.zeros(3), p)
    assert out.tolist() == [205.0, 0.0, 1023.0]


def test_soft_saturation_keeps_peak_inside_range() -> None:
    """The largest allowed peak plus the largest offset stays below V_sat = 4.7 V < 5 V full scale."""
    p = ElectronicsParams()
    gains = UnitGains(peak_v=np.array([p.peak_v_max, 100.0]), dark_v=np.array([p.dark_v_max, 0.0]))
    v = volts_from_response(np.ones(2), gains, p)
    assert v[0] < p.saturation_v
    assert v[1] == pytest.approx(p.saturation_v)
    assert counts_from_volts(v, np.zeros(2), p).max() < p.full_scale_counts


def test_gain_draws_within_bounds_and_spread() -> None:
    p = ElectronicsParams()
    g = UnitGains.draw(p, 2000, np.random.default_rng(0))
    assert g.peak_v.min() >= p.peak_v_min and g.peak_v.max() <= p.peak_v_max
    assert g.peak_v.max() / g.peak_v.min() > 4.0  # many-fold part-to-part spread
    assert np.all((g.dark_v >= p.dark_v_min) & (g.dark_v <= p.dark_v_max))


def test_same_seed_same_stream_and_different_seed_differs() -> None:
    p = ElectronicsParams()
    relative = np.full((300, 4), 0.5)
    a = Electronics(p, 4, 100.0, np.random.default_rng(7)).sample_block(relative)
    b = Electronics(p, 4, 100.0, np.random.default_rng(7)).sample_block(relative)
    c = Electronics(p, 4, 100.0, np.random.default_rng(8)).sample_block(relative)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.all(a == np.rint(a))


def test_noise_components_have_their_variances() -> None:
    """Stationary variances: white 0.99, drift 0.36 (AR(1) started stationary), spikes at 0.2 %."""
    p = ElectronicsParams()
    n = NoiseProcess(p, 8, 100.0, np.random.default_rng(1)).next(40000)
    spikes = np.abs(n) > 4.5
    assert spikes.mean() == pytest.approx(p.spike_rate, rel=0.2)
    assert n[~spikes].var() == pytest.approx(p.white_var_counts2 + p.drift_var_counts2, rel=0.08)


def test_drift_is_slow() -> None:
    """Drift alone: lag-1 autocorrelation equals the pole a = exp(-2π·1/100) = 0.9391."""
    p = ElectronicsParams(white_var_counts2=0.0, spike_rate=0.0)
    proc = NoiseProcess(p, 4, 100.0, np.random.default_rng(2))
    x = proc.next(50000)
    r1 = np.mean([np.corrcoef(x[:-1, u], x[1:, u])[0, 1] for u in range(4)])
    assert r1 == pytest.approx(np.exp(-2 * np.pi / 100), abs=0.01)


def test_paper_e1_variances_without_spikes() -> None:
    """Paper E1: 20 positions × 200 samples: raw ≈ 1.38, MA(10) ≈ 0.35 counts² (within 15 %).

    Averaged over 5 sessions to keep the test from hinging on one draw.
    """
    p = ElectronicsParams(spike_rate=0.0)
    res = [stability_test(ReflectiveResponse(), p, np.random.default_rng(s)) for s in range(5)]
    raw = np.mean([r.raw_mean for r in res])
    ma = np.mean([r.ma_mean for r in res])
    assert raw == pytest.approx(1.38, rel=0.15)
    assert ma == pytest.approx(0.35, rel=0.15)


def test_next_one_continues_the_stream() -> None:
    p = ElectronicsParams()
    proc = NoiseProcess(p, 3, 100.0, np.random.default_rng(3), block=16)
    rows = np.stack([proc.next_one() for _ in range(40)])
    assert rows.shape == (40, 3)
    assert len({tuple(r) for r in rows}) == 40


def test_bad_parameters() -> None:
    with pytest.raises(ConfigError, match="spike_rate"):
        ElectronicsParams(spike_rate=2.0)
    with pytest.raises(ConfigError, match="gains has 2 units"):
        Electronics(ElectronicsParams(), 3, 100.0, np.random.default_rng(0),
                    gains=UnitGains(np.ones(2), np.zeros(2)))


def test_the_probe_adds_the_pull_up_divider_and_leaves_the_readings_alone() -> None:
    """Pull-up probe: V_probe = (V + 5 V r)/(1 + r), r = 1.2 kOhm / R_pu, under the same soft cap; its
    conversion shares the drift, not the white noise. Adding it changed none of the reading's draws."""
    p = ElectronicsParams(spike_rate=0.0)
    relative = np.tile(np.array([0.0, 0.2, 0.5, 0.9]), (4000, 1))
    plain = Electronics(p, 4, 100.0, np.random.default_rng(7)).sample_block(relative)
    elec = Electronics(p, 4, 100.0, np.random.default_rng(7), probe_rng=np.random.default_rng(8))
    counts, probe = elec.sample_block_with_probe(relative)
    np.testing.assert_array_equal(counts, plain)
    assert elec.pullup_ohm is not None
    assert ((elec.pullup_ohm >= 20e3) & (elec.pullup_ohm <= 50e3)).all()
    r = p.load_ohm / elec.pullup_ohm
    v_lin = elec.gains.peak_v * relative[0] + elec.gains.dark_v
    v = p.saturation_v * np.tanh(v_lin / p.saturation_v)
    expected = (v + (5.0 - v) * r / (1 + r) - v) * p.counts_per_v  # the divider, below the cap
    shift = (probe - counts).mean(axis=0)
    np.testing.assert_allclose(shift, expected, rtol=0.25, atol=0.15)  # the cap compresses the upper units
    assert (shift[relative[0] < 0.6] > 8.0).all()  # conclusive where the readings are low
    # only the fast noise differs between the two conversions: var(probe - reading) ~ 2 x white + rounding
    assert 1.8 < float((probe - counts).var(axis=0).mean()) < 2.6
    one = Electronics(p, 4, 100.0, np.random.default_rng(7), probe_rng=np.random.default_rng(8))
    c1, p1 = one.sample_with_probe(relative[0])
    assert c1.tolist() == plain[0].tolist() and p1.shape == (4,)


def test_the_probe_solves_the_node_and_never_reads_below_the_reading() -> None:
    """V_probe = V_sat tanh((V_lin + r (5 V - V_probe)) / V_sat): the pull-up only adds current, so from dark
    to far beyond the cap the probe is at or above the reading, and the node equation holds."""
    p = ElectronicsParams()
    v_lin = np.linspace(0.0, 12.0, 241)[:, None]
    pullup = np.array([20e3, 35e3, 50e3])
    v_probe = probe_volts(v_lin, pullup, p)
    v = p.saturation_v * np.tanh(v_lin / p.saturation_v)
    assert (v_probe >= v).all()
    r = p.load_ohm / pullup
    residual = v_probe - p.saturation_v * np.tanh((v_lin + r * (5.0 - v_probe)) / p.saturation_v)
    assert np.abs(residual).max() < 1e-5
    np.testing.assert_allclose(v_probe[0], 5.0 * r / (1 + r), rtol=2e-3)  # dark: the divider (tanh: -0.1 %)


def test_without_a_probe_stream_there_is_no_probe() -> None:
    with pytest.raises(ConfigError, match="probe_rng"):
        Electronics(ElectronicsParams(), 2, 100.0, np.random.default_rng(0)).sample_with_probe(np.zeros(2))
