"""Who may do what on the router: Zenoh access-control rules and credentials made from the key table.

Each service authenticates as its own user (a client certificate and a password naming it,
``radrv.runtime.identity``) and may only do what its part in the key table needs: put its own
outputs (``keys.PUBLISHER``), its heartbeat and what it heard of the services it watches; receive
its inputs and the heartbeats and liveliness of those it watches; declare its own liveliness token
and state queryable. The recorder may receive everything and ask every service's state; a viewer
(``radrv demo``'s, a dashboard) may only receive, and so may the live Foxglove view, which holds its
ready token besides. Everything else is denied (a rogue command on ``adapter/command`` from the
observer's credentials never reaches the controller). The rules are made from the processors'
declared inputs and watches, so they cannot drift from the code.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from radrv.ros2.codec import STRING, RosCodec
from radrv.ros2.topics import qualified
from radrv.ros2.wire import RmwZenoh
from radrv.runtime import identity, keys
from radrv.runtime.processor import Processor
from radrv.runtime.router import Router
from radrv.services.adapter.policy import AdapterLogic
from radrv.services.bridge.logic import BridgeLogic
from radrv.services.controller.lowlevel import SimulatedController
from radrv.services.controller.ros_robot import RosRobot
from radrv.services.estimator.bayes import EstimatorLogic
from radrv.services.observer.tracker import ObserverLogic
from radrv.services.verifier.logic import VerifierLogic

LOGIC: dict[str, type[Processor]] = {"observer": ObserverLogic, "estimator": EstimatorLogic,
                                     "verifier": VerifierLogic, "adapter": AdapterLogic,
                                     "controller": SimulatedController}
RECORDER = "recorder"
VIEWER = "viewer"
FOXGLOVE = "foxglove"  # the live view (radrv foxglove): a viewer with a ready token
EVERYTHING = keys.everything()  # as the recorder subscribes (rad/*/** would not include it)
BRIDGE = "bridge"
USERS = (*LOGIC, BRIDGE, RECORDER, VIEWER, FOXGLOVE)
FLEET_SERVICES = tuple(name for name in LOGIC if name != "controller")  # replicas, discovering robots
ROUTER_LISTEN = ("tls/0.0.0.0:7447",)  # the compose router's


def _rule(rule_id: str, flow: str, messages: list[str], key_exprs: list[str]) -> dict[str, Any]:
    if not key_exprs:
        raise ValueError(f"rule {rule_id}: no key expressions (Zenoh refuses an empty list)")
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": messages,
            "key_exprs": sorted(set(key_exprs))}


@dataclass(frozen=True)
class Part:
    """What one service does on the wire, for every robot: the key expressions it puts and
    subscribes to (radrv's and a ROS 2 robot's), the services it watches, the liveliness tokens it
    holds besides its own (the ROS graph's)."""

    name: str
    puts: tuple[str, ...]
    subscribes: tuple[str, ...]
    watches: tuple[str, ...] = ()
    tokens: tuple[str, ...] = ()


def part_of(name: str) -> Part:
    """A service of the key table: its outputs (``keys.PUBLISHER``), its inputs as the runner
    declares them (a stage's wildcard), its watches."""
    logic = LOGIC[name]
    return Part(name, tuple(keys.key("*", t) for t, publisher in keys.PUBLISHER.items() if publisher == name),
                tuple(keys.subscriptions("*", logic.inputs)), tuple(logic.watches))


def bridge_part(codec: RosCodec) -> Part:
    """The bridge: the robot's inputs put on radrv's keys, commands and verdicts taken from them;
    the map's ROS keys the other way round; the ROS graph's tokens."""
    bridge = BridgeLogic("*", codec, (0, 0))
    ros_out = [codec.key(r) for r in codec.map.outputs]
    if codec.map.prompt is not None:
        ros_out.append(codec.flavour.key(qualified(codec.namespace, codec.map.prompt.ros_topic), STRING))
    return Part(BRIDGE, (*(keys.key("*", r.topic) for r in codec.map.inputs), *ros_out),
                (*keys.subscriptions("*", bridge.inputs), *bridge.raw_inputs), tokens=_graph(codec))


def ros_robot_part(codec: RosCodec) -> Part:
    """The simulated robot speaking ROS 2: its topics on the robot's keys, commands from them."""
    return Part("controller", tuple(codec.key(r) for r in codec.map.inputs),
                codec.listen(RosRobot.command_routes(codec)), tuple(SimulatedController.watches),
                _graph(codec))


def _graph(codec: RosCodec) -> tuple[str, ...]:
    """Where a ROS node's liveliness tokens go (rmw_zenoh's graph, or ros2dds's route announcements)."""
    flavour = codec.flavour
    return (f"@ros2_lv/{flavour.domain}/**",) if isinstance(flavour, RmwZenoh) else ("@/*/@ros2_lv/**",)


def service_rules(part: Part) -> list[dict[str, Any]]:
    """What a service may send to the router (ingress) and receive from it (egress), for every robot."""
    name = part.name
    own = {"alive": keys.alive("*", name), "state": keys.state("*", name)}
    sent = [*part.puts, keys.heartbeat("*", name), keys.dependency("*", name)]
    beats = [keys.heartbeat("*", w) for w in part.watches]
    tokens = [keys.alive("*", w) for w in part.watches]
    inputs = list(part.subscribes)
    fleet = _fleet_rules(name) if name in FLEET_SERVICES else []
    foreign = [k for k in part.puts if not k.startswith(f"{keys.ROOT}/")]
    # a ROS subscriber may declare any type hash (the bridge does): learn of those too
    learn = [EVERYTHING, *foreign, *(k.rsplit("/", 1)[0] + "/*" for k in foreign)]
    return [
        *fleet,
        _rule(f"{name}-put", "ingress", ["put"], sent),
        # a publisher sends only where it knows of a subscriber: it may learn of any (not their data)
        _rule(f"{name}-learn", "egress", ["declare_subscriber"], learn),
        _rule(f"{name}-subscribe", "ingress", ["declare_subscriber"], [*inputs, *beats]),
        _rule(f"{name}-receive", "egress", ["put"], [*inputs, *beats]),
        _rule(f"{name}-token", "ingress", ["liveliness_token"], [own["alive"], *part.tokens]),
        # its own token is asked for at start (a second one refuses to run), and those it watches
        _rule(f"{name}-watch", "ingress", ["declare_liveliness_subscriber", "liveliness_query"],
              [own["alive"], *tokens]),
        _rule(f"{name}-see", "egress", ["liveliness_token", "reply"], [own["alive"], *tokens]),
        _rule(f"{name}-answer", "egress", ["query"], [own["state"]]),
        _rule(f"{name}-queryable", "ingress", ["declare_queryable", "reply"], [own["state"]]),
    ]


def _fleet_rules(name: str) -> list[dict[str, Any]]:
    """A pipeline service in a fleet: its replica token, the other replicas' and the robots'
    announcers' (it discovers robots from them), the state its replicas hand on."""
    handoff = [keys.handoff("*", name)]
    seen = [keys.replica(name, "*"), *(keys.alive("*", a) for a in keys.ANNOUNCERS)]
    return [
        _rule(f"{name}-fleet-token", "ingress", ["liveliness_token"], [keys.replica(name, "*")]),
        _rule(f"{name}-fleet-watch", "ingress", ["declare_liveliness_subscriber", "liveliness_query"], seen),
        _rule(f"{name}-fleet-see", "egress", ["liveliness_token", "reply"], seen),
        _rule(f"{name}-handoff", "ingress", ["put", "declare_subscriber"], handoff),
        _rule(f"{name}-handoff-receive", "egress", ["put"], handoff),
    ]


def viewer_rules(name: str = VIEWER) -> list[dict[str, Any]]:
    """A viewer receives everything (messages and liveliness) and sends nothing."""
    everything = [EVERYTHING]
    return [
        _rule(f"{name}-subscribe", "ingress", ["declare_subscriber", "declare_liveliness_subscriber",
                                               "liveliness_query"], everything),
        _rule(f"{name}-receive", "egress", ["put", "liveliness_token", "reply"], everything),
    ]


def foxglove_rules() -> list[dict[str, Any]]:
    """The live view receives everything and sends nothing but its ready token."""
    return [*viewer_rules(FOXGLOVE),
            _rule(f"{FOXGLOVE}-token", "ingress", ["liveliness_token"], [keys.ready(FOXGLOVE)])]


def recorder_rules(ros: Sequence[str] = ()) -> list[dict[str, Any]]:
    """The recorder views everything (and the robot's ``ros`` keys), asks every service's state,
    holds its ready token."""
    robot = [_rule("recorder-ros", "ingress", ["declare_subscriber"], list(ros)),
             _rule("recorder-ros-receive", "egress", ["put"], list(ros))] if ros else []
    return [
        *viewer_rules(RECORDER),
        *robot,
        _rule("recorder-ask", "ingress", ["query"], [keys.state("*", "*")]),
        _rule("recorder-learn", "egress", ["declare_queryable"], [keys.state("*", "*")]),
        _rule("recorder-token", "ingress", ["liveliness_token"], [keys.alive(keys.SESSION, "*")]),
    ]


def access_control(ros: RosCodec | None = None) -> dict[str, Any]:
    """The router's ``access_control`` section: deny by default, each user its own rules; ``ros``:
    the robot speaks ROS 2 through this codec (the bridge's rules, the controller's on the robot's
    keys, the recorder's on both sides)."""
    parts = {name: part_of(name) for name in LOGIC}
    if ros is not None:
        parts[BRIDGE], parts["controller"] = bridge_part(ros), ros_robot_part(ros)
    rules: list[dict[str, Any]] = []
    policies = []
    for user in USERS:
        if user == RECORDER:
            mine = recorder_rules(() if ros is None else ros.recorded()[0])
        elif user == VIEWER:
            mine = viewer_rules()
        elif user == FOXGLOVE:
            mine = foxglove_rules()
        else:
            mine = service_rules(parts[user]) if user in parts else []
        rules += mine
        if mine:  # a user without rules (the bridge, with no ROS robot) may do nothing
            policies.append({"rules": [r["id"] for r in mine], "subjects": [user]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            # both the certificate and the password must name the user
            "subjects": [{"id": user, "usernames": [user], "cert_common_names": [user]} for user in USERS],
            "policies": policies}


def issue_credentials(directory: Path, hosts: Sequence[str] | None = None,
                      days: int = identity.DEFAULT_DAYS, rotate: Sequence[str] = (),
                      replace: bool = False, listen: Sequence[str] = ROUTER_LISTEN,
                      ros: RosCodec | None = None) -> dict[str, Path]:
    """Every user's identity (``radrv.runtime.identity.issue``) and ``router.json5``, the secured
    router's configuration with these rules (``ros``: for a robot speaking ROS 2 through this
    codec). Returns each user's credentials file."""
    files = identity.issue(directory, USERS, hosts or identity.DEFAULT_HOSTS, days, rotate, replace)
    identity.write_router_config(directory, access_control(ros), listen)
    return files


def secured_router(directory: Path, listen: Sequence[str], ros: RosCodec | None = None) -> Router:
    """A router (not yet open) that admits only the users of ``directory``, over TLS, under these
    rules: what ``radrv router --secure`` and ``radrv up --secure`` run."""
    identity.check_tls_endpoints(listen, "router")
    return Router(listen, settings=identity.router_settings(directory, access_control(ros)))
