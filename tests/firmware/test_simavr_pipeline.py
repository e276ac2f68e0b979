"""The real firmware under simavr, through a pseudo-terminal, into SerialSource and the pipeline.

ADC voltages are chosen from a known calibration curve so that each unit sits at a known
gap; the map must report those gaps. This is the hardware path end to end, minus the board,
with the firmware's default protocol v2: the pull-up probes reach the health check, which
must find every unit live.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from simavr_harness import Firmware, build, harness_pty, start, toolchain_missing

from circumsense.calibration import LogisticParams, fit_calibration, reading_from_gap
from circumsense.config import load_config
from circumsense.io.serial_source import SerialSource
from circumsense.messages import RangeStatus, Zone
from circumsense.pipeline import Pipeline

pytestmark = [
    pytest.mark.simavr,
    pytest.mark.skipif(toolchain_missing() is not None, reason=str(toolchain_missing())),
]

PARAMS = LogisticParams(v_max=900.0, k_per_mm=-2.2, d0_mm=1.6, epsilon=40.0)
GAPS_MM = np.array([0.9, 1.4, 1.9, 3.5])  # intrusion, warning, warning, beyond the band


@pytest.fixture(scope="module")
def fw4() -> Firmware:
    return build(channels=4, rate_hz=100)


def test_firmware_adc_values_become_the_expected_gaps(fw4: Firmware) -> None:
    config = load_config()
    d = np.linspace(0.6, 3.0, 60)
    v = np.stack([reading_from_gap(d, PARAMS)] * 4, axis=1)
    calib = fit_calibration(d, v, config.unit_names(), model="logistic4")
    counts = reading_from_gap(GAPS_MM, PARAMS)
    # simavr's ADC rounds down: feed the middle of each count's voltage interval.
    mv = [round(float(c + 0.5) / 1023.0 * 5000.0) for c in np.round(counts)]
    pipe = Pipeline(config, calib)
    updates = []
    frames = []
    with harness_pty(fw4, mv, seconds=1.0) as (path, proc):
        source = SerialSource(path, config, reconnect=False)
        try:
            start(proc)
            t_end = time.monotonic() + 10.0
            while time.monotonic() < t_end and len(updates) < 60:
                frame = source.read(timeout_s=0.5)
                if frame is not None:
                    frames.append(frame)
                    updates.append(pipe.step(frame))
            health = source.health()
        finally:
            source.close()
    assert len(updates) >= 60, f"only {len(updates)} frames arrived; link health {health}"
    assert health.crc_errors == 0 and health.seq_gaps == 0
    last = updates[-1]
    # Quantisation to whole counts moves a gap by < 0.01 mm at these slopes.
    np.testing.assert_allclose(last.gap_mm[:3], GAPS_MM[:3], atol=0.02)
    assert last.status[3] == RangeStatus.OUT_OF_RANGE
    assert last.zones.tolist() == [Zone.INTRUSION, Zone.WARNING, Zone.WARNING, Zone.SAFE]
    seqs = [u.seq for u in updates]
    assert np.all(np.diff(seqs) == 1)
    # the default firmware sends protocol v2: every frame carries the live inputs' pull-up probes
    assert all(f.probe_counts is not None and np.all(f.probe_counts > f.readings_counts) for f in frames)
    assert not any(last.reasons), last.reasons
