"""End to end: the real firmware on a simulated ATmega328P (simavr), decoded by the host parser.

Expected readings: the UNO's ADC with the AVcc = 5 V reference gives
``round(V / 5 V · 1023)`` counts within ±2 (simavr truncates, the datasheet allows ±2 LSB).
Expected timing: Timer1 CTC at F_CPU/8 = 2 MHz with OCR1A = 2e6/RATE_HZ - 1, so frame k
is stamped k · 1e6/RATE_HZ µs after boot and carries seq k (the first tick is k = 1).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from simavr_harness import Firmware, build, harness_pty, run_harness, start, toolchain_missing

from circumsense.io.protocol import FrameDecoder, WireFrame, frame_length

pytestmark = [
    pytest.mark.simavr,
    pytest.mark.skipif(toolchain_missing() is not None, reason=str(toolchain_missing())),
]


def expected_counts(mv: list[int]) -> np.ndarray:
    return np.round(np.asarray(mv) / 5000.0 * 1023.0)


def decode(data: bytes) -> tuple[list[WireFrame], FrameDecoder]:
    """Decode a whole capture; the last frame may be cut off mid-transmission and stays held."""
    dec = FrameDecoder()
    return dec.feed(data), dec


@pytest.fixture(scope="module")
def fw4() -> Firmware:
    return build(channels=4, rate_hz=100)


def test_default_firmware_4ch_100hz(fw4: Firmware) -> None:
    """2 s at 100 Hz: 199 or 200 clean frames, seq 1, 2, ..., 10 000 µs apart, readings = V/5·1023 ± 2."""
    mv = [0, 1250, 3300, 5000]
    data = run_harness(fw4, mv, seconds=2.0)
    frames, dec = decode(data)
    assert dec.errors == 0 and dec.resync_bytes == 0
    assert 198 <= len(frames) <= 200
    assert len(data) == len(frames) * frame_length(4)
    seq = np.array([f.seq for f in frames])
    t_us = np.array([f.device_t_us for f in frames], dtype=np.int64)
    assert seq[0] == 1 and np.all(np.diff(seq) == 1)
    dt = np.diff(t_us)
    assert np.all(np.abs(dt - 10_000) <= 100)  # ±1 %; the firmware is in fact exact
    assert t_us[0] == 10_000
    readings = np.stack([f.readings_counts for f in frames])
    assert readings.shape == (len(frames), 4)
    assert np.all(np.abs(readings - expected_counts(mv)) <= 2)


def test_schedule_changes_inputs_at_the_given_time(fw4: Firmware) -> None:
    """ADC0 steps 1000 → 4000 mV at 300 ms: frames stamped ≥ 310 ms read the new value."""
    data = run_harness(fw4, [1000, 2000, 3000, 4000], seconds=0.6, schedule="0 1000 2000 3000 4000\n300 4000\n")
    frames, _ = decode(data)
    before = [f for f in frames if f.device_t_us is not None and f.device_t_us <= 290_000]
    after = [f for f in frames if f.device_t_us is not None and f.device_t_us >= 310_000]
    assert before and after
    assert all(abs(f.readings_counts[0] - 205) <= 2 for f in before)
    assert all(abs(f.readings_counts[0] - 818) <= 2 for f in after)
    assert all(abs(f.readings_counts[3] - 818) <= 2 for f in frames)


def test_2ch_at_1khz_keeps_up() -> None:
    """1 kHz × 2 channels = 16 kB/s < 25 kB/s at 250 kbaud: no frame dropped, 1000 µs apart."""
    fw = build(channels=2, rate_hz=1000)
    frames, dec = decode(run_harness(fw, [2500, 100], seconds=0.5))
    assert dec.errors == 0
    assert len(frames) >= 495
    assert np.all(np.diff([f.seq for f in frames]) == 1)
    assert np.all(np.diff([f.device_t_us for f in frames]) == 1000)
    assert all(f.n_channels == 2 for f in frames)
    assert np.all(np.abs(np.stack([f.readings_counts for f in frames]) - expected_counts([2500, 100])) <= 2)


def test_overload_drops_whole_frames_and_seq_gaps_show_it() -> None:
    """6 ch at 2 kHz needs 48 kB/s (> 25 kB/s) and 6 × 104 µs of ADC per 500 µs tick.

    The firmware must never block or send a torn frame: every frame that arrives is
    valid, time stamps stay tied to seq (t = 500 µs · seq), and the loss shows as gaps.
    About one tick in two is sampled (ADC) and the UART carries ~950 frames/s of 24 B
    (simavr counts 11 bits per byte: 22.7 kB/s), so ~470 frames arrive in 0.5 s.
    """
    fw = build(channels=6, rate_hz=2000)
    data = run_harness(fw, [100, 200, 300, 400, 500, 600], seconds=0.5)
    frames, dec = decode(data)
    assert dec.errors == 0 and dec.resync_bytes == 0
    seq = np.array([f.seq for f in frames])
    t_us = np.array([f.device_t_us for f in frames])
    assert np.all(t_us == 500 * seq)
    gaps = np.diff(seq)
    assert np.all(gaps >= 1) and np.any(gaps > 1)
    assert 350 <= len(frames) <= 520


def test_pty_bridge_with_pyserial(fw4: Firmware) -> None:
    """The harness owns a pty; pyserial opens it like /dev/ttyACM0 and reads real-time frames."""
    import serial

    with harness_pty(fw4, [1000, 2000, 3000, 4000], seconds=0.5) as (path, proc):
        port = serial.serial_for_url(path, baudrate=250000, timeout=0.1)
        try:
            start(proc)
            dec = FrameDecoder()
            frames: list[WireFrame] = []
            t_end = time.monotonic() + 5.0
            try:
                while proc.poll() is None and time.monotonic() < t_end:
                    frames += dec.feed(port.read(4096))
            except serial.SerialException:
                pass  # the harness closed the pty at the end: a pulled cable
        finally:
            port.close()
    assert dec.errors == 0
    assert len(frames) >= 45
    assert np.all(np.diff([f.seq for f in frames]) == 1)
    readings = np.stack([f.readings_counts for f in frames])
    assert np.all(np.abs(readings - expected_counts([1000, 2000, 3000, 4000])) <= 2)


@pytest.mark.parametrize(
    ("var", "value", "message"), [("CHANNELS", 7, "CHANNELS must be 1..6"), ("RATE_HZ", 20, "RATE_HZ out of range")]
)
def test_build_refuses_impossible_configuration(tmp_path, var: str, value: int, message: str) -> None:
    """The UNO has A0-A5 only, and Timer1 at 2 MHz cannot count periods longer than 32.8 ms."""
    with pytest.raises(RuntimeError, match=message):
        build(**{var.lower(): value}, build_dir=tmp_path)  # type: ignore[arg-type]
