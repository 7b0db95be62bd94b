"""The generic Zenoh service runner, driven over real loopback sockets with tiny processors."""

from __future__ import annotations

import io
import json
import threading
import time
from collections.abc import Callable
from typing import Any

import pytest

zenoh = pytest.importorskip("zenoh", reason="eclipse-zenoh is needed for the service runner")

from radrv.runtime import keys  # noqa: E402
from radrv.runtime.messages import (  # noqa: E402
    HEARTBEAT_S,
    TaggedEvent,
    Vector3,
    Wrench,
    decode,
    digest,
    encode,
)
from radrv.runtime.processor import Job, Output, Processor, Topic  # noqa: E402
from radrv.runtime.router import free_tcp_endpoint  # noqa: E402
from radrv.runtime.service import (  # noqa: E402
    QUERY_WAIT_S,
    Log,
    ScaledClock,
    ServiceRunner,
    describe_rejection,
    query_state,
    zenoh_config,
)

ROBOT = "t1"


class Tagger(Processor):
    """Turns each wrench into an event carrying its force x, so order and content can be checked."""

    name = "tagger"
    inputs: tuple[Topic, ...] = (keys.WRENCH,)

    def __init__(self, fail_on: float | None = None, delay_s: float = 0.0,
                 tick_period_s: float | None = None) -> None:
        self.seen: list[float] = []
        self.ticks: list[int] = []
        self.fail_on = fail_on
        self.delay_s = delay_s
        self.tick_period_s = tick_period_s
        self.threads: set[str] = set()

    def handle(self, topic: Topic, msg: Any) -> list[Output]:
        self.threads.add(threading.current_thread().name)
        if msg.force.x == self.fail_on:
            raise RuntimeError("boom")
        time.sleep(self.delay_s)
        self.seen.append(msg.force.x)
        return [(keys.EVENT, TaggedEvent(robot=msg.robot, stamp_ns=msg.stamp_ns, kind="tagged",
                                         source="force", value=msg.force.x))]

    def tick(self, now_ns: int) -> list[Output]:
        self.ticks.append(now_ns)
        return []

    def snapshot(self) -> dict[str, Any]:
        return {"seen": len(self.seen), "last": self.seen[-1] if self.seen else None}


def wrench(x: float, robot: str = ROBOT) -> bytes:
    zero = Vector3(0.0, 0.0, 0.0)
    return encode(Wrench(robot=robot, stamp_ns=int(x * 1000), force=Vector3(x, 0.0, 0.0), torque=zero))


def wait_for(cond: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


def start(proc: Tagger, endpoint: str, **kw: Any) -> tuple[ServiceRunner, io.StringIO]:
    logs = io.StringIO()
    runner = ServiceRunner(proc, ROBOT, connect=[endpoint], log=Log(proc.name, ROBOT, logs), **kw)
    runner.start()
    return runner, logs


def collect(client: Any, topic: Topic) -> list[Any]:
    got: list[Any] = []
    client.declare_subscriber(keys.key(ROBOT, topic), lambda s: got.append(
        (str(s.encoding), decode(s.payload.to_bytes(), TaggedEvent))))
    return got


def test_handles_in_order_on_one_worker_and_publishes_json(endpoint: str, client: Any) -> None:
    proc = Tagger(delay_s=0.001)  # slower than the burst: the queue, not Zenoh's thread, absorbs it
    runner, _ = start(proc, endpoint)
    got = collect(client, keys.EVENT)
    time.sleep(0.3)
    pub = client.declare_publisher(keys.key(ROBOT, keys.WRENCH))
    for i in range(200):
        pub.put(wrench(float(i)))
    assert wait_for(lambda: len(got) == 200)
    runner.stop()
    assert [m.value for _, m in got] == [float(i) for i in range(200)]
    assert {enc for enc, _ in got} == {"application/json"}
    assert proc.threads == {"tagger-worker"}
    assert runner.counters.handled["sensor/wrench"] == 200
    assert runner.counters.published["observer/event"] == 200


def test_rejects_bad_messages_with_key_field_reason_and_keeps_running(endpoint: str, client: Any) -> None:
    proc = Tagger()
    runner, logs = start(proc, endpoint)
    time.sleep(0.3)
    key = keys.key(ROBOT, keys.WRENCH)
    bad_type = wrench(1.0).replace(b'"x":1.0', b'"x":"heavy"')
    client.put(key, b"{not json")
    client.put(key, bad_type)
    client.put(key, b'{"robot":"t1"}')
    client.put(key, wrench(2.0, robot="other"))
    client.put(key, wrench(2.5).replace(b'"stamp_ns":2500', b'"stamp_ns":-1'))  # out of range
    client.put(key, wrench(3.0))
    assert wait_for(lambda: proc.seen == [3.0])
    runner.stop()
    assert runner.counters.rejected["sensor/wrench"] == 5
    records = [json.loads(line) for line in logs.getvalue().splitlines()]
    rejected = [r for r in records if r["event"] == "rejected"]
    assert [r["field"] for r in rejected] == ["", "force.x", "stamp_ns", "robot", "stamp_ns"]
    assert all(r["key"] == key and r["reason"] for r in rejected)
    assert "Expected float, got str" in rejected[1]["reason"]
    assert rejected[4]["reason"] == "Expected int >= 0"


def test_handler_failure_is_counted_not_fatal(endpoint: str, client: Any) -> None:
    proc = Tagger(fail_on=1.0)
    runner, logs = start(proc, endpoint)
    time.sleep(0.3)
    for x in (1.0, 2.0):
        client.put(keys.key(ROBOT, keys.WRENCH), wrench(x))
    assert wait_for(lambda: proc.seen == [2.0])
    runner.stop()
    assert runner.counters.errors == 1
    assert "RuntimeError: boom" in logs.getvalue()


def test_queryable_and_liveliness(endpoint: str, client: Any) -> None:
    proc = Tagger()
    runner, _ = start(proc, endpoint)
    events: list[bytes] = []
    sub = client.declare_subscriber(keys.key(ROBOT, keys.EVENT),
                                    lambda s: events.append(s.payload.to_bytes()))
    time.sleep(0.3)
    client.put(keys.key(ROBOT, keys.WRENCH), wrench(7.0))
    assert wait_for(lambda: proc.seen == [7.0] and len(events) == 1)
    state = query_state(client, ROBOT, "tagger")
    assert state == {"service": "tagger", "robot": ROBOT,
                     "counters": {"received": {keys.key(ROBOT, keys.WRENCH): 1},
                                  "handled": {"sensor/wrench": 1}, "rejected": {}, "dropped": {},
                                  "published": {"observer/event": 1}, "errors": 0, "ticks": 0},
                     "snapshot": {"seen": 1, "last": 7.0},
                     # which samples the state is after: what was sent and what was received
                     "last_input": {keys.key(ROBOT, keys.WRENCH): digest(wrench(7.0))},
                     "last_output": {keys.key(ROBOT, keys.EVENT): digest(events[0])}, "in_flight": 0,
                     "replica": "", "released": False}
    sub.undeclare()
    alive = [str(r.ok.key_expr) for r in client.liveliness().get(keys.alive(ROBOT, "*"), timeout=2)]
    assert alive == [keys.alive(ROBOT, "tagger")]
    runner.stop()
    assert wait_for(lambda: not list(client.liveliness().get(keys.alive(ROBOT, "*"), timeout=1)))


def test_ticks_periodically_with_the_runner_clock(endpoint: str) -> None:
    proc = Tagger(tick_period_s=0.02)
    fake_now = iter(range(10**9, 10**10, 10**6))
    reads: list[int] = []

    class FakeClock(ScaledClock):
        def __call__(self) -> int:
            reads.append(next(fake_now))
            return reads[-1]

    runner, _ = start(proc, endpoint, clock=FakeClock())
    assert wait_for(lambda: len(proc.ticks) >= 5)
    runner.stop()
    # each tick gets a fresh reading of the runner's clock (heartbeats read it too)
    assert proc.ticks == sorted(set(proc.ticks)) and set(proc.ticks) <= set(reads)


def test_describe_rejection_names_field_and_reason() -> None:
    import msgspec

    with pytest.raises(msgspec.ValidationError) as err:
        decode(wrench(1.0).replace(b'"z":0.0}', b'"z":null}', 1), Wrench)
    assert describe_rejection(err.value) == ("force.z", "Expected float, got null")


def test_listen_makes_a_peer_that_clients_reach_directly() -> None:
    endpoint = free_tcp_endpoint()
    proc = Tagger()
    runner = ServiceRunner(proc, ROBOT, listen=[endpoint], log=Log(proc.name, ROBOT, io.StringIO()))
    runner.start()
    try:
        assert runner.mode == "peer"
        session = zenoh.open(zenoh_config("client", [endpoint]))  # no router anywhere
        try:
            time.sleep(0.3)
            session.put(keys.key(ROBOT, keys.WRENCH), wrench(5.0))
            assert wait_for(lambda: proc.seen == [5.0])
            assert query_state(session, ROBOT, "tagger")["snapshot"]["last"] == 5.0
        finally:
            session.close()
    finally:
        runner.stop()


class SlowTagger(Tagger):
    """Hands a follow-up event per wrench to the runner as offloadable work (fails on x == 13)."""

    def __init__(self) -> None:
        super().__init__()
        self.waiting: list[Any] = []
        self.job_threads: set[str] = set()

    def handle(self, topic: Topic, msg: Any) -> list[Output]:
        out = super().handle(topic, msg)
        self.waiting.append(msg)
        return out

    def offload(self) -> list[Job]:
        jobs, self.waiting = [lambda m=m: self.follow_up(m) for m in self.waiting], []
        return jobs

    def follow_up(self, msg: Any) -> list[Output]:
        self.job_threads.add(threading.current_thread().name)
        if msg.force.x == 13.0:
            raise RuntimeError("no follow-up")
        return [(keys.EVENT, TaggedEvent(robot=msg.robot, stamp_ns=msg.stamp_ns, kind="followed",
                                         source="force", value=msg.force.x))]


def sent_wrenches(proc: Tagger, endpoint: str, client: Any,
                  n: int) -> tuple[ServiceRunner, io.StringIO, list[Any]]:
    """``proc`` running, sent wrenches 0 .. n-1 by the test's client, which hears its events."""
    runner, logs = start(proc, endpoint)
    got = collect(client, keys.EVENT)
    time.sleep(0.3)
    pub = client.declare_publisher(keys.key(ROBOT, keys.WRENCH))
    for i in range(n):
        pub.put(wrench(float(i)))
    return runner, logs, got


def test_offloaded_work_runs_off_the_worker_and_is_published_in_order(endpoint: str, client: Any) -> None:
    proc = SlowTagger()
    runner, logs, got = sent_wrenches(proc, endpoint, client, 50)
    assert wait_for(lambda: len(got) == 99)
    runner.stop()
    followed = [m.value for _, m in got if m.kind == "followed"]
    assert followed == [float(i) for i in range(50) if i != 13]
    assert proc.threads == {"tagger-worker"} and proc.job_threads == {"tagger-offload"}
    assert runner.counters.errors == 1 and "offload_failed" in logs.getvalue()
    assert runner.counters.published["observer/event"] == 99


class GatedTagger(SlowTagger):
    """Its offloaded follow-ups wait until the test opens the gate."""

    def __init__(self) -> None:
        super().__init__()
        self.gate = threading.Event()

    def follow_up(self, msg: Any) -> list[Output]:
        self.gate.wait(10)
        return super().follow_up(msg)


def test_a_state_query_waits_for_offloaded_work_in_flight(endpoint: str, client: Any) -> None:
    """A snapshot a replay can start from has no work in flight: the query waits for it, and after
    QUERY_WAIT_S is answered anyway, saying so."""
    proc = GatedTagger()
    runner, _ = start(proc, endpoint)
    got = collect(client, keys.EVENT)
    time.sleep(0.3)
    client.put(keys.key(ROBOT, keys.WRENCH), wrench(5.0))
    assert wait_for(lambda: len(got) == 1)  # the immediate event; the follow-up waits at the gate
    held = query_state(client, ROBOT, "tagger", timeout_s=QUERY_WAIT_S + 2)
    assert held is not None and held["in_flight"] == 1
    assert held["counters"]["published"] == {"observer/event": 1}
    answer: dict[str, Any] = {}
    asker = threading.Thread(target=lambda: answer.update(query_state(client, ROBOT, "tagger") or {}))
    asker.start()
    time.sleep(0.3)
    proc.gate.set()
    asker.join(5)
    runner.stop()
    assert answer["in_flight"] == 0 and answer["counters"]["published"] == {"observer/event": 2}
    assert answer["last_output"] == {keys.key(ROBOT, keys.EVENT): digest(encode(got[-1][1]))}


class HeldTagger(SlowTagger):
    """Its offloaded follow-ups wait on what it holds, which only ``close`` lets go of (as the
    verifier's wait on a statistics child that a busy machine starves)."""

    def __init__(self) -> None:
        super().__init__()
        self.held = threading.Event()
        self.started: list[float] = []

    def follow_up(self, msg: Any) -> list[Output]:
        self.started.append(msg.force.x)
        if not self.held.wait(30):
            return super().follow_up(msg)
        raise RuntimeError("released by close")

    def close(self) -> None:
        self.held.set()


def test_stopping_drops_offloaded_work_not_started_and_closes_before_waiting_for_the_rest(
        endpoint: str, client: Any) -> None:
    """At stop, the follow-ups would never be published: those still queued are not run, and the
    one in hand is let go by ``close`` instead of being waited for."""
    proc = HeldTagger()
    runner, logs, got = sent_wrenches(proc, endpoint, client, 5)
    assert wait_for(lambda: len(got) == 5 and proc.started == [0.0])
    runner.stop()
    assert runner._helper is not None and not runner._helper.is_alive()  # let go, not timed out
    assert proc.started == [0.0] and proc.job_threads == set()
    stopped = [json.loads(line) for line in logs.getvalue().splitlines()][-1]
    assert stopped["event"] == "stopped" and stopped["offload_dropped"] == 4


class Merger(Processor):
    """The observer's inputs, one history: the order in which force samples and controller states
    arrived."""

    name = "merger"
    inputs: tuple[Topic, ...] = (keys.WRENCH, keys.TRAJECTORY, keys.UTTERANCE, keys.CONTROLLER_STATE)

    def __init__(self) -> None:
        self.order: list[int] = []

    def handle(self, topic: Topic, msg: Any) -> list[Output]:
        self.order.append(msg.stamp_ns)
        return []


def test_inputs_of_one_publisher_keep_their_order_across_subscriptions(endpoint: str, client: Any) -> None:
    """Samples of one publisher on the observer's inputs reach the processor in the order they were
    sent (it needs force and controller state so); other keys never arrive."""
    import random

    from radrv.runtime.messages import ControllerState

    proc = Merger()
    runner, _ = start(proc, endpoint)
    time.sleep(0.3)
    block = zenoh.CongestionControl.BLOCK
    pubs = {t: client.declare_publisher(keys.key(ROBOT, t), congestion_control=block)
            for t in (keys.WRENCH, keys.CONTROLLER_STATE, keys.EVENT)}
    rng = random.Random(4)
    n, sent_inputs = 20_000, []
    for i in range(n):
        r = rng.random()
        if r < 0.8:
            zero = Vector3(0.0, 0.0, 0.0)
            pubs[keys.WRENCH].put(encode(Wrench(robot=ROBOT, stamp_ns=i, force=zero, torque=zero)))
            sent_inputs.append(i)
        elif r < 0.9:
            pubs[keys.CONTROLLER_STATE].put(encode(ControllerState(
                robot=ROBOT, stamp_ns=i, mode="nominal", episode=0, speed_scale=1.0, force_limit_n=30.0)))
            sent_inputs.append(i)
        else:  # published by the same session, but not an input: never delivered to this service
            pubs[keys.EVENT].put(b"{}")
    assert wait_for(lambda: len(proc.order) == len(sent_inputs), timeout_s=30)
    runner.stop()
    assert proc.order == sent_inputs
    assert set(runner.counters.received) == {keys.key(ROBOT, t) for t in (keys.WRENCH, keys.CONTROLLER_STATE)}
    assert sum(runner.counters.received.values()) == len(sent_inputs)


class Remembering(Tagger):
    """A tagger whose count of seen samples survives a restart."""

    def restore(self, snapshot: dict[str, Any]) -> None:
        self.seen = [float(x) for x in snapshot["all"]]

    def snapshot(self) -> dict[str, Any]:
        return {"all": self.seen}


def test_a_state_file_is_restored_at_start_and_written_at_stop(endpoint: str, client: Any,
                                                              tmp_path: Any) -> None:
    from radrv.errors import RadrvError

    path = tmp_path / "state.json"
    first = Remembering()
    runner, _ = start(first, endpoint, state_file=path)
    time.sleep(0.3)
    for x in (1.0, 2.0):
        client.put(keys.key(ROBOT, keys.WRENCH), wrench(x))
    assert wait_for(lambda: first.seen == [1.0, 2.0])
    runner.stop()
    assert json.loads(path.read_text()) == {"all": [1.0, 2.0]}
    second = Remembering()
    runner, _ = start(second, endpoint, state_file=path)
    runner.stop()
    assert second.seen == [1.0, 2.0]
    path.write_text('{"none": 1}')
    with pytest.raises(RadrvError, match=f"state file {path}: cannot restore the tagger's state: no 'all'"):
        ServiceRunner(Remembering(), ROBOT, connect=[endpoint], state_file=path)
    with pytest.raises(RadrvError, match="the tagger keeps no state to restore"):
        ServiceRunner(Tagger(), ROBOT, connect=[endpoint], state_file=path)


def test_a_second_service_of_the_same_name_for_the_same_robot_is_refused(endpoint: str) -> None:
    from radrv.errors import RadrvError

    first, _ = start(Tagger(), endpoint)
    try:
        time.sleep(0.3)
        second = ServiceRunner(Tagger(), ROBOT, connect=[endpoint], log=Log("tagger", ROBOT, io.StringIO()))
        with pytest.raises(RadrvError, match=r"the tagger of robot t1 is already running"):
            second.start()
        other_robot = ServiceRunner(Tagger(), "t2", connect=[endpoint],
                                    log=Log("tagger", "t2", io.StringIO()))
        other_robot.start()  # the same service for another robot is no double
        other_robot.stop()
    finally:
        first.stop()


class Watching(Tagger):
    """Follows the liveliness of the tagger of its robot."""

    name = "watcher"
    watches = ("tagger",)

    def __init__(self) -> None:
        super().__init__()
        self.heard: list[tuple[str, bool]] = []

    def dependency(self, service: str, alive: bool, now_ns: int, why: str = "liveliness") -> list[Output]:
        self.heard.append((service, alive))
        return [(keys.EVENT, TaggedEvent(robot=ROBOT, stamp_ns=now_ns, kind=f"{service}_{alive}",
                                         source="controller"))]


def test_a_watched_services_liveliness_reaches_the_processor_and_is_logged(endpoint: str,
                                                                          client: Any) -> None:
    tagger, _ = start(Tagger(), endpoint)
    time.sleep(0.3)
    proc = Watching()
    got = collect(client, keys.EVENT)
    runner, logs = start(proc, endpoint)
    try:
        assert wait_for(lambda: proc.heard == [("tagger", True)])  # alive before: seen at start
        tagger.stop()
        assert wait_for(lambda: proc.heard == [("tagger", True), ("tagger", False)])
        assert wait_for(lambda: [e.kind for _, e in got] == ["tagger_True", "tagger_False"])
        events = [json.loads(line)["event"] for line in logs.getvalue().splitlines()]
        assert "dependency_alive" in events and "dependency_lost" in events
    finally:
        runner.stop()


class Stuck(Tagger):
    """Its worker blocks on a wrench with force x = 99 until the test opens the gate."""

    def __init__(self) -> None:
        super().__init__()
        self.gate = threading.Event()

    def handle(self, topic: Topic, msg: Any) -> list[Output]:
        if msg.force.x == 99.0:
            self.gate.wait(10)
        return super().handle(topic, msg)


class WatchingBeats(Watching):
    """Follows the tagger's heartbeats too."""

    stale_after_s = 0.5

    def __init__(self) -> None:
        super().__init__()
        self.why: list[tuple[float, str]] = []

    def dependency(self, service: str, alive: bool, now_ns: int, why: str = "liveliness") -> list[Output]:
        self.why.append((time.monotonic(), why))
        return super().dependency(service, alive, now_ns, why)


def test_a_stuck_worker_in_a_live_process_is_lost_by_its_heartbeat(endpoint: str, client: Any) -> None:
    """Its liveliness token stays (Zenoh's own threads keep the session), its heartbeats stop: lost
    after stale_after_s, with the reason; back when it works again."""
    stuck = Stuck()
    tagger, _ = start(stuck, endpoint)
    proc = WatchingBeats()
    runner, logs = start(proc, endpoint)
    try:
        assert wait_for(lambda: proc.heard == [("tagger", True)])
        time.sleep(0.5)  # heartbeats flowing: nothing is stale
        assert proc.heard == [("tagger", True)]
        client.put(keys.key(ROBOT, keys.WRENCH), wrench(99.0))
        blocked_at = time.monotonic()
        assert wait_for(lambda: len(proc.heard) == 2, timeout_s=5.0)
        lost_at, why = proc.why[-1]
        assert proc.heard[-1] == ("tagger", False) and why.startswith("stale: no heartbeat for")
        assert 0.5 - HEARTBEAT_S <= lost_at - blocked_at < 2.0  # silent since its last beat
        assert keys.alive(ROBOT, "tagger") in {str(r.ok.key_expr) for r in client.liveliness().get(
            keys.alive(ROBOT, "*"), timeout=2) if r.ok is not None}  # its process lives
        stuck.gate.set()
        assert wait_for(lambda: proc.heard[-1] == ("tagger", True), timeout_s=2.0)
        lost = [json.loads(line) for line in logs.getvalue().splitlines()
                if json.loads(line)["event"] == "dependency_lost"]
        assert [r["why"][:6] for r in lost] == ["stale:"]
    finally:
        stuck.gate.set()
        runner.stop()
        tagger.stop()


def test_a_key_flooded_beyond_the_queue_bound_is_dropped_and_counted(endpoint: str, client: Any,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    from radrv.runtime import service

    monkeypatch.setattr(service, "MAX_QUEUED", 5)
    stuck = Stuck()
    runner, logs = start(stuck, endpoint)
    try:
        time.sleep(0.3)
        client.put(keys.key(ROBOT, keys.WRENCH), wrench(99.0))  # the worker blocks on it
        assert wait_for(lambda: runner.counters.received[keys.key(ROBOT, keys.WRENCH)] == 1)
        time.sleep(0.1)
        for i in range(20):
            client.put(keys.key(ROBOT, keys.WRENCH), wrench(float(i)))
        assert wait_for(lambda: runner.counters.received[keys.key(ROBOT, keys.WRENCH)] == 21)
        stuck.gate.set()
        assert wait_for(lambda: stuck.seen[-1:] == [4.0])
        assert stuck.seen == [99.0, 0.0, 1.0, 2.0, 3.0, 4.0]  # the first five waited, the rest dropped
        assert runner.counters.dropped == {keys.key(ROBOT, keys.WRENCH): 15}
        assert wait_for(lambda: '"event": "dropped"' in logs.getvalue(), timeout_s=3.0)
    finally:
        stuck.gate.set()
        runner.stop()


def test_values_that_parse_but_should_not_are_refused_and_logged_in_excerpts() -> None:
    """An unknown schema version, a stamp beyond 64 bits, a 5 MB utterance, a 100 KB payload: each
    refused with its field, none handled, no log record longer than a bounded excerpt."""
    from radrv.runtime.messages import MAX_PAYLOAD, Utterance

    logs = io.StringIO()
    runner = ServiceRunner(Tagger(), ROBOT, log=Log("tagger", ROBOT, logs))
    key = keys.key(ROBOT, keys.WRENCH)
    good = wrench(1.0)
    cases = {
        "v": good.replace(b'"v":1', b'"v":2'),
        "stamp_ns": good.replace(b'"stamp_ns":1000', b'"stamp_ns":1180591620717411303424'),  # 2**70
        "": good + b" " * MAX_PAYLOAD,  # too large, refused before decoding
        "frame_id": good.replace(b'"frame_id":""', b'"frame_id":"' + b"x" * 300 + b'"'),
    }
    for payload in cases.values():
        assert runner.handle_payload(key, payload) == []
    for text in ("ouch " * 1_000_000, "ouch " * 2_000):  # 5 MB: too large; 10 KB: too long a text
        chat = encode(Utterance(robot=ROBOT, stamp_ns=1, text=text))
        assert runner.handle_payload(keys.key(ROBOT, keys.UTTERANCE), chat) == []
    rejected = [json.loads(line) for line in logs.getvalue().splitlines()]
    assert [r["field"] for r in rejected] == [*cases, "", "text"]
    assert "exceeds" in rejected[2]["reason"] and "exceeds" in rejected[4]["reason"]
    assert all(len(line) < 1000 for line in logs.getvalue().splitlines())
    assert runner.counters.handled == {}


def test_a_flood_of_bad_input_is_counted_whole_but_logged_sparingly() -> None:
    from radrv.runtime.service import LOG_EVERY, LOG_FIRST

    logs = io.StringIO()
    runner = ServiceRunner(Tagger(), ROBOT, log=Log("tagger", ROBOT, logs))
    for _ in range(2 * LOG_EVERY):
        assert runner.handle_payload(keys.key(ROBOT, keys.WRENCH), b"not json") == []
    assert runner.counters.rejected["sensor/wrench"] == 2 * LOG_EVERY
    lines = [json.loads(line) for line in logs.getvalue().splitlines()]
    assert [r["count"] for r in lines] == [*range(1, LOG_FIRST + 1), LOG_EVERY, 2 * LOG_EVERY]
