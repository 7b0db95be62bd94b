"""ROS 2 without ROS: the rmw_zenoh and zenoh-bridge-ros2dds wire formats against the examples of
their own documents, CDR from rosbags, and every conversion's round trip on recorded messages."""

from __future__ import annotations

import math
from pathlib import Path

import msgspec
import pytest
from radrv.errors import RadrvError
from radrv.record.reader import Recording
from radrv.ros2.convert import CONVERSIONS, conversion, header_stamp
from radrv.ros2.types import NO_HASH, RosTypes, dds_name
from radrv.ros2.wire import RELIABLE_QOS, SENSOR_QOS, Entity, Qos, RmwZenoh, Ros2Dds
from radrv.runtime.messages import TOPIC_TYPES, Message, decode, encode

STRING = "std_msgs/msg/String"
# as ros2/rmw_zenoh's docs/design.md shows it
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
ZID = "aac3178e146ba6f1fc6e6a4085e77f21"  # the design doc's listener
SESSION = Path(__file__).parent / "data" / "sessions" / "snag_hri.mcap"


@pytest.fixture(scope="module")
def types() -> RosTypes:
    return RosTypes("jazzy")


def test_rmw_zenoh_keys_and_tokens_are_those_of_its_design_document(types: RosTypes) -> None:
    """ros2/rmw_zenoh docs/design.md: the demo listener's subscription, on domain 2."""
    rmw = RmwZenoh(types, domain=2)
    assert types.type_hash(STRING) == STRING_HASH
    assert rmw.key("/chatter", STRING) == f"2/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
    assert rmw.key("/robot1/chatter", STRING) == (
        f"2/robot1/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}")
    listener = Entity("/chatter", STRING, Qos(reliable=True, depth=10), publisher=False)
    assert rmw.entity_token(ZID, "/", "listener", 10, listener) == (
        f"@ros2_lv/2/{ZID}/0/10/MS/%/%/listener/%chatter/std_msgs::msg::dds_::String_/{STRING_HASH}/::,10:,:,:,,")
    assert rmw.node_token(ZID, "/", "listener") == f"@ros2_lv/2/{ZID}/0/0/NN/%/%/listener"
    assert rmw.node_token(ZID, "/robot1", "radrv_bridge").endswith("/NN/%/%robot1/radrv_bridge")
    assert SENSOR_QOS.rmw_zenoh() == "2::,5:,:,:,," and RELIABLE_QOS.rmw_zenoh() == "::,10:,:,:,,"
    assert Qos(reliable=True, depth=42).rmw_zenoh() == "::,:,:,:,,"  # rmw_zenoh's default depth: empty
    assert rmw.subscription("/wrench", "geometry_msgs/msg/WrenchStamped") == (
        "2/wrench/geometry_msgs::msg::dds_::WrenchStamped_/*")
    assert rmw.foreign_hash(rmw.key("/chatter", STRING), STRING) == ""
    assert rmw.foreign_hash("2/chatter/std_msgs::msg::dds_::String_/RIHS01_00", STRING) == "RIHS01_00"
    humble = RmwZenoh(RosTypes("humble"))
    assert humble.key("/chatter", STRING) == f"0/chatter/std_msgs::msg::dds_::String_/{NO_HASH}"
    with pytest.raises(RadrvError, match="domain id 300"):
        RmwZenoh(types, domain=300)


def test_rmw_zenoh_attachment_bytes(types: RosTypes) -> None:
    """33 bytes: int64 LE sequence number and source timestamp, GID length 16, the GID."""
    rmw = RmwZenoh(types)
    gid = bytes(range(0x10, 0x20))
    data = rmw.attachment(1, 1718000000123456789, gid)
    assert data.hex(" ") == ("01 00 00 00 00 00 00 00 15 cd 7a d3 e5 8f d7 17 10 "
                             "10 11 12 13 14 15 16 17 18 19 1a 1b 1c 1d 1e 1f")
    assert rmw.read_attachment(data) == (1, 1718000000123456789)
    for bad in (None, data[:20], data + b"\x00", data[:16] + b"\x0c" + data[17:]):
        with pytest.raises(ValueError, match="attachment"):
            rmw.read_attachment(bad)


def test_ros2dds_keys_and_route_tokens(types: RosTypes) -> None:
    """zenoh-bridge-ros2dds: the topic name without its leading slash, under the bridge's namespace;
    routes announced with '/' written as '§' and its QoS grammar K:rel:dur:hist,depth."""
    assert Ros2Dds(types).key("/wrench", "x") == "wrench"
    assert Ros2Dds(types, "/bot1").key("/wrench", "x") == "bot1/wrench"
    assert Ros2Dds(types, "/bot1").key("/robot/arm/wrench", "x") == "bot1/robot/arm/wrench"
    [token] = Ros2Dds(types, "/bot1").tokens("72be8e63", "/", "n", [
        Entity("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", RELIABLE_QOS, publisher=True)])
    assert token == "@/72be8e63/@ros2_lv/MP/bot1§diagnostics/diagnostic_msgs§msg§DiagnosticArray/:1::0,10"
    assert Ros2Dds(types).attachment(1, 2, b"") is None and Ros2Dds(types).read_attachment(None) is None


def test_cdr_is_what_ros_sends(types: RosTypes) -> None:
    """rmw_zenoh's design document: "Hello World: 1" as std_msgs/String, CDR little-endian."""
    data = types.serialize(types.make(STRING, data="Hello World: 1"), STRING)
    assert data.hex(" ") == "00 01 00 00 0f 00 00 00 48 65 6c 6c 6f 20 57 6f 72 6c 64 3a 20 31 00"
    with pytest.raises(ValueError, match="not a CDR std_msgs/msg/String"):
        types.deserialize(data[:9], STRING)
    assert dds_name("radrv_msgs/msg/VerdictSet") == "radrv_msgs::msg::dds_::VerdictSet_"
    assert all(types.known(f"radrv_msgs/msg/{n}") for n in
               ("Command", "ControllerState", "DressingProgress", "Verdict", "VerdictSet"))
    assert types.type_hash("radrv_msgs/msg/Command").startswith("RIHS01_")
    with pytest.raises(RadrvError, match="unknown ROS 2 distribution"):
        RosTypes("iron-ish")


def recorded(radrv_type: type[Message], limit: int = 40) -> list[Message]:
    topics = sorted("rad/r1/" + "/".join(t) for t, cls in TOPIC_TYPES.items() if cls is radrv_type)
    with Recording(SESSION) as rec:
        out = []
        for _s, channel, message in rec.messages(topics=topics):
            out.append(decode(message.data, TOPIC_TYPES[tuple(channel.topic.split("/")[2:])]))
            if len(out) == limit:
                break
    return out


@pytest.mark.parametrize("conv", CONVERSIONS, ids=lambda c: c.ros_type.split("/")[-1])
def test_every_conversion_round_trips_recorded_messages_through_cdr(types: RosTypes, conv) -> None:
    """radrv -> ROS -> CDR -> ROS -> radrv gives the message back (what ROS cannot carry aside: a
    headerless type's stamp, a verdict's gradient)."""
    messages = recorded(conv.radrv_type)
    assert messages, conv.radrv_type
    for msg in messages:
        data = types.serialize(conv.to_ros(types, msg), conv.ros_type)
        back = types.deserialize(data, conv.ros_type)
        stamp = header_stamp(back) or msg.stamp_ns
        again = conv.to_radrv(back, msg.robot, stamp)
        expected = msg
        if conv.radrv_type.__name__ == "VerdictSet":
            expected = msgspec.structs.replace(msg, verdicts=tuple(
                msgspec.structs.replace(v, gradient={}) for v in msg.verdicts))
        if conv.ros_type == "geometry_msgs/msg/Wrench":
            expected = msgspec.structs.replace(msg, frame_id="")
        assert encode(again) == encode(expected), conv.ros_type
        assert decode(encode(again), type(msg)) == again  # within the wire contract


def test_nan_and_infinity_from_ros_are_none_or_refused(types: RosTypes) -> None:
    cmd = conversion("radrv_msgs/msg/Command", TOPIC_TYPES[("adapter", "command")])
    wrench = conversion("geometry_msgs/msg/Wrench", TOPIC_TYPES[("sensor", "wrench")])
    assert cmd is not None and wrench is not None
    sent = recorded(cmd.radrv_type, 1)[0]
    ros = cmd.to_ros(types, sent)
    ros.value, ros.bound = math.inf, math.nan
    got = cmd.to_radrv(ros, "r1", 1)
    assert got.value is None and got.bound is None
    vec = types.make("geometry_msgs/msg/Vector3", x=math.nan, y=0.0, z=0.0)
    bad = wrench.to_radrv(types.make("geometry_msgs/msg/Wrench", force=vec, torque=vec), "r1", 1)
    with pytest.raises(msgspec.ValidationError):  # JSON has no NaN: null is no float
        decode(encode(bad), type(bad))


def test_a_verdict_s_speed_mode_travels_both_ways(types: RosTypes) -> None:
    """Every property at every speed mode: each verdict keeps its mode through ROS and CDR, and a
    mode that is none of radrv's is refused by the wire contract."""
    from radrv.runtime.messages import SPEED_MODES, Verdict, VerdictSet

    conv = conversion("radrv_msgs/msg/VerdictSet", VerdictSet)
    assert conv is not None
    sent = recorded(VerdictSet, 1)[0]
    assert isinstance(sent, VerdictSet)
    per_mode = tuple(msgspec.structs.replace(v, mode=mode, gradient={}) for mode in SPEED_MODES
                     for v in sent.verdicts)
    msg = msgspec.structs.replace(sent, verdicts=per_mode,
                                  what_if={"mitigation_success_hri": 0.8, "confidence_hri": 0.95})
    ros = conv.to_ros(types, msg)
    assert [v.mode for v in ros.verdicts] == [v.mode for v in per_mode]
    back = conv.to_radrv(types.deserialize(types.serialize(ros, conv.ros_type), conv.ros_type), "r1",
                         msg.stamp_ns)
    assert isinstance(back, VerdictSet) and encode(back) == encode(msg)
    names = {v.name for v in sent.verdicts}
    assert {m: set(back.at(m)) for m in SPEED_MODES} == dict.fromkeys(SPEED_MODES, names)
    ros.verdicts[0].mode = "ludicrous"
    bad = conv.to_radrv(ros, "r1", msg.stamp_ns)
    assert isinstance(bad, VerdictSet) and isinstance(bad.verdicts[0], Verdict)
    with pytest.raises(msgspec.ValidationError, match=r"verdicts\[0\]\.mode"):
        decode(encode(bad), VerdictSet)
