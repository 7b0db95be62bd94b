"""``radrv replay FILE.mcap``: publish a recording (or a ROS 2 bag) to Zenoh, or ``--check`` it."""

from __future__ import annotations

import argparse
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from radrv.record.replay import Item, Retime, Source


def add_arguments(parser: argparse.ArgumentParser, name: str) -> None:
    parser.add_argument("file", metavar="FILE.mcap",
                        help="a radrv recording, or a ROS 2 bag with --topic-map")
    pace = parser.add_mutually_exclusive_group()
    pace.add_argument("--rate", type=float, default=1.0, metavar="R",
                      help="play R times faster than recorded (default 1)")
    pace.add_argument("--fast", action="store_true", help="publish as fast as possible, no waiting")
    parser.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    parser.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                        help="skip the first S seconds of the recording")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="play only S seconds (from the start offset)")
    parser.add_argument("--keys", nargs="+", default=[], metavar="KEYEXPR",
                        help="play only keys these key expressions include, e.g. 'rad/*/sensor/**'")
    parser.add_argument("--exclude", nargs="+", default=[], metavar="KEYEXPR", help="do not play these keys")
    parser.add_argument("--inputs", action="store_true",
                        help="play only the pipeline's inputs (sensor, chat, controller state), to drive "
                        "running observer/estimator/verifier/adapter services")
    parser.add_argument("--keep-stamps", action="store_true",
                        help="publish the recorded stamps (default: stamped as they are published, which "
                        "running services need: they refuse messages stamped far from their own clocks)")
    parser.add_argument("--remap", action="append", default=[], metavar="OLD:=NEW",
                        help="rename keys starting with OLD (whole chunks), e.g. rad/r1:=rad/lab/r1")
    parser.add_argument("--robot", metavar="ID",
                        help="play as robot ID: rewrites the key's robot chunk and the messages' robot field "
                        "(for ROS 2 bags: the robot to publish for, default r1)")
    parser.add_argument("--topic-map", metavar="FILE.toml",
                        help="the ROS 2 topic map for a ROS 2 bag (ros2msg/cdr): its [in] routes "
                        "(default: the bridge's shipped map)")
    parser.add_argument("--to-ros", action="store_true",
                        help="play a ROS 2 bag's CDR on the robot's own keys ([ros] flavour, as a ROS 2 "
                        "robot publishes it) for a radrv bridge to take, instead of as radrv messages")
    from radrv.cli.services import ros_arguments

    ros_arguments(parser, topic_map=False)
    parser.add_argument("--ros", choices=("rmw_zenoh", "ros2dds"), help="with --to-ros: the flavour")
    parser.add_argument("--delay", type=float, default=0.5, metavar="S",
                        help="wait S seconds after connecting, so the router learns the subscribers first")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        help="router endpoint (repeatable; default [zenoh] connect, else tcp/127.0.0.1:7447)")
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                        help="listen instead, as a peer (repeatable)")
    parser.add_argument("--check", action="store_true",
                        help="no Zenoh: feed the recorded inputs through the services' logic in-process and "
                        "compare what it produces with the recording; exit 1 on the first difference")
    parser.add_argument("--config", metavar="FILE",
                        help="with --check: override the recording's configuration with this TOML file")


def run(args: argparse.Namespace) -> int:
    from radrv.errors import RadrvError

    if args.rate <= 0:
        raise RadrvError("--rate must be positive")
    if args.check:
        from radrv.record.check import check_recording
        from radrv.services.pipeline import Pipeline

        publishing = [flag for flag, used in (
            ("--rate", args.rate != 1.0), ("--fast", args.fast), ("--loop", args.loop),
            ("--start-offset", args.start_offset != 0.0), ("--duration", args.duration is not None),
            ("--keys", bool(args.keys)), ("--exclude", bool(args.exclude)), ("--inputs", args.inputs),
            ("--remap", bool(args.remap)), ("--robot", args.robot is not None),
            ("--keep-stamps", args.keep_stamps), ("--topic-map", args.topic_map is not None),
            ("--to-ros", args.to_ros),
            ("--connect", bool(args.connect)),
            ("--listen", bool(args.listen))) if used]
        if publishing:
            raise RadrvError(f"--check runs the whole recording in-process: {', '.join(publishing)} "
                             "only apply when publishing")
        return check_recording(args.file, Pipeline.for_recording, args.config)
    if args.config:
        raise RadrvError("--config is only used with --check")
    return _publish(args, _source(args))


@dataclass
class Played:
    """What replay publishes: items in log-time order, where its time window starts, the ROS topics
    skipped (a ROS 2 bag), how a payload's stamp moves, and what sending adds (an attachment)."""

    items: Source
    origin: int
    skipped: Counter[str] | None = None
    retime: Retime | None = None
    sent: Callable[[Item, int], Item] | None = None


def _source(args: argparse.Namespace) -> Played:
    from radrv.errors import RadrvError
    from radrv.record import replay
    from radrv.record.reader import Recording
    from radrv.record.ros2 import RosSource, is_ros2_bag
    from radrv.ros2.topics import load_topic_map

    with Recording(args.file) as rec:
        ros = is_ros2_bag(rec)
    if not ros:
        if args.topic_map or args.to_ros:
            raise RadrvError(f"{args.file} is a radrv recording: --topic-map and --to-ros are for ROS 2 bags")
        items, origin = replay.recording_source(args.file)
        return Played(items, origin)
    codec = None
    if args.to_ros:
        from radrv.cli.services import ros_section
        from radrv.runtime.config import load_config
        from radrv.services.pipeline import Pipeline

        codec = Pipeline(ros_section(load_config(None), args)).codec("radrv_replay")
        topic_map, types = codec.map, codec.types
    else:
        topic_map, types = load_topic_map(args.topic_map)
    try:
        src = RosSource(args.file, topic_map, types, args.robot or "r1", codec=codec)
    except ValueError as err:
        raise RadrvError(str(err)) from err
    if codec is None:
        return Played(src.items, src.origin_ns, src.skipped)
    return Played(src.items, src.origin_ns, src.skipped, src.retime, src.sent)


def _publish(args: argparse.Namespace, played: Played) -> int:
    import time

    from radrv.errors import RadrvError
    from radrv.record import replay
    from radrv.record.check import INPUT_TOPICS
    from radrv.runtime import keys
    from radrv.runtime.config import load_config
    from radrv.runtime.service import Log

    robot = args.robot
    if robot is not None:
        try:
            keys.check_robot_id(robot)
        except ValueError as err:
            raise RadrvError(str(err)) from err
    only = list(args.keys) + ([keys.key("*", t) for t in INPUT_TOPICS] if args.inputs else [])
    skipped = played.skipped
    sel = replay.Selection(
        start_offset_s=args.start_offset, duration_s=args.duration, keys=only, exclude=args.exclude,
        remap=[replay.parse_remap(r) for r in args.remap], robot=None if skipped is not None else robot,
    )
    sent = played.sent
    rate = None if args.fast else args.rate
    cfg = load_config(None)
    log = Log("replay", robot or "*")
    with replay.ZenohPublisher(args.connect or cfg.zenoh.connect, args.listen or cfg.zenoh.listen) as pub:
        time.sleep(max(0.0, args.delay))
        total, t0 = 0, time.monotonic()
        publish = pub.put if sent is None else (lambda item: pub.put(sent(item, time.time_ns())))
        while True:
            count = replay.play(replay.select(played.items(), sel, played.origin), publish, rate,
                                restamp=None if args.keep_stamps else time.time_ns,
                                retime=played.retime or replay.json_retime)
            total += count
            if not args.loop or count == 0:
                break
        log("info", "replayed", file=args.file, messages=total, seconds=round(time.monotonic() - t0, 3),
            skipped=dict(skipped or {}))
    return 0
