"""Several hosts, on loopback: two Zenoh routers connected to each other, the robots' controller on
one and the services on the other, each a client of its local router. The closed loop works across
them, and survives the services' router being restarted."""

from __future__ import annotations

import io
import queue
import time
from pathlib import Path
from typing import Any

import pytest

zenoh = pytest.importorskip("zenoh", reason="two real routers")

from radrv.cli.up import Launch, service_command  # noqa: E402
from radrv.runtime import keys  # noqa: E402
from radrv.runtime.messages import Command, ControllerState  # noqa: E402
from radrv.runtime.router import free_tcp_endpoint  # noqa: E402
from radrv.runtime.service import Log, decode_sample, zenoh_config  # noqa: E402
from radrv.runtime.supervise import Supervisor, wait_for_tokens  # noqa: E402
from radrv.services.pipeline import PIPELINE, WORLD  # noqa: E402

ROBOTS = ["r1", "r2"]
PY = ["-m", "radrv.cli"]


def taken(inbox: queue.SimpleQueue[Any], seconds: float) -> tuple[set[str], set[str]]:
    """Robots whose adapter's commands were seen on the robots' router, and robots whose controller
    took one of those (its state names it as in force), within ``seconds``."""
    commanded, obeyed = set(), set()
    seqs: dict[str, set[int]] = {r: set() for r in ROBOTS}
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and (commanded != set(ROBOTS) or obeyed != set(ROBOTS)):
        try:
            decoded = decode_sample(inbox.get(timeout=0.2))
        except queue.Empty:
            continue
        if decoded is None:
            continue
        robot, _topic, msg = decoded
        if isinstance(msg, Command):
            commanded.add(robot)
            seqs[robot].add(msg.seq)
        elif isinstance(msg, ControllerState) and msg.command_seq in seqs[robot]:
            obeyed.add(robot)
    return commanded, obeyed


def test_robots_on_one_router_services_on_another_and_a_router_restart(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    robots_router, services_router = free_tcp_endpoint(), free_tcp_endpoint()
    logs = io.StringIO()
    sup = Supervisor(Log("test", "-", logs), tmp_path)
    session = None
    try:
        sup.start("router-robots", [sys.executable, *PY, "router", "--listen", robots_router])
        services_cmd = [sys.executable, *PY, "router", "--listen", services_router,
                        "--connect", robots_router]
        sup.start("router-services", services_cmd)
        time.sleep(1.5)
        session = zenoh.open(zenoh_config("client", [robots_router]))  # a watcher on the robots' side
        inbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
        session.declare_subscriber(keys.all_keys(), inbox.put)
        # paper-guard: the robots go to nominal speed, so the controllers take the adapters' commands
        services = Launch(connect=services_router, config="paper-guard", scenario="nominal", seed=3)
        for svc in PIPELINE:
            sup.start(svc, service_command(svc, ROBOTS, services))
        tokens = {keys.alive(r, s) for r in ROBOTS for s in PIPELINE}
        assert not wait_for_tokens(session, keys.alive("*", "*"), tokens, 60, sup), logs.getvalue()
        world = Launch(connect=robots_router, config="paper-guard", scenario="nominal", seed=3)
        sup.start(WORLD, service_command(WORLD, ROBOTS, world))
        commanded, obeyed = taken(inbox, 30)
        assert commanded == obeyed == set(ROBOTS), (commanded, obeyed)

        # the services' router goes and comes back: the clients reconnect, the loop closes again
        sup.stop(only=["router-services"])
        time.sleep(2.0)
        sup.start("router-services", services_cmd)
        while not inbox.empty():
            inbox.get_nowait()
        commanded, obeyed = taken(inbox, 40)
        assert commanded == obeyed == set(ROBOTS), (commanded, obeyed)
        assert sup.failed() == [], logs.getvalue()
    finally:
        if session is not None:
            session.close()
        sup.stop()
