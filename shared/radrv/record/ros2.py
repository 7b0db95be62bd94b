"""ROS 2 bags in MCAP (``ros2msg`` schemas, ``cdr`` messages) as a replay source, without ROS.

The bridge's topic map (``radrv.ros2.topics``) says which ROS topic feeds which radrv topic, in
which ROS type; its ``in`` routes are read, under the bag's namespace (default ``/``). Each decoded
message becomes the radrv Struct of its key, stamped with its header stamp when it has one and its
log time otherwise. With a codec, the bag's CDR is played instead on the robot's own keys, as a
ROS 2 robot would publish it (rmw_zenoh's attachments included), for a bridge to take. Unmapped
topics are skipped and counted.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path

from radrv.errors import RadrvError
from radrv.record.reader import Recording
from radrv.record.replay import Item
from radrv.ros2.codec import CDR, ROS2_SCHEMA, RosCodec
from radrv.ros2.convert import conversion, header_stamp
from radrv.ros2.topics import Route, TopicMap
from radrv.ros2.types import RosTypes
from radrv.runtime import keys
from radrv.runtime.messages import TOPIC_TYPES, encode


def is_ros2_bag(rec: Recording) -> bool:
    """Only ROS 2 topics (a radrv recording of both sides also holds some: it is not a bag)."""
    channels = rec.summary.channels.values()
    return bool(channels) and all(ch.message_encoding == CDR for ch in channels) and any(
        s.encoding == ROS2_SCHEMA for s in rec.summary.schemas.values())


class RosSource:
    """A ROS 2 MCAP bag read through a topic map's ``in`` routes, as radrv replay items for one robot."""

    def __init__(self, path: str | Path, topic_map: TopicMap, types: RosTypes, robot: str,
                 namespace: str = "/", codec: RosCodec | None = None) -> None:
        self.path = path
        self.routes: dict[str, Route] = {r.name(namespace): r for r in topic_map.inputs}
        self.codec = codec
        self._by_key = {} if codec is None else {codec.key(r): r for r in topic_map.inputs}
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
                if self.codec is not None:
                    yield Item(message.log_time, self.codec.key(route), bytes(message.data), foreign=True)
                    continue
                ros = self.types.deserialize(message.data, route.ros_type)
                conv = conversion(route.ros_type, TOPIC_TYPES[route.topic])
                assert conv is not None  # the map was checked
                msg = conv.to_radrv(ros, self.robot, header_stamp(ros) or message.log_time)
                yield Item(message.log_time, keys.key(self.robot, route.topic), encode(msg))

    def retime(self, item: Item, new: Callable[[int], int]) -> Item:
        """A sample on the robot's key with its header stamp moved (``replay.play``'s restamping)."""
        route = self._by_key[item.key]
        ros = self.types.deserialize(item.payload, route.ros_type)
        if not hasattr(ros, "header"):
            return item
        sec, nanosec = divmod(new(header_stamp(ros) or item.log_time_ns), 1_000_000_000)
        ros.header.stamp = self.types.make("builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec)
        return item._replace(payload=self.types.serialize(ros, route.ros_type))

    def sent(self, item: Item, now_ns: int) -> Item:
        """A sample on the robot's key as the flavour sends it, once, at ``now_ns``: with the next
        sequence number and the source timestamp in its attachment (rmw_zenoh)."""
        assert self.codec is not None
        route = self._by_key[item.key]
        ros = self.types.deserialize(item.payload, route.ros_type)
        stamp = header_stamp(ros) or now_ns
        sample = self.codec.raw_sample(item.key, item.payload, stamp, route.qos.reliable)
        return item._replace(attachment=sample.attachment)
