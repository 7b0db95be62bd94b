"""``radrv up``: an embedded router and every service as its own OS process, for all the robots.

The process list is built in one place, ``service_commands``: one controller process for every
robot's simulated world, one process of each pipeline service (or ``--replicas`` of them) serving
the session's robots from the start and any other that appears (``--robots r1,r2,*``), a bridge
per robot with ``--ros``. A service that runs once per session rather than per robot (the
recorder, ``--record``) is passed to it as a session service. Children run in their own process
group so the supervisor (``radrv.runtime.supervise``) decides the shutdown order: services get
SIGTERM (SIGKILL after a grace period), then the router closes.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from radrv.cli.foxglove import DEFAULT_PORT
from radrv.runtime.supervise import Supervisor, wait_for_tokens
from radrv.services.pipeline import BRIDGE, PIPELINE, SERVICES, WORLD

PER_ROBOT_SERVICES = SERVICES
# A once-per-session service: (subcommand, extra arguments), e.g. ("record", ("-o", "s.mcap")).
SessionService = tuple[str, tuple[str, ...]]


@dataclass(frozen=True)
class Launch:
    """Everything every child gets: where the router is and how the session is set up."""

    connect: str
    config: str | None = None
    scenario: str | None = None
    speedup: float = 1.0
    epoch_ns: int = field(default_factory=time.time_ns)
    seed: int | None = None
    state_dir: str | None = None  # where the STATEFUL services keep their state across a restart
    credentials_dir: str | None = None  # secured: each service's <user>.credentials is there
    ros: bool = False  # the simulated robot speaks ROS 2, and each robot has a bridge
    replicas: int = 1  # processes of each pipeline service, sharing the robots
    user: str | None = None  # the person the robot dresses: the estimator keeps their beliefs (--user)

    def services(self) -> tuple[str, ...]:
        """Every robot's services, in data-flow order (the bridge between the world and the rest)."""
        return (WORLD, BRIDGE, *PIPELINE) if self.ros else PER_ROBOT_SERVICES


STATEFUL = ("observer", "estimator", "adapter")  # restarted, they continue from their state files
ANY_OTHER = "*"  # in a pipeline service's robots: and every other robot that appears
FOXGLOVE_LAYOUT = "docs/foxglove/radrv-layout.json"  # what to import in Foxglove to see the session
STATUS_S = 5.0  # how often radrv up asks who serves each robot (logged when it changed)


def robot_ids(n: int) -> list[str]:
    return [f"r{i + 1}" for i in range(n)]


def service_command(service: str, robots: Sequence[str] | None, launch: Launch,
                    extra: Sequence[str] = ()) -> list[str]:
    """The command line of one service process for ``robots`` (``None``: a session service, which
    serves no robot in particular); docker-compose runs the same, minus the prefix."""
    cmd = [sys.executable, "-m", "radrv.cli", service, "--connect", launch.connect]
    if robots:
        one = len(robots) == 1
        cmd += ["--robot" if one else "--robots", ",".join(robots), "--speedup", repr(launch.speedup),
                "--epoch-ns", str(launch.epoch_ns)]
        if service == "estimator" and launch.user is not None:  # its state: the person's beliefs
            cmd += ["--user", launch.user]
        elif service in STATEFUL and launch.state_dir is not None:
            cmd += ["--state", str(Path(launch.state_dir) / f"{service}-{robots[0]}.json")] if one else \
                ["--state-dir", launch.state_dir]
    if launch.config:
        cmd += ["--config", launch.config]
    if launch.credentials_dir is not None:
        user = "recorder" if service == "record" else service
        cmd += ["--credentials", str(Path(launch.credentials_dir) / f"{user}.credentials")]
    if service == WORLD:
        if launch.ros:
            cmd += ["--ros"]
        if launch.scenario:
            cmd += ["--scenario", launch.scenario]
        if launch.seed is not None:
            cmd += ["--seed", str(launch.seed)]  # robot i gets seed + i
    return [*cmd, *extra]


def label(service: str, robots: Sequence[str]) -> str:
    """A child's name: its service and the robots it serves: ``controller[r1]``,
    ``controller[r1,r2]``, ``controller[r1..r10]``, every robot ``verifier[all]``, a replica
    ``verifier#2[all]`` (log files are named after it)."""
    if ANY_OTHER in robots:
        return f"{service}[all]"
    return f"{service}[{','.join(robots) if len(robots) <= 2 else f'{robots[0]}..{robots[-1]}'}]"


def service_commands(robots: Sequence[str], launch: Launch,
                     session_services: Sequence[SessionService] = ()) -> list[tuple[str, list[str]]]:
    """(label, command) of every process of a session, in start order: session services (the
    recorder) first, so they see everything the robots' services say; then one process per
    service for all the robots (a bridge speaks for one robot: one each)."""
    out = [(name, service_command(name, None, launch, extra)) for name, extra in session_services]
    for svc in launch.services():
        person = svc == "estimator" and launch.user is not None  # one process, the person's robot only
        groups = [[r] for r in robots] if svc == BRIDGE else [list(robots)] if person or svc not in PIPELINE \
            else [[*robots, ANY_OTHER]]
        for group in groups:
            if svc in PIPELINE and launch.replicas > 1 and not person:  # they share the group's robots
                out += [(label(f"{svc}#{k}", group),
                         service_command(svc, group, launch, ("--replica", str(k))))
                        for k in range(1, launch.replicas + 1)]
            else:
                out.append((label(svc, group), service_command(svc, group, launch)))
    return out


def of_service(labels: Sequence[str], service: str) -> list[str]:
    """The children of a service (its replicas, ``estimator#2[...]``, included)."""
    return [name for name in labels if name.startswith((f"{service}[", f"{service}#"))]


def recorder(output: str, launch: Launch, scenario: str) -> SessionService:
    """The recorder of a session: with ``--ros``, the robots' ROS 2 side too; the simulated world's
    scenario (``launch``'s, else the configuration's) and seed in its metadata."""
    seed = () if launch.seed is None else ("--seed", str(launch.seed))
    world = ("--scenario", launch.scenario or scenario, *seed)
    return ("record", ("-o", output, *world, *(("--ros",) if launch.ros else ())))


def foxglove(port: int) -> SessionService:
    """The live view of a session: a Foxglove WebSocket server on this host's ``port``."""
    return ("foxglove", ("--port", str(port)))


def stop_session(supervisor: Supervisor) -> None:
    """Stop a session in the reverse of its start: the worlds, then the adapters, then the other
    services, then the session services: a service always stops before what it watches, so nobody
    reports (or records) a dependency lost at a clean shutdown."""
    for wave in (WORLD, "adapter"):
        supervisor.stop(only=of_service(list(supervisor.children), wave))
    supervisor.stop(only=[name for name in supervisor.children if "[" in name])
    supervisor.stop()


def owners(session: Any, timeout_s: float = 2.0) -> dict[str, dict[str, list[str]]]:
    """Who serves each robot now, per pipeline service: process (a replica's name, else ``-``) ->
    robots, from the state every lane answers."""
    import json

    from radrv.runtime import keys

    out: dict[str, dict[str, list[str]]] = {}
    asked = {svc: session.get(keys.state("*", svc), timeout=timeout_s) for svc in PIPELINE}  # at once
    for svc, replies in asked.items():
        served: dict[str, list[str]] = {}
        for reply in replies:
            if reply.ok is not None:
                state = json.loads(reply.ok.payload.to_bytes())
                served.setdefault(state.get("replica") or "-", []).append(state["robot"])
        out[svc] = {name: sorted(robots, key=_robot_order) for name, robots in sorted(served.items())}
    return out


def _robot_order(robot: str) -> tuple[int, str]:
    """r2 before r10."""
    digits = robot.lstrip("abcdefghijklmnopqrstuvwxyz_-")
    return (int(digits), robot) if digits.isdigit() else (0, robot)


def wait_alive(session: Any, robots: Sequence[str], timeout_s: float = 30.0,
               supervisor: Supervisor | None = None, services: Sequence[str] = PER_ROBOT_SERVICES) -> bool:
    """Block until every per-robot service holds its liveliness token (or a child died)."""
    from radrv.runtime import keys

    wanted = {keys.alive(r, s) for r in robots for s in services}
    return not wait_for_tokens(session, keys.alive("*", "*"), wanted, timeout_s, supervisor)


def start_session(supervisor: Supervisor, session: Any, robots: Sequence[str], launch: Launch,
                  session_services: Sequence[SessionService] = (), timeout_s: float = 30.0) -> None:
    """Start a session in the order that loses nothing: the session services (the recorder) until
    each holds its ready token, then every robot's pipeline services (and bridges) until each holds
    its liveliness token, then the controllers, so that nobody misses what the world says first."""
    from radrv.runtime import keys

    commands = dict(service_commands(robots, launch, session_services))
    before_world = [s for s in launch.services() if s != WORLD]
    stages = [
        ([name for name, _ in session_services], {keys.ready(name) for name, _ in session_services}),
        ([name for s in before_world for name in of_service(list(commands), s)],
         {keys.alive(r, s) for r in robots for s in before_world}),
        (of_service(list(commands), WORLD), set()),
    ]
    for labels, tokens in stages:
        for name in labels:
            supervisor.start(name, commands[name])
        if tokens:
            wait_for_tokens(session, keys.alive("*", "*"), tokens, timeout_s, supervisor)


def add_arguments(parser: argparse.ArgumentParser, name: str) -> None:
    parser.add_argument("--robots", type=int, default=1,
                        help="number of simulated robots, r1..rN, all served by one process of each "
                        "service (default 1)")
    parser.add_argument("--scenario", default=None,
                        help="simulation scenario (default: [simulation] scenario)")
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                        help="router endpoint (repeatable; default: [zenoh] router_listen)")
    parser.add_argument("--config", metavar="FILE",
                        help="TOML configuration passed to every service, or a shipped preset (paper-guard)")
    parser.add_argument("--speedup", type=float, default=1.0, help="simulated time per wall time (default 1)")
    parser.add_argument("--seed", type=int, default=None,
                        help="simulation seed: r1 gets SEED, r2 SEED + 1, ... (default: every controller "
                        "uses [simulation] seed)")
    parser.add_argument("--log-dir", metavar="DIR", help="write each child's log there instead of stderr")
    parser.add_argument("--state-dir", metavar="DIR",
                        help="where a restarted observer, estimator or adapter finds its state (default: "
                        "a new temporary directory, removed at the end: each session starts afresh; with "
                        "--user the estimator's is the person's file)")
    parser.add_argument("--record", metavar="FILE.mcap", help="also run the recorder, writing every message")
    parser.add_argument("--foxglove", nargs="?", type=int, const=DEFAULT_PORT, metavar="PORT",
                        help="also serve every message live to Foxglove on ws://127.0.0.1:PORT (default "
                        f"{DEFAULT_PORT}; docs/foxglove.md)")
    parser.add_argument("--secure", action="store_true",
                        help="mutual TLS: every service authenticates to the router with an identity made "
                        "for this session, and may only do its own part of the key table (docs/security.md)")
    parser.add_argument("--ros", action="store_true",
                        help="the simulated robot speaks ROS 2 ([ros] flavour), each robot's bridge "
                        "translates (docs/ros2.md)")
    parser.add_argument("--replicas", type=int, default=1, metavar="K",
                        help="K processes of each of observer, estimator, verifier and adapter, sharing the "
                        "robots (each robot served by one; a dead one's robots go on on the others)")
    user_argument(parser)


def user_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--user", metavar="ID",
                        help="the robot dresses this person: the estimator starts from their beliefs "
                        "([estimator] users_dir/ID.json) and keeps them there for the next session "
                        "(one robot)")


def check_user(config: Any, user: str | None, robots: int, replicas: int) -> None:
    """``--user``: a good id, beliefs that restore (if any yet), one robot and one estimator; a
    one-line ``RadrvError`` otherwise, before anything starts."""
    from radrv.errors import RadrvError
    from radrv.services.pipeline import Pipeline

    if user is None:
        return
    Pipeline(config).user_beliefs(user)
    if robots != 1:
        raise RadrvError(f"--user is the beliefs of the one person a robot dresses: not with --robots "
                         f"{robots}")
    if replicas != 1:
        raise RadrvError(f"--user is kept by one estimator: not with --replicas {replicas}")


def open_router(listen: Sequence[str], credentials: Path | None, launch: Launch, config: Any) -> Any:
    """The session's router, open: plain, or secured with credentials made anew in ``credentials``
    for this session (its certificate also names the hosts it listens on), under the rules of the
    session's services (with ``--ros``, the bridge's and the ROS-speaking robot's)."""
    from radrv.runtime.router import Router

    if credentials is None:
        return Router(listen).open()
    from radrv.runtime.identity import DEFAULT_HOSTS, endpoint_host
    from radrv.services.access import issue_credentials, secured_router
    from radrv.services.pipeline import Pipeline

    hosts = dict.fromkeys([*DEFAULT_HOSTS, *(endpoint_host(client_endpoint(e)) for e in listen)])
    issue_credentials(credentials, list(hosts), replace=True)
    ros = Pipeline(config).codec("rules") if launch.ros else None
    return secured_router(credentials, listen, ros).open()


def client_endpoint(listen: str) -> str:
    """Where children connect for a router listening on ``listen`` (0.0.0.0 means loopback too)."""
    return listen.replace("0.0.0.0", "127.0.0.1").replace("[::]", "[::1]")


def run(args: argparse.Namespace) -> int:
    from radrv.errors import RadrvError
    from radrv.runtime import keys
    from radrv.runtime.config import load_config
    from radrv.runtime.service import Log
    from radrv.runtime.supervise import serve_until_signal

    if args.robots < 1 or args.replicas < 1:
        raise RadrvError("--robots and --replicas must be at least 1")
    cfg = load_config(args.config)
    check_user(cfg, args.user, args.robots, args.replicas)
    listen = args.listen or cfg.zenoh.router_listen
    log = Log("up", "-")
    state_dir = args.state_dir or tempfile.mkdtemp(prefix="radrv-up-state-")
    Path(state_dir).mkdir(parents=True, exist_ok=True)
    credentials = Path(state_dir) / "credentials" if args.secure else None
    if credentials is not None:
        from radrv.runtime.identity import tls_endpoint

        listen = [tls_endpoint(e) for e in listen]
    launch = Launch(connect=client_endpoint(listen[0]), config=args.config, scenario=args.scenario,
                    speedup=args.speedup, seed=args.seed, state_dir=state_dir,
                    credentials_dir=None if credentials is None else str(credentials), ros=args.ros,
                    replicas=args.replicas, user=args.user)
    robots = robot_ids(args.robots)
    log_dir = Path(args.log_dir) if args.log_dir else None
    if log_dir:
        log_dir.mkdir(parents=True, exist_ok=True)
    try:
        router = open_router(listen, credentials, launch, cfg)
    except ConnectionError as err:
        raise RadrvError(str(err)) from err
    supervisor = Supervisor(log, log_dir)
    extra = [*([recorder(args.record, launch, cfg.simulation.scenario)] if args.record else []),
             *([foxglove(args.foxglove)] if args.foxglove is not None else [])]

    def start() -> None:
        start_session(supervisor, router.session, robots, launch, extra)
        if wait_alive(router.session, robots, supervisor=supervisor, services=launch.services()):
            log("info", "ready", robots=robots, router=listen, watch=keys.all_keys())
            if args.foxglove is not None:
                log("info", "foxglove", url=f"ws://127.0.0.1:{args.foxglove}", layout=FOXGLOVE_LAYOUT,
                    note="in Foxglove: Open connection, Foxglove WebSocket, this URL (docs/foxglove.md)")

    shown: dict[str, Any] = {"at": time.monotonic(), "owners": None}

    def healthy() -> bool:
        supervisor.restart_dead()  # with backoff; one that keeps dying is given up on, loudly
        if set(supervisor.children) <= supervisor.given_up:
            log("error", "all_children_exited")
            return False
        if time.monotonic() - shown["at"] >= STATUS_S:  # the status line: who serves which robot
            shown["at"] = time.monotonic()
            now = owners(router.session)
            if now != shown["owners"]:
                shown["owners"] = now
                log("info", "owners", **now)
        return True

    def stop() -> None:
        stop_session(supervisor)
        router.close()
        if not args.state_dir:  # ours, for restarts within this session only
            shutil.rmtree(state_dir, ignore_errors=True)

    return serve_until_signal(start, stop, log, healthy)
