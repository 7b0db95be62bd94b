"""Compile settings files (TOML): model, properties, parameters and constants in PRISM's spelling,
so the shipped defaults (``radrv/data/models/rad_snag.toml``) are one file, not a command line."""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

from radrv.errors import RadrvError
from radrv.tomlfile import read_toml


@dataclass(frozen=True)
class Settings:
    model: Path
    properties: Path
    region: dict[str, tuple[Fraction, Fraction] | None]
    constants: dict[str, bool | int | Fraction]


def load_settings(path: str | Path) -> Settings:
    """Read a settings file; relative model/properties paths are relative to the file."""
    from radrv.prism import parse_const_assignments, parse_param_ranges

    path = Path(path)
    data = read_toml(path, "settings")
    for key in ("model", "properties", "param", "const"):
        if not isinstance(data.get(key), str):
            raise RadrvError(f"{path}: {key}: expected a string")
    unknown = sorted(set(data) - {"model", "properties", "param", "const"})
    if unknown:
        raise RadrvError(f"{path}: unknown key {unknown[0]!r}")
    return Settings(
        model=path.parent / data["model"],
        properties=path.parent / data["properties"],
        region=parse_param_ranges(data["param"]),
        constants=parse_const_assignments(data["const"]),
    )


def shipped_settings() -> Settings:
    """The paper model's default compile settings."""
    return load_settings(Path(__file__).resolve().parent.parent / "data" / "models" / "rad_snag.toml")
