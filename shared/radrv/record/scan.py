"""The messages of an MCAP file's data section, parsed straight from its bytes, in file order.

For readers that go through a whole recording once (``replay --check``, the session report): the
``mcap`` library builds several objects per message and reads every field through a stream
object, about 10 µs a message; a message here is one ``unpack_from`` and one slice. Only what
those readers need is parsed: channels (id -> topic) and messages (topic, log time, data), inside
chunks or not; every other record is skipped by its length. Layout as the MCAP specification
gives it (https://mcap.dev/spec): little-endian; a record is an opcode byte, a uint64 content
length and the content; a string is a uint32 length and UTF-8.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator

MAGIC = b"\x89MCAP0\r\n"
CHANNEL, MESSAGE, CHUNK, DATA_END, FOOTER = 0x04, 0x05, 0x06, 0x0F, 0x02
_RECORD = struct.Struct("<BQ")  # opcode, content length
_MESSAGE = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time; then the data
_CHANNEL = struct.Struct("<HHI")  # id, schema id, topic length; then the topic, encoding, metadata
_CHUNK = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_U64 = struct.Struct("<Q")

Item = tuple[str, int, bytes]  # topic, log time (ns), data


class ScanError(ValueError):
    """The bytes are not the MCAP the specification describes (what and where)."""


def scan(data: bytes | memoryview) -> Iterator[Item]:
    """``(topic, log time, data)`` of every message of the data section, in file order."""
    if bytes(data[: len(MAGIC)]) != MAGIC:
        raise ScanError("no MCAP magic at the start")
    view = memoryview(data)
    yield from _items(view, len(MAGIC), len(view), {}, outer=True)


def _items(view: memoryview, pos: int, stop: int, topics: dict[int, str], outer: bool) -> Iterator[Item]:
    """The messages of the records in ``view[pos:stop]``: the data section (``outer``, where chunks
    are opened and the section's end ends it) or one chunk's records."""
    for opcode, start, end in _records(view, pos, stop):
        if opcode in (MESSAGE, CHANNEL):
            item = _take(opcode, view, start, end, topics)
            if item is not None:
                yield item
        elif outer and opcode == CHUNK:
            records = _chunk_records(view, start, end)
            yield from _items(records, 0, len(records), topics, outer=False)
        elif outer and opcode in (DATA_END, FOOTER):
            return


def _records(view: memoryview, pos: int, stop: int) -> Iterator[tuple[int, int, int]]:
    """``(opcode, content start, content end)`` of each record in ``view[pos:stop]``."""
    header = _RECORD.size
    while pos < stop:
        if pos + header > stop:
            raise ScanError(f"a record header cut short at byte {pos}")
        opcode, length = _RECORD.unpack_from(view, pos)
        start = pos + header
        pos = start + length
        if pos > stop:
            raise ScanError(f"record 0x{opcode:02x} at byte {start - header} runs past its end")
        yield opcode, start, pos


def _take(opcode: int, view: memoryview, start: int, end: int, topics: dict[int, str]) -> Item | None:
    """A message as an item, or a channel remembered (None)."""
    if end - start < (_MESSAGE.size if opcode == MESSAGE else _CHANNEL.size):
        raise ScanError(f"record 0x{opcode:02x} at byte {start}: {end - start} bytes, too short")
    if opcode == MESSAGE:
        channel, _seq, log_time, _publish = _MESSAGE.unpack_from(view, start)
        topic = topics.get(channel)
        if topic is None:
            raise ScanError(f"a message at byte {start} on channel {channel}, never declared")
        return topic, log_time, bytes(view[start + _MESSAGE.size : end])
    channel, _schema, size = _CHANNEL.unpack_from(view, start)
    first = start + _CHANNEL.size
    if first + size > end:
        raise ScanError(f"channel {channel} at byte {start}: its topic runs past the record")
    topics[channel] = str(view[first : first + size], "utf-8")
    return None


def _chunk_records(view: memoryview, start: int, end: int) -> memoryview:
    """A chunk's records, uncompressed."""
    if end - start < _CHUNK.size:
        raise ScanError(f"the chunk at byte {start}: {end - start} bytes, too short")
    _first, _last, size, _crc, length = _CHUNK.unpack_from(view, start)
    pos = start + _CHUNK.size
    if pos + length + _U64.size > end:
        raise ScanError(f"the chunk at byte {start}: its compression name runs past it")
    compression = str(view[pos : pos + length], "utf-8")
    pos += length
    (stored,) = _U64.unpack_from(view, pos)
    pos += _U64.size
    if pos + stored > end:
        raise ScanError(f"the chunk at byte {start}: its records run past it")
    records = memoryview(_decompress(compression, view[pos : pos + stored], size))
    if len(records) != size:
        raise ScanError(f"the chunk at byte {start}: {len(records)} bytes uncompressed, {size} declared")
    return records


def _decompress(compression: str, stored: memoryview, size: int) -> bytes | memoryview:
    if compression == "":
        return stored
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(stored, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        out: bytes = lz4.frame.decompress(stored)
        return out
    raise ScanError(f"a chunk compressed with {compression!r} (known: zstd, lz4, none)")
