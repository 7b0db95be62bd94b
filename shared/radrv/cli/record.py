"""``radrv record``: join a running session's router and write every message to MCAP until Ctrl-C."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from radrv.ros2.codec import BagChannel


def add_arguments(parser: argparse.ArgumentParser, name: str) -> None:
    parser.add_argument("-o", "--output", metavar="FILE.mcap",
                        help="output file (default: radrv-<UTC date-time>.mcap in the current directory)")
    parser.add_argument("--keys", nargs="+", metavar="KEYEXPR",
                        help="Zenoh key expressions to record (default rad/**, or rad/ID/** per robot of "
                        "--robot or --robots)")
    robots = parser.add_mutually_exclusive_group()
    robots.add_argument("--robot", metavar="ID", help="record only this robot (and name it in the metadata)")
    robots.add_argument("--robots", metavar="ID,ID,...",
                        help="record only these robots ('*', the default: every robot and the fleet's keys)")
    parser.add_argument("--config", metavar="FILE",
                        help="the TOML configuration the session runs with (stored in the metadata)")
    parser.add_argument("--scenario", metavar="NAME|FILE",
                        help="the simulated world's scenario, stored in the metadata (radrv report then "
                        "shows its hidden truth); radrv up and demo pass theirs")
    parser.add_argument("--seed", type=int, help="the simulated world's seed, stored with the scenario")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        help="router endpoint (repeatable; default [zenoh] connect, else tcp/127.0.0.1:7447)")
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                        help="listen instead, as a peer (repeatable)")
    parser.add_argument("--ros", nargs="?", const="", choices=("", "rmw_zenoh", "ros2dds"), metavar="FLAVOUR",
                        help="also record the robot's side: its ROS 2 topics of the topic map, as ROS 2 "
                        "channels (ros2msg/cdr) a ROS tool reads ([ros] flavour unless given)")
    from radrv.cli.services import ros_arguments

    ros_arguments(parser)
    parser.add_argument("--credentials", metavar="FILE",
                        help="the recorder's credentials file, to authenticate to a secured router (radrv "
                        "credentials makes them)")


def run(args: argparse.Namespace) -> int:
    import time

    from radrv.errors import RadrvError
    from radrv.record.metadata import session_metadata
    from radrv.runtime import keys
    from radrv.runtime.config import load_config
    from radrv.runtime.identity import read_identity
    from radrv.runtime.service import Log
    from radrv.services.recorder.service import RecorderService

    cfg = load_config(args.config)
    robots = [args.robot] if args.robot else [] if args.robots in (None, "*") else args.robots.split(",")
    try:
        for robot in robots:
            keys.check_robot_id(robot)
    except ValueError as err:
        raise RadrvError(str(err)) from err
    key_exprs = args.keys or [keys.all_keys(r) for r in robots] or [keys.everything()]
    output = args.output or time.strftime("radrv-%Y%m%d-%H%M%S.mcap", time.gmtime())
    meta = session_metadata(cfg, args.config, ",".join(robots) or None, key_exprs)
    if args.scenario:
        meta["simulation"] = {"scenario": args.scenario,
                              **({"seed": str(args.seed)} if args.seed is not None else {})}
    foreign_keys: tuple[str, ...] = ()
    foreign = None
    if args.ros is not None:
        from radrv.cli.services import ros_section
        from radrv.services.pipeline import Pipeline

        codec = Pipeline(ros_section(cfg, args)).codec("radrv_recorder")
        foreign_keys, channels = codec.recorded()

        def foreign(key: str) -> BagChannel | None:
            return codec.bag_channel(channels, key)
    service = RecorderService(output, key_exprs, metadata=meta, config=cfg, foreign_keys=foreign_keys,
                              foreign=foreign,
                              connect=args.connect or cfg.zenoh.connect,
                              listen=args.listen or cfg.zenoh.listen,
                              log=Log("recorder", ",".join(robots) or "*"),
                              identity=read_identity(args.credentials))
    try:
        return service.run_until_signal()
    except ConnectionError as err:
        raise RadrvError(str(err)) from err
    except OSError as err:
        raise RadrvError(f"cannot write {output}: {err.strerror}") from err
