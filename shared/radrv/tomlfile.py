"""TOML files read with errors that name the file: configurations, settings, observation files."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from radrv.errors import RadrvError


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """The tables of ``path``; ``what`` names the file's role in the error when it cannot be read."""
    try:
        return tomllib.loads(Path(path).read_text())
    except OSError as err:
        raise RadrvError(f"cannot read {what} {path}: {err.strerror}") from None
    except tomllib.TOMLDecodeError as err:
        raise RadrvError(f"{path}: {err}") from None
