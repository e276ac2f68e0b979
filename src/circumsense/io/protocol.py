"""Wire protocol v1 between the Arduino firmware and the host (firmware/PROTOCOL.md).

A binary frame is ``12 + 2 n`` bytes, little-endian::

    offset  size  field
    0       2     sync 0xA5 0x5A
    2       1     version (1)
    3       1     n_channels n (1..26)
    4       2     seq, u16, wraps
    6       4     device time, u32, µs since boot, wraps
    10      2n    n readings, u16, 10-bit ADC counts 0..1023
    10+2n   2     CRC-16/CCITT-FALSE over bytes [2, 10+2n), u16

The host also reads plain CSV text, one line of ``n`` integers per sample
(``"512,498,530,601\\n"``; commas, semicolons, tabs or spaces separate), the
output of most lab sketches; :class:`AutoDecoder` tells the two apart.

Corruption is data, not an exception: every decoder here counts what it
rejected (``crc_errors``, ``resync_bytes``, ...) and never yields a frame whose
CRC or header failed. Decoders are incremental (feed any chunking of the byte
stream, get the same frames) and hold at most one incomplete frame or line.
"""

from __future__ import annotations

import binascii
import re
import struct
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from circumsense.errors import FrameError

__all__ = [
    "HEADER_LEN",
    "MAX_CHANNELS",
    "MAX_COUNTS",
    "MAX_FRAME_LEN",
    "SYNC",
    "VERSION",
    "AutoDecoder",
    "CounterUnwrapper",
    "CsvLineDecoder",
    "FrameDecoder",
    "StreamFormat",
    "WireFrame",
    "crc16_ccitt_false",
    "decode_all",
    "encode_frame",
    "frame_length",
]

SYNC = b"\xa5\x5a"  #: the two sync bytes that open every binary frame
VERSION = 1  #: the protocol version this module speaks
MAX_CHANNELS = 26  #: 12 + 2·26 = 64 bytes, the UNO's TX buffer
MAX_COUNTS = 1023  #: largest valid 10-bit reading
HEADER_LEN = 10  #: sync + version + n_channels + seq + device time
CRC_LEN = 2
MAX_FRAME_LEN = HEADER_LEN + 2 * MAX_CHANNELS + CRC_LEN

_HEADER = struct.Struct("<BBHI")  # version, n_channels, seq, device_t_us (after the sync)
_CRC = struct.Struct("<H")
_READINGS = [struct.Struct(f"<{n}H") for n in range(MAX_CHANNELS + 1)]


def frame_length(n_channels: int) -> int:
    """Length of a binary frame carrying ``n_channels`` readings, bytes (``12 + 2 n``)."""
    return HEADER_LEN + 2 * n_channels + CRC_LEN


def crc16_ccitt_false(data: bytes | bytearray | memoryview, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE of ``data``: poly 0x1021, init 0xFFFF, not reflected, xorout 0.

    Parameters
    ----------
    data : bytes-like
        The bytes to check (for a frame: offsets 2 .. 10 + 2n).
    crc : int, optional
        Running value, to continue a CRC over several chunks.

    Returns
    -------
    int
        The CRC, 0..0xFFFF.

    Examples
    --------
    The catalogue check value (Greg Cook's CRC catalogue, "CRC-16/IBM-3740"):

    >>> hex(crc16_ccitt_false(b"123456789"))
    '0x29b1'
    """
    # binascii.crc_hqx is exactly this polynomial without reflection or final xor.
    return binascii.crc_hqx(data, crc)


def encode_frame(seq: int, device_t_us: int, readings: ArrayLike, version: int = VERSION) -> bytes:
    """Encode one sample as a binary frame of protocol v1.

    Parameters
    ----------
    seq : int
        Sequence number, 0..65535 (the caller wraps: ``seq & 0xFFFF``).
    device_t_us : int
        Device time, µs, 0..2**32 - 1 (the caller wraps).
    readings : array_like of int, shape (n,)
        ADC counts 0..1023, ``1 <= n <= 26``.
    version : int, optional
        Version byte; only tests write anything but :data:`VERSION`.

    Returns
    -------
    bytes
        ``12 + 2 n`` bytes.

    Raises
    ------
    FrameError
        If a field does not fit its wire width or a reading is outside 0..1023.
    """
    values = np.asarray(readings)
    if values.ndim != 1 or not 1 <= values.shape[0] <= MAX_CHANNELS:
        raise FrameError(
            f"encode_frame: readings must have shape (n,) with 1 <= n <= {MAX_CHANNELS}, got shape {values.shape}"
        )
    if not np.all(np.isfinite(values)) or np.any(values != np.round(values)):
        raise FrameError(f"encode_frame: readings must be whole ADC counts, got {values.tolist()}")
    if np.any(values < 0) or np.any(values > MAX_COUNTS):
        raise FrameError(f"encode_frame: readings must be 0..{MAX_COUNTS} counts, got {values.tolist()}")
    if not 0 <= seq <= 0xFFFF:
        raise FrameError(f"encode_frame: seq must be 0..65535 (u16 at byte offset 4), got {seq}")
    if not 0 <= device_t_us <= 0xFFFFFFFF:
        raise FrameError(f"encode_frame: device_t_us must be 0..2**32-1 (u32 at byte offset 6), got {device_t_us}")
    if not 0 <= version <= 0xFF:
        raise FrameError(f"encode_frame: version must be a byte, got {version}")
    n = values.shape[0]
    body = _HEADER.pack(version, n, seq, device_t_us) + _READINGS[n].pack(*values.astype(np.int64).tolist())
    return SYNC + body + _CRC.pack(crc16_ccitt_false(body))


@dataclass(frozen=True, slots=True)
class WireFrame:
    """One decoded sample.

    Attributes
    ----------
    seq : int or None
        Device sequence number as sent, 0..65535 (wraps); ``None`` for CSV lines,
        which carry none.
    device_t_us : int or None
        Device time as sent, µs, 0..2**32 - 1 (wraps); ``None`` for CSV lines.
    readings_counts : ndarray of float64, shape (n_channels,)
        ADC counts 0..1023.
    offset : int
        Byte offset in the whole stream fed to the decoder where the frame (its
        first sync byte) or the line starts.
    """

    seq: int | None
    device_t_us: int | None
    readings_counts: NDArray[np.float64]
    offset: int

    @property
    def n_channels(self) -> int:
        return int(self.readings_counts.shape[0])


class FrameDecoder:
    """Incremental decoder of binary protocol v1 frames.

    Scans for the sync bytes, checks the header (version, channel count), waits
    for the whole frame, checks the CRC and the 10-bit range of every reading.
    A candidate that fails any check is counted and skipped by one byte, so a
    real frame hiding behind a false sync is still found; nothing that failed
    is ever yielded. The internal buffer never holds more than one incomplete
    frame (< 64 bytes) between calls.

    Parameters
    ----------
    expected_channels : int, optional
        If given, frames with another channel count are rejected as header errors.

    Attributes
    ----------
    frames_ok : int
        Frames yielded.
    crc_errors : int
        Complete candidates whose CRC did not match.
    header_errors : int
        Candidates with n_channels 0, > 26 or not ``expected_channels``.
    version_errors : int
        Candidates with a version byte other than 1 (counted, refused).
    range_errors : int
        CRC-valid candidates with a reading > 1023.
    resync_bytes : int
        Bytes skipped while looking for the next valid frame.
    bytes_in : int
        Bytes fed so far.
    """

    def __init__(self, expected_channels: int | None = None) -> None:
        if expected_channels is not None and not 1 <= expected_channels <= MAX_CHANNELS:
            raise FrameError(f"FrameDecoder: expected_channels must be 1..{MAX_CHANNELS}, got {expected_channels}")
        self.expected_channels = expected_channels
        self._pending = b""
        self._pending_offset = 0  # stream offset of _pending[0]
        self.frames_ok = 0
        self.crc_errors = 0
        self.header_errors = 0
        self.version_errors = 0
        self.range_errors = 0
        self.resync_bytes = 0
        self.bytes_in = 0

    @property
    def errors(self) -> int:
        """All rejected candidates: CRC, header, version and range errors."""
        return self.crc_errors + self.header_errors + self.version_errors + self.range_errors

    def flush(self) -> list[WireFrame]:
        """End of stream: give up on the incomplete candidate held, return any frames behind it.

        A corrupted header announcing more channels than were sent holds the
        frames after it until enough bytes arrive (at most 64); on a live stream
        they do, at the end of a recording they never will.
        """
        out: list[WireFrame] = []
        while self._pending:
            self._pending = self._pending[1:]  # drop the sync byte of the incomplete candidate
            self._pending_offset += 1
            self.resync_bytes += 1
            out += self.feed(b"")
        return out

    def feed(self, data: bytes | bytearray | memoryview) -> list[WireFrame]:
        """Consume ``data``; return the frames it completed, in stream order."""
        self.bytes_in += len(data)
        buf = self._pending + bytes(data) if self._pending else bytes(data)
        base = self._pending_offset
        found: list[tuple[int, int, tuple[int, ...], int]] = []
        find = buf.find
        unpack_header = _HEADER.unpack_from
        expected = self.expected_channels
        size = len(buf)
        pos = 0
        skipped = 0
        while True:
            i = find(SYNC, pos)
            if i < 0:
                # keep a trailing 0xA5: it may be the first half of the next sync
                keep = size - 1 if size > pos and buf[size - 1] == 0xA5 else size
                skipped += keep - pos
                pos = keep
                break
            skipped += i - pos
            pos = i
            if size - pos < 4:
                break
            version = buf[pos + 2]
            n = buf[pos + 3]
            if version != VERSION:
                self.version_errors += 1
                pos += 1
                skipped += 1
                continue
            if n == 0 or n > MAX_CHANNELS or (expected is not None and n != expected):
                self.header_errors += 1
                pos += 1
                skipped += 1
                continue
            end = pos + HEADER_LEN + 2 * n
            if end + CRC_LEN > size:
                break  # incomplete: wait for more bytes
            crc = buf[end] | (buf[end + 1] << 8)
            if binascii.crc_hqx(buf[pos + 2 : end], 0xFFFF) != crc:
                self.crc_errors += 1
                pos += 1
                skipped += 1
                continue
            readings = _READINGS[n].unpack_from(buf, pos + HEADER_LEN)
            if max(readings) > MAX_COUNTS:
                self.range_errors += 1
                pos += 1
                skipped += 1
                continue
            _, _, seq, t_us = unpack_header(buf, pos + 2)
            found.append((seq, t_us, readings, base + pos))
            pos = end + CRC_LEN
        self.resync_bytes += skipped
        out = _frames_from(found)
        self.frames_ok += len(out)
        self._pending = buf[pos:]
        self._pending_offset = base + pos
        return out


def _frames_from(found: list[tuple[int, int, tuple[int, ...], int]]) -> list[WireFrame]:
    """Build frames; one float64 array for all readings of a chunk (rows are views) when widths agree."""
    if not found:
        return []
    if len(found) > 1 and len({len(r) for _, _, r, _ in found}) == 1:
        rows = np.array([r for _, _, r, _ in found], dtype=np.float64)
        return [WireFrame(s, t, row, o) for (s, t, _, o), row in zip(found, rows, strict=True)]
    return [WireFrame(s, t, np.array(r, dtype=np.float64), o) for s, t, r, o in found]


_CSV_SPLIT = re.compile(rb"[,;\s]+")
_CSV_LINE = re.compile(rb"[0-9,; \t]+")


class CsvLineDecoder:
    """Incremental decoder of CSV text lines of ``analogRead`` values.

    A line of ``n`` integers (0..1023) is one sample of ``n`` channels; there is
    no time or sequence column. Lines end in ``\\n`` (a ``\\r`` before it is
    ignored); fields are separated by commas, semicolons, tabs or spaces. The
    channel count locks to the first valid line (or ``expected_channels``);
    lines with another count, non-numeric text (a sketch's banner) or values
    > 1023 are counted in ``line_errors`` and skipped. Blank lines are ignored.

    Parameters
    ----------
    expected_channels : int, optional
        Channel count to require; by default the first valid line sets it.
    skip_first_line : bool, optional
        Discard everything before the first newline (default True): a reader
        that opens a port mid-line cannot tell a fragment from a short line.
    max_line_len : int, optional
        A line longer than this (bytes) is garbage; it is skipped and counted.

    Attributes
    ----------
    frames_ok, line_errors, resync_bytes, bytes_in : int
        Lines yielded; lines rejected; bytes discarded (fragments, rejected
        lines, over-long garbage); bytes fed.
    """

    def __init__(
        self,
        expected_channels: int | None = None,
        skip_first_line: bool = True,
        max_line_len: int = 256,
    ) -> None:
        if expected_channels is not None and not 1 <= expected_channels <= MAX_CHANNELS:
            raise FrameError(f"CsvLineDecoder: expected_channels must be 1..{MAX_CHANNELS}, got {expected_channels}")
        self.n_channels = expected_channels
        self.max_line_len = max_line_len
        self._skipping = skip_first_line
        self._pending = b""
        self._pending_offset = 0
        self._overlong = False
        self.frames_ok = 0
        self.line_errors = 0
        self.resync_bytes = 0
        self.bytes_in = 0

    def parse_line(self, line: bytes) -> tuple[int, ...] | None:
        """Parse one line (without ``\\n``) into counts, or ``None`` if it is not a valid sample."""
        text = line.strip()
        if not text or _CSV_LINE.fullmatch(text) is None:
            return None
        try:
            values = tuple(int(f) for f in _CSV_SPLIT.split(text) if f)
        except ValueError:
            return None
        if not values or len(values) > MAX_CHANNELS or max(values) > MAX_COUNTS:
            return None
        return values

    def feed(self, data: bytes | bytearray | memoryview) -> list[WireFrame]:
        """Consume ``data``; return one frame per complete valid line."""
        self.bytes_in += len(data)
        buf = self._pending + bytes(data) if self._pending else bytes(data)
        base = self._pending_offset
        out: list[WireFrame] = []
        pos = 0
        while True:
            nl = buf.find(b"\n", pos)
            if nl < 0:
                if len(buf) - pos > self.max_line_len:
                    # no newline in sight: drop the garbage, remember we are mid-line
                    self.resync_bytes += len(buf) - pos
                    if not self._overlong and not self._skipping:
                        self.line_errors += 1
                    self._overlong = True
                    pos = len(buf)
                break
            line = buf[pos:nl]
            start = pos
            pos = nl + 1
            if self._skipping or self._overlong:
                self.resync_bytes += pos - start
                self._skipping = self._overlong = False
                continue
            if not line.strip():
                continue
            values = self.parse_line(line) if len(line) <= self.max_line_len else None
            if values is not None and self.n_channels is None:
                self.n_channels = len(values)
            if values is None or len(values) != self.n_channels:
                self.line_errors += 1
                self.resync_bytes += pos - start
                continue
            out.append(WireFrame(None, None, np.array(values, dtype=np.float64), base + start))
        self.frames_ok += len(out)
        self._pending = buf[pos:]
        self._pending_offset = base + pos
        return out


class StreamFormat(StrEnum):
    """What an :class:`AutoDecoder` has decided it is receiving."""

    DETECTING = "detecting"
    BINARY = "binary"
    CSV = "csv"


class AutoDecoder:
    """Decode a stream that is either binary protocol v1 or CSV lines, telling which.

    Until it decides, every byte goes to both a :class:`FrameDecoder` and a
    :class:`CsvLineDecoder` and nothing is yielded. It locks to binary at the
    first CRC-valid frame (a false one needs a sync, a valid header and a CRC
    match: about 2**-32 per random position), and to CSV after
    ``csv_lock_lines`` consecutive valid lines of equal channel count with no
    binary frame; at the lock it yields the frames the chosen decoder already
    holds. If a locked stream yields nothing for ``relock_bytes`` bytes (a
    re-flashed device, another sketch), it goes back to detecting.

    Parameters
    ----------
    expected_channels : int, optional
        Passed to both decoders.
    csv_lock_lines : int, optional
        Consecutive valid CSV lines needed to lock to CSV (default 3).
    relock_bytes : int, optional
        Bytes without a valid frame after which a locked decoder re-detects.

    Attributes
    ----------
    mode : StreamFormat
        ``detecting``, ``binary`` or ``csv``.
    binary : FrameDecoder
    csv : CsvLineDecoder
    """

    def __init__(
        self,
        expected_channels: int | None = None,
        csv_lock_lines: int = 3,
        relock_bytes: int = 4096,
    ) -> None:
        self.expected_channels = expected_channels
        self.csv_lock_lines = csv_lock_lines
        self.relock_bytes = relock_bytes
        self.mode = StreamFormat.DETECTING
        self.relocks = 0
        self._retired = {"crc_errors": 0, "resync_bytes": 0, "frames_ok": 0}
        self._new_decoders()
        self._bytes_since_ok = 0

    def _new_decoders(self) -> None:
        self.binary = FrameDecoder(self.expected_channels)
        self.csv = CsvLineDecoder(self.expected_channels)
        self._held_binary: list[WireFrame] = []
        self._held_csv: list[WireFrame] = []

    @property
    def frames_ok(self) -> int:
        """Frames yielded so far (in whichever format)."""
        if self.mode is StreamFormat.CSV:
            return self._retired["frames_ok"] + self.csv.frames_ok
        return self._retired["frames_ok"] + self.binary.frames_ok

    @property
    def crc_errors(self) -> int:
        """CRC errors of the binary decoder (0 on a CSV stream)."""
        return self._retired["crc_errors"] + (0 if self.mode is StreamFormat.CSV else self.binary.crc_errors)

    @property
    def resync_bytes(self) -> int:
        """Bytes discarded by the decoder in use (binary while detecting)."""
        current = self.csv.resync_bytes if self.mode is StreamFormat.CSV else self.binary.resync_bytes
        return self._retired["resync_bytes"] + current

    def feed(self, data: bytes | bytearray | memoryview) -> list[WireFrame]:
        """Consume ``data``; return decoded frames once the format is known."""
        if self.mode is StreamFormat.BINARY:
            return self._locked(self.binary.feed(data), len(data))
        if self.mode is StreamFormat.CSV:
            return self._locked(self.csv.feed(data), len(data))
        self._held_binary.extend(self.binary.feed(data))
        self._held_csv.extend(self.csv.feed(data))
        if self._held_binary:
            self.mode = StreamFormat.BINARY
            out, self._held_binary, self._held_csv = self._held_binary, [], []
            self._bytes_since_ok = 0
            return out
        if self.csv.line_errors:
            # a rejected line breaks the run of consecutive valid lines
            self._held_csv.clear()
            self.csv.line_errors = 0
            self.csv.n_channels = self.expected_channels
        if len(self._held_csv) >= self.csv_lock_lines:
            self.mode = StreamFormat.CSV
            out, self._held_binary, self._held_csv = self._held_csv, [], []
            self._bytes_since_ok = 0
            return out
        return []

    def _locked(self, frames: list[WireFrame], n_bytes: int) -> list[WireFrame]:
        if frames:
            self._bytes_since_ok = 0
        else:
            self._bytes_since_ok += n_bytes
            if self._bytes_since_ok > self.relock_bytes:
                self._retire()
        return frames

    def _retire(self) -> None:
        self._retired["frames_ok"] = self.frames_ok
        self._retired["crc_errors"] = self.crc_errors
        self._retired["resync_bytes"] = self.resync_bytes
        self.mode = StreamFormat.DETECTING
        self.relocks += 1
        self._bytes_since_ok = 0
        self._new_decoders()


class CounterUnwrapper:
    """Unwrap a wrapping counter (seq u16, device time u32) into a monotonic int.

    Each value is taken as the nearest forward step from the previous one
    modulo ``modulus`` (steps of half the modulus or more count as backwards,
    i.e. a duplicate or reordering, and return a smaller value).

    Parameters
    ----------
    modulus : int
        2**16 for ``seq``, 2**32 for ``device_t_us``.

    Examples
    --------
    >>> u = CounterUnwrapper(2**16)
    >>> [u.unwrap(s) for s in (65534, 65535, 0, 3)]
    [65534, 65535, 65536, 65539]
    """

    def __init__(self, modulus: int) -> None:
        if modulus < 2:
            raise FrameError(f"CounterUnwrapper: modulus must be >= 2, got {modulus}")
        self.modulus = modulus
        self._last: int | None = None

    def reset(self) -> None:
        """Forget the history (after a reconnect or device reset)."""
        self._last = None

    def unwrap(self, raw: int) -> int:
        """The unwrapped value of ``raw`` (0 <= raw < modulus)."""
        if self._last is None:
            self._last = raw % self.modulus
            return self._last
        m = self.modulus
        step = (raw - self._last) % m
        if step >= m // 2:
            step -= m
        self._last += step
        return self._last


def decode_all(data: bytes, expected_channels: int | None = None) -> list[WireFrame]:
    """Decode a whole byte string of binary frames (a convenience for tests and tools)."""
    return FrameDecoder(expected_channels).feed(data)
