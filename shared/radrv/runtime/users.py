"""Per-person beliefs across sessions (``--user ID``): where they are kept, what a user id may be.

A person's estimator keeps its state in ``<users_dir>/<ID>.json`` (``[estimator] users_dir``) the
way ``--state FILE`` keeps it across a restart: restored at start when the file exists, written
before each estimate leaves and at stop. So the next session of the same person starts from what
the last one learnt. ``radrv evaluate --user ID`` only reads the file.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from radrv.errors import RadrvError
from radrv.runtime.config import EstimatorSection

_USER_ID = re.compile(r"^[A-Za-z0-9_\-]+$")


def check_user_id(user: str) -> str:
    """User ids name files: no slashes, dots, wildcards or spaces (as robot ids)."""
    if not _USER_ID.match(user):
        raise ValueError(f"user id {user!r} must be letters, digits, '_' or '-'")
    return user


def users_dir(section: EstimatorSection) -> Path:
    """``[estimator] users_dir``; "": $XDG_DATA_HOME/radrv/users, else ~/.local/share/radrv/users."""
    if section.users_dir:
        return Path(section.users_dir).expanduser()
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "radrv" / "users"


def user_file(section: EstimatorSection, user: str) -> Path:
    """Where ``user``'s beliefs are kept; a bad id is a ``RadrvError``."""
    try:
        return users_dir(section) / f"{check_user_id(user)}.json"
    except ValueError as err:
        raise RadrvError(f"--user: {err}") from None
