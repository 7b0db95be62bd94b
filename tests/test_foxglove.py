"""The live Foxglove view: the same channels, schemas and bytes as a recording, on a real
``radrv up --foxglove`` spoken to as Foxglove does; and the shipped layout names only real keys and
fields."""

from __future__ import annotations

import contextlib
import io
import json
import re
import struct
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgspec
import pytest

foxglove = pytest.importorskip("foxglove", reason="the Foxglove SDK serves the live view")
websockets_client = pytest.importorskip("websockets.sync.client", reason="the test speaks Foxglove's")
zenoh = pytest.importorskip("zenoh", reason="eclipse-zenoh is needed for radrv up")

from mcap.reader import make_reader  # noqa: E402
from radrv.record import schema  # noqa: E402
from radrv.record.writer import SessionWriter, message_type  # noqa: E402
from radrv.runtime import keys  # noqa: E402
from radrv.runtime.messages import TOPIC_TYPES, Conformance, decode, encode  # noqa: E402
from radrv.runtime.router import free_tcp_endpoint  # noqa: E402
from radrv.runtime.service import Log  # noqa: E402
from radrv.services.foxglove.service import Channels  # noqa: E402
from upsession import records, up_session  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SESSIONS = ROOT / "tests" / "data" / "sessions"
LAYOUT = ROOT / "docs" / "foxglove" / "radrv-layout.json"
SUBPROTOCOL = "foxglove.sdk.v1"  # the SDK's name for the protocol of foxglove.websocket.v1 (the same)
MESSAGE_DATA = 0x01  # opcode, then u32 subscription id, u64 log time (little-endian), payload


def recorded(path: Path) -> list[tuple[str, bytes, int]]:
    """(key, payload, log time) of every message of a recording."""
    with open(path, "rb") as f:
        return [(c.topic, m.data, m.log_time) for _, c, m in make_reader(f).iter_messages()]


def mcap_channels(data: bytes) -> dict[str, tuple[str, str | None, bytes]]:
    """topic -> (message encoding, schema name, schema data; schemaless: None, b"")."""
    summary = make_reader(io.BytesIO(data)).get_summary()
    assert summary is not None
    out = {}
    for c in summary.channels.values():
        s = summary.schemas.get(c.schema_id)
        out[c.topic] = (c.message_encoding, s.name if s and s.data else None, s.data if s else b"")
    return out


def test_channels_carry_what_the_recorder_writes_and_drop_what_is_not_json(tmp_path: Path) -> None:
    """Without a network: a recorded session's messages, a liveliness record and a key outside the
    wire contract through ``Channels`` into the SDK's own MCAP sink give the same channels, schemas
    and bytes as the recorder's writer; a payload that is not JSON is dropped and counted, and its
    key gets no channel."""
    samples = recorded(SESSIONS / "snag_hri.mcap")[:400]
    end = samples[-1][2]  # (the reader gives log-time order)
    samples += [(keys.alive("r1", "verifier"), b'{"alive":true,"before":false}', end + 1),
                ("rad/r1/lab/notes", b'{"text":"outside the contract"}', end + 2)]
    logged = io.StringIO()
    context = foxglove.Context()
    sink = foxglove.open_mcap(tmp_path / "live.mcap", context=context)
    channels = Channels(context, Log("foxglove", "*", logged))
    assert all(channels.forward(*s) for s in samples)
    assert not channels.forward(keys.key("r1", keys.CONFORMANCE), b"\xffnot json", end + 3)
    sink.close()
    reference = io.BytesIO()
    writer = SessionWriter(reference)
    for key, payload, t in samples:
        writer.write(key, payload, t)
    writer.close()

    live, written = (tmp_path / "live.mcap").read_bytes(), reference.getvalue()
    assert mcap_channels(live) == mcap_channels(written)
    assert mcap_channels(live)["rad/r1/lab/notes"] == ("json", None, b"")  # schemaless JSON
    assert mcap_channels(live)[keys.alive("r1", "verifier")][1] == "radrv.Liveliness"
    assert recorded(tmp_path / "live.mcap") == samples
    assert (channels.forwarded, channels.rejected) == (len(samples), 1)
    assert len(channels) == len(mcap_channels(live))
    assert channels.rejected_keys == [keys.key("r1", keys.CONFORMANCE)]
    [warning] = [json.loads(line) for line in logged.getvalue().splitlines()]
    assert warning["event"] == "not_json" and warning["key"] == keys.key("r1", keys.CONFORMANCE)


class FoxgloveClient:
    """Foxglove's side of the protocol: the server's info, its channels as advertised, the message
    data of our subscriptions."""

    def __init__(self, ws: Any) -> None:
        self.ws = ws
        self.info = json.loads(self.ws.recv(timeout=5))
        self.channels: dict[str, dict[str, Any]] = {}  # topic -> advertised channel
        self.data: dict[int, list[tuple[int, bytes]]] = {}  # subscription -> (log time, payload)
        self.topic_of: dict[int, str] = {}

    def pump(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            try:
                frame = self.ws.recv(timeout=left)
            except TimeoutError:
                return
            if isinstance(frame, bytes):
                assert frame[0] == MESSAGE_DATA, frame[:1]
                sub, log_time = struct.unpack_from("<IQ", frame, 1)
                self.data.setdefault(sub, []).append((log_time, frame[13:]))
            elif (msg := json.loads(frame))["op"] == "advertise":
                self.channels.update({c["topic"]: c for c in msg["channels"]})

    def wait_for(self, topics: set[str], timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not topics <= set(self.channels) and time.monotonic() < deadline:
            self.pump(0.2)
        assert topics <= set(self.channels), sorted(topics - set(self.channels))

    def subscribe(self, topics: list[str]) -> None:
        first = len(self.topic_of) + 1
        subs = [{"id": first + i, "channelId": self.channels[t]["id"]} for i, t in enumerate(topics)]
        self.topic_of.update({s["id"]: t for s, t in zip(subs, topics, strict=True)})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def received(self, topic: str) -> list[tuple[int, bytes]]:
        return [m for sub, t in self.topic_of.items() if t == topic for m in self.data.get(sub, [])]


@contextlib.contextmanager
def foxglove_client(url: str, timeout_s: float = 30.0) -> Iterator[FoxgloveClient]:
    """A client of ``url`` once it serves (closed however the test ends)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            connection = websockets_client.connect(url, subprotocols=[SUBPROTOCOL], open_timeout=2)
            break
        except OSError:
            assert time.monotonic() < deadline, f"nothing serves {url}"
            time.sleep(0.2)
    with connection as ws:
        yield FoxgloveClient(ws)


STREAMS = [keys.key("r1", t) for t in (keys.WRENCH, keys.TRAJECTORY, keys.CONTROLLER_STATE, keys.TRANSITION,
                                      keys.ESTIMATE, keys.VERDICT, keys.COMMAND)]


def test_up_foxglove_serves_the_sessions_messages_as_they_are_on_zenoh(tmp_path: Path) -> None:
    """``radrv up --foxglove PORT``, spoken to as Foxglove does: every r1 stream advertised with
    the recordings' flattened schema; what arrives on a subscription is, byte for byte and in
    order, a run of what a Zenoh subscriber of the same key received; a key first heard later is
    advertised then; a payload that is not JSON is dropped, the server goes on, and its log counts
    it when it stops."""
    port = int(free_tcp_endpoint().rsplit(":", 1)[1])
    heard: dict[str, list[bytes]] = {}
    lock = threading.Lock()

    def on_sample(sample: Any) -> None:
        with lock:
            heard.setdefault(str(sample.key_expr), []).append(sample.payload.to_bytes())

    started_ns = time.time_ns()
    conformance = keys.key("r1", keys.CONFORMANCE)
    with up_session(tmp_path, "--foxglove", str(port), "--speedup", "4") as ups, \
            foxglove_client(f"ws://127.0.0.1:{port}") as client:
        sub = ups.session.declare_subscriber(keys.all_keys("r1"), on_sample)
        assert client.info["op"] == "serverInfo" and client.info["name"] == "radrv"
        client.wait_for(set(STREAMS), timeout_s=30)
        for topic, channel in client.channels.items():
            cls = message_type(topic)
            assert channel["encoding"] == "json", channel
            if cls is not None:
                assert channel["schemaName"] == schema.schema_name(cls)
                assert channel["schemaEncoding"] == schema.ENCODING
                assert channel["schema"].encode() == schema.schema_bytes(cls)  # the recordings' own
                assert json.loads(channel["schema"])["type"] == "object"
                assert "$ref" not in channel["schema"] and "anyOf" not in channel["schema"]  # flattened
        client.subscribe(STREAMS)
        client.pump(3.0)

        assert conformance not in client.channels  # nothing said there yet
        one = Conformance(robot="r1", stamp_ns=time.time_ns(), seq=1, src=0, dst=3, expected=(0, 1),
                          cause="test")
        ups.session.put(conformance, encode(one))
        client.wait_for({conformance}, timeout_s=5)
        assert client.channels[conformance]["schemaName"] == "radrv.Conformance"
        client.subscribe([conformance])
        client.pump(0.5)
        two = msgspec.structs.replace(one, seq=2)
        ups.session.put(conformance, b"not json {")
        ups.session.put(conformance, encode(two))
        before = {t: len(client.received(t)) for t in STREAMS}
        client.pump(1.5)
        client.ws.close()
        time.sleep(0.5)  # what the server sent last has reached our Zenoh subscriber too
        sub.undeclare()
        assert all(len(client.received(t)) > before[t] for t in (keys.key("r1", keys.WRENCH),)), \
            "the server stopped sending after the bad payload"
        assert [decode(p, Conformance) for _, p in client.received(conformance)] == [two]
        pids = ups.pids()

    with lock:
        for topic in STREAMS:
            got = client.received(topic)
            assert got or topic == keys.key("r1", keys.CONTROLLER_STATE), f"nothing on {topic}"  # (rare)
            if not got:
                continue
            payloads = [p for _, p in got]
            on_zenoh = heard[topic]
            start = on_zenoh.index(payloads[0])
            assert on_zenoh[start:start + len(payloads)] == payloads, topic  # none lost, none reordered
            cls = TOPIC_TYPES[keys.parse(topic)[1]]
            assert [decode(p, cls) for p in payloads] == [decode(p, cls) for p in on_zenoh[start:][:len(got)]]
            times = [t for t, _ in got]
            assert times == sorted(times) and started_ns < times[0] and times[-1] < time.time_ns()
    log, up_log = records(tmp_path / "logs" / "foxglove.log"), records(ups.stderr)
    assert not [r for r in up_log if r["event"] == "child_exited" and r["child"] == "foxglove"]
    assert [r["pid"] for r in up_log if r["event"] == "child_started" and r["child"] == "foxglove"] \
        == [pids["foxglove"]]
    [warning] = [r for r in log if r["event"] == "not_json"]
    [stopped] = [r for r in log if r["event"] == "stopped"]
    assert warning["key"] == conformance
    assert stopped["rejected"] == 1 and stopped["rejected_keys"] == [conformance]
    assert stopped["forwarded"] >= sum(len(client.received(t)) for t in [*STREAMS, conformance])
    [up_said] = [r for r in up_log if r["event"] == "foxglove"]
    assert up_said["url"] == f"ws://127.0.0.1:{port}"


# The layout's message paths (Foxglove's syntax): a topic, then .field, [slice], {field==value}...
# (several filters: all must hold).
_PATH = re.compile(r"(?P<topic>[A-Za-z0-9_]+(?:/[A-Za-z0-9_]+)*)(?P<rest>.*)")
_FILTER = r"\{(?P<field>[A-Za-z0-9_]+)==\"(?P<value>[^\"]*)\"\}"
_ELEMENT = re.compile(rf"\.(?P<name>[A-Za-z0-9_]+)(?P<slice>\[:?\])?(?P<filters>(?:{_FILTER})*)")
Element = tuple[str, bool, tuple[tuple[str, str], ...]]  # (field, sliced, filters)


def parse_path(path: str) -> tuple[str, list[Element]]:
    """(topic, [(field, sliced, filters)]) of a message path, or an assertion naming it."""
    m = _PATH.fullmatch(path)
    assert m, path
    rest, elements = m["rest"], []
    while rest:
        e = _ELEMENT.match(rest)
        assert e, f"{path}: cannot read {rest!r}"
        filters = tuple((f["field"], f["value"]) for f in re.finditer(_FILTER, e["filters"]))
        elements.append((e["name"], bool(e["slice"]), filters))
        rest = rest[e.end():]
    return m["topic"], elements


def _struct_fields(t: Any) -> dict[str, Any]:
    """The fields of a Struct type (behind ``X | None``), by name; {} for anything else."""
    if isinstance(t, msgspec.inspect.UnionType):
        [t] = [u for u in t.types if not isinstance(u, msgspec.inspect.NoneType)]
    return {f.name: f.type for f in t.fields} if isinstance(t, msgspec.inspect.StructType) else {}


def walk_type(cls: type, elements: list[Element]) -> None:
    """Every element names a field of the Struct it is applied to (a map takes any key)."""
    t: Any = msgspec.inspect.type_info(cls)
    for name, sliced, filters in elements:
        if isinstance(t, msgspec.inspect.DictType):
            t = t.value_type
        else:
            fields = _struct_fields(t)
            assert name in fields, f"{cls.__name__} has no field {name!r} here ({sorted(fields)})"
            t = fields[name]
        if sliced:
            assert isinstance(t, msgspec.inspect.VarTupleType | msgspec.inspect.ListType), name
            t = t.item_type
        for field, _value in filters:
            assert field in _struct_fields(t), f"{name}: filter on a field that is not there: {field}"


def evaluate(message: Any, elements: list[Element]) -> list[Any]:
    """The values a path takes in one decoded JSON message, as Foxglove reads them."""
    values = [message]
    for name, sliced, filters in elements:
        values = [v[name] for v in values if isinstance(v, dict) and name in v]
        if sliced:
            values = [item for v in values for item in v]
        values = [v for v in values if all(v.get(field) == value for field, value in filters)]
    return values


def layout_paths() -> list[tuple[str, str, str]]:
    """(panel, kind, path) of every message path of the shipped layout."""
    layout = json.loads(LAYOUT.read_text())
    out = []
    for panel, config in layout["configById"].items():
        kind = panel.split("!")[0]
        out += [(panel, kind, p["value"]) for p in config.get("paths", [])]
        if "topicPath" in config:
            out.append((panel, kind, config["topicPath"]))
    return out


def test_the_layout_names_real_keys_and_fields_and_shows_something_in_every_recorded_session() -> None:
    """Valid JSON with every panel the mosaic names configured; every path's topic a key radrv
    publishes (without a leading slash: Foxglove's topic is the Zenoh key), every field a field of
    that topic's Struct, and every plotted path a number in the recorded sessions."""
    layout = json.loads(LAYOUT.read_text())

    def leaves(node: Any) -> list[str]:
        return [node] if isinstance(node, str) else [*leaves(node["first"]), *leaves(node["second"])]

    assert sorted(leaves(layout["layout"])) == sorted(layout["configById"])
    assert {p.split("!")[0] for p in layout["configById"]} == {"Plot", "StateTransitions", "RawMessages"}
    messages: dict[str, list[Any]] = {}
    for session in sorted(SESSIONS.glob("*.mcap")):
        for key, payload, _ in recorded(session):
            messages.setdefault(key, []).append(json.loads(payload))
    paths = layout_paths()
    assert len(paths) > 20
    for panel, kind, path in paths:
        topic, elements = parse_path(path)
        robot, key_topic = keys.parse(topic)
        assert keys.key(robot, key_topic) == topic and key_topic in keys.TOPICS, f"{panel}: {topic}"
        walk_type(TOPIC_TYPES[key_topic], elements)
        values = [v for m in messages[topic] for v in evaluate(m, elements)]
        assert values, f"{panel}: {path} is empty in every recorded session"
        if kind == "Plot":
            assert any(isinstance(v, int | float) and not isinstance(v, bool) for v in values), \
                f"{panel}: {path}"
