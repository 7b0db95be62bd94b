"""argparse's help formatters, sized without ``shutil``.

argparse builds a formatter for every ``add_argument`` (to check its metavar), and each asks
``shutil.get_terminal_size`` for the width: importing shutil, and with it bz2 and lzma, is about
4 ms of every command's start. These ask ``os`` the same questions, in shutil's order.
"""

from __future__ import annotations

import argparse
import os
import sys


def terminal_columns() -> int:
    """``$COLUMNS``, else the width of the terminal on stdout, else 80 (as shutil answers)."""
    try:
        return int(os.environ["COLUMNS"])
    except (KeyError, ValueError):
        pass
    try:
        return os.get_terminal_size(sys.__stdout__.fileno()).columns or 80
    except (AttributeError, ValueError, OSError):
        return 80


class _Sized(argparse.HelpFormatter):
    def __init__(self, prog: str, indent_increment: int = 2, max_help_position: int = 24,
                 width: int | None = None) -> None:
        super().__init__(prog, indent_increment, max_help_position,
                         terminal_columns() - 2 if width is None else width)


class HelpFormatter(_Sized):
    """argparse's default: every text re-wrapped to the width."""


class RawDescriptionHelpFormatter(_Sized, argparse.RawDescriptionHelpFormatter):
    """Descriptions and epilogs kept as written (examples, tables)."""
