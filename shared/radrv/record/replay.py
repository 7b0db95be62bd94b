"""Replay: recorded messages back onto Zenoh in log-time order, with the options of ``ros2 bag play``.

A source is a function returning a fresh iterator of ``Item``s in log-time order (so ``--loop`` can
read the file again instead of holding it in memory); ``select`` applies the time window, key filters,
remaps and robot rewrite; ``play`` paces and publishes.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import msgspec

from radrv.errors import RadrvError
from radrv.record.reader import Recording
from radrv.record.schema import schema_name
from radrv.record.writer import Liveliness, message_stamp
from radrv.ros2.codec import CDR
from radrv.runtime import keys
from radrv.runtime.messages import ENCODING
from radrv.runtime.service import open_session, session_mode


class Item(NamedTuple):
    log_time_ns: int
    key: str
    payload: bytes
    attachment: bytes | None = None
    foreign: bool = False  # a ROS 2 robot's CDR on its own key, not a radrv message


Source = Callable[[], Iterator[Item]]
LIVELINESS_SCHEMA = schema_name(Liveliness)


@dataclass
class Selection:
    """Which recorded messages to play, and how to rename them (``ros2 bag play``'s filters)."""

    start_offset_s: float = 0.0
    duration_s: float | None = None
    keys: Sequence[str] = ()  # key expressions to keep (all when empty)
    exclude: Sequence[str] = ()  # key expressions to drop
    remap: Sequence[tuple[str, str]] = ()  # (old, new) key prefixes, whole chunks
    robot: str | None = None  # rewrite the robot chunk of rad/ keys and the messages' robot field
    _verdicts: dict[str, bool] = field(default_factory=dict, repr=False)

    def wants(self, key: str) -> bool:
        """Keep/exclude by Zenoh key-expression inclusion, decided once per distinct key."""
        verdict = self._verdicts.get(key)
        if verdict is None:
            verdict = (not self.keys or any(_includes(p, key) for p in self.keys)) and not any(
                _includes(p, key) for p in self.exclude
            )
            self._verdicts[key] = verdict
        return verdict

    def rename(self, key: str) -> str:
        for old, new in self.remap:
            if key == old or key.startswith(old + "/"):
                key = new + key[len(old):]
                break
        if self.robot is not None:
            parts = key.split("/")
            if len(parts) > 2 and parts[0] == keys.ROOT:
                parts[1] = self.robot
                key = "/".join(parts)
        return key


def parse_remap(text: str) -> tuple[str, str]:
    """``old:=new`` as in ROS 2 remapping rules."""
    old, sep, new = text.partition(":=")
    if not sep or not old.strip("/") or not new.strip("/"):
        raise RadrvError(f"--remap {text!r}: expected OLD:=NEW, e.g. rad/r1:=rad/r2")
    return old.strip("/"), new.strip("/")


def recording_source(path: str | Path) -> tuple[Source, int]:
    """The items of a radrv recording, and its first log time (the origin of ``--start-offset``)."""
    with Recording(path) as rec:
        stats = rec.summary.statistics
        first = stats.message_start_time if stats else 0

    def items() -> Iterator[Item]:
        with Recording(path) as rec:
            for schema, channel, message in rec.messages():
                if schema is not None and schema.name == LIVELINESS_SCHEMA:
                    continue  # who was alive when: a fact about the recorded session, not a message
                if channel.message_encoding == CDR:
                    continue  # the robot's side of the session (its ROS 2 topics), recorded as heard
                yield Item(message.log_time, keys.current(channel.topic), message.data)

    return items, first


def select(items: Iterable[Item], sel: Selection, origin_ns: int) -> Iterator[Item]:
    """Apply the window (relative to ``origin_ns``), the key filters and the renaming."""
    start = origin_ns + round(sel.start_offset_s * 1e9)
    end = None if sel.duration_s is None else start + round(sel.duration_s * 1e9)
    for item in items:
        if item.log_time_ns < start or not sel.wants(item.key):
            continue
        if end is not None and item.log_time_ns >= end:
            return
        key = sel.rename(item.key)
        payload = item.payload if sel.robot is None or item.foreign else _with(item.payload, robot=sel.robot)
        yield item._replace(key=key, payload=payload)


Retime = Callable[[Item, Callable[[int], int]], Item]  # (item, recorded stamp -> new stamp) -> item


def json_retime(item: Item, new: Callable[[int], int]) -> Item:
    """A radrv message with its ``stamp_ns`` moved."""
    stamp = message_stamp(item.payload, item.log_time_ns)
    return item._replace(payload=_with(item.payload, stamp_ns=new(stamp)))


def play(
    items: Iterable[Item],
    publish: Callable[[Item], None],
    rate: float | None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    restamp: Callable[[], int] | None = None,
    retime: Retime = json_retime,
) -> int:
    """Publish ``items`` keeping their log-time spacing divided by ``rate`` (``None``: no waiting).

    ``restamp``: a clock (ns); each message is stamped with its time at publication, plus how far
    its stamp was from its log time (divided by ``rate``), so running services, which refuse
    messages stamped far from their own clocks, take it as happening now; ``retime`` moves the
    stamp inside the payload (JSON for radrv's messages, CDR for a ROS 2 bag's)."""
    count = 0
    t0 = first = None
    for item in items:
        if rate is not None:
            if t0 is None or first is None:
                t0, first = clock(), item.log_time_ns
            delay = t0 + (item.log_time_ns - first) / 1e9 / rate - clock()
            if delay > 0:
                sleep(delay)
        if restamp is not None:
            now, log_time = restamp(), item.log_time_ns
            item = retime(item, lambda stamp: now + round((stamp - log_time) / (rate or 1.0)))  # noqa: B023
        publish(item)
        count += 1
    return count


class ZenohPublisher:
    """Publishes replayed messages reliably: congestion control BLOCK, so a fast replay waits, never drops."""

    def __init__(self, connect: Sequence[str] = (), listen: Sequence[str] = ()) -> None:
        self.mode, self.connect = session_mode(connect, listen)
        self.listen = list(listen)
        self._session: Any = None
        self._publishers: dict[str, Any] = {}

    def __enter__(self) -> ZenohPublisher:
        try:
            self._session = open_session(self.mode, self.connect, self.listen)
        except ConnectionError as err:
            raise RadrvError(str(err)) from err
        return self

    def put(self, item: Item) -> None:
        pub = self._publishers.get(item.key)
        if pub is None:
            import zenoh

            encoding = zenoh.Encoding.ZENOH_BYTES if item.foreign else zenoh.Encoding(ENCODING)
            pub = self._session.declare_publisher(
                item.key, encoding=encoding, congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE)
            self._publishers[item.key] = pub
        pub.put(item.payload, attachment=item.attachment)

    def __exit__(self, *exc: object) -> None:
        for pub in self._publishers.values():
            pub.undeclare()
        self._publishers.clear()
        self._session.close()


_generic = msgspec.json.Decoder()
_encoder = msgspec.json.Encoder()


def _with(payload: bytes, **fields: Any) -> bytes:
    """The same JSON message with these fields changed (another robot, another stamp); payloads
    without them pass unchanged."""
    try:
        data = _generic.decode(payload)
    except msgspec.DecodeError:
        return payload
    if not isinstance(data, dict) or not set(fields) <= set(data):
        return payload
    data.update(fields)
    return _encoder.encode(data)


def _includes(pattern: str, key: str) -> bool:
    """Zenoh's key-expression inclusion for a concrete key: ``*`` one chunk, ``**`` any number."""
    return _match(pattern.strip("/").split("/"), key.split("/"))


def _match(pat: list[str], parts: list[str]) -> bool:
    if not pat:
        return not parts
    head = pat[0]
    if head == "**":
        return any(_match(pat[1:], parts[i:]) for i in range(len(parts) + 1))
    if not parts:
        return False
    return (head == "*" or _chunk_match(head, parts[0])) and _match(pat[1:], parts[1:])


def _chunk_match(pattern: str, chunk: str) -> bool:
    """``$*`` inside a chunk matches any run of characters, as in Zenoh."""
    if "$*" not in pattern:
        return pattern == chunk
    pieces = pattern.split("$*")
    if not chunk.startswith(pieces[0]) or not chunk.endswith(pieces[-1]):
        return False
    pos = len(pieces[0])
    for piece in pieces[1:-1]:
        found = chunk.find(piece, pos)
        if found < 0:
            return False
        pos = found + len(piece)
    return pos <= len(chunk) - len(pieces[-1])
