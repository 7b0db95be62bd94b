"""The bridge's logic and the simulated robot's ROS face, in-process: every robot-side message
through ROS 2 encoding comes out as the radrv message the plain world makes; commands reach the
robot's controller; bad samples are refused with their reason; the prompt is said once per HRI."""

from __future__ import annotations

import msgspec
import pytest
from radrv.runtime import keys
from radrv.runtime.config import load_config
from radrv.runtime.messages import Command, encode
from radrv.services.pipeline import Options, Pipeline

pytest.importorskip("rosbags", reason="rosbags encodes CDR")

PERIOD = 10**7  # 100 Hz force samples
T0 = 1_800_000_000 * 10**9  # a wall-clock time: the bridge checks stamps against its clock


def build(flavour: str = "rmw_zenoh", namespace: str = "/"):
    cfg = load_config(None)
    cfg = msgspec.structs.replace(cfg, ros=msgspec.structs.replace(cfg.ros, flavour=flavour,
                                                                   namespace=namespace))
    plain = Pipeline(cfg, Options(scenario="snag_prone", seed=4))
    ros = Pipeline(cfg, Options(scenario="snag_prone", seed=4, ros=True))
    return (plain.processor("controller", "r1"), ros.processor("controller", "r1"),
            ros.processor("bridge", "r1"))


@pytest.mark.parametrize(("flavour", "namespace"), [("rmw_zenoh", "/"), ("rmw_zenoh", "/robot1"),
                                                    ("ros2dds", "/bot1")])
def test_through_ros_the_robot_says_what_the_plain_world_says(flavour: str, namespace: str) -> None:
    world, robot, bridge = build(flavour, namespace)
    robot.tokens("1a2b"), bridge.tokens("3c4d")
    plain, through = [], []
    for k in range(800):  # 8 s: dressing, snags, progress, controller states
        now = T0 + k * PERIOD
        plain += [encode(m) for _t, m in world.tick(now)]
        robot.tick(now)
        for sample in robot.raw_outputs():
            assert sample.key.startswith(("0/", "bot1/")), sample.key
            got = bridge.handle_raw(sample.key, sample.payload, sample.attachment, now)
            through += [encode(m) for _t, m in got]
    assert len(plain) > 500 and through == plain
    assert bridge.snapshot()["stamps"].get("receipt", 0) == 0  # every stamp is the robot's


def test_commands_reach_the_robot_and_the_prompt_is_said_once_per_hri() -> None:
    _world, robot, bridge = build()
    robot.tick(T0)
    robot.raw_outputs()
    go = Command(robot="r1", stamp_ns=T0, seq=5, action="continue", speed_scale=1.0, force_limit_n=30.0,
                 valid_for_s=1.0, reason="test", property="H1", value=0.1, bound=0.3)
    assert bridge.handle(keys.COMMAND, go) == []
    sent = bridge.raw_outputs()
    assert {s.key.split("/")[2] for s in sent} == {"command", "speed_scale", "mode"}
    [cmd] = [s for s in sent if "/command/" in s.key]
    robot.handle_raw(cmd.key, cmd.payload, cmd.attachment, T0 + 1)
    assert robot.controller.command == go
    hri = msgspec.structs.replace(go, seq=6, action="hri")
    for seq in (6, 7, 8):  # re-issued: one prompt
        bridge.handle(keys.COMMAND, msgspec.structs.replace(hri, seq=seq))
    prompts = [s for s in bridge.raw_outputs() if "/prompt/" in s.key]
    assert len(prompts) == 1 and bridge.prompts == 1
    bridge.handle(keys.COMMAND, go)
    bridge.handle(keys.COMMAND, hri)
    assert len([s for s in bridge.raw_outputs() if "/prompt/" in s.key]) == 1


def test_bad_samples_are_refused_with_their_reason() -> None:
    _world, robot, bridge = build()
    robot.tick(T0)
    [wrench, *_] = [s for s in robot.raw_outputs() if "/wrench/" in s.key]
    assert bridge.handle_raw(wrench.key, wrench.payload, wrench.attachment, T0)
    cases = {
        "not a CDR": (wrench.key, wrench.payload[:12], wrench.attachment),
        "attachment of 20 bytes": (wrench.key, wrench.payload, wrench.attachment[:20]),
        "no attachment": (wrench.key, wrench.payload, None),
        "no route": ("0/elsewhere/geometry_msgs::msg::dds_::WrenchStamped_/x", wrench.payload,
                     wrench.attachment),
        "from this host's clock": (wrench.key, wrench.payload, wrench.attachment),
    }
    for reason, (key, payload, attachment) in cases.items():
        now = T0 + 30 * 10**9 if reason == "from this host's clock" else T0
        with pytest.raises(ValueError, match=reason):
            bridge.handle_raw(key, payload, attachment, now)
    assert bridge.snapshot()["skewed"] == {wrench.key: 1}
    # another definition of the type: read, said once
    other = wrench.key.rsplit("/", 1)[0] + "/RIHS01_" + "0" * 64
    bridge.handle_raw(other, wrench.payload, wrench.attachment, T0)
    bridge.handle_raw(other, wrench.payload, wrench.attachment, T0)
    [notice] = bridge.notices()
    assert "type hash RIHS01_000" in notice and bridge.notices() == []
