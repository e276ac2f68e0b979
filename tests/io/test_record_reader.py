"""The replay's record reader (recording.read_records) against mcap's own StreamReader, record for record."""

from __future__ import annotations

import io
import math
import struct
from pathlib import Path
from typing import Any

import pytest
from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Schema
from mcap.stream_reader import StreamReader

from circumsense.config import load_config
from circumsense.io.recording import PREFIX, Recorder, read_records
from support.io_fakes import make_frame, make_update

V1_FILE = Path(__file__).parent / "data" / "format_v1_sim_40frames.mcap"


def _key(r: Any) -> tuple[Any, ...]:
    """A record's fields as mcap reads them (the records a replay can see)."""
    if isinstance(r, Message):
        return ("message", r.channel_id, r.sequence, r.log_time, r.publish_time, bytes(r.data))
    if isinstance(r, Channel):
        return ("channel", r.id, r.topic, r.message_encoding, r.schema_id, tuple(sorted(r.metadata.items())))
    if isinstance(r, Schema):
        return ("schema", r.id, r.name, r.encoding, bytes(r.data))
    assert isinstance(r, Footer)
    return ("footer", r.summary_start, r.summary_offset_start, r.summary_crc)


def _read(reader: Any) -> tuple[list[tuple[Any, ...]], str | None]:
    """The records a reader yields before it stops, and the kind of error that stopped it (None: none)."""
    out = []
    try:
        for r in reader:
            if isinstance(r, Message | Channel | Schema | Footer):
                out.append(_key(r))
    except (McapError, EOFError, struct.error) as exc:  # mcap's reader: struct.error on a short read
        return out, type(exc).__name__
    return out, None


def _mcap(data: bytes) -> tuple[list[tuple[Any, ...]], str | None]:
    return _read(StreamReader(io.BytesIO(data), skip_magic=False).records)


def _ours(data: bytes, topics: Any = None, block_size: int = 1 << 20) -> tuple[list[tuple[Any, ...]], str | None]:
    return _read(read_records(io.BytesIO(data), topics, block_size=block_size))


def _recording(tmp_path: Path, n: int, chunk_size: int = 64 * 1024) -> bytes:
    path = tmp_path / "r.mcap"
    with Recorder(path, load_config(), None, chunk_size=chunk_size) as rec:
        for i in range(n):
            rec.write_frame(make_frame(i, probe=i % 2 == 0))
            rec.write_update(make_update(i))
            rec.write_truth(0.1 + i * 0.01, {"gap_mm": [1.0, 2.0, math.nan, 4.0]}, seq=i)
    return path.read_bytes()


@pytest.mark.parametrize("block_size", [64, 4096, 1 << 20])
def test_every_record_as_mcap_reads_it(tmp_path: Path, block_size: int) -> None:
    """Channels, schemas, messages (in and out of chunks) and the footer, in order, field for field,
    whatever the block the file is read in (records across block boundaries)."""
    data = _recording(tmp_path, 120, chunk_size=2048)
    want, err = _mcap(data)
    assert err is None and sum(k[0] == "message" for k in want) >= 3 * 120 and want[-1][0] == "footer"
    assert _ours(data, block_size=block_size) == (want, None)


def test_a_recording_of_format_1_as_mcap_reads_it() -> None:
    data = V1_FILE.read_bytes()
    want = _mcap(data)
    assert want[1] is None and any(k[0] == "message" for k in want[0])
    assert _ours(data) == want


def test_only_the_messages_of_the_topics_asked_for(tmp_path: Path) -> None:
    data = _recording(tmp_path, 30)
    every, _ = _mcap(data)
    topics = {PREFIX + "raw_frames", PREFIX + "map_updates"}
    ids = {k[1] for k in every if k[0] == "channel" and k[2] in topics}
    want = [k for k in every if k[0] != "message" or k[1] in ids]
    got, err = _ours(data, topics)
    assert err is None and got == want
    assert sum(k[0] == "message" for k in got) == 60


@pytest.mark.parametrize("keep", [0.0, 0.003, 0.1, 0.37, 0.5, 0.81, 0.97, 0.999])
def test_a_file_cut_short_reads_as_far_as_mcap_reads_it(tmp_path: Path, keep: float) -> None:
    """A recording cut anywhere (a crash before the footer): the same records before the error, and an
    error (mcap's end-of-file or bad magic) where mcap raises one."""
    data = _recording(tmp_path, 200, chunk_size=2048)
    cut = data[: int(len(data) * keep)]
    want, want_err = _mcap(cut)
    got, got_err = _ours(cut, block_size=4096)
    assert got == want
    assert want_err is not None and got_err is not None


def test_a_damaged_chunk_yields_none_of_its_records(tmp_path: Path) -> None:
    """A chunk whose content does not decompress: the records before it, then mcap's error (or
    zstandard's), as mcap; none of that chunk's records."""
    data = bytearray(_recording(tmp_path, 60, chunk_size=2048))
    at = data.index(b"zstd", len(data) // 2) + 4 + 8 + 20  # inside the compressed data of a middle chunk
    data[at:at + 16] = b"\xff" * 16
    want: list[Any] = []
    try:
        for r in StreamReader(io.BytesIO(bytes(data)), skip_magic=False).records:
            want.append(_key(r) if isinstance(r, Message | Channel | Schema | Footer) else None)
    except Exception:
        pass
    got: list[Any] = []
    with pytest.raises(Exception):  # noqa: B017 -- whatever decompression raises, as with mcap
        for r in read_records(io.BytesIO(bytes(data))):
            got.append(_key(r))
    assert got == [k for k in want if k is not None]
    assert 0 < len(got) < len(_mcap(bytes(_recording(tmp_path, 60, chunk_size=2048)))[0])
