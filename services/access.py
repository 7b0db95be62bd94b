"""Who may do what on the router: Zenoh access-control rules and credentials made from the key table.

Each service authenticates as its own user (a client certificate and a password naming it,
``radrv.runtime.identity``) and may only do what its part in the key table needs: put its own
outputs (``keys.PUBLISHER``), its heartbeat and what it heard of the services it watches; receive
its inputs and the heartbeats and liveliness of those it watches; declare its own liveliness token
and state queryable. The recorder may receive everything and ask every service's state; a viewer
(``radrv demo``'s, a dashboard) may only receive. Everything else is denied (a rogue command on
``adapter/command`` from the observer's credentials never reaches the controller). The rules are
made from the processors' declared inputs and watches, so they cannot drift from the code.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from radrv.runtime import identity, keys
from radrv.runtime.processor import Processor
from radrv.runtime.router import Router
from radrv.services.adapter.policy import AdapterLogic
from radrv.services.controller.lowlevel import SimulatedController
from radrv.services.estimator.bayes import EstimatorLogic
from radrv.services.observer.tracker import ObserverLogic
from radrv.services.verifier.logic import VerifierLogic

LOGIC: dict[str, type[Processor]] = {"observer": ObserverLogic, "estimator": EstimatorLogic,
                                     "verifier": VerifierLogic, "adapter": AdapterLogic,
                                     "controller": SimulatedController}
RECORDER = "recorder"
VIEWER = "viewer"
EVERYTHING = f"{keys.ROOT}/**"  # as the recorder subscribes (rad/*/** would not include it)
USERS = (*LOGIC, RECORDER, VIEWER)
ROUTER_LISTEN = ("tls/0.0.0.0:7447",)  # the compose router's


def _rule(rule_id: str, flow: str, messages: list[str], key_exprs: list[str]) -> dict[str, Any]:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": messages,
            "key_exprs": sorted(set(key_exprs))}


def service_rules(name: str) -> list[dict[str, Any]]:
    """What service ``name`` may send to the router (ingress) and receive from it (egress), for
    every robot."""
    logic = LOGIC[name]
    outputs = [keys.key("*", t) for t, publisher in keys.PUBLISHER.items() if publisher == name]
    inputs = keys.subscriptions("*", logic.inputs)  # as the runner declares them (a stage's wildcard)
    watched = list(logic.watches)
    own = {"alive": keys.alive("*", name), "state": keys.state("*", name)}
    sent = [*outputs, keys.heartbeat("*", name), keys.dependency("*", name)]
    beats = [keys.heartbeat("*", w) for w in watched]
    tokens = [keys.alive("*", w) for w in watched]
    return [
        _rule(f"{name}-put", "ingress", ["put"], sent),
        # a publisher sends only where it knows of a subscriber: it may learn of any (not their data)
        _rule(f"{name}-learn", "egress", ["declare_subscriber"], [EVERYTHING]),
        _rule(f"{name}-subscribe", "ingress", ["declare_subscriber"], [*inputs, *beats]),
        _rule(f"{name}-receive", "egress", ["put"], [*inputs, *beats]),
        _rule(f"{name}-token", "ingress", ["liveliness_token"], [own["alive"]]),
        # its own token is asked for at start (a second one refuses to run), and those it watches
        _rule(f"{name}-watch", "ingress", ["declare_liveliness_subscriber", "liveliness_query"],
              [own["alive"], *tokens]),
        _rule(f"{name}-see", "egress", ["liveliness_token", "reply"], [own["alive"], *tokens]),
        _rule(f"{name}-answer", "egress", ["query"], [own["state"]]),
        _rule(f"{name}-queryable", "ingress", ["declare_queryable", "reply"], [own["state"]]),
    ]


def viewer_rules(name: str = VIEWER) -> list[dict[str, Any]]:
    """A viewer receives everything (messages and liveliness) and sends nothing."""
    everything = [EVERYTHING]
    return [
        _rule(f"{name}-subscribe", "ingress", ["declare_subscriber", "declare_liveliness_subscriber",
                                               "liveliness_query"], everything),
        _rule(f"{name}-receive", "egress", ["put", "liveliness_token", "reply"], everything),
    ]


def recorder_rules() -> list[dict[str, Any]]:
    """The recorder views everything, asks every service's state, holds its ready token."""
    return [
        *viewer_rules(RECORDER),
        _rule("recorder-ask", "ingress", ["query"], [keys.state("*", "*")]),
        _rule("recorder-learn", "egress", ["declare_queryable"], [keys.state("*", "*")]),
        _rule("recorder-token", "ingress", ["liveliness_token"], [keys.alive("_session", "*")]),
    ]


def access_control() -> dict[str, Any]:
    """The router's ``access_control`` section: deny by default, each user its own rules."""
    rules: list[dict[str, Any]] = []
    policies = []
    for user in USERS:
        mine = (recorder_rules() if user == RECORDER else viewer_rules() if user == VIEWER
                else service_rules(user))
        rules += mine
        policies.append({"rules": [r["id"] for r in mine], "subjects": [user]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            # both the certificate and the password must name the user
            "subjects": [{"id": user, "usernames": [user], "cert_common_names": [user]} for user in USERS],
            "policies": policies}


def issue_credentials(directory: Path, hosts: Sequence[str] | None = None,
                      days: int = identity.DEFAULT_DAYS, rotate: Sequence[str] = (),
                      replace: bool = False, listen: Sequence[str] = ROUTER_LISTEN) -> dict[str, Path]:
    """Every user's identity (``radrv.runtime.identity.issue``) and ``router.json5``, the secured
    router's configuration with these rules. Returns each user's credentials file."""
    files = identity.issue(directory, USERS, hosts or identity.DEFAULT_HOSTS, days, rotate, replace)
    identity.write_router_config(directory, access_control(), listen)
    return files


def secured_router(directory: Path, listen: Sequence[str]) -> Router:
    """A router (not yet open) that admits only the users of ``directory``, over TLS, under these
    rules: what ``radrv router --secure`` and ``radrv up --secure`` run."""
    identity.check_tls_endpoints(listen, "router")
    return Router(listen, settings=identity.router_settings(directory, access_control()))
