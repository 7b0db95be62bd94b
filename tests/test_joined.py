"""Recordings that join running services, or span a killed and restarted one, check exactly: each
life of a service starts from the state the recorder asked it for (``radrv.record.joined``), and
the watchers hear of losses as they did (their recorded ``DependencyChange``s); in-process with the
recorder's timing imitated, and over Zenoh against a real ``radrv up``."""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import time
from contextlib import redirect_stdout
from pathlib import Path

import msgspec
import pytest
from radrv.cli import main
from radrv.record.check import check_file
from radrv.record.reader import Recording
from radrv.record.writer import Liveliness, SessionWriter
from radrv.runtime import keys
from radrv.runtime.config import load_config
from radrv.runtime.messages import ServiceState, digest, encode
from radrv.runtime.processor import LocalBus
from radrv.services.pipeline import PIPELINE, Options, Pipeline


def _joined_session(path: Path, *, join: int, state_at: int, steps: int, states: bool,
                    lagging: bool = False) -> None:
    """A simulated session recorded from step ``join`` on, its services having run since step 0; at
    the first step from ``state_at`` with no confidence pending, each service's ``ServiceState`` is
    recorded as the recorder would, after that step's messages, or (``lagging``) before them: the
    recorder took the state's last samples after the answer."""
    cfg = load_config(None)
    built = Pipeline(cfg, Options(scenario="snag_prone", seed=3))
    pipeline = {name: built.processor(name, "r1") for name in PIPELINE}
    bus = LocalBus([built.controller("r1"), *pipeline.values()], record=True)
    writer = SessionWriter(str(path))
    writer.add_metadata({"config": {"json": msgspec.json.encode(cfg).decode()}})
    period = round(1e9 / cfg.simulation.force_rate_hz)
    last: dict[str, bytes] = {}  # per key, the last message sent: what every subscriber last took
    taken = False
    for k in range(steps):
        if k == join:
            for name in PIPELINE:
                writer.write(keys.alive("r1", name), msgspec.json.encode(Liveliness(True, before=True)),
                             k * period)
        bus.tick(k * period)
        for rank, (topic, msg) in enumerate(bus.log, 1):
            last[keys.key("r1", topic)] = payload = encode(msg)
            if k >= join:
                writer.write(keys.key("r1", topic), payload, k * period + 10 * rank)
        bus.log.clear()
        if states and not taken and k >= state_at and not pipeline["verifier"].pending:
            taken = True
            for name, proc in pipeline.items():
                topics = {key: keys.parse(key)[1] for key in last}
                state = ServiceState(
                    service=name, robot="r1", counters={},
                    snapshot=msgspec.json.decode(msgspec.json.encode(proc.snapshot())),
                    last_input={key: digest(p) for key, p in last.items() if topics[key] in proc.inputs},
                    last_output={key: digest(p) for key, p in last.items() if topics[key][0] == name})
                writer.write(keys.state("r1", name), msgspec.json.encode(state),
                             k * period + (5 if lagging else 9999))
    assert not states or taken
    writer.close()


@pytest.mark.parametrize("lagging", [False, True], ids=["in-order", "lagging"])
def test_a_joined_recording_reproduces_from_the_recorded_states(tmp_path: Path, lagging: bool) -> None:
    path = tmp_path / "joined.mcap"
    _joined_session(path, join=400, state_at=430, steps=1500, states=True, lagging=lagging)
    out = check_file(path, Pipeline.for_recording)
    assert out.difference is None, out.difference.describe()
    assert sorted(out.restored) == sorted(f"{name}[r1]" for name in PIPELINE) and not out.joined
    assert out.compared > 20 and out.carried > 0


def test_without_its_states_a_joined_recording_shows_a_difference(tmp_path: Path) -> None:
    """The check is not vacuous: started afresh, the services disagree with what they published."""
    path = tmp_path / "stateless.mcap"
    _joined_session(path, join=400, state_at=430, steps=1500, states=False)
    out = check_file(path, Pipeline.for_recording)
    assert out.difference is not None and not out.restored
    assert sorted(out.joined) == sorted(f"{name}[r1]" for name in PIPELINE)


def _without(src: Path, dst: Path, stage: str) -> int:
    """``src`` rewritten without its records under ``stage``; returns how many there were."""
    dropped = 0
    with Recording(src) as rec:
        writer = SessionWriter(str(dst))
        writer.add_metadata(rec.metadata())
        for _s, channel, message in rec.messages():
            if channel.topic.split("/")[2] == stage:
                dropped += 1
                continue
            writer.write(channel.topic, message.data, message.log_time, message.publish_time)
        for a in rec.attachments():
            writer.attach(a.name, a.media_type, a.data, a.log_time)
        writer.close()
    return dropped


def test_record_joining_a_running_up_reproduces_exactly(tmp_path: Path) -> None:
    """``radrv record`` started 10 s into ``radrv up``, stopped 8 s later: ``replay --check`` reproduces
    every output; the same file without its state records does not."""
    pytest.importorskip("zenoh", reason="radrv up runs the services over Zenoh")
    from upsession import up_session

    out = tmp_path / "joined.mcap"
    with up_session(tmp_path) as up:
        time.sleep(10.0)
        rec = subprocess.Popen([sys.executable, "-m", "radrv.cli", "record", "-o", str(out), "--connect",
                                up.endpoint], stderr=subprocess.PIPE)
        time.sleep(8.0)
        rec.send_signal(signal.SIGINT)
        _, err = rec.communicate(timeout=30)
    assert rec.returncode == 0, err.decode()[-2000:]
    text = io.StringIO()
    with redirect_stdout(text):
        assert main(["replay", str(out), "--check"]) == 0, text.getvalue()
    report = text.getvalue()
    assert "reproduces exactly" in report and "note:" not in report, report
    for name in PIPELINE:
        assert f"{name}[r1]" in report.splitlines()[0]
    compared = int(report.split(" outputs compared")[0].rsplit(", ", 1)[-1])
    assert compared > 20, report
    assert _without(out, tmp_path / "stateless.mcap", keys.STATE) >= len(PIPELINE)
    with redirect_stdout(io.StringIO()):
        assert main(["replay", str(tmp_path / "stateless.mcap"), "--check"]) == 1


def test_a_recording_across_a_killed_estimator_reproduces_exactly(tmp_path: Path) -> None:
    """``radrv up --record``: the estimator SIGKILLed and restarted by ``up`` (from its state file);
    the adapter went compliant naming it; ``replay --check`` reproduces every output, the loss and
    return included; without the recorded dependency changes it does not."""
    pytest.importorskip("zenoh", reason="radrv up runs the services over Zenoh")
    from radrv.runtime.messages import Command, decode
    from upsession import records, up_session

    out = tmp_path / "killed.mcap"
    with up_session(tmp_path, "--record", str(out), "--config", "paper-guard") as up:  # at nominal speed
        time.sleep(6.0)
        os.kill(up.pids()["estimator[all]"], signal.SIGKILL)
        deadline = time.monotonic() + 30
        while sum(1 for r in records(up.stderr)
                  if r["event"] == "child_started" and r["child"] == "estimator[all]") < 2:
            assert time.monotonic() < deadline, "the estimator was not restarted"
            time.sleep(0.2)
        time.sleep(6.0)
    with Recording(out) as rec:
        reasons = [decode(m.data, Command).reason for _s, _c, m in rec.messages(
            topics=[keys.key("r1", keys.COMMAND)])]
    assert any("estimator lost (liveliness)" in r for r in reasons)
    assert any("estimator back after" in r for r in reasons)  # the dwell after its return
    text = io.StringIO()
    with redirect_stdout(text):
        assert main(["replay", str(out), "--check"]) == 0, text.getvalue()
    report = text.getvalue()
    assert "reproduces exactly" in report and "losses and returns" in report, report
    assert report.splitlines()[0].count("estimator[r1]") == 2, report  # both lives from their states
    assert _without(out, tmp_path / "unheard.mcap", keys.DEPENDENCY) >= 2
    with redirect_stdout(io.StringIO()):
        assert main(["replay", str(tmp_path / "unheard.mcap"), "--check"]) == 1


def test_a_recorded_state_that_does_not_restore_is_said_not_hidden(tmp_path: Path) -> None:
    """A damaged snapshot: the check goes on from a fresh start for that service and says which
    state would not restore and why (it used to count as no state at all, silently)."""
    good, broken = tmp_path / "joined.mcap", tmp_path / "broken.mcap"
    _joined_session(good, join=400, state_at=430, steps=1500, states=True)
    with Recording(good) as rec:
        writer = SessionWriter(str(broken))
        writer.add_metadata(rec.metadata())
        for _s, channel, message in rec.messages():
            data = message.data
            if channel.topic == keys.state("r1", "estimator"):
                state = msgspec.json.decode(data)
                data = msgspec.json.encode({**state, "snapshot": {"garbage": 1}})
            writer.write(channel.topic, data, message.log_time, message.publish_time)
        writer.close()
    out = check_file(broken, Pipeline.for_recording)
    assert [u.split(" (")[0] for u in out.unrestored] == ["estimator[r1]"]
    assert "estimator[r1]" not in out.restored and len(out.restored) == len(PIPELINE) - 1
    text = io.StringIO()
    with redirect_stdout(text):
        main(["replay", str(broken), "--check"])
    assert "note: the state recorded for estimator[r1] (no " in text.getvalue()
