"""Rewriting a recording for a test: the same schemas, channels and metadata, its messages edited."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import NamedTuple

from mcap.reader import make_reader
from mcap.writer import Writer


class Record(NamedTuple):
    topic: str
    log_time: int
    data: bytes
    publish_time: int


def rewrite(src: Path, dst: Path, edit: Callable[[list[Record]], list[Record]] = list,
            topics: Mapping[str, str] | None = None) -> None:
    """Copy ``src`` to ``dst`` with its messages, in file order, replaced by ``edit(messages)``,
    and the channels of ``topics`` under their new names."""
    rename = topics or {}
    with src.open("rb") as f, dst.open("wb") as out:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        writer = Writer(out)
        writer.start("radrv-recorder", "test")
        schemas = {sid: writer.register_schema(s.name, s.encoding, s.data)
                   for sid, s in summary.schemas.items()}
        channels = {ch.topic: writer.register_channel(rename.get(ch.topic, ch.topic), ch.message_encoding,
                                                      schemas.get(ch.schema_id, 0))
                    for ch in summary.channels.values()}
        for m in reader.iter_metadata():
            writer.add_metadata(m.name, dict(m.metadata))
        records = [Record(ch.topic, m.log_time, m.data, m.publish_time)
                   for _s, ch, m in reader.iter_messages(log_time_order=False)]
        for r in edit(records):
            writer.add_message(channels[r.topic], r.log_time, r.data, r.publish_time)
        for a in reader.iter_attachments():
            writer.add_attachment(a.log_time, a.create_time, a.name, a.media_type, a.data)
        writer.finish()
