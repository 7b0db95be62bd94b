"""The one key scheme: every Zenoh key expression of radrv is built here (``rad/<robot>/<stage>/<topic>``).

No leading slash; stages in data-flow order, so ``rad/*/verifier/verdict`` or ``rad/r1/**`` select
what a user expects. ``sensor`` is the robot's side (the low-level controller or its bridge, and the
chatbot): everything the observer senses, under one stage so that one subscription receives it in
the order it was sent.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

ROOT = "rad"
_ROBOT_ID = re.compile(r"^[A-Za-z0-9_\-]+$")

Topic = tuple[str, str]

# (stage, topic) of every data key, with who publishes it; documented in the README's key table.
WRENCH = ("sensor", "wrench")
TRAJECTORY = ("sensor", "trajectory")
UTTERANCE = ("sensor", "utterance")
CONTROLLER_STATE = ("sensor", "controller")
EVENT = ("observer", "event")
TRANSITION = ("observer", "transition")
CONFORMANCE = ("observer", "conformance")
ESTIMATE = ("estimator", "estimate")
VERDICT = ("verifier", "verdict")
COMMAND = ("adapter", "command")
TOPICS = (WRENCH, TRAJECTORY, UTTERANCE, CONTROLLER_STATE, EVENT, TRANSITION, CONFORMANCE, ESTIMATE, VERDICT,
          COMMAND)
# Who publishes each topic (the key table's publisher column): the router's access rules are made
# from it (radrv.services.access), so no other service may put there.
PUBLISHER: dict[Topic, str] = {WRENCH: "controller", TRAJECTORY: "controller", UTTERANCE: "controller",
                               CONTROLLER_STATE: "controller", EVENT: "observer", TRANSITION: "observer",
                               CONFORMANCE: "observer", ESTIMATE: "estimator", VERDICT: "verifier",
                               COMMAND: "adapter"}
# Keys of earlier versions, read from older recordings under their current names.
RENAMED: dict[Topic, Topic] = {("chat", "utterance"): UTTERANCE, ("controller", "state"): CONTROLLER_STATE}
ALIVE = "alive"  # the stage chunk of liveliness tokens
STATE = "state"  # the stage chunk of state queryables
HEARTBEAT = "heartbeat"  # the stage chunk of heartbeats
DEPENDENCY = "dependency"  # the stage chunk of what a watching service heard of those it watches
HANDOFF = "handoff"  # the stage chunk of a robot's state, as its owning replica hands it on
FLEET = "_fleet"  # the robot chunk of keys about a service's replicas, not about one robot
SESSION = "_session"  # the robot chunk of once-per-session services' liveliness tokens
# A robot is there while one of these holds its token: its controller, or a ROS 2 robot's bridge
# (a service serving every robot, ``--robots '*'``, discovers robots by them)
ANNOUNCERS = ("controller", "bridge")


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


def ready(service: str) -> str:
    """Held by a session service (named by its subcommand: ``record``, ``foxglove``) once it is
    ready, e.g. the recorder once its subscriptions are declared: ``radrv up`` starts the robots
    after it appears."""
    return alive(SESSION, service)


def parse_token(key_expr: str) -> tuple[str, str]:
    """(robot, service) of a service's liveliness token; raises ValueError for any other key."""
    parts = key_expr.split("/")
    if len(parts) != 4 or parts[0] != ROOT or parts[2] != ALIVE:
        raise ValueError(f"not a radrv liveliness token: {key_expr!r}")
    return parts[1], parts[3]


def state(robot: str, service: str) -> str:
    """Queryable that answers a service's current state."""
    return f"{ROOT}/{robot}/{STATE}/{service}"


def heartbeat(robot: str, service: str) -> str:
    """Where a service's worker says it is working."""
    return f"{ROOT}/{robot}/{HEARTBEAT}/{service}"


def dependency(robot: str, watcher: str) -> str:
    """Where a watching service says a service it watches was lost or is back."""
    return f"{ROOT}/{robot}/{DEPENDENCY}/{watcher}"


def handoff(robot: str, service: str) -> str:
    """Where the replica owning a robot puts its state, for the one that takes the robot over."""
    return f"{ROOT}/{robot}/{HANDOFF}/{service}"


def replica(service: str, name: str) -> str:
    """Liveliness token of one replica of a service (``name`` may be ``*``)."""
    return f"{ROOT}/{FLEET}/replica/{service}/{name}"


def all_keys(robot: str = "*") -> str:
    return f"{ROOT}/{robot}/**"


def everything() -> str:
    """Every radrv key, the fleet's and the session's included (``rad/**``): what the recorder and
    the live view subscribe to."""
    return f"{ROOT}/**"


def subscriptions(robot: str, inputs: Sequence[Topic]) -> list[str]:
    """Key expressions that deliver exactly ``inputs``: a stage's wildcard (``rad/r1/sensor/*``) where
    every topic of that stage is an input, since one subscription keeps the order its samples were
    sent in (Zenoh delivers each subscription's samples on a thread of its own); else each input's
    own key."""
    out: list[str] = []
    for stage in dict.fromkeys(s for s, _ in inputs):
        wanted = [t for t in inputs if t[0] == stage]
        if len(wanted) > 1 and set(wanted) == {t for t in TOPICS if t[0] == stage}:
            out.append(f"{ROOT}/{robot}/{stage}/*")
        else:
            out.extend(key(robot, t) for t in wanted)
    return out


def current(key_expr: str) -> str:
    """``key_expr`` with a renamed topic (an older recording's) under its current name."""
    parts = key_expr.split("/")
    if len(parts) == 4 and parts[0] == ROOT and (parts[2], parts[3]) in RENAMED:
        stage, topic = RENAMED[(parts[2], parts[3])]
        return f"{ROOT}/{parts[1]}/{stage}/{topic}"
    return key_expr


def parse(key_expr: str) -> tuple[str, Topic]:
    """Split a concrete data key into (robot, (stage, topic)); raises ValueError for foreign keys."""
    parts = key_expr.split("/")
    if len(parts) != 4 or parts[0] != ROOT:
        raise ValueError(f"not a radrv data key: {key_expr!r}")
    return parts[1], (parts[2], parts[3])
