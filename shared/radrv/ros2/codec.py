"""radrv messages as ROS 2 samples on a robot's Zenoh keys, and back: one topic map, one flavour.

Both ends of a ROS link use it: the bridge (ROS ``in`` routes received, ``out`` routes sent) and
the simulated robot that speaks ROS like a real one (the other way round). Received samples are
checked against the wire contract as any radrv message is (a NaN force, a bad mode: refused with the
field), and stamped with the robot's time: the header stamp, else the rmw_zenoh attachment's source
timestamp, else the time of receipt.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass

import msgspec

from radrv.ros2.convert import SCALARS, conversion, header_stamp, scalar
from radrv.ros2.topics import Route, TopicMap, check_namespace, load_topic_map, qualified
from radrv.ros2.types import RosTypes
from radrv.ros2.wire import RELIABLE_QOS, Entity, Flavour, RmwZenoh, Ros2Dds, gid
from radrv.runtime.config import RosSection
from radrv.runtime.messages import TOPIC_TYPES, Message, decode, encode
from radrv.runtime.processor import RawSample

STRING = "std_msgs/msg/String"
ROS2_SCHEMA = "ros2msg"  # MCAP's names, as ros2 bag writes them
CDR = "cdr"


@dataclass(frozen=True)
class BagChannel:
    """How a robot's key is recorded: as the ROS 2 topic a ``ros2 bag`` would hold (MCAP
    ``ros2msg`` schema, ``cdr`` messages), so ROS tools and ``radrv replay --to-ros`` read it."""

    topic: str  # the fully qualified ROS name
    ros_type: str
    definition: bytes  # the schema: the type's message definition, dependencies included


@dataclass(frozen=True)
class Received:
    """A decoded sample: the radrv message and where its stamp came from."""

    route: Route
    message: Message
    stamp_from: str  # "header", "attachment" or "receipt"
    foreign_hash: str  # the type hash of a robot built against another definition ("" if none)


class RosCodec:
    """Encodes and decodes the routes of a topic map on one flavour, under one namespace."""

    def __init__(self, topic_map: TopicMap, types: RosTypes, flavour: Flavour, namespace: str = "/",
                 node: str = "radrv_bridge") -> None:
        self.map, self.types, self.flavour = topic_map, types, flavour
        self.namespace, self.node = namespace, node
        self._seq: Counter[str] = Counter()  # per published key
        self._gids: dict[str, bytes] = {}  # per published key, from its liveliness token
        self._by_prefix: dict[str, Route] = {}  # received key without its type hash -> route

    def key(self, route: Route) -> str:
        return self.flavour.key(route.name(self.namespace), route.ros_type)

    def subscription(self, route: Route) -> str:
        return self.flavour.subscription(route.name(self.namespace), route.ros_type)

    def listen(self, routes: Iterable[Route]) -> tuple[str, ...]:
        """The key expressions to subscribe to for ``routes`` (remembered to find them again)."""
        out = []
        for route in routes:
            self._by_prefix[self._prefix(self.key(route))] = route
            out.append(self.subscription(route))
        return tuple(out)

    def recorded(self) -> tuple[tuple[str, ...], dict[str, BagChannel]]:
        """Every key of the map both ways (and the prompt's), to subscribe to; and how each is
        recorded, by key without its type hash (``bag_channel`` finds them)."""
        routes = [*self.map.inputs, *self.map.outputs]
        names = [(r.name(self.namespace), r.ros_type) for r in routes]
        if self.map.prompt is not None:
            names.append((qualified(self.namespace, self.map.prompt.ros_topic), STRING))
        channels = {}
        for name, ros_type in dict.fromkeys(names):
            definition = self.types.store.generate_msgdef(ros_type, ros_version=2)[0].encode()
            channels[self._prefix(self.flavour.key(name, ros_type))] = BagChannel(name, ros_type, definition)
        subscriptions = tuple(dict.fromkeys(self.flavour.subscription(n, t) for n, t in names))
        return subscriptions, channels

    def bag_channel(self, channels: dict[str, BagChannel], key: str) -> BagChannel | None:
        return channels.get(self._prefix(key))

    def _prefix(self, key: str) -> str:
        return key.rsplit("/", 1)[0] if isinstance(self.flavour, RmwZenoh) else key

    def tokens(self, zid: str, published: Iterable[Route], subscribed: Iterable[Route],
               prompt: bool = False) -> list[str]:
        """The node's liveliness tokens for its publishers (with the map's prompt, if ``prompt``)
        and subscriptions; each publisher's GID is derived from its token."""
        entities = [Entity(r.name(self.namespace), r.ros_type, r.qos, True) for r in published]
        if prompt and self.map.prompt is not None:
            said = qualified(self.namespace, self.map.prompt.ros_topic)
            entities.append(Entity(said, STRING, RELIABLE_QOS, True))
        entities += [Entity(r.name(self.namespace), r.ros_type, r.qos, False) for r in subscribed]
        tokens = self.flavour.tokens(zid, self.namespace, self.node, entities)
        for entity, token in zip(entities, tokens[len(tokens) - len(entities):], strict=True):
            if entity.publisher:
                self._gids[self.flavour.key(entity.ros_topic, entity.ros_type)] = gid(token)
        return tokens

    # -- radrv -> ROS -------------------------------------------------------------------------------

    def sample(self, route: Route, msg: Message) -> RawSample:
        """``msg`` on ``route``'s key: its conversion, or one field as a standard scalar."""
        if route.ros_type in SCALARS and route.field:
            ros = scalar(self.types, route.ros_type, getattr(msg, route.field))
        else:
            conv = conversion(route.ros_type, type(msg))
            assert conv is not None  # the map was checked
            ros = conv.to_ros(self.types, msg)
        return self.raw_sample(self.key(route), self.types.serialize(ros, route.ros_type), msg.stamp_ns,
                               route.qos.reliable)

    def text(self, ros_topic: str, text: str, stamp_ns: int) -> RawSample:
        """A ``std_msgs/String`` on a topic relative to the namespace (the HRI prompt)."""
        key = self.flavour.key(qualified(self.namespace, ros_topic), STRING)
        data = self.types.serialize(scalar(self.types, STRING, text), STRING)
        return self.raw_sample(key, data, stamp_ns, True)

    def raw_sample(self, key: str, payload: bytes, stamp_ns: int, reliable: bool) -> RawSample:
        """CDR on a key as this flavour sends it: with the next sequence number's attachment."""
        self._seq[key] += 1  # rmw_zenoh's sequence numbers start at 1, per publisher
        attachment = self.flavour.attachment(self._seq[key], stamp_ns, self._gids.get(key, bytes(16)))
        return RawSample(key, payload, attachment, reliable)

    # -- ROS -> radrv -------------------------------------------------------------------------------

    def receive(self, key: str, payload: bytes, attachment: bytes | None, robot: str,
                now_ns: int) -> Received:
        """The radrv message a sample carries; ``ValueError`` saying what is wrong with it."""
        route = self._by_prefix.get(self._prefix(key))
        if route is None:
            raise ValueError("no route of the topic map for this key")
        read = self.flavour.read_attachment(attachment)
        ros = self.types.deserialize(payload, route.ros_type)
        stamp, source = header_stamp(ros), "header"
        if not stamp and read is not None and not hasattr(ros, "header"):
            stamp, source = read[1], "attachment"
        if stamp <= 0:
            stamp, source = now_ns, "receipt"
        conv = conversion(route.ros_type, TOPIC_TYPES[route.topic])
        assert conv is not None
        msg = conv.to_radrv(ros, robot, stamp)
        try:  # as any radrv message is checked on receipt: NaN, out of range, too long
            checked = decode(encode(msg), type(msg))
        except (msgspec.ValidationError, msgspec.DecodeError, TypeError, ValueError) as err:
            raise ValueError(f"{route.ros_type} is no valid {type(msg).__name__}: {err}") from None
        return Received(route, checked, source, self.flavour.foreign_hash(key, route.ros_type))


def codec_for(ros: RosSection, node: str, loaded: tuple[TopicMap, RosTypes] | None = None) -> RosCodec:
    """The codec [ros] describes, for one ROS node (``loaded``: its topic map, already read).
    rmw_zenoh puts the namespace in the topic names; zenoh-bridge-ros2dds in front of its keys."""
    topic_map, types = loaded or load_topic_map(ros.topic_map or None, ros.distro)
    namespace = check_namespace(ros.namespace)
    if ros.flavour == "rmw_zenoh":
        return RosCodec(topic_map, types, RmwZenoh(types, ros.domain), namespace, node)
    return RosCodec(topic_map, types, Ros2Dds(types, namespace), "/", node)
