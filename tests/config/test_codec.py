"""The one config codec: TOML <-> Config <-> recording, exact at non-default values of every key.

Hypothesis draws configurations with every key away from its default (several segments and
rings, both cable layouts and models, both filter orders, health switches off, odd thresholds),
and each must come back equal through the document, through TOML text, and through a recording
(the recorder writes it, the reader rebuilds and validates it). A recording that dropped a
table (as format 1 dropped [health]) fails here.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import fields
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from circumsense.config import (
    LED_LINES,
    Config,
    FilterConfig,
    HealthConfig,
    RangingConfig,
    RingConfig,
    SegmentConfig,
    TissueConfig,
    ZoneConfig,
    config_from_dict,
    config_to_doc,
    config_to_toml,
    load_config,
)
from circumsense.io.recording import Recorder, RecordingReader

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


def _pos(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(min_value=lo, max_value=hi, allow_nan=False, exclude_min=True)


@st.composite
def configs(draw: st.DrawFn) -> Config:
    n_seg = draw(st.integers(1, 3))
    segments = tuple(SegmentConfig(
        name=f"s{i}", length_mm=draw(_pos(1.0, 200.0)), cable_radius_mm=draw(_pos(0.5, 10.0)),
        n_cables=draw(st.integers(3, 6)), n_disks=draw(st.integers(1, 20)),
        first_cable_azimuth_rad=draw(st.floats(-math.pi, math.pi)),
        cable_numbering=draw(st.sampled_from(("clockwise", "counterclockwise"))),
        cable_model=draw(st.sampled_from(("arc", "chord")))) for i in range(n_seg))
    rings = []
    ch = 0
    for i in range(draw(st.integers(1, 3))):
        seg = draw(st.integers(0, n_seg - 1))
        n_units = draw(st.integers(1, 6))
        diameter = draw(_pos(4.0, 20.0))
        rings.append(RingConfig(
            name=f"r{i}", segment=seg, disk=draw(st.integers(1, segments[seg].n_disks)), n_units=n_units,
            sleeve_diameter_mm=diameter, unit_spacing_mm=draw(_pos(0.1, math.pi * diameter / (n_units + 1))),
            first_azimuth_rad=draw(st.floats(-math.pi, math.pi)), axial_offset_mm=draw(st.floats(-5, 5)),
            optical_offset_mm=draw(st.floats(0, 2)), channels=tuple(range(ch, ch + n_units)),
            calibration=draw(st.sampled_from((None, Path("/abs/calib.json"))))))
        ch += n_units
    intrusion = draw(_pos(0.1, 2.0))
    warning = intrusion + draw(_pos(0.2, 2.0))
    led_min = draw(st.floats(0, 500))
    return Config(
        segments=segments, rings=tuple(rings),
        filter=FilterConfig(order=draw(st.sampled_from(("reject_first", "average_first"))),
                            ma_window=draw(st.integers(1, 50)), iqr_window=draw(st.integers(4, 50)),
                            iqr_k=draw(_pos(0.1, 5)), iqr_floor_counts=draw(st.floats(0, 10)),
                            fast_window=draw(st.integers(1, 15))),
        ranging=RangingConfig(max_distance_mm=warning + draw(_pos(0.1, 5.0))),
        zones=ZoneConfig(intrusion_mm=intrusion, warning_mm=warning, stale_s=draw(_pos(0.001, 1.0)),
                         max_age_s=draw(_pos(0.1, 10.0)), hysteresis_mm=draw(st.floats(0, 0.19)),
                         release_samples=draw(st.integers(1, 20)), max_approach_mm_s=draw(st.floats(0, 500))),
        health=HealthConfig(enabled=draw(st.booleans()), rail_low_counts=draw(st.floats(0, 5)),
                            rail_high_counts=draw(st.floats(900, 1023)), rail_samples=draw(st.integers(1, 9)),
                            rail_high_samples=draw(st.integers(1, 9)), stuck_samples=draw(st.integers(2, 50)),
                            band_margin_frac=draw(st.floats(0, 1)), jump_counts=draw(_pos(1, 200)),
                            jump_min_units=draw(st.integers(2, 8)), jump_hold_s=draw(st.floats(0, 5)),
                            max_frames_lost=draw(st.integers(0, 9)), link_recover_frames=draw(st.integers(1, 9)),
                            probe_max_counts=draw(st.floats(0, 1000)), probe_silent_counts=draw(st.floats(0, 9)),
                            probe_frames=3, probe_window=draw(st.integers(3, 16)),
                            probe_open_frac=draw(_pos(0.01, 1.0)), led_min_counts=led_min,
                            led_max_counts=led_min + draw(_pos(1, 500)), dark_max_counts=draw(st.floats(1, 1023)),
                            dark_shift_max_counts=draw(st.floats(1, 100)), dark_shift_frames=draw(st.integers(1, 50)),
                            flicker_max_counts=draw(st.floats(1, 500)), flicker_hold_s=draw(st.floats(0, 60)),
                            fingerprint_check=draw(st.booleans()), fingerprint_frames=draw(st.integers(1, 100)),
                            fingerprint_tolerance_frac=draw(_pos(0.001, 0.2)), drift_max_frac=draw(_pos(0.01, 0.9)),
                            drift_smoothing_frames=draw(st.integers(1, 1000)),
                            led_line_tolerance_frac=draw(_pos(0.001, 0.5)), led_rise_max_frac=draw(_pos(0.01, 0.9))),
        tissue=TissueConfig(reflectance_min_rel=draw(_pos(0.05, 1.0)), reflectance_max_rel=draw(st.floats(1.0, 20.0)),
                            max_tilt_deg=draw(st.floats(0.0, 80.0)), tilt_exponent=draw(st.floats(0.0, 5.0))),
        rate_hz=draw(_pos(1.0, 5000.0)), led_line=draw(st.sampled_from(LED_LINES)))


def test_the_strategy_draws_every_key_of_the_configuration() -> None:
    """A key the strategy leaves at its default is a key the round trips never try."""
    drawn = {"rate_hz", "led_line", "segments", "rings", "filter", "ranging", "zones", "health", "tissue"}
    assert {f.name for f in fields(Config)} - {"source"} == drawn
    text = Path(__file__).read_text()
    source = text[text.index("def configs("):text.index("def test_the_strategy_draws")]
    for section in (SegmentConfig, RingConfig, FilterConfig, RangingConfig, ZoneConfig, HealthConfig, TissueConfig):
        missing = [f.name for f in fields(section) if f"{f.name}=" not in source]
        assert not missing, f"{section.__name__}: the strategy never draws {missing}"


@settings(max_examples=60)
@given(configs())
def test_document_and_toml_round_trips_are_exact(config: Config) -> None:
    doc = config_to_doc(config)
    assert config_from_dict(json.loads(json.dumps(doc)), file="<doc>").with_overrides(source=config.source) == config
    back = config_from_dict(tomllib.loads(config_to_toml(config)), file="<toml>")
    assert back.with_overrides(source=config.source) == config


@settings(max_examples=10)
@given(config=configs())
def test_a_recording_replays_with_the_configuration_it_ran_with(tmp_path_factory: pytest.TempPathFactory,
                                                               config: Config) -> None:
    path = tmp_path_factory.mktemp("rec") / "c.mcap"
    Recorder(path, config, None).close()
    assert RecordingReader(path).config == config


def test_the_shipped_file_and_its_document_agree() -> None:
    shipped = load_config()
    assert config_from_dict(config_to_doc(shipped)).with_overrides(source=shipped.source) == shipped


def test_an_angle_given_twice_is_an_error() -> None:
    from circumsense.errors import ConfigError

    with pytest.raises(ConfigError, match=r"rings\[0\]\.first_azimuth_deg and rings\[0\]\.first_azimuth_rad"):
        config_from_dict({"rings": [{"first_azimuth_deg": 10.0, "first_azimuth_rad": 0.1}]})
