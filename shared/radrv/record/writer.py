"""Writing sessions to MCAP: one channel per key, JSON messages with flattened JSON Schemas.

``SessionWriter`` is the file format; ``QueuedWriter`` puts it behind a queue and a thread so a
subscriber callback never blocks on disk or compression, and flushes on a clock so a crash loses at
most the last flush interval.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Mapping
from typing import IO, Any

import msgspec
from mcap.writer import CompressionType, Writer

from radrv.record import schema
from radrv.ros2.codec import CDR, ROS2_SCHEMA, BagChannel
from radrv.runtime import keys
from radrv.runtime.messages import TOPIC_TYPES, DependencyChange, Heartbeat, ServiceState

LIBRARY = "radrv-recorder"
FLUSH_INTERVAL_S = 0.5  # well inside the promised "at most the last second lost"
CHUNK_SIZE = 1 << 20


LIVELINESS_STAGE = keys.ALIVE  # rad/<robot>/alive/<service>: recorded as Liveliness messages
STATE_STAGE = keys.STATE  # rad/<robot>/state/<service>: a service's ServiceState, recorded as it joins


class Liveliness(msgspec.Struct, frozen=True):
    """A service's liveliness token appeared (``alive``) or went: when it could receive messages.
    ``before``: it was already there when the recording started (the service may hold state from
    messages the file does not have)."""

    alive: bool
    before: bool = False


def raw_handlers(put: Callable[[str, bytes, int], None], appeared: Callable[[str], None] | None = None,
                 ) -> tuple[Callable[[Any], None], Callable[[Any], None]]:
    """Zenoh callbacks (samples, liveliness) that hand on raw payloads as recorded: ``put(key,
    payload, receive time)``, a token's change as a ``Liveliness`` record on its key, and the key of
    a token that appeared to ``appeared``. The recorder's and the live Foxglove view's, so the two
    say the same; nothing is decoded."""
    import zenoh

    alive, gone = msgspec.json.encode(Liveliness(True)), msgspec.json.encode(Liveliness(False))

    def on_sample(sample: Any) -> None:
        put(str(sample.key_expr), sample.payload.to_bytes(), time.time_ns())

    def on_token(sample: Any) -> None:
        key, up = str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT
        put(key, alive if up else gone, time.time_ns())
        if up and appeared is not None:
            appeared(key)

    return on_sample, on_token


class _Stamped(msgspec.Struct):
    stamp_ns: int


_stamp_decoder = msgspec.json.Decoder(_Stamped)


_MAX_TIME = 2**64  # MCAP times are unsigned 64-bit nanoseconds


def message_stamp(payload: bytes, default: int) -> int:
    """The message's own stamp (MCAP publish time); ``default`` for payloads without a usable one."""
    try:
        stamp = _stamp_decoder.decode(payload).stamp_ns
    except (msgspec.DecodeError, msgspec.ValidationError):
        return default
    return stamp if 0 <= stamp < _MAX_TIME else default


class SessionWriter:
    """An MCAP file of radrv messages; not thread-safe (``QueuedWriter`` owns one from one thread)."""

    def __init__(self, output: str | IO[bytes], chunk_size: int = CHUNK_SIZE,
                 foreign: Callable[[str], BagChannel | None] | None = None) -> None:
        """``foreign``: how a key outside radrv's (a ROS 2 robot's) is recorded, if it is one."""
        self._file: IO[bytes] = open(output, "wb") if isinstance(output, str) else output  # noqa: SIM115
        self._foreign = foreign
        self._owns_file = isinstance(output, str)
        self._mcap = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._mcap.start(library=LIBRARY)
        self._schemas: dict[type, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self.count = 0

    def add_metadata(self, records: Mapping[str, Mapping[str, str]]) -> None:
        for name, data in records.items():
            self._mcap.add_metadata(name, dict(data))

    def write(self, key: str, payload: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one message; the publish time defaults to the payload's ``stamp_ns``."""
        channel = self._channels.get(key)
        if channel is None:
            channel = self._register(key)
        seq = self._sequence[channel] = self._sequence[channel] + 1
        if publish_time_ns is None:
            publish_time_ns = message_stamp(payload, log_time_ns)
        self._mcap.add_message(channel, log_time_ns, payload, publish_time_ns, seq)
        self.count += 1

    def attach(self, name: str, media_type: str, data: bytes, log_time_ns: int) -> None:
        self._mcap.add_attachment(create_time=log_time_ns, log_time=log_time_ns, name=name,
                                  media_type=media_type, data=data)

    def flush(self) -> None:
        self._mcap.flush()

    def close(self) -> None:
        self._mcap.finish()
        if self._owns_file:
            self._file.close()
        else:
            self._file.flush()

    def _register(self, key: str) -> int:
        bag = self._foreign(key) if self._foreign is not None else None
        if bag is not None:  # a ROS 2 topic, as ros2 bag records it
            schema_id = self._mcap.register_schema(bag.ros_type, ROS2_SCHEMA, bag.definition)
            channel = self._mcap.register_channel(bag.topic, CDR, schema_id)
            self._channels[key] = channel
            self._sequence[channel] = 0
            return channel
        cls = message_type(key)
        schema_id = 0
        if cls is not None:
            schema_id = self._schemas.get(cls, 0)
            if not schema_id:
                schema_id = self._mcap.register_schema(
                    schema.schema_name(cls), schema.ENCODING, schema.schema_bytes(cls)
                )
                self._schemas[cls] = schema_id
        channel = self._mcap.register_channel(key, schema.MESSAGE_ENCODING, schema_id)
        self._channels[key] = channel
        self._sequence[channel] = 0
        return channel


def message_type(key: str) -> type | None:
    """The Struct of a radrv key; None for keys outside the wire contract (recorded schemaless).
    The one mapping from keys to schemas: the recorder's channels and the live Foxglove view's."""
    parts = key.split("/")
    if parts[:2] == [keys.ROOT, keys.FLEET] and len(parts) == 5:  # a replica's token
        return Liveliness
    try:
        _, topic = keys.parse(key)
    except ValueError:
        return None
    stage_types = {LIVELINESS_STAGE: Liveliness, STATE_STAGE: ServiceState, keys.HEARTBEAT: Heartbeat,
                   keys.DEPENDENCY: DependencyChange, keys.HANDOFF: ServiceState}
    return stage_types.get(topic[0]) or TOPIC_TYPES.get(topic)


class QueuedWriter:
    """A ``SessionWriter`` fed through an unbounded queue by any thread, written by its own thread.

    ``put`` is a lock-free queue append, so Zenoh's callback thread never waits; the writer thread
    drains the queue and flushes at least every ``flush_interval_s``.
    """

    def __init__(self, writer: SessionWriter, flush_interval_s: float = FLUSH_INTERVAL_S) -> None:
        self.writer = writer
        self._interval = flush_interval_s
        self._queue: queue.SimpleQueue[tuple[str, bytes, int] | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._error: BaseException | None = None
        self._thread.start()

    def put(self, key: str, payload: bytes, log_time_ns: int) -> None:
        self._queue.put((key, payload, log_time_ns))

    def close(self, before_finish: Callable[[SessionWriter], None] | None = None) -> None:
        """Write everything queued so far, then finish the file (summary and index).

        ``before_finish`` may add last records (attachments) once the queue is drained."""
        self._queue.put(None)
        self._thread.join()
        if before_finish is not None and self._error is None:
            before_finish(self.writer)
        self.writer.close()
        if self._error is not None:
            raise self._error

    def _run(self) -> None:
        try:
            self._drain()
        except BaseException as err:  # surfaced by close(); the recorder must not die silently
            self._error = err

    def _drain(self) -> None:
        next_flush = time.monotonic() + self._interval
        while True:
            try:
                item = self._queue.get(timeout=max(0.0, next_flush - time.monotonic()))
            except queue.Empty:
                pass
            else:
                if item is None:
                    return
                self.writer.write(*item)
            if time.monotonic() >= next_flush:
                self.writer.flush()
                next_flush = time.monotonic() + self._interval
