"""An earlier revision of radrv, importable beside this one: for benchmarks that compare with it in
the same run (``--against REV``)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def worktree(rev: str, where: Path) -> dict[str, str]:
    """An environment that imports radrv from revision ``rev`` (checked out at ``where``)."""
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(where), rev], check=True,
                   capture_output=True)
    # radrv.services lives beside radrv in the tree: the installed (editable) layout, by a link
    (where / "shared" / "radrv" / "services").symlink_to(where / "services")
    return {**os.environ, "PYTHONPATH": str(where / "shared")}


def remove_worktree(where: Path) -> None:
    subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(where)], check=False)
