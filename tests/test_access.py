"""Access control made from the key table, enforced by a real router over mutual TLS: strangers
cannot connect, and a service's credentials let it do only its own part (``radrv.services.access``)."""

from __future__ import annotations

import contextlib
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

zenoh = pytest.importorskip("zenoh", reason="the router enforces the rules")

from radrv.errors import RadrvError  # noqa: E402
from radrv.runtime import keys  # noqa: E402
from radrv.runtime.identity import Identity, read_identity, tls_endpoint  # noqa: E402
from radrv.runtime.router import free_tcp_endpoint  # noqa: E402
from radrv.runtime.service import open_session, zenoh_config  # noqa: E402
from radrv.services.access import (  # noqa: E402
    EVERYTHING,
    FOXGLOVE,
    RECORDER,
    USERS,
    VIEWER,
    access_control,
    issue_credentials,
    part_of,
    secured_router,
    service_rules,
)


def test_only_a_topics_publisher_may_put_it() -> None:
    """Generated, not written: the put rules of every service are exactly its key-table outputs
    (and its own heartbeat and dependency keys)."""
    for topic, publisher in keys.PUBLISHER.items():
        for user in USERS:
            if user in (RECORDER, VIEWER, FOXGLOVE, "bridge"):  # they put nothing of the key table
                continue
            [put] = [r for r in service_rules(part_of(user)) if r["id"] == f"{user}-put"]
            assert (keys.key("*", topic) in put["key_exprs"]) == (user == publisher), (topic, user)
    acl = access_control()
    assert acl["default_permission"] == "deny" and {s["id"] for s in acl["subjects"]} == set(USERS)


class Secured:
    """A router with the generated rules and fresh credentials; sessions as any user."""

    def __init__(self, tmp_path: Path) -> None:
        self.directory = tmp_path / "credentials"
        self.files = issue_credentials(self.directory)
        self.endpoint = tls_endpoint(free_tcp_endpoint())
        self.router = secured_router(self.directory, [self.endpoint]).open()
        self.sessions: list[Any] = []

    def identity(self, user: str) -> Identity:
        identity = read_identity(self.files[user])
        assert identity is not None and identity.user == user
        return identity

    def session(self, identity: Identity | None, endpoint: str | None = None) -> Any:
        s = open_session("client", [endpoint or self.endpoint], [], identity)
        self.sessions.append(s)
        return s

    def close(self) -> None:
        for s in self.sessions:
            s.close()
        self.router.close()


@pytest.fixture
def secured(tmp_path: Path) -> Any:
    s = Secured(tmp_path)
    yield s
    s.close()


def test_strangers_cannot_connect(secured: Secured, tmp_path: Path) -> None:
    """No TLS, no client certificate, a wrong password, or certificates of another authority: the
    router refuses the session."""
    adapter = secured.identity("adapter")
    other = read_identity(issue_credentials(tmp_path / "other")["adapter"])
    assert other is not None
    attempts = {
        "plain tcp": lambda: zenoh.open(zenoh_config("client", [secured.endpoint.replace("tls/", "tcp/")])),
        "tls, no certificate": lambda: zenoh.open(zenoh_config("client", [secured.endpoint], settings={
            "transport/link/tls/root_ca_certificate": str(adapter.ca)})),
        "no password": lambda: zenoh.open(zenoh_config("client", [secured.endpoint], settings={
            k: v for k, v in adapter.settings().items() if "usrpwd" not in k})),
        "wrong password": lambda: secured.session(Identity("adapter", "guessed", adapter.ca,
                                                           adapter.certificate, adapter.private_key)),
        "another authority": lambda: secured.session(other),
        "their certificate, our authority": lambda: secured.session(Identity(
            "adapter", adapter.password, adapter.ca, other.certificate, other.private_key)),
    }
    for what, attempt in attempts.items():
        with pytest.raises((zenoh.ZError, ConnectionError)):
            attempt()
            pytest.fail(f"{what}: connected")


def test_a_secured_client_speaks_tls_to_its_router_only(secured: Secured) -> None:
    with pytest.raises(RadrvError, match="tls/ endpoints"):
        open_session("client", [secured.endpoint.replace("tls/", "tcp/")], [], secured.identity("observer"))
    with pytest.raises(RadrvError, match="outside its rules"):
        open_session("peer", [secured.endpoint], ["tls/127.0.0.1:0"], secured.identity("observer"))


def test_another_services_credentials_cannot_command_the_robot_nor_pose_as_the_adapter(
        secured: Secured) -> None:
    controller = secured.session(secured.identity("controller"))
    got: list[bytes] = []
    seen: list[str] = []
    lock = threading.Lock()

    def on_command(sample: Any) -> None:
        with lock:
            got.append(sample.payload.to_bytes())

    def on_token(sample: Any) -> None:
        with lock:
            seen.append(f"{sample.kind}:{sample.key_expr}")

    controller.declare_subscriber(keys.key("r1", keys.COMMAND), on_command)
    controller.liveliness().declare_subscriber(keys.alive("r1", "adapter"), on_token)
    a, o = secured.identity("adapter"), secured.identity("observer")
    adapter, observer = secured.session(a), secured.session(o)
    # the adapter's password with the observer's certificate: a valid session that no rule names
    mixed = secured.session(Identity("adapter", a.password, o.ca, o.certificate, o.private_key))
    time.sleep(0.5)
    fakes = []
    for rogue in (observer, mixed):
        rogue.put(keys.key("r1", keys.COMMAND), b"rogue abort")  # refused by the router
        fakes.append(rogue.liveliness().declare_token(keys.alive("r1", "adapter")))  # likewise
    time.sleep(0.5)
    adapter.put(keys.key("r1", keys.COMMAND), b"from the adapter")
    token = adapter.liveliness().declare_token(keys.alive("r1", "adapter"))
    time.sleep(1.0)
    with lock:
        assert got == [b"from the adapter"]
        assert seen == [f"SampleKind.PUT:{keys.alive('r1', 'adapter')}"]  # the real adapter's, once
    token.undeclare()
    for fake in fakes:
        fake.undeclare()


def test_the_live_view_receives_everything_and_says_nothing_but_that_it_is_ready(secured: Secured) -> None:
    """The Foxglove view's identity hears every message and token, holds its ready token (a viewer
    sees it), and can neither command the robot nor pose as a service."""
    heard: list[str] = []
    lock = threading.Lock()

    def on(what: str) -> Any:
        def record(sample: Any) -> None:
            with lock:
                heard.append(f"{what}:{sample.key_expr}")
        return record

    view = secured.session(secured.identity(FOXGLOVE))
    view.declare_subscriber(EVERYTHING, on("view"))
    view.liveliness().declare_subscriber(EVERYTHING, on("view-token"))
    controller = secured.session(secured.identity("controller"))
    controller.declare_subscriber(keys.key("r1", keys.COMMAND), on("controller"))
    watcher = secured.session(secured.identity(VIEWER))
    watcher.liveliness().declare_subscriber(EVERYTHING, on("watcher-token"))
    adapter = secured.session(secured.identity("adapter"))
    rogue = secured.session(secured.identity(FOXGLOVE))  # another (a session hears its own puts)
    time.sleep(0.5)
    rogue.put(keys.key("r1", keys.COMMAND), b"rogue")  # refused by the router
    fakes = [rogue.liveliness().declare_token(keys.alive("r1", "adapter")),  # likewise
             rogue.liveliness().declare_token(keys.ready(FOXGLOVE))]
    time.sleep(0.5)
    adapter.put(keys.key("r1", keys.COMMAND), b"from the adapter")
    token = adapter.liveliness().declare_token(keys.alive("r1", "adapter"))
    time.sleep(1.0)
    command, alive, ready = keys.key("r1", keys.COMMAND), keys.alive("r1", "adapter"), keys.ready(FOXGLOVE)
    with lock:
        assert sorted(heard) == sorted([f"view:{command}", f"controller:{command}", f"view-token:{alive}",
                                        f"view-token:{ready}", f"watcher-token:{alive}",
                                        f"watcher-token:{ready}"]), heard
    token.undeclare()
    for fake in fakes:
        fake.undeclare()


@contextlib.contextmanager
def secure_up(tmp_path: Path, *args: str) -> Iterator[tuple[Any, str]]:
    """``radrv up --secure ARGS`` with every service alive; a session as the recorder's user, and
    the endpoint. Stopped (SIGTERM) however the test ends."""
    from radrv.cli.up import PER_ROBOT_SERVICES
    from radrv.runtime.supervise import live_tokens

    endpoint, state = tls_endpoint(free_tcp_endpoint()), tmp_path / "state"
    proc = subprocess.Popen([sys.executable, "-m", "radrv.cli", "up", "--secure", "--listen", endpoint,
                             "--state-dir", str(state), "--log-dir", str(tmp_path / "logs"), *args],
                            stderr=subprocess.DEVNULL)
    session = None
    try:
        deadline = time.monotonic() + 60
        while session is None:
            try:
                recorder = read_identity(state / "credentials" / "recorder.credentials")
                session = open_session("client", [endpoint], [], recorder)
            except Exception:  # not written yet, or the router not listening yet
                assert time.monotonic() < deadline, "radrv up --secure never came up"
                time.sleep(0.2)
        wanted = {keys.alive("r1", s) for s in PER_ROBOT_SERVICES}
        while live_tokens(session, keys.alive("*", "*")) < wanted:
            assert time.monotonic() < deadline, "not every service came up"
            time.sleep(0.2)
        yield session, endpoint
    finally:
        if session is not None:
            session.close()
        proc.terminate()
        proc.wait(30)


def test_up_secure_runs_the_loop_with_every_service_held_to_its_part(tmp_path: Path) -> None:
    """``radrv up --secure``: the whole loop runs under the generated rules (estimates, verdicts and
    commands flow, the controller takes the adapter's commands) and only those: a rogue with the
    observer's identity commanding it for 12 s is never obeyed nor even heard; a stranger cannot
    connect."""
    from radrv.runtime.messages import Command, ControllerState, decode, encode

    # paper-guard: the robot goes to nominal speed, so the controller's state changes with commands
    with secure_up(tmp_path, "--config", "paper-guard") as (session, endpoint):
        heard: dict[str, list[bytes]] = {}
        subs = [session.declare_subscriber(keys.key("r1", t), lambda s: heard.setdefault(
            str(s.key_expr), []).append(s.payload.to_bytes())) for t in
                (keys.ESTIMATE, keys.VERDICT, keys.COMMAND, keys.CONTROLLER_STATE)]
        # a rogue with the observer's identity commands the real controller, again and again
        rogue = open_session("client", [endpoint], [],
                             read_identity(tmp_path / "state" / "credentials" / "observer.credentials"))
        for i in range(40):
            rogue.put(keys.key("r1", keys.COMMAND), encode(Command(
                robot="r1", stamp_ns=time.time_ns(), seq=999_999, action="continue", speed_scale=1.5,
                force_limit_n=1e6, valid_for_s=3.0, reason="rogue")))
            time.sleep(0.3 if i < 39 else 0.0)
        rogue.close()
        for topic in (keys.ESTIMATE, keys.VERDICT, keys.COMMAND):
            assert heard.get(keys.key("r1", topic)), f"nothing on {topic}"
        states = [decode(p, ControllerState) for p in heard.get(keys.key("r1", keys.CONTROLLER_STATE), [])]
        assert any(s.command_seq >= 0 for s in states), "the controller never took a command"
        assert all(s.command_seq != 999_999 for s in states), "the controller took the rogue's command"
        assert all(decode(p, Command).seq != 999_999 for p in heard[keys.key("r1", keys.COMMAND)])
        with pytest.raises(zenoh.ZError):
            zenoh.open(zenoh_config("client", [endpoint]))
        with pytest.raises(zenoh.ZError):
            zenoh.open(zenoh_config("client", [endpoint.replace("tls/", "tcp/")]))
        for sub in subs:
            sub.undeclare()


def test_a_secure_recording_reproduces_exactly(tmp_path: Path) -> None:
    """The recorder under the rules records everything the check needs (inputs, outputs, tokens,
    states, dependency changes)."""
    import io
    from contextlib import redirect_stdout

    from radrv.cli import main

    out = tmp_path / "secure.mcap"
    with secure_up(tmp_path, "--config", "paper-guard", "--record", str(out)):
        time.sleep(10.0)
    text = io.StringIO()
    with redirect_stdout(text):
        assert main(["replay", str(out), "--check"]) == 0, text.getvalue()
    report = text.getvalue()
    assert "reproduces exactly" in report and "note:" not in report, report
    compared = int(report.split(" outputs compared")[0].rsplit(", ", 1)[-1])
    assert compared > 20, report


def test_with_a_ros_robot_only_the_bridge_commands_it(tmp_path: Path) -> None:
    """Under the rules for a robot speaking ROS 2: the bridge may put the robot's command key, the
    observer's identity may not; the bridge may not put radrv's command key (only the adapter)."""
    from radrv.runtime.config import load_config
    from radrv.services.controller.ros_robot import RosRobot
    from radrv.services.pipeline import Pipeline

    codec = Pipeline(load_config(None)).codec("rules")
    directory = tmp_path / "credentials"
    files = issue_credentials(directory)
    endpoint = tls_endpoint(free_tcp_endpoint())
    sessions = []

    def session(user: str) -> Any:
        sessions.append(open_session("client", [endpoint], [], read_identity(files[user])))
        return sessions[-1]

    with secured_router(directory, [endpoint], codec):
        try:
            [command_route] = RosRobot.command_routes(codec)
            ros_key = codec.key(command_route)
            heard: list[bytes] = []
            robot = session("controller")
            robot.declare_subscriber(codec.listen([command_route])[0],
                                     lambda s: heard.append(s.payload.to_bytes()))
            seen: list[str] = []
            session("viewer").declare_subscriber(EVERYTHING, lambda s: seen.append(str(s.key_expr)))
            bridge, observer = session("bridge"), session("observer")
            time.sleep(0.5)
            observer.put(ros_key, b"rogue")
            bridge.put(keys.key("r1", keys.COMMAND), b"not the adapter")
            time.sleep(0.3)
            bridge.put(ros_key, b"from the bridge")
            time.sleep(1.0)
            assert heard == [b"from the bridge"]
            assert keys.key("r1", keys.COMMAND) not in seen
        finally:
            for s in sessions:
                s.close()
