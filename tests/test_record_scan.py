"""``Recording.scan`` parses the data section itself: it must give exactly what the ``mcap`` library
reads, in the same order, for every way a file can be written, and refuse damaged bytes clearly."""

from __future__ import annotations

import random
import struct
from pathlib import Path

import pytest
from mcap.writer import CompressionType, Writer
from radrv.errors import RadrvError
from radrv.record.reader import Recording
from radrv.record.scan import MAGIC, ScanError, scan

SESSIONS = sorted((Path(__file__).parent / "data" / "sessions").glob("*.mcap"))


def library(path: Path) -> list[tuple[str, int, bytes]]:
    with Recording(path) as rec:
        return [(c.topic, m.log_time, m.data) for _s, c, m in rec.messages(in_log_time_order=False)]


def written(path: Path, **options: object) -> Path:
    """Three channels, some declared late, 600 messages of random sizes and times (not sorted)."""
    rng = random.Random(7)
    with path.open("wb") as f:
        writer = Writer(f, **options)  # type: ignore[arg-type]
        writer.start("radrv-test", "test")
        schema = writer.register_schema("s", "jsonschema", b"{}")
        channels = [writer.register_channel("rad/r1/sensor/wrench", "json", schema)]
        for i in range(600):
            if i in (200, 400):
                channels.append(writer.register_channel(f"rad/r{i}/other/τόπος", "json", schema))
            payload = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 300)))
            writer.add_message(rng.choice(channels), log_time=rng.randrange(2**40), data=payload,
                               publish_time=0, sequence=i)
        writer.finish()
    return path


@pytest.mark.parametrize("path", SESSIONS, ids=lambda p: p.stem)
def test_every_recorded_session_scans_as_the_library_reads_it(path: Path) -> None:
    with Recording(path) as rec:
        assert list(rec.scan()) == library(path)


@pytest.mark.parametrize("options", [
    {"compression": CompressionType.ZSTD, "chunk_size": 4096},
    {"compression": CompressionType.LZ4, "chunk_size": 4096},
    {"compression": CompressionType.NONE, "chunk_size": 2048},
    {"use_chunking": False},
], ids=["zstd", "lz4", "uncompressed", "unchunked"])
def test_every_way_of_writing_scans_as_the_library_reads_it(tmp_path: Path,
                                                            options: dict[str, object]) -> None:
    path = written(tmp_path / "f.mcap", **options)
    expected = library(path)
    assert len(expected) == 600 and len({t for t, _, _ in expected}) == 3
    with Recording(path) as rec:
        assert list(rec.scan()) == expected


def test_damaged_bytes_end_in_one_error_naming_the_file(tmp_path: Path) -> None:
    """Every byte of a small file's data section overwritten in turn: the scan gives the messages
    or one RadrvError, never another exception (a reader of hostile files)."""
    good = written(tmp_path / "good.mcap", compression=CompressionType.NONE, chunk_size=512).read_bytes()
    damaged = tmp_path / "damaged.mcap"
    failures = 0
    for pos in range(8, 1600, 3):
        data = bytearray(good)
        data[pos] ^= 0xA5
        damaged.write_bytes(bytes(data))
        try:
            with Recording(damaged) as rec:
                list(rec.scan())
        except RadrvError as err:
            assert str(damaged) in str(err) and "BufferError" not in str(err), err  # the parse error itself
            failures += 1
    assert failures > 0


def test_what_is_not_mcap_says_so() -> None:
    with pytest.raises(ScanError, match="magic"):
        list(scan(b"PK\x03\x04 not a recording"))
    with pytest.raises(ScanError, match=r"cut short|runs past"):
        list(scan(b"\x89MCAP0\r\n\x01\xff\xff"))
    channel = struct.pack("<HHI", 1, 0, 1) + b"a" + struct.pack("<II", 0, 0)  # id 1, topic "a"
    short_message = struct.pack("<BQ", 0x04, len(channel)) + channel + struct.pack("<BQ", 0x05, 0)
    with pytest.raises(ScanError, match="too short"):  # not a message made up of the next bytes
        list(scan(MAGIC + short_message + struct.pack("<BQI", 0x0F, 4, 0)))
