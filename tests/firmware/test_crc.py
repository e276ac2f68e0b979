"""The firmware's CRC, run on the simulated ATmega328P: avr-libc's ``_crc_xmodem_update`` started
from 0xFFFF is CRC-16/CCITT-FALSE, the protocol's CRC (firmware/PROTOCOL.md, "CRC").

``crc_check.c`` is compiled with the firmware's flags against ``firmware/src/crc16.h`` and against
the portable C block printed in PROTOCOL.md (copied verbatim, so the documentation cannot drift),
and prints both CRCs of the test vector and of 65 buffers of length 0..64 over the UART. The
reference is the host's: ``binascii.crc_hqx(data, 0xFFFF)`` (the decoder's own check); the test
vector's value, CRC("123456789") = 0x29B1, is the catalogue's (CRC-16/IBM-3740, alias
CCITT-FALSE, in Greg Cook's CRC RevEng catalogue).
"""

from __future__ import annotations

import binascii

import pytest
from simavr_harness import build, build_crc_check, portable_crc_source, run_program, toolchain_missing

pytestmark = [
    pytest.mark.simavr,
    pytest.mark.skipif(toolchain_missing() is not None, reason=str(toolchain_missing())),
]


def case_data(n: int) -> bytes:
    """The bytes crc_check.c checks for length ``n`` (its header comment)."""
    return bytes(((k * 73 + 41) & 0xFF) ^ (k >> 3) for k in range(n))


@pytest.fixture(scope="module")
def crc_lines(tmp_path_factory: pytest.TempPathFactory) -> list[list[str]]:
    harness = build(channels=4, rate_hz=100).harness
    elf = build_crc_check(tmp_path_factory.mktemp("crc_check"))
    out = run_program(harness, elf, seconds=0.5).decode()
    lines = [line.split() for line in out.splitlines()]
    assert lines and lines[-1] == ["end"], f"crc_check did not finish: {out[-200:]!r}"
    return lines


def test_the_test_vector_on_the_avr(crc_lines: list[list[str]]) -> None:
    """CRC("123456789") = 0x29B1, from the firmware's crc16.h and from PROTOCOL.md's portable C."""
    vector = [line for line in crc_lines if line[0] == "vector"]
    assert vector == [["vector", str(0x29B1), str(0x29B1)]]
    assert binascii.crc_hqx(b"123456789", 0xFFFF) == 0x29B1  # the host's reference agrees


def test_firmware_and_portable_crc_equal_the_hosts_at_every_length(crc_lines: list[list[str]]) -> None:
    """Lengths 0..64 (every frame the firmware sends: 12..32 B of CRC span; 0 is the init value)."""
    cases = {int(line[1]): (int(line[2]), int(line[3])) for line in crc_lines if line[0] == "case"}
    assert sorted(cases) == list(range(65))
    for n, (firmware, portable) in cases.items():
        expected = binascii.crc_hqx(case_data(n), 0xFFFF)
        assert (firmware, portable) == (expected, expected), n


def test_the_portable_block_is_found_in_the_protocol() -> None:
    """The block compiled above is PROTOCOL.md's bitwise loop (not, say, the avr-libc snippet before it)."""
    src = portable_crc_source()
    assert "uint16_t crc16_ccitt_false(const uint8_t *data, uint8_t len)" in src
    assert "0x1021" in src and "_crc_xmodem_update" not in src
