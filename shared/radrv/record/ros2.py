"""ROS 2 bags in MCAP (``ros2msg`` schemas, ``cdr`` messages) as a replay source, without ROS.

The bridge's topic map (``radrv.ros2.topics``) says which ROS topic feeds which radrv topic, in
which ROS type; its ``in`` routes are read, under the bag's namespace (default ``/``). Each decoded
message becomes the radrv Struct of its key, stamped with its header stamp when it has one and its
log time otherwise. Unmapped topics are skipped and counted.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from pathlib import Path

from radrv.errors import RadrvError
from radrv.record.reader import Recording
from radrv.record.replay import Item
from radrv.ros2.convert import conversion, header_stamp
from radrv.ros2.topics import Route, TopicMap
from radrv.ros2.types import RosTypes
from radrv.runtime import keys
from radrv.runtime.messages import TOPIC_TYPES, encode

ROS2_SCHEMA = "ros2msg"
CDR = "cdr"


def is_ros2_bag(rec: Recording) -> bool:
    return any(s.encoding == ROS2_SCHEMA for s in rec.summary.schemas.values())


class RosSource:
    """A ROS 2 MCAP bag read through a topic map's ``in`` routes, as radrv replay items for one robot."""

    def __init__(self, path: str | Path, topic_map: TopicMap, types: RosTypes, robot: str,
                 namespace: str = "/") -> None:
        self.path = path
        self.routes: dict[str, Route] = {r.name(namespace): r for r in topic_map.inputs}
        self.types = types
        self.robot = keys.check_robot_id(robot)
        self.skipped: Counter[str] = Counter()  # messages of unmapped topics, per topic
        with Recording(path) as rec:
            stats = rec.summary.statistics
            self.origin_ns = stats.message_start_time if stats else 0
            for ch in rec.summary.channels.values():
                route = self.routes.get(ch.topic)
                if route is None:
                    continue
                sch = rec.summary.schemas.get(ch.schema_id)
                if ch.message_encoding != CDR or sch is None or sch.encoding != ROS2_SCHEMA:
                    raise RadrvError(f"{path}: topic {ch.topic} is not ros2msg/cdr "
                                     f"({sch.encoding if sch else 'no schema'}/{ch.message_encoding})")
                if sch.name != route.ros_type:
                    raise RadrvError(f"{path}: topic {ch.topic} holds {sch.name}; the map says "
                                     f"{route.ros_type}")

    def items(self) -> Iterator[Item]:
        with Recording(self.path) as rec:
            for _schema, channel, message in rec.messages():
                route = self.routes.get(channel.topic)
                if route is None:
                    self.skipped[channel.topic] += 1
                    continue
                conv = conversion(route.ros_type, TOPIC_TYPES[route.topic])
                assert conv is not None  # the map was checked
                ros = self.types.deserialize(message.data, route.ros_type)
                msg = conv.to_radrv(ros, self.robot, header_stamp(ros) or message.log_time)
                yield Item(message.log_time, keys.key(self.robot, route.topic), encode(msg))
