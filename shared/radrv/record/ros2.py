"""ROS 2 bags in MCAP (``ros2msg`` schemas, ``cdr`` messages) as a replay source, without ROS.

A topic-mapping file (TOML) says which ROS topic feeds which radrv topic and what its ROS type is::

    "/ft_sensor/wrench" = {key = "sensor/wrench", type = "geometry_msgs/msg/WrenchStamped"}
    "/chatbot/text" = {key = "sensor/utterance", type = "std_msgs/msg/String"}

CDR is decoded with ``rosbags``' typestore of ROS 2 Humble types; each decoded message becomes the
radrv Struct of its key, stamped with its header stamp when it has one and its log time otherwise.
Unmapped topics are skipped and counted.
"""

from __future__ import annotations

import tomllib
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec

from radrv.errors import Pos, RadrvError
from radrv.record.reader import Recording
from radrv.record.replay import Item
from radrv.runtime import keys
from radrv.runtime.messages import TOPIC_TYPES, Intent, Message, Utterance, Vector3, Wrench, encode

ROS2_SCHEMA = "ros2msg"
CDR = "cdr"


@dataclass(frozen=True)
class Mapping:
    ros_topic: str
    topic: tuple[str, str]  # radrv (stage, topic)
    ros_type: str  # e.g. geometry_msgs/msg/WrenchStamped


Converter = Callable[[Any, str, int], Message]  # (decoded ROS message, robot, log time) -> radrv message


def _stamp(header: Any, log_time_ns: int) -> int:
    ns = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
    return ns or log_time_ns


def _vec(v: Any) -> Vector3:
    return Vector3(float(v.x), float(v.y), float(v.z))


def _wrench_stamped(m: Any, robot: str, t: int) -> Message:
    return Wrench(robot=robot, stamp_ns=_stamp(m.header, t), force=_vec(m.wrench.force),
                  torque=_vec(m.wrench.torque), frame_id=str(m.header.frame_id))


def _wrench(m: Any, robot: str, t: int) -> Message:
    return Wrench(robot=robot, stamp_ns=t, force=_vec(m.force), torque=_vec(m.torque))


class _NluResult(msgspec.Struct):
    """A Rasa-style parse result carried as JSON in a ``std_msgs/String``."""

    text: str
    intent: Intent | None = None


def _string(m: Any, robot: str, t: int) -> Message:
    """Plain text becomes an utterance; a JSON NLU result keeps its intent."""
    data = str(m.data)
    if data.lstrip().startswith("{"):
        try:
            nlu = msgspec.json.decode(data, type=_NluResult)
        except (msgspec.DecodeError, msgspec.ValidationError):
            pass
        else:
            return Utterance(robot=robot, stamp_ns=t, text=nlu.text, intent=nlu.intent)
    return Utterance(robot=robot, stamp_ns=t, text=data)


CONVERTERS: dict[str, tuple[type[Message], Converter]] = {
    "geometry_msgs/msg/WrenchStamped": (Wrench, _wrench_stamped),
    "geometry_msgs/msg/Wrench": (Wrench, _wrench),
    "std_msgs/msg/String": (Utterance, _string),
}


def load_mapping(path: str | Path) -> dict[str, Mapping]:
    """Parse and check a topic-mapping file; errors name the file, line and ROS topic."""
    try:
        text = Path(path).read_text()
    except OSError as err:
        raise RadrvError(f"cannot read topic map {path}: {err.strerror}") from err
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise RadrvError(f"{path}: {err}") from err
    out: dict[str, Mapping] = {}
    for ros_topic, entry in data.items():
        pos = _place(text, ros_topic, str(path))
        if not isinstance(entry, dict) or set(entry) != {"key", "type"}:
            raise RadrvError(f"topic {ros_topic!r}: expected {{key = 'stage/topic', type = 'pkg/msg/Type'}}",
                             pos)
        stage, _, name = str(entry["key"]).partition("/")
        topic = keys.RENAMED.get((stage, name), (stage, name))  # an older map's names still work
        if topic not in TOPIC_TYPES:
            known = ", ".join("/".join(t) for t in TOPIC_TYPES)
            raise RadrvError(f"topic {ros_topic!r}: key {entry['key']!r} is not a radrv topic ({known})", pos)
        conv = CONVERTERS.get(entry["type"])
        if conv is None:
            raise RadrvError(f"topic {ros_topic!r}: no conversion from {entry['type']!r} "
                             f"(supported: {', '.join(CONVERTERS)})", pos)
        if conv[0] is not TOPIC_TYPES[topic]:
            raise RadrvError(f"topic {ros_topic!r}: {entry['type']} converts to {conv[0].__name__}, but "
                             f"{entry['key']} carries {TOPIC_TYPES[topic].__name__}", pos)
        out[ros_topic] = Mapping(ros_topic, topic, entry["type"])
    if not out:
        raise RadrvError(f"{path}: the topic map maps no topic")
    return out


def _place(text: str, ros_topic: str, file: str) -> Pos:
    for i, line in enumerate(text.splitlines(), 1):
        col = line.find(ros_topic)
        if col >= 0:
            return Pos(i, col + 1, file)
    return Pos(1, 1, file)


def is_ros2_bag(rec: Recording) -> bool:
    return any(s.encoding == ROS2_SCHEMA for s in rec.summary.schemas.values())


class RosSource:
    """A ROS 2 MCAP bag read through a topic map, as radrv replay items for one robot."""

    def __init__(self, path: str | Path, mapping: dict[str, Mapping], robot: str) -> None:
        self.path = path
        self.mapping = mapping
        self.robot = keys.check_robot_id(robot)
        self.skipped: Counter[str] = Counter()  # messages of unmapped topics, per topic
        self._store = _typestore()
        with Recording(path) as rec:
            stats = rec.summary.statistics
            self.origin_ns = stats.message_start_time if stats else 0
            for ch in rec.summary.channels.values():
                m = mapping.get(ch.topic)
                if m is None:
                    continue
                sch = rec.summary.schemas.get(ch.schema_id)
                if ch.message_encoding != CDR or sch is None or sch.encoding != ROS2_SCHEMA:
                    raise RadrvError(f"{path}: topic {ch.topic} is not ros2msg/cdr "
                                     f"({sch.encoding if sch else 'no schema'}/{ch.message_encoding})")
                if sch.name != m.ros_type:
                    raise RadrvError(f"{path}: topic {ch.topic} holds {sch.name}; the map says {m.ros_type}")

    def items(self) -> Iterator[Item]:
        with Recording(self.path) as rec:
            for _schema, channel, message in rec.messages():
                m = self.mapping.get(channel.topic)
                if m is None:
                    self.skipped[channel.topic] += 1
                    continue
                ros = self._store.deserialize_cdr(message.data, m.ros_type)
                msg = CONVERTERS[m.ros_type][1](ros, self.robot, message.log_time)
                yield Item(message.log_time, keys.key(self.robot, m.topic), encode(msg))


def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)
