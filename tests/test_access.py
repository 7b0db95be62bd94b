"""Access control made from the key table, enforced by a real router: strangers cannot connect, and
a service's credentials let it do only its own part (``radrv.services.access``)."""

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

from radrv.runtime import keys  # noqa: E402
from radrv.runtime.router import Router, free_tcp_endpoint  # noqa: E402
from radrv.runtime.service import read_credentials, zenoh_config  # noqa: E402
from radrv.services.access import USERS, access_control, service_rules, write_credentials  # noqa: E402


def test_only_a_topics_publisher_may_put_it() -> None:
    """Generated, not written: the put rules of every service are exactly its key-table outputs
    (and its own heartbeat and dependency keys)."""
    for topic, publisher in keys.PUBLISHER.items():
        for user in USERS[:-1]:  # the recorder puts nothing
            [put] = [r for r in service_rules(user) if r["id"] == f"{user}-put"]
            assert (keys.key("*", topic) in put["key_exprs"]) == (user == publisher), (topic, user)
    acl = access_control()
    assert acl["default_permission"] == "deny" and {s["id"] for s in acl["subjects"]} == set(USERS)


class Secured:
    """A router with the generated rules and fresh credentials; sessions as any user."""

    def __init__(self, tmp_path: Path) -> None:
        self.files = write_credentials(tmp_path / "credentials")
        self.endpoint = free_tcp_endpoint()
        self.router = Router([self.endpoint], users=tmp_path / "credentials" / "users.txt",
                             access=access_control()).open()
        self.sessions: list[Any] = []

    def session(self, user: str | None, password: str | None = None) -> Any:
        credentials = None if user is None else (user, password or self.password(user))
        s = zenoh.open(zenoh_config("client", [self.endpoint], credentials=credentials))
        self.sessions.append(s)
        return s

    def password(self, user: str) -> str:
        credentials = read_credentials(self.files[user])
        assert credentials is not None and credentials[0] == user
        return credentials[1]

    def close(self) -> None:
        for s in self.sessions:
            s.close()
        self.router.close()


@pytest.fixture
def secured(tmp_path: Path) -> Any:
    s = Secured(tmp_path)
    yield s
    s.close()


def test_no_credentials_or_wrong_ones_cannot_connect(secured: Secured) -> None:
    for user, password in ((None, None), ("adapter", "guessed"), ("stranger", "x")):
        with pytest.raises(zenoh.ZError):
            secured.session(user, password)


def test_another_services_credentials_cannot_command_the_robot_nor_pose_as_the_adapter(
        secured: Secured) -> None:
    controller = secured.session("controller")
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
    adapter, observer = secured.session("adapter"), secured.session("observer")
    time.sleep(0.5)
    observer.put(keys.key("r1", keys.COMMAND), b"rogue abort")  # refused by the router
    fake = observer.liveliness().declare_token(keys.alive("r1", "adapter"))  # likewise
    time.sleep(0.5)
    adapter.put(keys.key("r1", keys.COMMAND), b"from the adapter")
    token = adapter.liveliness().declare_token(keys.alive("r1", "adapter"))
    time.sleep(1.0)
    with lock:
        assert got == [b"from the adapter"]
        assert seen == [f"SampleKind.PUT:{keys.alive('r1', 'adapter')}"]  # the real adapter's, once
    token.undeclare()
    fake.undeclare()


@contextlib.contextmanager
def secure_up(tmp_path: Path, *args: str) -> Iterator[tuple[Any, str]]:
    """``radrv up --secure ARGS`` with every service alive; a session as the recorder's user, and
    the endpoint. Stopped (SIGTERM) however the test ends."""
    from radrv.cli.up import PER_ROBOT_SERVICES
    from radrv.runtime.supervise import live_tokens

    endpoint, state = free_tcp_endpoint(), tmp_path / "state"
    proc = subprocess.Popen([sys.executable, "-m", "radrv.cli", "up", "--secure", "--listen", endpoint,
                             "--state-dir", str(state), "--log-dir", str(tmp_path / "logs"), *args],
                            stderr=subprocess.DEVNULL)
    session = None
    try:
        deadline = time.monotonic() + 60
        while session is None:
            try:
                credentials = read_credentials(state / "credentials" / "recorder.credentials")
                session = zenoh.open(zenoh_config("client", [endpoint], credentials=credentials))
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
    commands flow, the controller takes the adapter's commands); a stranger cannot connect."""
    from radrv.runtime.messages import ControllerState, decode

    # paper-guard: the robot goes to nominal speed, so the controller's state changes with commands
    with secure_up(tmp_path, "--config", "paper-guard") as (session, endpoint):
        heard: dict[str, list[bytes]] = {}
        subs = [session.declare_subscriber(keys.key("r1", t), lambda s: heard.setdefault(
            str(s.key_expr), []).append(s.payload.to_bytes())) for t in
                (keys.ESTIMATE, keys.VERDICT, keys.COMMAND, keys.CONTROLLER_STATE)]
        time.sleep(12.0)
        for topic in (keys.ESTIMATE, keys.VERDICT, keys.COMMAND):
            assert heard.get(keys.key("r1", topic)), f"nothing on {topic}"
        states = [decode(p, ControllerState) for p in heard.get(keys.key("r1", keys.CONTROLLER_STATE), [])]
        assert any(s.command_seq >= 0 for s in states), "the controller never took a command"
        with pytest.raises(zenoh.ZError):
            zenoh.open(zenoh_config("client", [endpoint]))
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
