"""Recording and replaying over real Zenoh sockets on loopback: nothing lost, crash recovery, replay."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

zenoh = pytest.importorskip("zenoh", reason="eclipse-zenoh is needed to record and replay")

from radrv.record.reader import Recording  # noqa: E402
from radrv.record.writer import SessionWriter  # noqa: E402
from radrv.runtime import keys  # noqa: E402
from radrv.runtime.messages import Utterance, Vector3, Wrench, decode, encode  # noqa: E402

RADRV = [sys.executable, "-c", "import sys; from radrv.cli import main; sys.exit(main())"]


def _publishers(session: Any, robots: list[str]) -> list[Any]:
    return [session.declare_publisher(keys.key(r, keys.WRENCH), reliability=zenoh.Reliability.RELIABLE,
                                      congestion_control=zenoh.CongestionControl.BLOCK) for r in robots]


def _await_subscriber(pubs: list[Any], timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not all(p.matching_status.matching for p in pubs):
        assert time.monotonic() < deadline, "the recorder never subscribed"
        time.sleep(0.05)


def _sample(robot: str, k: int, stamp_ns: int) -> bytes:
    return encode(Wrench(robot=robot, stamp_ns=stamp_ns, force=Vector3(float(k), 0.0, 0.0),
                         torque=Vector3(0.0, 0.0, 0.0)))


def _publish_at(pubs: list[Any], robots: list[str], rate_hz: float, n: int) -> list[int]:
    """``n`` rounds at ``rate_hz``, one sample per robot each; returns each round's wall time (ns)."""
    sent = []
    t0 = time.monotonic()
    for k in range(n):
        stamp = time.time_ns()
        for robot, pub in zip(robots, pubs, strict=True):
            pub.put(_sample(robot, k, stamp))
        sent.append(stamp)
        delay = t0 + (k + 1) / rate_hz - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    return sent


def test_rated_load_reaches_the_file_whole_and_in_order(tmp_path: Path, endpoint: str, client: Any) -> None:
    """1 kHz force for each of 10 robots: every sample is in the file, in order, with its stamp."""
    out = tmp_path / "load.mcap"
    rec = subprocess.Popen([*RADRV, "record", "-o", str(out), "--connect", endpoint], stderr=subprocess.PIPE)
    robots = [f"r{i}" for i in range(10)]
    pubs = _publishers(client, robots)
    try:
        _await_subscriber(pubs)
        sent = _publish_at(pubs, robots, 1000.0, 1500)
        time.sleep(0.5)
    finally:
        rec.send_signal(signal.SIGINT)
        _, err = rec.communicate(timeout=30)
    assert rec.returncode == 0, err.decode()
    with Recording(out) as r:
        per_robot: dict[str, list[tuple[int, float, int]]] = {}
        for _s, _ch, m in r.messages(topics=[keys.key(robot, keys.WRENCH) for robot in robots]):
            w = decode(m.data, Wrench)
            per_robot.setdefault(w.robot, []).append((m.sequence, w.force.x, m.publish_time))
        assert r.metadata()["session"]["keys"] == "rad/**"
    assert sorted(per_robot) == robots
    for robot in robots:
        got = per_robot[robot]
        assert [s for s, _, _ in got] == list(range(1, 1501)), robot
        assert [x for _, x, _ in got] == [float(k) for k in range(1500)], robot
        assert [p for _, _, p in got] == sent, robot


def test_sigkilled_recorder_loses_only_the_last_second(tmp_path: Path, endpoint: str, client: Any) -> None:
    out = tmp_path / "killed.mcap"
    rec = subprocess.Popen([*RADRV, "record", "-o", str(out), "--connect", endpoint],
                           stderr=subprocess.DEVNULL)
    robots = ["r1"]
    pubs = _publishers(client, robots)
    try:
        _await_subscriber(pubs)
        sent = _publish_at(pubs, robots, 1000.0, 2500)
        killed_at = time.time_ns()
        rec.kill()
    finally:
        rec.wait(10)
    fixed = tmp_path / "fixed.mcap"
    got = subprocess.run([*RADRV, "recover", str(out), "-o", str(fixed)], capture_output=True, text=True)
    assert got.returncode == 0 and "truncated" in got.stdout, got.stdout + got.stderr
    with Recording(fixed) as r:
        stamps = [m.publish_time for _s, _c, m in r.messages(topics=[keys.key("r1", keys.WRENCH)])]
    must_have = [s for s in sent if s < killed_at - 1_000_000_000]
    assert len(must_have) > 1000
    assert stamps[: len(must_have)] == must_have  # everything older than a second, in order
    assert stamps == sent[: len(stamps)]  # and nothing that was not sent


def _recording(path: Path) -> list[tuple[str, bytes]]:
    w = SessionWriter(str(path))
    msgs = []
    for k in range(200):
        robot = ("r1", "r2")[k % 2]
        if k % 10 == 9:
            key = keys.key(robot, keys.UTTERANCE)
            payload = encode(Utterance(robot=robot, stamp_ns=k, text=f"t{k}"))
        else:
            key, payload = keys.key(robot, keys.WRENCH), _sample(robot, k, k)
        w.write(key, payload, 1_000_000_000 + k * 1_000_000)
        msgs.append((key, payload))
    w.close()
    return msgs


class Collector:
    def __init__(self, session: Any, key_expr: str) -> None:
        self.got: list[tuple[str, bytes]] = []
        self._lock = threading.Lock()
        self.sub = session.declare_subscriber(key_expr, self._on)

    def _on(self, sample: Any) -> None:
        with self._lock:
            self.got.append((str(sample.key_expr), sample.payload.to_bytes()))

    def wait_for(self, n: int, timeout_s: float = 20.0) -> list[tuple[str, bytes]]:
        deadline = time.monotonic() + timeout_s
        while len(self.got) < n and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.2)
        return list(self.got)


def test_fast_replay_publishes_every_message_in_log_time_order(tmp_path: Path, endpoint: str,
                                                               client: Any) -> None:
    path = tmp_path / "s.mcap"
    msgs = _recording(path)
    sink = Collector(client, "rad/**")
    run = subprocess.run([*RADRV, "replay", str(path), "--fast", "--keep-stamps", "--connect", endpoint],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert sink.wait_for(len(msgs)) == msgs


def test_replay_as_another_robot_with_filters(tmp_path: Path, endpoint: str, client: Any) -> None:
    path = tmp_path / "s.mcap"
    msgs = _recording(path)
    sink = Collector(client, "rad/**")
    run = subprocess.run([*RADRV, "replay", str(path), "--rate", "20", "--keep-stamps", "--keys", "rad/r1/**",
                          "--exclude", "rad/*/chat/**", "--robot", "r7", "--connect", endpoint],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    want = [(k.replace("rad/r1/", "rad/r7/"), p) for k, p in msgs if k == "rad/r1/sensor/wrench"]
    got = sink.wait_for(len(want))
    assert [k for k, _ in got] == [k for k, _ in want]
    assert [json.loads(p) for _, p in got] == [{**json.loads(p), "robot": "r7"} for _, p in want]


def test_ros2_bag_replays_into_radrv_messages(tmp_path: Path, endpoint: str, client: Any) -> None:
    pytest.importorskip("rosbags", reason="rosbags decodes CDR without ROS")
    from tests.test_replay import MAP, make_ros2_bag

    bag = tmp_path / "bag.mcap"
    make_ros2_bag(bag)
    (tmp_path / "map.toml").write_text(MAP)
    sink = Collector(client, "rad/**")
    run = subprocess.run([*RADRV, "replay", str(bag), "--topic-map", str(tmp_path / "map.toml"),
                          "--robot", "r2", "--fast", "--connect", endpoint],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    got = sink.wait_for(7)
    assert [k for k, _ in got].count("rad/r2/sensor/wrench") == 5
    said = [decode(p, Utterance) for k, p in got if k == keys.key("r2", keys.UTTERANCE)]
    assert [u.text for u in said] == ["ouch that hurts", "done"]


@pytest.mark.parametrize("flag, chosen", [("--robot", ["r2"]), ("--robots", ["r2", "r3"])])
def test_record_chosen_robots_with_their_metadata(tmp_path: Path, endpoint: str, client: Any, flag: str,
                                                 chosen: list[str]) -> None:
    out = tmp_path / "chosen.mcap"
    rec = subprocess.Popen([*RADRV, "record", "-o", str(out), flag, ",".join(chosen), "--connect", endpoint],
                           stderr=subprocess.PIPE)
    robots = ["r1", "r2", "r3"]
    pubs = _publishers(client, robots)
    try:
        deadline = time.monotonic() + 20
        while not all(pubs[robots.index(r)].matching_status.matching for r in chosen):
            assert time.monotonic() < deadline, "the recorder never subscribed"
            time.sleep(0.05)
        _publish_at(pubs, robots, 200.0, 100)
        time.sleep(0.5)
    finally:
        rec.send_signal(signal.SIGINT)
        _, err = rec.communicate(timeout=30)
    assert rec.returncode == 0, err.decode()
    with Recording(out) as r:
        counts = {ch.topic: r.summary.statistics.channel_message_counts.get(cid, 0)
                  for cid, ch in r.summary.channels.items()}
        meta = r.metadata()
    assert counts == {f"rad/{robot}/sensor/wrench": 100 for robot in chosen}
    assert meta["session"]["robot"] == ",".join(chosen)
    assert meta["session"]["keys"] == " ".join(f"rad/{robot}/**" for robot in chosen)
    assert {"config", "model", "artifact"} <= set(meta)


def test_a_service_that_appears_is_asked_for_its_state_after_what_reached_it_first(
        tmp_path: Path, endpoint: str, client: Any) -> None:
    """Samples routed to a service just before its token appears are recorded before the token, and
    taken by the service on a callback thread that may lag its queryable's: the state the recorder
    asks for must hold them, else a replay that starts the service there never hands them over."""
    from radrv.services.recorder.service import JOIN_SETTLE_S, RecorderService

    out = tmp_path / "appeared.mcap"
    recorder = RecorderService(str(out), ["rad/**"], metadata={}, connect=[endpoint])
    recorder.start()
    key = keys.key("r1", keys.WRENCH)
    taken: list[bytes] = []

    def lagging_take(sample: Any) -> None:  # a busy service's callback thread
        time.sleep(JOIN_SETTLE_S / 6)
        taken.append(sample.payload.to_bytes())

    declared = [client.declare_subscriber(key, lagging_take),
                client.declare_queryable(keys.state("r1", "estimator"),
                                         lambda q: q.reply(q.key_expr, json.dumps({"taken": len(taken)})))]
    try:
        pub = client.declare_publisher(key)
        deadline = time.monotonic() + 20
        while not pub.matching_status.matching:
            assert time.monotonic() < deadline, "the recorder never subscribed"
            time.sleep(0.05)
        pub.put(_sample("r1", 1, time.time_ns()))
        declared.append(client.liveliness().declare_token(keys.alive("r1", "estimator")))
        deadline = time.monotonic() + 20
        while recorder.states == 0:
            assert time.monotonic() < deadline, "the recorder never asked for the state"
            time.sleep(0.05)
    finally:
        recorder.stop()
        for entity in declared:
            entity.undeclare()
    with Recording(out) as rec:
        states = [json.loads(m.data) for _s, _c, m in rec.messages(topics=[keys.state("r1", "estimator")])]
    assert states == [{"taken": 1}]
