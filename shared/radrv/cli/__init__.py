"""The ``radrv`` command: one subcommand per job, each in its own module, imported only when used."""

from __future__ import annotations

import argparse
import gc
import importlib
import os
import sys
from typing import NoReturn

from radrv.cli.formatters import HelpFormatter
from radrv.errors import RadrvError
from radrv.threads import one_blas_thread

one_blas_thread()  # before any command imports numpy

# name -> (module under radrv.cli, one-line help). Modules define add_arguments(parser) and run(args) -> int.
COMMANDS: dict[str, tuple[str, str]] = {
    "check": ("check", "check PCTL properties of a PRISM DTMC numerically (exact or floating point)"),
    "compile": ("compile", "compute closed-form rational functions for properties of a parametric DTMC"),
    "eval": ("evaluate_artifact", "evaluate a compiled artifact at a parameter point"),
    "heatmap": ("heatmap", "draw an annotated heatmap of a property over two parameters"),
    "observer": ("services", "run the observer service (tags sensor and chatbot events)"),
    "estimator": ("services", "run the estimator service (Bayesian update with ageing)"),
    "verifier": ("services", "run the verifier service (evaluates H1-H5 on each estimate)"),
    "adapter": ("services", "run the adapter service (commands for the low-level controller)"),
    "controller": ("services", "run the simulated low-level controller and dressing world"),
    "bridge": ("services", "run the ROS 2 bridge: a robot's topics on Zenoh <-> radrv's keys"),
    "router": ("services", "run a Zenoh router opened from Python"),
    "credentials": ("credentials", "make the certificates, passwords and rules of a secured deployment"),
    "up": ("up", "start a router and every service as its own process"),
    "demo": ("demo", "run a whole simulated dressing session with live progress and a summary"),
    "evaluate": ("evaluate_policy", "run the closed loop in-process and compare policies"),
    "priors": ("priors", "learn the estimator's population priors from recorded sessions (empirical Bayes)"),
    "record": ("record", "record every message of a session to MCAP"),
    "foxglove": ("foxglove", "serve every message of a session live to Foxglove (WebSocket)"),
    "replay": ("replay", "replay a recorded session (MCAP or ROS 2 bag) to Zenoh, or --check it"),
    "info": ("info", "summarise an MCAP recording"),
    "report": ("report", "draw a recorded session as one self-contained HTML page (--json: its numbers)"),
    "recover": ("recover", "salvage the complete chunks of a truncated MCAP recording"),
}


def build_parser(selected: str | None, alone: bool = False) -> argparse.ArgumentParser:
    """The parser, with ``selected``'s arguments; ``alone``: with that command only (every
    subparser costs argparse's gettext look-ups, about 0.5 ms each, for nothing the command uses)."""
    parser = argparse.ArgumentParser(
        prog="radrv",
        formatter_class=HelpFormatter,
        description="Symbolic runtime verification and adaptive decision-making for robot-assisted "
        "dressing, as distributed services over Eclipse Zenoh.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        if alone and name != selected:
            continue
        cmd = sub.add_parser(name, help=help_text, description=help_text, formatter_class=HelpFormatter)
        if name == selected:
            importlib.import_module(f"radrv.cli.{module}").add_arguments(cmd, name)
    return parser


def command() -> NoReturn:
    """The ``radrv`` command (and ``python -m radrv.cli``): ``main``, then exit. What is left is
    kept until then, so it is frozen out of the interpreter's last collections, which would only
    traverse it all (about 14 ms of a 0.14 s compile); finalisers still run."""
    code = main()
    gc.freeze()
    sys.exit(code)


def main(argv: list[str] | None = None) -> int:
    try:
        try:
            return _dispatch(sys.argv[1:] if argv is None else argv)
        finally:
            sys.stdout.flush()
    except BrokenPipeError:
        # The reader went away (`radrv check ... | head`): stop quietly, as Unix tools do; stdout
        # goes to /dev/null so the interpreter's final flush does not fail a second time.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


def _dispatch(argv: list[str]) -> int:
    selected = next((a for a in argv if not a.startswith("-")), None)
    alone = bool(argv) and argv[0] in COMMANDS  # the command first, no option of radrv's own before it
    parser = build_parser(selected if selected in COMMANDS else None, alone)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    module = importlib.import_module(f"radrv.cli.{COMMANDS[args.command][0]}")
    try:
        return int(module.run(args) or 0)
    except RadrvError as err:
        print(f"radrv {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
