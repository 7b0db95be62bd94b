"""``radrv credentials DIR``: the certificates, passwords and router configuration of a secured
deployment (docs/security.md), one identity per service; ``--rotate USER`` renews some."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser, name: str) -> None:
    from radrv.runtime.identity import DEFAULT_DAYS, DEFAULT_HOSTS
    from radrv.services.access import ROUTER_LISTEN, USERS

    parser.add_argument("directory", metavar="DIR", help="where to write them (made private to you)")
    parser.add_argument("--host", action="append", default=[], metavar="NAME",
                        help="a name or address clients reach the router by, for its certificate "
                        f"(repeatable; default {', '.join(DEFAULT_HOSTS)})")
    parser.add_argument("--days", type=int, default=DEFAULT_DAYS,
                        help="how long the certificates are valid (default %(default)s)")
    parser.add_argument("--rotate", action="append", default=[], metavar="USER", choices=USERS,
                        help="renew this user's password and certificate only (repeatable; one of "
                        f"{', '.join(USERS)})")
    parser.add_argument("--replace", action="store_true",
                        help="make everything anew in a directory that has credentials (the old ones "
                        "stop working)")
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                        help=f"where router.json5 listens (repeatable; default {', '.join(ROUTER_LISTEN)})")
    parser.add_argument("--ros", nargs="?", const="", choices=("", "rmw_zenoh", "ros2dds"), metavar="FLAVOUR",
                        help="router.json5's rules for a robot speaking ROS 2 through a bridge ([ros] of "
                        "--config, flavour unless given)")
    parser.add_argument("--config", metavar="FILE", help="the configuration whose [ros] the rules follow")
    from radrv.cli.services import ros_arguments

    ros_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from radrv.errors import RadrvError
    from radrv.services.access import ROUTER_LISTEN, issue_credentials

    if args.rotate and args.replace:
        raise RadrvError("--rotate renews some users in place, --replace all: not both")
    directory = Path(args.directory)
    ros = None
    if args.ros is not None:
        from radrv.cli.services import ros_section
        from radrv.runtime.config import load_config
        from radrv.services.pipeline import Pipeline

        ros = Pipeline(ros_section(load_config(args.config), args)).codec("rules")
    files = issue_credentials(directory, tuple(args.host) or None, args.days, args.rotate, args.replace,
                              tuple(args.listen) or ROUTER_LISTEN, ros)
    renewed = args.rotate or list(files)
    print(f"radrv credentials: {directory}: {'renewed' if args.rotate else 'made'} "
          f"{', '.join(renewed)}; the router's configuration is {directory / 'router.json5'}. "
          "Restart the router to take them (radrv router --secure DIR, or zenohd -c router.json5 run "
          "from DIR).", file=sys.stdout)
    return 0
