"""The topic map: which ROS 2 topic carries which radrv key, in which ROS type, both ways.

A TOML file (the default is shipped: ``radrv/data/ros2/topics.toml``)::

    msg_dirs = ["my_msgs"]                  # custom .msg packages, relative to this file

    [in.wrench]                             # robot -> radrv; ROS names relative to the namespace
    type = "geometry_msgs/msg/WrenchStamped"
    key = "sensor/wrench"
    qos = "sensor"                          # sensor (best effort, depth 5) or reliable (depth 10)

    [out."dressing/speed_scale"]            # radrv -> robot
    type = "std_msgs/msg/Float64"
    key = "adapter/command"
    field = "speed_scale"                   # a standard scalar carries one field of the message

    [prompt]                                # said when the adapter chooses to ask the user
    topic = "chat/prompt"
    text = "The sleeve is caught. Could you help me free it?"

Every error names the file, line and column of the entry.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from radrv.errors import Pos, RadrvError
from radrv.ros2.convert import SCALARS, conversion
from radrv.ros2.types import RosTypes
from radrv.ros2.wire import RELIABLE_QOS, SENSOR_QOS, Qos
from radrv.runtime import keys
from radrv.runtime.messages import TOPIC_TYPES

QOS = {"sensor": SENSOR_QOS, "reliable": RELIABLE_QOS}
DIRECTIONS = ("in", "out")


@dataclass(frozen=True)
class Route:
    ros_topic: str  # relative to the namespace, no leading slash: "wrench", "dressing/command"
    ros_type: str
    topic: tuple[str, str]  # the radrv (stage, topic)
    qos: Qos
    field: str = ""  # a standard scalar's field of the radrv message

    def name(self, namespace: str) -> str:
        return qualified(namespace, self.ros_topic)


@dataclass(frozen=True)
class Prompt:
    ros_topic: str
    text: str


@dataclass(frozen=True)
class TopicMap:
    inputs: tuple[Route, ...]
    outputs: tuple[Route, ...]
    prompt: Prompt | None
    msg_dirs: tuple[Path, ...]
    path: Path


def qualified(namespace: str, ros_topic: str) -> str:
    """The fully qualified ROS name of a topic relative to ``namespace``."""
    return f"{namespace.rstrip('/')}/{ros_topic}"


def default_map() -> Path:
    return Path(str(resources.files("radrv") / "data" / "ros2" / "topics.toml"))


def check_namespace(namespace: str) -> str:
    """A ROS namespace: absolute, chunks of letters, digits and underscores."""
    chunks = namespace.strip("/").split("/") if namespace.strip("/") else []
    if not namespace.startswith("/") or not all(c and (c.replace("_", "").isalnum()) for c in chunks):
        raise RadrvError(f"namespace {namespace!r} is not a ROS namespace (e.g. / or /robot1)")
    return "/" + "/".join(chunks)


def _place(text: str, needle: str, file: str) -> Pos:
    for i, line in enumerate(text.splitlines(), 1):
        col = line.find(needle)
        if col >= 0:
            return Pos(i, col + 1, file)
    return Pos(1, 1, file)


def _ros_name(topic: str, pos: Pos) -> str:
    name = topic.strip()
    chunks = name.split("/")
    if name.startswith("/") or not all(c and c.replace("_", "").isalnum() and not c[0].isdigit()
                                       for c in chunks):
        raise RadrvError(f"ROS topic {topic!r}: a name relative to the namespace, e.g. wrench or "
                         "dressing/command", pos)
    if chunks[0] == keys.ROOT:
        raise RadrvError(f"ROS topic {topic!r}: none under /{keys.ROOT} (zenoh-bridge-ros2dds would put it "
                         f"inside radrv's own {keys.ROOT}/** keys)", pos)
    return name


def _route(direction: str, topic: str, entry: Any, types: RosTypes, pos: Pos) -> Route:
    allowed = {"type", "key", "qos", "field"}
    if not isinstance(entry, dict) or not {"type", "key"} <= set(entry) or set(entry) - allowed:
        raise RadrvError(f"[{direction}.{topic!r}]: expected type, key and optionally qos and field", pos)
    name = _ros_name(topic, pos)
    stage, _, rest = str(entry["key"]).partition("/")
    radrv_topic = (stage, rest)
    if radrv_topic not in TOPIC_TYPES:
        raise RadrvError(f"{topic}: key {entry['key']!r} is not a radrv topic "
                         f"({', '.join('/'.join(t) for t in TOPIC_TYPES)})", pos)
    ros_type, radrv_type = str(entry["type"]), TOPIC_TYPES[radrv_topic]
    if not types.known(ros_type):
        raise RadrvError(f"{topic}: unknown ROS 2 type {ros_type!r} (a custom one needs its package in "
                         "msg_dirs)", pos)
    field = str(entry.get("field", ""))
    if ros_type in SCALARS and direction == "out":
        if field not in radrv_type.__struct_fields__:
            raise RadrvError(f"{topic}: a {ros_type} carries one field of {radrv_type.__name__}: field = one "
                             f"of {', '.join(radrv_type.__struct_fields__)}", pos)
    elif field:
        raise RadrvError(f"{topic}: field is for std_msgs scalars on the way out only", pos)
    elif conversion(ros_type, radrv_type) is None:
        raise RadrvError(f"{topic}: no conversion between {ros_type} and {radrv_type.__name__} "
                         f"({entry['key']})", pos)
    qos = str(entry.get("qos", "sensor" if direction == "in" and stage == "sensor" else "reliable"))
    if qos not in QOS:
        raise RadrvError(f"{topic}: qos {qos!r} is not one of {', '.join(QOS)}", pos)
    return Route(name, ros_type, radrv_topic, QOS[qos], field)


def load_topic_map(path: str | Path | None = None, distro: str = "jazzy") -> tuple[TopicMap, RosTypes]:
    """The map at ``path`` (default: the shipped one) and the types it needs, its custom ones
    registered."""
    path = Path(path) if path is not None else default_map()
    try:
        text = path.read_text()
        data = tomllib.loads(text)
    except OSError as err:
        raise RadrvError(f"cannot read topic map {path}: {err.strerror}") from None
    except tomllib.TOMLDecodeError as err:
        raise RadrvError(f"{path}: {err}") from None
    unknown = set(data) - {*DIRECTIONS, "prompt", "msg_dirs"}
    if unknown:
        raise RadrvError(f"unknown table {sorted(unknown)[0]!r} (the map has in, out, prompt and msg_dirs)",
                         _place(text, sorted(unknown)[0], str(path)))
    dirs = data.get("msg_dirs", [])
    if not isinstance(dirs, list) or not all(isinstance(d, str) for d in dirs):
        raise RadrvError("msg_dirs: a list of directories", _place(text, "msg_dirs", str(path)))
    msg_dirs = tuple(path.parent / d for d in dirs)
    types = RosTypes(distro, msg_dirs)
    routes: dict[str, tuple[Route, ...]] = {}
    for direction in DIRECTIONS:
        table = data.get(direction, {})
        if not isinstance(table, dict):
            raise RadrvError(f"{direction}: a table of ROS topics", _place(text, direction, str(path)))
        routes[direction] = tuple(_route(direction, topic, entry, types, _place(text, topic, str(path)))
                                  for topic, entry in table.items())
    prompt = None
    if "prompt" in data:
        entry, pos = data["prompt"], _place(text, "[prompt]", str(path))
        if not isinstance(entry, dict) or set(entry) != {"topic", "text"}:
            raise RadrvError("[prompt]: expected topic and text", pos)
        prompt = Prompt(_ros_name(str(entry["topic"]), pos), str(entry["text"]))
    if not routes["in"] and not routes["out"]:
        raise RadrvError(f"{path}: the topic map maps no topic")
    return TopicMap(routes["in"], routes["out"], prompt, msg_dirs, path), types
