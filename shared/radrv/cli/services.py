"""``radrv observer|estimator|verifier|adapter|controller|router``: one long-running process each.

The processor comes from ``radrv.services.pipeline`` (built as for every other driver, with ``live`` set), the
process around it is the generic ``ServiceRunner``. This module only turns flags into options.
"""

from __future__ import annotations

import argparse
from pathlib import Path

SERVICES = ("observer", "estimator", "verifier", "adapter", "controller")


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
        return
    parser.add_argument("--credentials", metavar="FILE",
                        help="this service's credentials file, to authenticate to a secured router over "
                        "TLS (radrv credentials makes them; radrv up --secure passes one)")
    parser.add_argument("--robot", default="r1", metavar="ID", help="robot id, a key chunk (default r1)")
    parser.add_argument("--speedup", type=float, default=1.0,
                        help="run simulated time this many times faster than wall time (default 1)")
    parser.add_argument("--epoch-ns", type=int, default=None, metavar="NS",
                        help="common origin of sped-up clocks (radrv up passes one to every service)")
    # every service's namespace has every option; each service adds the flags that set its own
    parser.set_defaults(policy=None, scenario=None, seed=None, rate=None, state=None, artifact=None)
    from radrv.cli.up import STATEFUL

    if name in STATEFUL:
        parser.add_argument("--state", metavar="FILE.json",
                            help="keep the service's state in this file across restarts (restored when it "
                            "exists; radrv up passes one)")
    if name == "adapter":
        parser.add_argument("--policy", choices=("adaptive", "fixed", "none"),
                            help="adaptation policy (default: [adapter] policy)")
    elif name == "controller":
        parser.add_argument("--scenario",
                            help="shipped scenario or TOML file (default: [simulation] scenario)")
        parser.add_argument("--seed", type=int, help="world seed (default: [simulation] seed)")
        parser.add_argument("--rate", type=float, metavar="HZ",
                            help="force samples per simulated second (default: [simulation] force_rate_hz)")
    elif name == "verifier":
        parser.add_argument("--artifact", metavar="FILE",
                            help="compiled artifact to load (overrides [verifier] artifact)")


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
        return _run_router(listen or cfg.zenoh.router_listen, connect, args.secure)
    from radrv.runtime import keys
    from radrv.runtime.identity import read_identity
    from radrv.runtime.service import Log, ScaledClock, ServiceRunner
    from radrv.services.pipeline import Options, Pipeline

    try:
        keys.check_robot_id(args.robot)
        clock = ScaledClock(args.speedup, args.epoch_ns)
    except ValueError as err:
        raise RadrvError(str(err)) from err
    if args.rate is not None and args.rate <= 0:
        raise RadrvError("--rate must be positive")
    log = Log(args.command, args.robot)
    options = Options(live=True, policy=args.policy, artifact=args.artifact, scenario=args.scenario,
                      seed=args.seed, rate_hz=args.rate)
    processor = Pipeline(cfg, options, log).processor(args.command, args.robot)
    runner = ServiceRunner(processor, args.robot, connect=connect, listen=listen, clock=clock, log=log,
                           state_file=Path(args.state) if args.state else None,
                           skew_s=(cfg.zenoh.max_ahead_s, cfg.zenoh.max_behind_s),
                           identity=read_identity(args.credentials))
    try:
        return runner.run_until_signal()
    except ConnectionError as err:
        raise RadrvError(str(err)) from err


def _run_router(listen: list[str], connect: list[str], secure: str | None) -> int:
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
        router = secured_router(Path(secure), listen)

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
