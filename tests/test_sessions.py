"""The recorded sessions of tests/data/sessions: reproduced by the logic in-process (``--check``) and by
the real services over Zenoh on loopback; a changed threshold is caught with a readable difference."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import time
from contextlib import redirect_stdout
from pathlib import Path
from typing import Any

import msgspec
import pytest
from mcap_rewrite import rewrite
from radrv.cli import main
from radrv.record.artifacts import unpack_artifacts
from radrv.record.check import INPUT_TOPICS, check_file, field_differences, recorded_topics
from radrv.record.metadata import recorded_config
from radrv.record.reader import Recording
from radrv.record.writer import LIVELINESS_STAGE, STATE_STAGE
from radrv.runtime import keys
from radrv.services.pipeline import PIPELINE, Options, Pipeline

SESSIONS_DIR = Path(__file__).parent / "data" / "sessions"
SESSIONS = sorted(SESSIONS_DIR.glob("*.mcap"))
NAMES = [p.stem for p in SESSIONS]
LIVE_RATE = 10.0  # replay speed for the Zenoh runs: 4-14 s per session. At 20x a 100 ms scheduling
# delay on a loaded machine is 2 simulated seconds, enough to move a dwell-timed adapter command.
INPUT_STAGES = {stage for stage, _ in INPUT_TOPICS}
INFRASTRUCTURE = {LIVELINESS_STAGE, STATE_STAGE, keys.HEARTBEAT, keys.DEPENDENCY}  # the services' own


def test_the_promised_sessions_are_there() -> None:
    assert set(NAMES) == {"nominal", "snag_hri", "autonomous_recovery", "escalation_abort", "drift"}


@pytest.mark.parametrize("path", SESSIONS, ids=NAMES)
def test_session_is_small_self_describing_and_foxglove_ready(path: Path) -> None:
    assert path.stat().st_size < 1_000_000
    with Recording(path) as rec:
        meta = rec.metadata()
        assert {"session", "config", "model", "artifact", "simulation"} <= set(meta)
        assert recorded_config(meta, str(path)).simulation.force_rate_hz == 50.0
        assert sorted(a.name for a in rec.attachments()) == ["verifier/requirements.artifact.json",
                                                             "verifier/what_if.artifact.json"]
        for schema in rec.summary.schemas.values():
            body = json.loads(schema.data)
            assert schema.encoding == "jsonschema" and body["type"] == "object" and body["properties"]
            assert "$ref" not in schema.data.decode() and "anyOf" not in schema.data.decode()


@pytest.mark.parametrize("path", SESSIONS, ids=NAMES)
def test_check_reproduces_the_session_exactly(path: Path, tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """Bit for bit, with the artifacts the file carries: nothing is compiled into an empty cache (the
    parser's tables may be, for the conformance monitor reads the model)."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    out = check_file(path, Pipeline.for_recording)
    assert out.difference is None, out.difference.describe()
    assert out.compared > 100 and out.inputs > 1000 and out.rejected == 0
    assert not list((tmp_path / "cache").rglob("*.artifact.json"))


def test_check_cli_reports_exact_reproduction() -> None:
    text = io.StringIO()
    with redirect_stdout(text):
        assert main(["replay", str(SESSIONS_DIR / "escalation_abort.mcap"), "--check"]) == 0
    assert "reproduces exactly" in text.getvalue()


@pytest.mark.parametrize(("override", "where"), [
    ("[observer]\nsuspicion_n = 4.0\n", "rad/r1/observer/event"),
    ("[estimator]\nalpha = 1.05\n", "rad/r1/estimator/estimate"),
])
def test_a_changed_threshold_fails_with_a_readable_diff(tmp_path: Path, override: str, where: str) -> None:
    cfg = tmp_path / "override.toml"
    cfg.write_text(override)
    text = io.StringIO()
    with redirect_stdout(text):
        assert main(["replay", str(SESSIONS_DIR / "snag_hri.mcap"), "--check", "--config", str(cfg)]) == 1
    report = text.getvalue()
    assert report.startswith("first difference: message #") and where in report
    lines = report.splitlines()
    if "event" in where:  # a higher threshold: the snag is suspected later
        field, _, recorded, _, reproduced = lines[1].split()
        assert field == "stamp_ns:" and int(reproduced) > int(recorded.rstrip(","))
        assert lines[2].strip().startswith("value: recorded ") and ", reproduced " in lines[2]
    else:  # field paths with the recorded and reproduced values, one per line (a mode's parameters)
        assert any(line.strip().startswith("modes[") and ".params." in line and "reproduced" in line
                   for line in lines)


def test_the_script_regenerates_a_session_message_for_message(tmp_path: Path) -> None:
    script = Path(__file__).parents[1] / "scripts" / "make_sessions.py"
    run = subprocess.run([sys.executable, str(script), "--out", str(tmp_path), "--only", "escalation_abort"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr

    def messages(p: Path) -> list[tuple[str, int, int, int, bytes]]:
        with Recording(p) as rec:
            return [(c.topic, m.log_time, m.publish_time, m.sequence, m.data) for _s, c, m in rec.messages()]

    fresh = messages(tmp_path / "escalation_abort.mcap")
    stored = messages(SESSIONS_DIR / "escalation_abort.mcap")
    first = next((i for i, (a, b) in enumerate(zip(fresh, stored, strict=False)) if a != b), None)
    assert first is None and len(fresh) == len(stored), (
        f"the stored session is stale (model, properties or logic changed): first difference at message "
        f"#{first} on {stored[first][0] if first is not None else '-'}; run scripts/make_sessions.py")


# -- the real services over Zenoh -------------------------------------------------------------------

def _outputs(path: Path) -> dict[str, list[dict[str, Any]]]:
    """Each output key's messages, as the comparison with a live run sees them.

    Some things depend on a service's own clock, not on the recording: the estimator's first estimate
    (the priors, published on its first tick), the adapter's commands before its first verdict, and
    when the verifier's confidences (a second VerdictSet per estimate) follow: verdicts are compared
    per estimate. Commands are re-issued on the adapter's clock, each with the reason and values of
    the latest verdict: which verdict a re-issue quotes depends on that clock. So commands are
    compared as the sequence of orders to the controller (action and set points, consecutive repeats
    collapsed); ``--check`` of the live recording then pins every command, reasons included.
    """
    out: dict[str, list[dict[str, Any]]] = {}
    first_verdict: int | None = None
    with Recording(path) as rec:
        for _s, ch, m in rec.messages():
            _, robot, stage = ch.topic.split("/")[:3]
            if stage in INPUT_STAGES or stage in INFRASTRUCTURE or robot == keys.FLEET:
                continue
            msg = msgspec.json.decode(m.data)
            if stage == "verifier" and first_verdict is None:
                first_verdict = m.log_time
            if stage == "adapter":
                msg = {k: msg[k] for k in ("action", "speed_scale", "force_limit_n")}
                if first_verdict is None or out.get(ch.topic, [])[-1:] == [msg]:
                    continue  # the adapter's start-up, or a re-issue of the order in force
            elif msg.get("seq") == 0 or msg.get("estimate_seq") == 0:
                msg["stamp_ns"] = None  # the priors' stamp is the estimator's first tick
            out.setdefault(ch.topic, []).append(msg)
    for key, msgs in out.items():
        if key.endswith("/verifier/verdict"):  # confidences follow on the verifier's clock: per estimate
            msgs.sort(key=lambda m: (m["estimate_seq"], not m.get("confidence_pending", False)))
    return out


def _first_mismatch(recorded: list[dict[str, Any]], live: list[dict[str, Any]]) -> str:
    for i, (a, b) in enumerate(zip(recorded, live, strict=False)):
        if a != b:
            diffs = field_differences(a, b)
            return f"#{i}: " + "; ".join(f"{p}: recorded {x!r}, live {y!r}" for p, x, y in diffs)
    return f"recorded {len(recorded)} messages, live {len(live)}"


@pytest.mark.parametrize("path", SESSIONS, ids=NAMES)
def test_session_through_the_real_services_over_zenoh(path: Path, tmp_path: Path) -> None:
    """Replay the inputs (``radrv replay --inputs``) to observer, estimator, verifier and adapter runners
    on a loopback router; record what they publish; compare with the session, and ``--check`` the
    live recording itself (its ticks came from a wall clock)."""
    pytest.importorskip("zenoh", reason="eclipse-zenoh runs the services")
    from radrv.runtime.router import Router, free_tcp_endpoint
    from radrv.runtime.service import Log, ScaledClock, ServiceRunner
    from radrv.services.recorder.service import RecorderService

    with Recording(path) as rec:
        meta = rec.metadata()
        origin = rec.summary.statistics.message_start_time
        artifacts = unpack_artifacts(rec, tmp_path / "artifacts")  # the live verifier runs on them too
        topics = recorded_topics(rec)
    cfg = recorded_config(meta, str(path))
    robot = meta["session"]["robot"]
    endpoint = free_tcp_endpoint()
    live = tmp_path / "live.mcap"
    logs = io.StringIO()
    start = [time.time_ns() + 10**12]  # the services' clock shows the recording's start until the replay

    class Clock(ScaledClock):
        def __call__(self) -> int:
            return origin + max(0, int((time.time_ns() - start[0]) * LIVE_RATE))

    with Router([endpoint]):
        recorder = RecorderService(str(live), ["rad/**"], metadata=meta, config=cfg, connect=[endpoint],
                                   log=Log("recorder", "-", logs))
        pipeline = Pipeline.for_recording(cfg, artifacts, topics)
        runners = [ServiceRunner(pipeline.processor(name, robot), robot, connect=[endpoint], clock=Clock(),
                                 log=Log(name, robot, logs)) for name in PIPELINE]
        recorder.start()
        try:
            for r in runners:
                r.start()
            delay = 1.0
            start[0] = time.time_ns() + int(delay * 1e9)
            run = subprocess.run([sys.executable, "-m", "radrv.cli", "replay", str(path), "--inputs",
                                  "--keep-stamps", "--rate", str(LIVE_RATE), "--delay", str(delay),
                                  "--connect", endpoint],
                                 capture_output=True, text=True, timeout=120)
            assert run.returncode == 0, run.stderr
            time.sleep(1.0)
        finally:
            for r in reversed(runners):  # the adapter before what it watches: no loss at a clean stop
                r.stop()
            time.sleep(0.5)  # what they published last is still on its way to the recorder
            recorder.stop()
    assert '"event": "rejected"' not in logs.getvalue() and '"handler_failed"' not in logs.getvalue()
    with Recording(live) as rec:  # nothing the services published is missing from the live recording
        counts = {ch.topic: rec.summary.statistics.channel_message_counts.get(cid, 0)
                  for cid, ch in rec.summary.channels.items()}
    published = {f"rad/{robot}/{t}": n for r in runners for t, n in r.counters.published.items()}
    assert {k: counts.get(k, 0) for k in published} == published
    with Recording(path) as rec:  # and every replayed input reached the services that take it
        sent = {ch.topic.split("/", 2)[2]: rec.summary.statistics.channel_message_counts.get(cid, 0)
                for cid, ch in rec.summary.channels.items()}
    for r in runners:
        replayed = {"/".join(t): sent["/".join(t)] for t in r.processor.inputs
                    if t in INPUT_TOPICS and "/".join(t) in sent}
        handled = {t: r.counters.handled[t] for t in replayed}
        assert handled == replayed, (r.processor.name, r.counters.as_dict())
    want, got = _outputs(path), _outputs(live)
    assert sorted(got) == sorted(want)
    for key in want:
        assert got[key] == want[key], f"{key}: {_first_mismatch(want[key], got[key])}"
    out = check_file(live, Pipeline.for_recording, artifacts=artifacts)
    assert out.difference is None, out.difference.describe()


def test_a_demo_recording_opens_shows_flat_schemas_and_reproduces_exactly(tmp_path: Path) -> None:
    """``radrv demo --record``: the mcap reader opens it, every schema is a flat JSON Schema with a
    root object, replay skips the liveliness records, and ``--check`` reports an exact reproduction."""
    pytest.importorskip("zenoh", reason="radrv demo runs the services over Zenoh")
    from mcap.reader import make_reader
    from radrv.record.replay import recording_source

    out = tmp_path / "demo.mcap"
    run = subprocess.run([sys.executable, "-m", "radrv.cli", "demo", "--episodes", "1", "--record", str(out)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    with out.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    topics = {c.topic for c in summary.channels.values()}
    assert {"rad/r1/sensor/wrench", "rad/r1/verifier/verdict", "rad/r1/adapter/command",
            "rad/r1/alive/verifier"} <= topics
    for schema in summary.schemas.values():
        body = json.loads(schema.data)
        assert schema.encoding == "jsonschema" and body["type"] == "object" and body["properties"]
        assert "$ref" not in schema.data.decode() and "anyOf" not in schema.data.decode()
    items, _origin = recording_source(out)
    assert not any("/alive/" in item.key for item in items())
    text = io.StringIO()
    with redirect_stdout(text):
        assert main(["replay", str(out), "--check"]) == 0
    assert "reproduces exactly" in text.getvalue()


def _late_observer_session(path: Path, late_steps: int, with_liveliness: bool) -> None:
    """A simulated session whose observer starts ``late_steps`` force samples after the others,
    recorded with (or without) the liveliness records a live recorder would write."""
    from radrv.record.writer import Liveliness, SessionWriter
    from radrv.runtime.config import load_config
    from radrv.runtime.messages import encode
    from radrv.runtime.processor import LocalBus

    cfg = load_config(None)
    built = Pipeline(cfg, Options(scenario="snag_prone", seed=2))
    pipeline = {name: built.processor(name, "r1") for name in PIPELINE}
    bus = LocalBus([built.controller("r1"), *(p for n, p in pipeline.items() if n != "observer")],
                   record=True)
    writer = SessionWriter(str(path))
    writer.add_metadata({"config": {"json": msgspec.json.encode(cfg).decode()}})
    alive = msgspec.json.encode(Liveliness(True))
    period = round(1e9 / cfg.simulation.force_rate_hz)
    for k in range(1500):
        if k == late_steps:
            bus.processors.insert(1, pipeline["observer"])
        for name in pipeline:
            if with_liveliness and k == (late_steps if name == "observer" else 0):
                writer.write(keys.alive("r1", name), alive, k * period)
        bus.tick(k * period)
        for rank, (topic, msg) in enumerate(bus.log, 1):
            writer.write(keys.key("r1", topic), encode(msg), k * period + rank)
        bus.log.clear()
    writer.close()


def test_check_delivers_to_a_service_only_while_it_was_alive(tmp_path: Path) -> None:
    """A service that started late never saw the first samples: with the liveliness records the check
    reproduces that; without them, it feeds the observer everything and finds the difference."""
    _late_observer_session(tmp_path / "late.mcap", 300, with_liveliness=True)
    out = check_file(tmp_path / "late.mcap", Pipeline.for_recording)
    assert out.difference is None, out.difference.describe()
    assert out.compared > 10
    _late_observer_session(tmp_path / "unknown.mcap", 300, with_liveliness=False)
    assert check_file(tmp_path / "unknown.mcap", Pipeline.for_recording).difference is not None


def test_a_recording_with_the_keys_of_an_earlier_version_still_checks_and_replays(tmp_path: Path) -> None:
    """``chat/utterance`` and ``controller/state`` became ``sensor/utterance`` and ``sensor/controller``
    (all the observer's inputs under one stage); a recording made before (a session with those
    keys under their old names) still reproduces exactly, and replays under the current names."""
    from radrv.record.replay import recording_source

    legacy = tmp_path / "snag_hri-keys-v0.mcap"
    old = {keys.key("r1", new): keys.key("r1", was) for was, new in keys.RENAMED.items()}
    rewrite(SESSIONS_DIR / "snag_hri.mcap", legacy, topics=old)
    with Recording(legacy) as rec:
        recorded = {c.topic for c in rec.summary.channels.values()}
    assert {"rad/r1/chat/utterance", "rad/r1/controller/state"} <= recorded
    out = check_file(legacy, Pipeline.for_recording)
    assert out.difference is None and out.compared > 100 and out.ignored == 0, out
    items, _origin = recording_source(legacy)
    replayed = {item.key for item in items()}
    assert {keys.key("r1", keys.UTTERANCE), keys.key("r1", keys.CONTROLLER_STATE)} <= replayed
    assert not {"rad/r1/chat/utterance", "rad/r1/controller/state"} & replayed
