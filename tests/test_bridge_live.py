"""A live ``radrv bridge`` against a Zenoh client doing exactly what a ROS 2 robot does on the wire.

The robot side here is written from the published formats, not from radrv's code: rmw_zenoh's keys
(``<domain>/<topic>/<DDS type>/<RIHS01 hash>``), its 33-byte attachment and its liveliness tokens
(``ros2/rmw_zenoh`` docs/design.md), zenoh-bridge-ros2dds's keys (the topic name under the bridge's
namespace, no attachment); CDR bytes and hashes come from rosbags, radrv's own messages from the
shipped ``.msg`` files read by rosbags directly.
"""

from __future__ import annotations

import contextlib
import json
import struct
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

zenoh = pytest.importorskip("zenoh", reason="a live bridge needs Zenoh")
rosbags_typesys = pytest.importorskip("rosbags.typesys", reason="rosbags makes the robot's CDR")

from radrv.runtime import keys  # noqa: E402
from radrv.runtime.messages import Command, Utterance, Wrench, decode, encode  # noqa: E402
from radrv.runtime.router import Router, free_tcp_endpoint  # noqa: E402
from radrv.runtime.service import query_state, zenoh_config  # noqa: E402
from radrv.runtime.supervise import live_tokens  # noqa: E402

MSGS = Path(__file__).resolve().parents[1] / "ros2" / "radrv_msgs" / "msg"
GID = bytes(range(16))


def robot_types() -> Any:
    """The robot's typestore: Jazzy's standard messages and radrv_msgs from its .msg files."""
    store = rosbags_typesys.get_typestore(rosbags_typesys.Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for file in sorted(MSGS.glob("*.msg")):
        types.update(rosbags_typesys.get_types_from_msg(file.read_text(), f"radrv_msgs/msg/{file.stem}"))
    store.register(types)
    return store


def rmw_key(store: Any, topic: str, ros_type: str, domain: int = 0) -> str:
    package, _, name = ros_type.split("/")
    return f"{domain}/{topic}/{package}::msg::dds_::{name}_/{store.hash_rihs01(ros_type)}"


def wrench_cdr(store: Any, stamp_ns: int, force: tuple[float, float, float],
               torque: tuple[float, float, float], frame_id: str = "") -> bytes:
    """A ``geometry_msgs/WrenchStamped`` as the robot's driver publishes it (CDR by rosbags)."""
    t = store.types
    sec, nanosec = divmod(stamp_ns, 10**9)
    vec = t["geometry_msgs/msg/Vector3"]
    msg = t["geometry_msgs/msg/WrenchStamped"](
        header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
                                        frame_id=frame_id),
        wrench=t["geometry_msgs/msg/Wrench"](force=vec(x=force[0], y=force[1], z=force[2]),
                                             torque=vec(x=torque[0], y=torque[1], z=torque[2])))
    return bytes(store.serialize_cdr(msg, "geometry_msgs/msg/WrenchStamped"))


def attachment(seq: int, stamp_ns: int) -> bytes:
    return struct.pack("<qq", seq, stamp_ns) + bytes([16]) + GID


@contextlib.contextmanager
def running_bridge(tmp_path: Path,
                   args: list[str]) -> Iterator[tuple[Any, subprocess.Popen[bytes], Path, str]]:
    """A router, ``radrv bridge ARGS``, a client session (the robot) and the router's endpoint."""
    endpoint = free_tcp_endpoint()
    log = tmp_path / "bridge.log"
    with Router([endpoint]):
        session = zenoh.open(zenoh_config("client", [endpoint]))
        with log.open("w") as err:
            proc = subprocess.Popen([sys.executable, "-m", "radrv.cli", "bridge", "--robot", "r1",
                                     "--connect", endpoint, *args], stderr=err)
        try:
            deadline = time.monotonic() + 30
            while keys.alive("r1", "bridge") not in live_tokens(session, keys.alive("r1", "*")):
                assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
                time.sleep(0.1)
            yield session, proc, log, endpoint
        finally:
            proc.terminate()
            proc.wait(20)
            session.close()


@pytest.fixture
def bridge(tmp_path: Path,
           request: pytest.FixtureRequest) -> Iterator[tuple[Any, subprocess.Popen[bytes], Path]]:
    with running_bridge(tmp_path, request.param) as (session, proc, log, _endpoint):
        yield session, proc, log


def collect(session: Any, key_expr: str) -> list[Any]:
    got: list[Any] = []
    session.declare_subscriber(key_expr, got.append)
    return got


@pytest.mark.parametrize("bridge", [[]], indirect=True, ids=["rmw_zenoh"])
def test_rmw_zenoh_robot_and_bridge(bridge: tuple[Any, subprocess.Popen[bytes], Path]) -> None:
    session, proc, log = bridge
    store = robot_types()
    t = store.types
    # the graph, as `ros2 node list` / `ros2 topic list` on the robot would see it
    tokens = live_tokens(session, "@ros2_lv/0/**")
    zid = next(tok.split("/")[2] for tok in tokens if tok.endswith("/NN/%/%/radrv_bridge"))
    def token(kind: str, n: int, topic: str, ros_type: str, qos: str) -> str:
        package, _, name = ros_type.split("/")
        return (f"@ros2_lv/0/{zid}/0/{n}/{kind}/%/%/radrv_bridge/%{topic.replace('/', '%')}/"
                f"{package}::msg::dds_::{name}_/{store.hash_rihs01(ros_type)}/{qos}")
    assert token("MP", 1, "dressing/command", "radrv_msgs/msg/Command", "::,10:,:,:,,") in tokens
    assert any(tok.startswith(f"@ros2_lv/0/{zid}/0/") and "/MS/%/%/radrv_bridge/%wrench/"
               "geometry_msgs::msg::dds_::WrenchStamped_/" in tok and tok.endswith("/2::,5:,:,:,,")
               for tok in tokens), tokens
    assert any("/MP/%/%/radrv_bridge/%chat%prompt/std_msgs::msg::dds_::String_/" in tok for tok in tokens)

    # the robot's own graph, as an rmw_zenoh node declares it: its F/T driver and its publisher
    robot_zid = str(session.info.zid())
    wrench_hash = store.hash_rihs01("geometry_msgs/msg/WrenchStamped")
    graph = [session.liveliness().declare_token(tok) for tok in (
        f"@ros2_lv/0/{robot_zid}/0/0/NN/%/%/ft_driver",
        f"@ros2_lv/0/{robot_zid}/0/1/MP/%/%/ft_driver/%wrench/geometry_msgs::msg::dds_::WrenchStamped_/"
        f"{wrench_hash}/2::,5:,:,:,,")]
    wrenches = collect(session, keys.key("r1", keys.WRENCH))
    said = collect(session, keys.key("r1", keys.UTTERANCE))
    commands = collect(session, "0/dressing/command/**")
    speeds, prompts = collect(session, "0/dressing/speed_scale/**"), collect(session, "0/chat/prompt/**")
    time.sleep(0.5)
    now = time.time_ns()
    wrench_key = rmw_key(store, "wrench", "geometry_msgs/msg/WrenchStamped")
    data = wrench_cdr(store, now, (1.5, -2.0, 9.25), (0.0, 0.125, 0.0), "ft_link")
    # bad samples first: each refused with its reason, and the bridge goes on
    session.put(wrench_key, data[:10], attachment=attachment(1, now))  # cut CDR
    session.put(wrench_key, data, attachment=attachment(2, now)[:20])  # truncated attachment
    session.put(wrench_key, data)  # no attachment
    other_hash = wrench_key.rsplit("/", 1)[0] + "/RIHS01_" + "ab" * 32  # another definition: read, warned
    session.put(other_hash, data, attachment=attachment(3, now))
    session.put(wrench_key, data, attachment=attachment(4, now))
    utterance_key = rmw_key(store, "chat/utterance", "std_msgs/msg/String")
    ouch = bytes(store.serialize_cdr(t["std_msgs/msg/String"](data="ouch"), "std_msgs/msg/String"))
    session.put(utterance_key, ouch, attachment=attachment(1, now))
    # radrv's adapter turns to the user
    hri = Command(robot="r1", stamp_ns=time.time_ns(), seq=3, action="hri", speed_scale=0.5,
                  force_limit_n=20.0, valid_for_s=1.0, reason="snag: ask", property="mitigation_success_hri",
                  value=0.9, bound=None)
    session.put(keys.key("r1", keys.COMMAND), encode(hri))
    deadline = time.monotonic() + 10
    while (len(wrenches) < 2 or not said or not commands or not prompts) and time.monotonic() < deadline:
        time.sleep(0.1)
    got = [decode(s.payload.to_bytes(), Wrench) for s in wrenches]
    assert len(got) == 2 and all(w.stamp_ns == now and w.frame_id == "ft_link" for w in got)
    assert (got[0].force.x, got[0].force.y, got[0].force.z, got[0].torque.y) == (1.5, -2.0, 9.25, 0.125)
    assert decode(said[0].payload.to_bytes(), Utterance).text == "ouch"
    [cmd] = commands
    assert str(cmd.key_expr) == rmw_key(store, "dressing/command", "radrv_msgs/msg/Command")
    ros = store.deserialize_cdr(cmd.payload.to_bytes(), "radrv_msgs/msg/Command")
    assert (ros.seq, ros.action, ros.speed_scale, ros.force_limit_n, ros.valid_for_s, ros.reason,
            ros.property) == (3, "hri", 0.5, 20.0, 1.0, "snag: ask", "mitigation_success_hri")
    assert ros.value == 0.9 and ros.bound != ros.bound  # no bound: NaN
    assert ros.header.stamp.sec * 10**9 + ros.header.stamp.nanosec == hri.stamp_ns
    raw = cmd.attachment.to_bytes()
    assert len(raw) == 33 and struct.unpack_from("<qqB", raw) == (1, hri.stamp_ns, 16)
    assert store.deserialize_cdr(speeds[0].payload.to_bytes(), "std_msgs/msg/Float64").data == 0.5
    assert "caught" in store.deserialize_cdr(prompts[0].payload.to_bytes(), "std_msgs/msg/String").data
    state = query_state(session, "r1", "bridge")
    assert state is not None and state["counters"]["rejected"] == {wrench_key: 3}
    assert state["snapshot"]["foreign_type_hashes"] == {other_hash: "RIHS01_" + "ab" * 32}
    for token in graph:
        token.undeclare()
    proc.terminate()
    proc.wait(20)
    records = [json.loads(line) for line in log.read_text().splitlines() if line.startswith("{")]
    reasons = [r["reason"] for r in records if r["event"] == "rejected"]
    assert [r["key"] for r in records if r["event"] == "rejected"] == [wrench_key] * 3
    assert "not a CDR" in reasons[0] and "attachment of 20 bytes" in reasons[1]
    assert "no attachment" in reasons[2]
    assert [r["event"] for r in records].count("notice") == 1
    assert records[-1]["event"] == "stopped" and records[-1]["errors"] == 0


@pytest.mark.parametrize("bridge", [["--ros", "ros2dds", "--namespace", "/bot1"]], indirect=True,
                         ids=["ros2dds"])
def test_ros2dds_robot_and_bridge(bridge: tuple[Any, subprocess.Popen[bytes], Path]) -> None:
    """zenoh-bridge-ros2dds with namespace /bot1: keys bot1/<topic>, plain CDR, no attachment."""
    session, _proc, _log = bridge
    store = robot_types()
    routes = live_tokens(session, "@/*/@ros2_lv/**")
    assert any(tok.endswith("/@ros2_lv/MP/bot1§dressing§command/radrv_msgs§msg§Command/:1::0,10")
               for tok in routes), routes
    wrenches = collect(session, keys.key("r1", keys.WRENCH))
    commands = collect(session, "bot1/dressing/command")
    speeds, prompts = collect(session, "bot1/dressing/speed_scale"), collect(session, "bot1/chat/prompt")
    time.sleep(0.5)
    now = time.time_ns()
    session.put("bot1/wrench", wrench_cdr(store, now, (0.0, 0.0, 3.0), (0.0, 0.0, 0.0)))
    go = Command(robot="r1", stamp_ns=time.time_ns(), seq=1, action="hri", speed_scale=0.5,
                 force_limit_n=20.0, valid_for_s=1.0, reason="snag: ask")
    session.put(keys.key("r1", keys.COMMAND), encode(go))
    deadline = time.monotonic() + 10
    while (not wrenches or not commands or not prompts) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert decode(wrenches[0].payload.to_bytes(), Wrench).force.z == 3.0
    assert commands[0].attachment is None
    ros = store.deserialize_cdr(commands[0].payload.to_bytes(), "radrv_msgs/msg/Command")
    assert (ros.action, ros.speed_scale) == ("hri", 0.5)
    assert store.deserialize_cdr(speeds[0].payload.to_bytes(), "std_msgs/msg/Float64").data == 0.5
    assert "caught" in store.deserialize_cdr(prompts[0].payload.to_bytes(), "std_msgs/msg/String").data
    assert all(s.attachment is None for s in (*speeds, *prompts))


def test_a_ros2_bag_replayed_on_the_robots_keys_feeds_the_bridge(tmp_path: Path) -> None:
    """``radrv replay BAG --to-ros``: the bag's CDR on the robot's rmw_zenoh keys, restamped to now
    (the bridge refuses stamps far from its clock), with attachments; the bridge makes radrv
    messages of every mapped sample."""
    from tests.test_replay import MAP, make_ros2_bag

    bag, topic_map = tmp_path / "bag.mcap", tmp_path / "map.toml"
    make_ros2_bag(bag)
    topic_map.write_text(MAP)
    with running_bridge(tmp_path, ["--map", str(topic_map)]) as (session, _proc, _log, endpoint):
        wrenches = collect(session, keys.key("r1", keys.WRENCH))
        said = collect(session, keys.key("r1", keys.UTTERANCE))
        started = time.time_ns()
        done = subprocess.run([sys.executable, "-m", "radrv.cli", "replay", str(bag), "--to-ros",
                               "--topic-map", str(topic_map), "--connect", endpoint, "--rate", "10"],
                              capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, done.stderr
        deadline = time.monotonic() + 5
        while (len(wrenches) < 5 or len(said) < 2) and time.monotonic() < deadline:
            time.sleep(0.1)
        got = [decode(s.payload.to_bytes(), Wrench) for s in wrenches]
        assert [w.force.x for w in got] == [0.5 * i for i in range(5)]
        assert all(started <= w.stamp_ns <= time.time_ns() for w in got)  # restamped to now
        assert [decode(s.payload.to_bytes(), Utterance).text for s in said] == ["ouch that hurts", "done"]
        state = query_state(session, "r1", "bridge")
        assert state is not None and state["counters"]["rejected"] == {}


def test_a_recording_of_radrv_up_ros_holds_both_sides_and_reproduces(tmp_path: Path) -> None:
    """``--ros --record``: radrv's keys and the robot's ROS 2 topics (as ros2 bag would record them:
    ros2msg schemas, CDR) in one file; every force sample on both sides, the same values; the
    radrv side reproduces exactly under ``--check``."""
    from radrv.cli.demo import DemoOptions, run_session
    from radrv.record.check import check_file
    from radrv.record.reader import Recording
    from radrv.record.ros2 import is_ros2_bag
    from radrv.services.pipeline import Pipeline

    out = tmp_path / "both.mcap"
    config = tmp_path / "radrv.toml"
    config.write_text(f'[verifier]\ncache_dir = "{tmp_path / "cache"}"\n')
    result = run_session(DemoOptions(episodes=2, speedup=15.0, ros=True, record=str(out), config=str(config),
                                     timeout_s=60.0))
    assert result.finished and not result.dead, result.log_dir
    store = robot_types()
    with Recording(out) as rec:
        assert not is_ros2_bag(rec)
        schemas = {ch.topic: rec.summary.schemas[ch.schema_id] for ch in rec.summary.channels.values()}
        assert (schemas["/wrench"].name, schemas["/wrench"].encoding) == ("geometry_msgs/msg/WrenchStamped",
                                                                        "ros2msg")
        ros, radrv = [], []
        for _s, channel, message in rec.messages(topics=["/wrench", keys.key("r1", keys.WRENCH)]):
            if channel.topic == "/wrench":
                m = store.deserialize_cdr(message.data, "geometry_msgs/msg/WrenchStamped")
                ros.append((m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.wrench.force.z))
            else:
                w = decode(message.data, Wrench)
                radrv.append((w.stamp_ns, w.force.z))
    assert len(ros) > 500 and sorted(ros) == sorted(radrv)
    checked = check_file(out, Pipeline.for_recording)
    assert checked.difference is None, checked.difference.describe()
    assert checked.compared > 20
