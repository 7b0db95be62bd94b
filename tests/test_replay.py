"""Replay without a network: pacing, the ros2-bag-play filters, key matching, ROS 2 bags via a topic map."""

from __future__ import annotations

import json
from pathlib import Path

import msgspec
import pytest
from radrv.errors import RadrvError
from radrv.record.replay import Item, Selection, _includes, parse_remap, play, select
from radrv.runtime import keys
from radrv.runtime.messages import Utterance, Wrench, decode


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        assert s > 0
        self.now += s


def _items() -> list[Item]:
    return [Item(5_000_000_000 + int(t * 1e9), f"rad/r1/sensor/{k}", b'{"robot":"r1","stamp_ns":1}')
            for t, k in [(0.0, "wrench"), (0.1, "wrench"), (0.3, "trajectory"), (1.0, "wrench")]]


@pytest.mark.parametrize("rate", [1.0, 2.0, 0.5])
def test_play_keeps_the_recorded_spacing_divided_by_the_rate(rate: float) -> None:
    clock = FakeClock()
    sent: list[tuple[float, str]] = []
    n = play(_items(), lambda i: sent.append((clock(), i.key)), rate, clock=clock, sleep=clock.sleep)
    assert n == 4
    assert [t - 100.0 for t, _ in sent] == pytest.approx([0.0, 0.1 / rate, 0.3 / rate, 1.0 / rate])


@pytest.mark.parametrize("rate", [1.0, 4.0, None])
def test_play_restamps_each_message_as_it_is_published(rate: float | None) -> None:
    """Stamped at publication (on the given clock), plus its recorded stamp's distance from its log
    time, divided by the rate: running services take the replay as happening now."""
    clock = FakeClock()
    items = [Item(5_000_000_000 + round(t * 1e9), "rad/r1/sensor/wrench",
                  b'{"robot":"r1","stamp_ns":%d}' % (5_000_000_000 + round(t * 1e9) - 2_000_000))
             for t in (0.0, 0.5, 2.0)]
    sent: list[bytes] = []
    play(items, lambda i: sent.append(i.payload), rate, clock=clock, sleep=clock.sleep,
         restamp=lambda: round(clock() * 1e9))
    stamps = [msgspec.json.decode(p)["stamp_ns"] for p in sent]
    start = 100_000_000_000
    if rate is None:
        assert stamps == [start - 2_000_000] * 3
    else:
        assert stamps == [start + round(t / rate * 1e9) - round(2_000_000 / rate) for t in (0.0, 0.5, 2.0)]


def test_fast_play_never_waits() -> None:
    clock = FakeClock()
    sent: list[str] = []
    play(_items(), lambda i: sent.append(i.key), None, clock=clock, sleep=clock.sleep)
    assert clock.now == 100.0 and len(sent) == 4


def test_window_is_relative_to_the_start_of_the_recording() -> None:
    origin = 5_000_000_000
    kept = [i.log_time_ns - origin for i in select(_items(), Selection(start_offset_s=0.05, duration_s=0.5),
                                                  origin)]
    assert kept == [100_000_000, 300_000_000]


def test_keys_exclude_remap_and_robot() -> None:
    sel = Selection(keys=["rad/*/sensor/**"], exclude=["rad/r1/sensor/trajectory"])
    assert [i.key for i in select(_items(), sel, 0)] == ["rad/r1/sensor/wrench"] * 3
    sel = Selection(remap=[parse_remap("rad/r1/sensor:=lab/a")])
    assert {i.key for i in select(_items(), sel, 0)} == {"lab/a/wrench", "lab/a/trajectory"}
    out = list(select(_items(), Selection(robot="r9"), 0))
    assert {i.key for i in out} == {"rad/r9/sensor/wrench", "rad/r9/sensor/trajectory"}
    assert all(json.loads(i.payload)["robot"] == "r9" for i in out)
    with pytest.raises(RadrvError, match="OLD:=NEW"):
        parse_remap("rad/r1")


@pytest.mark.parametrize("pattern", ["rad/**", "rad/*/sensor/*", "rad/r1/**", "**/wrench", "rad/*",
                                     "rad/r$*/sensor/**", "rad/**/state", "rad/r1/sensor/wrench",
                                     "rad/*/*/*/*", "**", "rad/r$*1/**"])
def test_key_matching_agrees_with_zenoh(pattern: str) -> None:
    zenoh = pytest.importorskip("zenoh", reason="the reference is Zenoh's own key-expression logic")
    for key in ["rad/r1/sensor/wrench", "rad/r22/chat/utterance", "rad/r1/alive/observer", "rad/x",
                "lab/rad/r1/sensor/wrench", "rad/robot/controller/state"]:
        assert _includes(pattern, key) == zenoh.KeyExpr(pattern).includes(zenoh.KeyExpr(key)), (pattern, key)


# -- ROS 2 bags ------------------------------------------------------------------------------------

MAP = ('[in]\n"ft_sensor/wrench" = {key = "sensor/wrench", type = "geometry_msgs/msg/WrenchStamped"}\n'
       '"chatbot/text" = {key = "sensor/utterance", type = "std_msgs/msg/String"}\n')


def make_ros2_bag(path: Path) -> None:
    """A small ROS 2 bag as ``ros2 bag record -s mcap`` writes it: ros2msg schemas, CDR by rosbags."""
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    t = store.types
    wrench_t, string_t = "geometry_msgs/msg/WrenchStamped", "std_msgs/msg/String"
    vec = t["geometry_msgs/msg/Vector3"]
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        schemas = {n: w.register_schema(n, "ros2msg", store.generate_msgdef(n, ros_version=2)[0].encode())
                   for n in (wrench_t, string_t)}
        channel = {topic: w.register_channel(topic, "cdr", schemas[name])
                   for topic, name in [("/ft_sensor/wrench", wrench_t), ("/chatbot/text", string_t),
                                       ("/tf", string_t)]}

        def put(topic: str, log: int, msg: object, name: str) -> None:
            w.add_message(channel[topic], log, bytes(store.serialize_cdr(msg, name)), log)

        for i in range(5):
            stamp = t["builtin_interfaces/msg/Time"](sec=42, nanosec=i * 10**7)
            msg = t[wrench_t](header=t["std_msgs/msg/Header"](stamp=stamp, frame_id="ft_link"),
                              wrench=t["geometry_msgs/msg/Wrench"](force=vec(x=0.5 * i, y=1.0, z=-2.0),
                                                                   torque=vec(x=0.0, y=0.25, z=0.0)))
            put("/ft_sensor/wrench", 42 * 10**9 + i * 10**7 + 500, msg, wrench_t)
        nlu = '{"text": "done", "intent": {"name": "help_given", "confidence": 0.93}}'
        put("/chatbot/text", 42_015_000_000, t[string_t](data="ouch that hurts"), string_t)
        put("/chatbot/text", 42_035_000_000, t[string_t](data=nlu), string_t)
        put("/tf", 42_001_000_000, t[string_t](data="unmapped"), string_t)
        w.finish()


def test_ros2_bag_becomes_wrench_and_utterance_messages(tmp_path: Path) -> None:
    pytest.importorskip("rosbags", reason="rosbags decodes CDR without ROS")
    from radrv.record.ros2 import RosSource
    from radrv.ros2.topics import load_topic_map

    bag = tmp_path / "bag.mcap"
    make_ros2_bag(bag)
    (tmp_path / "map.toml").write_text(MAP)
    src = RosSource(bag, *load_topic_map(tmp_path / "map.toml"), "r3")
    items = list(src.items())
    assert [i.log_time_ns for i in items] == sorted(i.log_time_ns for i in items)
    wrenches = [decode(i.payload, Wrench) for i in items if i.key == keys.key("r3", keys.WRENCH)]
    assert [(w.stamp_ns, w.force.x, w.force.y, w.force.z, w.torque.y, w.frame_id) for w in wrenches] == [
        (42 * 10**9 + i * 10**7, 0.5 * i, 1.0, -2.0, 0.25, "ft_link") for i in range(5)]
    said = [decode(i.payload, Utterance) for i in items if i.key == keys.key("r3", keys.UTTERANCE)]
    assert [(u.text, u.stamp_ns, u.intent) for u in said[:1]] == [("ouch that hurts", 42_015_000_000, None)]
    assert said[1].text == "done" and said[1].intent is not None
    assert (said[1].intent.name, said[1].intent.confidence) == ("help_given", 0.93)
    assert all(u.robot == "r3" for u in said + wrenches)
    assert src.skipped == {"/tf": 1}


WRENCH_IN = 'key = "sensor/wrench", type = "geometry_msgs/msg/Wrench"'
SPEED_OUT = 'key = "adapter/command", type = "std_msgs/msg/Float64"'


@pytest.mark.parametrize(("text", "message"), [
    ('[in]\n"a" = {key = "sensor/nope", type = "std_msgs/msg/String"}\n',
     r"map.toml:2:2: a: key .* not a radrv topic"),
    ('[in]\na = {key = "sensor/wrench", type = "std_msgs/msg/String"}\n',
     "no conversion between std_msgs/msg/String and Wrench"),
    ('[in]\na = {key = "sensor/wrench", type = "sensor_msgs/msg/Imagex"}\n', "unknown ROS 2 type"),
    ('[in]\n\n"a" = {key = "sensor/wrench"}\n', "map.toml:3:2"),
    (f'[in]\n"/a" = {{{WRENCH_IN}}}\n', "relative to the namespace"),
    (f'[in]\n"rad/a" = {{{WRENCH_IN}}}\n', "none under /rad"),
    (f'[out]\nx = {{{SPEED_OUT}}}\n', "field = one of"),
    (f'[out]\nx = {{{SPEED_OUT}, field = "nope"}}\n', "field = one of"),
    (f'[in]\nx = {{{WRENCH_IN}, qos = "fast"}}\n', "qos 'fast'"),
    ('[prompt]\ntopic = "p"\n', r"map.toml:1:1: \[prompt\]: expected topic and text"),
    ('[inn]\n', "unknown table 'inn'"),
    ('msg_dirs = ["nowhere"]\n', "nowhere: no .msg files"),
])
def test_bad_topic_maps_are_reported_with_their_place(tmp_path: Path, text: str, message: str) -> None:
    from radrv.ros2.topics import load_topic_map

    (tmp_path / "map.toml").write_text(text)
    with pytest.raises(RadrvError, match=message):
        load_topic_map(tmp_path / "map.toml")


def test_type_mismatch_between_bag_and_map_is_an_error(tmp_path: Path) -> None:
    pytest.importorskip("rosbags", reason="rosbags decodes CDR without ROS")
    from radrv.record.ros2 import RosSource
    from radrv.ros2.topics import load_topic_map

    bag = tmp_path / "bag.mcap"
    make_ros2_bag(bag)
    (tmp_path / "map.toml").write_text('[in]\n"chatbot/text" = {key = "sensor/wrench", type = '
                                       '"geometry_msgs/msg/WrenchStamped"}\n')
    with pytest.raises(RadrvError, match="holds std_msgs/msg/String"):
        RosSource(bag, *load_topic_map(tmp_path / "map.toml"), "r1")


def test_msgspec_is_the_json_of_the_wire() -> None:
    """Replayed payloads are the recorded bytes: the robot rewrite keeps every other byte's meaning."""
    from radrv.record.replay import _with

    raw = (b'{"robot":"r1","stamp_ns":3,"v":1,"force":{"x":0.1,"y":1e-300,"z":-0.0},'
           b'"torque":{"x":0,"y":0,"z":0}}')
    out = msgspec.json.decode(_with(raw, robot="r2"))
    assert out == {**msgspec.json.decode(raw), "robot": "r2"}
    assert _with(b"not json", robot="r2") == b"not json"
    assert _with(b'{"stamp_ns":1}', robot="r2") == b'{"stamp_ns":1}'  # no robot field: unchanged


def test_user_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from radrv.cli import main

    assert main(["replay", str(tmp_path / "nope.mcap"), "--check"]) == 2
    assert main(["info", str(tmp_path / "nope.mcap")]) == 2
    (tmp_path / "cut.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 40)
    assert main(["replay", str(tmp_path / "cut.mcap"), "--fast"]) == 2
    session = Path(__file__).parent / "data" / "sessions" / "escalation_abort.mcap"
    assert main(["replay", str(session), "--remap", "nonsense"]) == 2
    assert main(["replay", str(session), "--check", "--fast", "--keys", "rad/**"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 5 and all(line.startswith("radrv ") for line in err)
    assert "No such file" in err[0] and "radrv recover" in err[2] and "OLD:=NEW" in err[3]
    assert "--fast, --keys only apply when publishing" in err[4]


def test_no_router_is_one_line_without_rust_places(capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("zenoh", reason="eclipse-zenoh is needed to publish")
    from radrv.cli import main
    from radrv.runtime.router import free_tcp_endpoint

    session = Path(__file__).parent / "data" / "sessions" / "escalation_abort.mcap"
    endpoint = free_tcp_endpoint()  # nobody listens there
    assert main(["replay", str(session), "--fast", "--connect", endpoint]) == 2
    [line] = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("radrv replay: error: cannot open a Zenoh session") and endpoint in line
    assert ".cargo" not in line and ".rs:" not in line


def test_a_topic_map_loads_custom_message_packages(tmp_path: Path) -> None:
    """``msg_dirs``: a robot's own .msg package, relative to the map, is registered (its RIHS01 hash
    computed); a route needs a conversion to radrv all the same, and says so."""
    from radrv.ros2.topics import load_topic_map

    package = tmp_path / "robot_msgs" / "msg"
    package.mkdir(parents=True)
    (package / "Status.msg").write_text("string state\nfloat64 load\n")
    wrench = 'wrench = {key = "sensor/wrench", type = "geometry_msgs/msg/WrenchStamped"}\n'
    (tmp_path / "map.toml").write_text(f'msg_dirs = ["robot_msgs"]\n[in]\n{wrench}')
    topic_map, types = load_topic_map(tmp_path / "map.toml")
    assert types.known("robot_msgs/msg/Status")
    assert types.type_hash("robot_msgs/msg/Status").startswith("RIHS01_")
    assert topic_map.msg_dirs == (tmp_path / "robot_msgs",)
    status = 'status = {key = "sensor/controller", type = "robot_msgs/msg/Status"}\n'
    (tmp_path / "map.toml").write_text(f'msg_dirs = ["robot_msgs"]\n[in]\n{status}')
    with pytest.raises(RadrvError, match="no conversion between robot_msgs/msg/Status and ControllerState"):
        load_topic_map(tmp_path / "map.toml")
    (package / "Broken.msg").write_text("int32[ x\n")
    with pytest.raises(RadrvError, match=r"Broken\.msg: not a ROS 2 message definition"):
        load_topic_map(tmp_path / "map.toml")
