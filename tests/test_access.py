"""Access control made from the key table, enforced by a real router: strangers cannot connect, and
a service's credentials let it do only its own part (``radrv.services.access``)."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import pytest

zenoh = pytest.importorskip("zenoh", reason="the router enforces the rules")

from radrv.runtime import keys  # noqa: E402
from radrv.runtime.router import Router, free_tcp_endpoint  # noqa: E402
from radrv.runtime.service import zenoh_config  # noqa: E402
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
        credentials = None if user is None else (user, password or self.files[user].read_text())
        s = zenoh.open(zenoh_config("client", [self.endpoint], credentials=credentials))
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
