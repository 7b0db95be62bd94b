"""How a ROS 2 robot's topics look on Zenoh, in the two flavours radrv speaks.

- ``rmw_zenoh`` (ROS 2 Jazzy and later natively; ``ros2/rmw_zenoh``'s ``docs/design.md``): data on
  ``<domain>/<topic>/<DDS type name>/<type hash>``, CDR payloads, every sample with a 33-byte
  attachment (sequence number and source timestamp as little-endian int64, then the 16-byte
  publisher GID with its one-byte length), and the graph as liveliness tokens under
  ``@ros2_lv/<domain>/`` for each node and each of its publishers and subscriptions.
- ``ros2dds`` (``zenoh-bridge-ros2dds`` in front of a DDS robot): data on the topic name without its
  leading ``/``, under the bridge's namespace if it has one, CDR payloads, no attachment; routes
  announced as ``@/<zid>/@ros2_lv/MP|MS/<key>/<type>/<qos>`` (``/`` written ``§``).

Only the rmw_zenoh attachment of Jazzy 0.2.4 / Humble 0.1.2 and later is spoken (before, its fields
had string labels).
"""

from __future__ import annotations

import hashlib
import struct
from dataclasses import dataclass

from radrv.errors import RadrvError
from radrv.ros2.types import RosTypes, dds_name

FLAVOURS = ("rmw_zenoh", "ros2dds")
ATTACHMENT = struct.Struct("<qqB")  # sequence number, source timestamp (ns), GID length
GID_BYTES = 16
ATTACHMENT_BYTES = ATTACHMENT.size + GID_BYTES


@dataclass(frozen=True)
class Qos:
    """What radrv needs of a topic's QoS: sensor streams are best effort, orders reliable."""

    reliable: bool
    depth: int

    def rmw_zenoh(self) -> str:
        """rmw_zenoh's QoS chunk: a field is empty where it is rmw_zenoh's default (reliable,
        volatile, keep last, depth 42, infinite durations, automatic liveliness)."""
        reliability = "" if self.reliable else "2"  # rmw's RMW_QOS_POLICY_RELIABILITY_BEST_EFFORT
        depth = "" if self.depth == 42 else str(self.depth)
        return f"{reliability}::,{depth}:,:,:,,"

    def ros2dds(self) -> str:
        """zenoh-bridge-ros2dds's: keyless : reliability (0 best effort, 1 reliable) : durability
        (default) : history kind (0 keep last), depth."""
        return f":{int(self.reliable)}::0,{self.depth}"


SENSOR_QOS = Qos(reliable=False, depth=5)  # rclcpp's SensorDataQoS
RELIABLE_QOS = Qos(reliable=True, depth=10)  # rclcpp's QoS(10)


@dataclass(frozen=True)
class Entity:
    """One publisher or subscription of the bridge's ROS node."""

    ros_topic: str  # fully qualified: /wrench, /robot1/wrench
    ros_type: str  # geometry_msgs/msg/WrenchStamped
    qos: Qos
    publisher: bool


def _mangle(name: str) -> str:
    return name.replace("/", "%")


def gid(token: str) -> bytes:
    """A publisher's 16-byte GID, derived from its liveliness token (rmw_zenoh hashes the token too,
    with XXH3; receivers only compare GIDs with each other)."""
    return hashlib.sha256(token.encode()).digest()[:GID_BYTES]


class RmwZenoh:
    """The rmw_zenoh flavour for one ROS domain and distribution."""

    name = "rmw_zenoh"

    def __init__(self, types: RosTypes, domain: int = 0) -> None:
        if not 0 <= domain <= 232:  # ROS 2's domain ids
            raise RadrvError(f"ROS domain id {domain} is outside 0..232")
        self.types, self.domain = types, domain

    def key(self, ros_topic: str, ros_type: str) -> str:
        return f"{self.domain}/{ros_topic.strip('/')}/{dds_name(ros_type)}/{self.types.type_hash(ros_type)}"

    def subscription(self, ros_topic: str, ros_type: str) -> str:
        """Any type hash: a robot built against another definition is heard, and warned about."""
        return f"{self.domain}/{ros_topic.strip('/')}/{dds_name(ros_type)}/*"

    def foreign_hash(self, key: str, ros_type: str) -> str:
        """The type hash of a received key when it is not the one expected ("" when it is)."""
        received, expected = key.rsplit("/", 1)[-1], self.types.type_hash(ros_type)
        return "" if received == expected else received

    def attachment(self, seq: int, stamp_ns: int, publisher_gid: bytes) -> bytes:
        return ATTACHMENT.pack(seq, stamp_ns, GID_BYTES) + publisher_gid

    def read_attachment(self, data: bytes | None) -> tuple[int, int]:
        """(sequence number, source timestamp) of a sample's attachment; ``ValueError`` saying
        what is wrong with it (rmw_zenoh itself drops samples without one)."""
        if data is None:
            raise ValueError("no attachment (rmw_zenoh sends one with every sample)")
        if len(data) != ATTACHMENT_BYTES or data[ATTACHMENT.size - 1] != GID_BYTES:
            raise ValueError(f"attachment of {len(data)} bytes, not rmw_zenoh's {ATTACHMENT_BYTES} (sequence "
                             "number, source timestamp, 16-byte GID; rmw_zenoh 0.2.4 / 0.1.2 and later)")
        seq, stamp, _ = ATTACHMENT.unpack_from(data)
        return seq, stamp

    def node_token(self, zid: str, namespace: str, node: str) -> str:
        return f"@ros2_lv/{self.domain}/{zid}/0/0/NN/%/{_mangle(namespace)}/{node}"

    def entity_token(self, zid: str, namespace: str, node: str, entity_id: int, entity: Entity) -> str:
        kind = "MP" if entity.publisher else "MS"
        return (f"@ros2_lv/{self.domain}/{zid}/0/{entity_id}/{kind}/%/{_mangle(namespace)}/{node}/"
                f"{_mangle(entity.ros_topic)}/{dds_name(entity.ros_type)}/"
                f"{self.types.type_hash(entity.ros_type)}/{entity.qos.rmw_zenoh()}")

    def tokens(self, zid: str, namespace: str, node: str, entities: list[Entity]) -> list[str]:
        """The node's token and one per publisher and subscription, so ``ros2 node list`` and
        ``ros2 topic list`` on the robot show the bridge and its topics."""
        return [self.node_token(zid, namespace, node),
                *(self.entity_token(zid, namespace, node, i, e) for i, e in enumerate(entities, 1))]


class Ros2Dds:
    """zenoh-bridge-ros2dds's flavour, for a bridge with this ``namespace`` ("/" for none)."""

    name = "ros2dds"

    def __init__(self, types: RosTypes, namespace: str = "/") -> None:
        self.types, self.prefix = types, namespace.strip("/")

    def key(self, ros_topic: str, ros_type: str) -> str:
        topic = ros_topic.strip("/")
        return f"{self.prefix}/{topic}" if self.prefix else topic

    def subscription(self, ros_topic: str, ros_type: str) -> str:
        return self.key(ros_topic, ros_type)

    def foreign_hash(self, key: str, ros_type: str) -> str:
        return ""  # its keys carry no type

    def attachment(self, seq: int, stamp_ns: int, publisher_gid: bytes) -> bytes | None:
        return None

    def read_attachment(self, data: bytes | None) -> tuple[int, int] | None:
        return None  # nothing to read: the CDR header stamp is all there is

    def tokens(self, zid: str, namespace: str, node: str, entities: list[Entity]) -> list[str]:
        """Routes as a remote bridge announces them, so a bridge in front of the robot creates its
        DDS readers and writers (and the topics show with their types) before the first sample."""
        return [f"@/{zid}/@ros2_lv/{'MP' if e.publisher else 'MS'}/"
                f"{self.key(e.ros_topic, e.ros_type).replace('/', '§')}/{e.ros_type.replace('/', '§')}/"
                f"{e.qos.ros2dds()}" for e in entities]


Flavour = RmwZenoh | Ros2Dds
