"""One message stamped ten years ahead on each input key of a running ``radrv up``: every service
refuses it by its own clock, so the adapter keeps re-issuing on time, the observer keeps tracking,
and the controller still goes safe when the adapter is killed."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import msgspec
import pytest

zenoh = pytest.importorskip("zenoh", reason="radrv up runs the services over Zenoh")

from radrv.record.reader import Recording  # noqa: E402
from radrv.runtime import keys  # noqa: E402
from radrv.runtime.messages import TOPIC_TYPES, ControllerState, Message, decode, encode  # noqa: E402
from upsession import log_of, records, up_session  # noqa: E402

SESSION = Path(__file__).parent / "data" / "sessions" / "snag_hri.mcap"
TEN_YEARS_NS = 10 * 365 * 86400 * 10**9
# who takes each input key (the services' declared inputs)
RECEIVER = {keys.WRENCH: "observer", keys.TRAJECTORY: "observer", keys.UTTERANCE: "observer",
            keys.CONTROLLER_STATE: "observer", keys.EVENT: "adapter", keys.TRANSITION: "estimator",
            keys.ESTIMATE: "verifier", keys.VERDICT: "adapter", keys.COMMAND: "controller"}


def one_of_each() -> dict[tuple[str, str], Message]:
    """A well-formed recorded message of every input key."""
    found: dict[tuple[str, str], Message] = {}
    with Recording(SESSION) as rec:
        for _s, channel, message in rec.messages():
            topic = keys.parse(channel.topic)[1]
            if topic in RECEIVER and topic not in found:
                found[topic] = decode(message.data, TOPIC_TYPES[topic])
    assert set(found) == set(RECEIVER)
    return found


class Heard:
    """Arrival times of the robot's commands, transitions and controller states."""

    def __init__(self, session: Any) -> None:
        self.lock = threading.Lock()
        self.got: list[tuple[float, tuple[str, str], Any]] = []
        self.subs = [session.declare_subscriber(keys.key("r1", t), self._on(t))
                     for t in (keys.COMMAND, keys.TRANSITION, keys.CONTROLLER_STATE)]

    def _on(self, topic: tuple[str, str]) -> Any:
        def callback(sample: Any) -> None:
            msg = decode(sample.payload.to_bytes(), TOPIC_TYPES[topic])
            with self.lock:
                self.got.append((time.monotonic(), topic, msg))
        return callback

    def since(self, t: float, topic: tuple[str, str]) -> list[tuple[float, Any]]:
        with self.lock:
            return [(at, m) for at, tp, m in self.got if at >= t and tp == topic]


def test_one_far_future_stamp_per_key_moves_no_clock(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    rogue = one_of_each()
    with up_session(tmp_path, "--scenario", "snag_prone", "--config", "paper-guard") as up:
        heard = Heard(up.session)
        time.sleep(3.0)
        future = time.time_ns() + TEN_YEARS_NS
        for topic, msg in rogue.items():
            up.session.put(keys.key("r1", topic), encode(msgspec.structs.replace(msg, robot="r1",
                                                                                 stamp_ns=future)))
        sent = time.monotonic()
        time.sleep(8.0)
        commands = [(at, m) for at, m in heard.since(sent + 1.0, keys.COMMAND) if at <= sent + 8.0]
        # re-issued every reissue_s (0.4 s) as before: about 17 in these 7 s, stamped now, not in 2036
        assert len(commands) >= 12, [m.reason for _, m in commands]
        assert all(abs(m.stamp_ns - time.time_ns()) < 30e9 for _, m in commands)
        assert heard.since(sent + 1.0, keys.TRANSITION), "the observer stopped tracking"
        for topic, service in RECEIVER.items():
            refused = [r for r in records(log_of(tmp_path / "logs", service))
                       if r["event"] == "rejected" and r["field"] == "stamp_ns"
                       and r["key"] == keys.key("r1", topic)]
            assert len(refused) == 1 and "s ahead" in refused[0]["reason"], (topic, service)
        observer_log = records(log_of(tmp_path / "logs", "observer"))
        assert not [r for r in observer_log if r["event"] == "handler_failed"]
        killed = time.monotonic()
        os.kill(up.pids()["adapter[all]"], signal.SIGKILL)
        time.sleep(1.0)
        # until up restarts it (after 0.5 s), the controller runs on no command
        after: list[ControllerState] = [m for at, m in heard.since(killed + 0.1, keys.CONTROLLER_STATE)
                                        if at < killed + 0.5]
        assert all(m.mode != "nominal" and m.command_seq == -1 for m in after), after
        controller_log = records(log_of(tmp_path / "logs", "controller"))
        assert [r["dependency"] for r in controller_log if r["event"] == "dependency_lost"] == ["adapter"]
