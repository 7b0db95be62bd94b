"""Arguments shared by the commands that read a PRISM model and a property file (check, compile).

Not a subcommand: ``check`` and ``compile`` take their inputs, constants and outputs alike, so
they are declared once here (cheap to import: argparse only).
"""

from __future__ import annotations

import argparse

from radrv.cli.formatters import RawDescriptionHelpFormatter


def add_inputs(parser: argparse.ArgumentParser, description: str, epilog: str, const_help: str) -> None:
    """The help texts, MODEL, PROPERTIES and ``--const`` (also PRISM's spelling ``-const``)."""
    parser.description = description
    parser.epilog = epilog
    parser.formatter_class = RawDescriptionHelpFormatter
    parser.add_argument("model", help="PRISM model file (.pm, .prism)")
    parser.add_argument("properties", help="PRISM property file (.pctl, .props)")
    parser.add_argument("--const", "-const", default="", metavar="'A=1,B=0.5'", help=const_help)
    parser.add_argument("--max-states", type=int, default=None, metavar="N",
                        help="stop with an error beyond N reachable states (default 2,000,000)")


def add_outputs(parser: argparse.ArgumentParser, verb: str) -> None:
    """``--json`` and ``--property`` (repeatable, by name or 1-based position)."""
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    parser.add_argument(
        "--property",
        action="append",
        metavar="NAME_OR_INDEX",
        help=f'{verb} only this property: its name ("name": ...) or 1-based position; repeatable',
    )
