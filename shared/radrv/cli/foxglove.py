"""``radrv foxglove``: join a session's router and serve every ``rad/**`` message live to Foxglove
(a WebSocket server speaking its protocol) until Ctrl-C; ``radrv up --foxglove`` starts it too."""

from __future__ import annotations

import argparse

# Here, not in the service module, which imports the Foxglove SDK (radrv up --help must not).
DEFAULT_PORT = 8765
DEFAULT_HOST = "127.0.0.1"


def add_arguments(parser: argparse.ArgumentParser, name: str) -> None:
    parser.add_argument("--port", type=int, default=DEFAULT_PORT,
                        help="the WebSocket server's port (default %(default)s; 0: any free one)")
    parser.add_argument("--host", default=DEFAULT_HOST,
                        help="the address it listens on (default %(default)s, this host only; 0.0.0.0: "
                        "every interface, anyone who reaches it sees the session)")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        help="router endpoint (repeatable; default [zenoh] connect, else tcp/127.0.0.1:7447)")
    parser.add_argument("--credentials", metavar="FILE",
                        help="the foxglove user's credentials file, to authenticate to a secured router "
                        "(radrv credentials makes them)")
    parser.add_argument("--config", metavar="FILE", help="TOML configuration ([zenoh] connect)")


def run(args: argparse.Namespace) -> int:
    from radrv.errors import RadrvError
    from radrv.runtime import keys
    from radrv.runtime.config import load_config
    from radrv.runtime.identity import read_identity
    from radrv.services.foxglove.service import FoxgloveService

    cfg = load_config(args.config)
    service = FoxgloveService([keys.everything()], host=args.host, port=args.port,
                              connect=args.connect or cfg.zenoh.connect,
                              identity=read_identity(args.credentials))
    try:
        return service.run_until_signal()
    except ConnectionError as err:
        raise RadrvError(str(err)) from err
