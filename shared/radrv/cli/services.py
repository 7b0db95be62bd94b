"""``radrv observer|estimator|verifier|adapter|controller|bridge|router``: one long-running process each.

The processor comes from ``radrv.services.pipeline`` (built as for every other driver, with ``live`` set), the
process around it is the generic ``ServiceRunner``. This module only turns flags into options.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from radrv.ros2.codec import RosCodec
    from radrv.runtime.config import Config
    from radrv.runtime.processor import Processor

FLAVOURS = ("rmw_zenoh", "ros2dds")


def add_arguments(parser: argparse.ArgumentParser, name: str) -> None:
    parser.add_argument("--config", metavar="FILE",
                        help="TOML configuration overriding the defaults, or a shipped preset (paper-guard)")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        help="Zenoh endpoint to connect to, e.g. tcp/router:7447 (repeatable; default: "
                        "[zenoh] connect, else tcp/127.0.0.1:7447)")
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                        help="Zenoh endpoint to listen on (repeatable): the service becomes a peer "
                        "others connect to (still connected to any --connect endpoints)")
    if name == "router":
        parser.add_argument("--secure", metavar="DIR",
                            help="admit only the users of this credentials directory (radrv credentials), "
                            "over TLS, each under its own access rules")
        parser.add_argument("--ros", nargs="?", const="", choices=("", *FLAVOURS), metavar="FLAVOUR",
                            help="with --secure: the robot speaks ROS 2 through a bridge (the rules of the "
                            "topic map's keys; [ros] flavour unless given)")
        ros_arguments(parser)
        return
    parser.add_argument("--credentials", metavar="FILE",
                        help="this service's credentials file, to authenticate to a secured router over "
                        "TLS (radrv credentials makes them; radrv up --secure passes one)")
    from radrv.runtime.service import RETIRE_AFTER_S
    from radrv.services.pipeline import PIPELINE

    robots = parser.add_mutually_exclusive_group()
    robots.add_argument("--robot", metavar="ID", help="robot id, a key chunk (default r1)")
    if name != "bridge":  # a bridge speaks for one robot: the robot's own keys do not name it
        robots.add_argument("--robots", metavar="ID,ID,...",
                            help="serve these robots in one process, each with a processor of its own; '*': "
                            "every robot whose controller (or bridge) appears, retired once it is gone "
                            "('r1,r2,*': those two from the start, and any other that appears)"
                            if name in PIPELINE else
                            "serve these robots in one process, each with a processor of its own")
    if name in PIPELINE:
        parser.add_argument("--retire-after", type=float, default=RETIRE_AFTER_S, metavar="S",
                            help="with --robots '*': a robot whose controller (or bridge) is gone and that "
                            f"sent nothing for S seconds is retired, its state saved "
                            f"(default {RETIRE_AFTER_S:g})")
        parser.add_argument("--replica", metavar="NAME",
                            help="one of several replicas sharing --robots: each robot is served by one live "
                            "replica, taken over from the state its previous one handed on")
    parser.add_argument("--speedup", type=float, default=1.0,
                        help="run simulated time this many times faster than wall time (default 1)")
    parser.add_argument("--epoch-ns", type=int, default=None, metavar="NS",
                        help="common origin of sped-up clocks (radrv up passes one to every service)")
    # every service's namespace has every option; each service adds the flags that set its own
    parser.set_defaults(policy=None, scenario=None, seed=None, rate=None, state=None, state_dir=None,
                        artifact=None, ros=None, robots=None, domain=None, ros_distro=None, namespace=None,
                        topic_map=None, node=None, rasa=None, replica=None, retire_after=RETIRE_AFTER_S,
                        user=None)
    from radrv.cli.up import STATEFUL

    if name in STATEFUL:
        state = parser.add_mutually_exclusive_group()
        state.add_argument("--state", metavar="FILE.json",
                           help="keep the service's state in this file across restarts (restored when it "
                           "exists; one robot)")
        state.add_argument("--state-dir", metavar="DIR",
                           help="keep each robot's state in DIR/<service>-<robot>.json across restarts "
                           "(radrv up passes one)")
    if name == "estimator":
        parser.add_argument("--user", metavar="ID",
                            help="the robot dresses this person: their beliefs are kept in [estimator] "
                            "users_dir/ID.json from session to session (restored at start when it "
                            "exists, written as --state is; one robot)")
    if name == "adapter":
        parser.add_argument("--policy", choices=("adaptive", "fixed", "none"),
                            help="adaptation policy (default: [adapter] policy)")
    elif name == "controller":
        parser.add_argument("--scenario",
                            help="shipped scenario or TOML file (default: [simulation] scenario)")
        parser.add_argument("--seed", type=int, help="world seed (default: [simulation] seed)")
        parser.add_argument("--rate", type=float, metavar="HZ",
                            help="force samples per simulated second (default: [simulation] force_rate_hz)")
        parser.add_argument("--ros", nargs="?", const="", choices=("", *FLAVOURS), metavar="FLAVOUR",
                            help="speak ROS 2 as a robot would (through radrv bridge): rmw_zenoh or ros2dds "
                            "(default: [ros] flavour)")
        ros_arguments(parser)
    elif name == "verifier":
        parser.add_argument("--artifact", metavar="FILE",
                            help="compiled artifact to load (overrides [verifier] artifact)")
    elif name == "bridge":
        parser.add_argument("--ros", choices=FLAVOURS,
                            help="the robot's ROS 2 on Zenoh: rmw_zenoh (ROS 2 Jazzy and later) or ros2dds "
                            "(zenoh-bridge-ros2dds) (default: [ros] flavour)")
        ros_arguments(parser)
        parser.add_argument("--node", help="the bridge's ROS node name (default: [ros] node)")
        parser.add_argument("--rasa", metavar="URL",
                            help="a Rasa server to parse plain-text utterances (its /model/parse; default: "
                            "[ros] rasa_url); unanswered, the keyword rules read them")


def ros_arguments(parser: argparse.ArgumentParser, topic_map: bool = True) -> None:
    """How to speak ROS 2 (over [ros]); ``topic_map``: with ``--map`` (a command may have its own)."""
    parser.add_argument("--domain", type=int, metavar="N",
                        help="ROS domain id (default: ROS_DOMAIN_ID, else [ros] domain)")
    parser.add_argument("--ros-distro", choices=("humble", "jazzy", "kilted", "rolling"),
                        help="the robot's ROS 2 distribution (default: [ros] distro)")
    parser.add_argument("--namespace", metavar="NS",
                        help="the robot's ROS namespace (default: [ros] namespace)")
    if topic_map:
        parser.add_argument("--map", dest="topic_map", metavar="FILE.toml",
                            help="topic map: ROS topics <-> radrv keys (default: [ros] topic_map, else the "
                            "shipped one; docs/ros2.md)")


def ros_section(cfg: Config, args: argparse.Namespace) -> Config:
    """[ros] with the command line's ROS options on top (ROS_DOMAIN_ID too, as ROS reads it)."""
    import os

    import msgspec

    from radrv.errors import RadrvError

    given = {"flavour": args.ros or None, "distro": args.ros_distro, "namespace": args.namespace,
             "topic_map": args.topic_map, "domain": args.domain,
             # the bridge's own options
             "node": getattr(args, "node", None), "rasa_url": getattr(args, "rasa", None)}
    if given["domain"] is None and os.environ.get("ROS_DOMAIN_ID", "").strip():
        try:
            given["domain"] = int(os.environ["ROS_DOMAIN_ID"])
        except ValueError:
            raise RadrvError(f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']!r} is not a domain id") from None
    try:
        ros = msgspec.structs.replace(cfg.ros, **{k: v for k, v in given.items() if v is not None})
        return msgspec.structs.replace(cfg, ros=msgspec.convert(msgspec.to_builtins(ros), type(ros)))
    except (msgspec.ValidationError, ValueError) as err:
        raise RadrvError(f"ROS options: {err}") from None


def run(args: argparse.Namespace) -> int:
    from radrv.errors import RadrvError
    from radrv.runtime.config import load_config

    cfg = load_config(args.config)
    connect = args.connect or cfg.zenoh.connect
    listen = args.listen or cfg.zenoh.listen
    if args.command == "router":
        if args.secure and not listen:
            from radrv.runtime.identity import tls_endpoint

            listen = [tls_endpoint(e) for e in cfg.zenoh.router_listen]
        ros = None
        if args.ros is not None:
            if not args.secure:
                raise RadrvError("--ros is for a --secure router's rules (a plain one has none)")
            from radrv.services.pipeline import Pipeline

            ros = Pipeline(ros_section(cfg, args)).codec("rules")
        return _run_router(listen or cfg.zenoh.router_listen, connect, args.secure, ros)
    from radrv.runtime import keys
    from radrv.runtime.identity import read_identity
    from radrv.runtime.service import Discovery, Log, ScaledClock, ServiceRunner
    from radrv.services.pipeline import PIPELINE, Options, Pipeline

    listed = args.robots.split(",") if args.robots else [args.robot or "r1"]
    discover = "*" in listed
    if discover and args.command not in PIPELINE:
        raise RadrvError(f"the {args.command} speaks for its robots: --robots '*' is for the "
                         f"{', '.join(PIPELINE)}")
    robots = [r for r in listed if r != "*"]
    try:
        for robot in robots:
            keys.check_robot_id(robot)
        clock = ScaledClock(args.speedup, args.epoch_ns)
    except ValueError as err:
        raise RadrvError(str(err)) from err
    if len(set(robots)) != len(robots):
        raise RadrvError(f"--robots names a robot twice: {args.robots}")
    if args.rate is not None and args.rate <= 0:
        raise RadrvError("--rate must be positive")
    if not args.retire_after > 0:
        raise RadrvError("--retire-after must be positive")
    if args.state and (len(robots) != 1 or discover):
        raise RadrvError("--state keeps one robot's state: with --robots, give --state-dir")
    user_state = _user_state(cfg, args, robots, discover) if args.user is not None else None
    log = Log(args.command, robots[0] if len(robots) == 1 and not discover else "*")
    cfg = ros_section(cfg, args)
    speaks_ros = args.command == "controller" and args.ros is not None
    options = Options(live=True, policy=args.policy, artifact=args.artifact, scenario=args.scenario,
                      seed=args.seed, rate_hz=args.rate, ros=speaks_ros, speedup=args.speedup)
    pipeline = Pipeline(cfg, options, log)
    state_dir = Path(args.state_dir) if args.state_dir else None
    if discover:
        served: Discovery | dict[str, Processor] = Discovery(
            lambda robot: pipeline.processor(args.command, robot), keys.ANNOUNCERS, state_dir,
            args.retire_after, tuple(robots))
    elif user_state is not None:  # the person's estimator: their beliefs are its state
        served = {robots[0]: pipeline.estimator(robots[0], carry_over=True)}
    else:
        served = {robot: pipeline.processor(args.command, robot, index=i) for i, robot in enumerate(robots)}
    state_files = {robot: state_dir / f"{args.command}-{robot}.json" for robot in robots} \
        if state_dir else {robots[0]: Path(args.state)} if args.state else \
        {robots[0]: user_state} if user_state else {}
    runner = ServiceRunner(served, connect=connect, listen=listen, clock=clock, log=log,
                           state_files=state_files, skew_s=(cfg.zenoh.max_ahead_s, cfg.zenoh.max_behind_s),
                           identity=read_identity(args.credentials), replica=args.replica)
    try:
        return runner.run_until_signal()
    except ConnectionError as err:
        raise RadrvError(str(err)) from err


def _user_state(cfg: Config, args: argparse.Namespace, robots: list[str], discover: bool) -> Path:
    """``--user``'s state file, its directory made; the options it cannot go with refused."""
    from radrv.errors import RadrvError
    from radrv.runtime.users import user_file

    path = user_file(cfg.estimator, args.user)
    if args.state or args.state_dir:
        raise RadrvError(f"--user keeps the estimator's state in {path}: not with --state or --state-dir")
    if len(robots) != 1 or discover:
        raise RadrvError("--user is the beliefs of the one person a robot dresses: one robot, not --robots "
                         f"{args.robots}")
    if args.replica is not None:
        raise RadrvError("--user is the beliefs of one estimator: not with --replica")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise RadrvError(f"--user: cannot make {path.parent}: {err.strerror or err}") from None
    return path


def _run_router(listen: list[str], connect: list[str], secure: str | None, ros: RosCodec | None) -> int:
    from radrv.errors import RadrvError
    from radrv.runtime.router import Router
    from radrv.runtime.service import Log
    from radrv.runtime.supervise import serve_until_signal

    log = Log("router", "-")
    if secure is None:
        router = Router(listen, connect)
    else:
        from radrv.services.access import secured_router

        if connect:
            raise RadrvError("a secured router connects to no other (its rules would not cover theirs)")
        router = secured_router(Path(secure), listen, ros)

    def start() -> None:
        router.open()
        log("info", "started", listen=listen, connect=connect)

    def stop() -> None:
        if router.session is not None:
            router.close()
            log("info", "stopped")

    try:
        return serve_until_signal(start, stop, log)
    except ConnectionError as err:
        raise RadrvError(str(err)) from err
