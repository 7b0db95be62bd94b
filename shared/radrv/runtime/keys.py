"""The one key scheme: every Zenoh key expression of radrv is built here (``rad/<robot>/<stage>/<topic>``).

No leading slash; stages in data-flow order, so ``rad/*/verifier/verdict`` or ``rad/r1/**`` select
what a user expects.
"""

from __future__ import annotations

import re

ROOT = "rad"
_ROBOT_ID = re.compile(r"^[A-Za-z0-9_\-]+$")

# (stage, topic) of every data key, with who publishes it; documented in the README's key table.
WRENCH = ("sensor", "wrench")
TRAJECTORY = ("sensor", "trajectory")
UTTERANCE = ("chat", "utterance")
CONTROLLER_STATE = ("controller", "state")
EVENT = ("observer", "event")
TRANSITION = ("observer", "transition")
ESTIMATE = ("estimator", "estimate")
VERDICT = ("verifier", "verdict")
COMMAND = ("adapter", "command")
ALIVE = "alive"  # the stage chunk of liveliness tokens
STATE = "state"  # the stage chunk of state queryables


def check_robot_id(robot: str) -> str:
    """Robot ids become key chunks: no slashes, wildcards or spaces."""
    if not _ROBOT_ID.match(robot):
        raise ValueError(f"robot id {robot!r} must be letters, digits, '_' or '-'")
    return robot


def key(robot: str, topic: tuple[str, str]) -> str:
    """The data key of ``topic`` for ``robot`` (``robot`` may be ``*`` to subscribe to all robots)."""
    if robot != "*":
        check_robot_id(robot)
    return f"{ROOT}/{robot}/{topic[0]}/{topic[1]}"


def alive(robot: str, service: str) -> str:
    """Liveliness token of a running service."""
    return f"{ROOT}/{robot}/{ALIVE}/{service}"


def state(robot: str, service: str) -> str:
    """Queryable that answers a service's current state."""
    return f"{ROOT}/{robot}/{STATE}/{service}"


def all_keys(robot: str = "*") -> str:
    return f"{ROOT}/{robot}/**"


def parse(key_expr: str) -> tuple[str, tuple[str, str]]:
    """Split a concrete data key into (robot, (stage, topic)); raises ValueError for foreign keys."""
    parts = key_expr.split("/")
    if len(parts) != 4 or parts[0] != ROOT:
        raise ValueError(f"not a radrv data key: {key_expr!r}")
    return parts[1], (parts[2], parts[3])
