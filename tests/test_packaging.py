"""The distribution ships every package of the tree: an editable install would hide a forgotten one
(CI's fresh install then fails on import)."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_python_package_of_the_tree_is_in_the_distribution() -> None:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    found = set()
    for name, base in config["package-dir"].items():
        for init in (ROOT / base).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / base).parts
            found.add(".".join((*name.split("."), *rel)))
    assert found <= listed, f"packages missing from pyproject.toml: {sorted(found - listed)}"
