"""``radrv up``: the process list, and a real run: every service alive, a dead child reported and
restarted, SIGTERM stops everything cleanly; no doubles, no orphans."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

zenoh = pytest.importorskip("zenoh", reason="eclipse-zenoh is needed for radrv up")

from radrv.cli.up import PER_ROBOT_SERVICES, Launch, service_commands  # noqa: E402
from radrv.runtime import keys  # noqa: E402
from radrv.runtime.service import query_state  # noqa: E402
from radrv.runtime.supervise import live_tokens  # noqa: E402
from radrv.services.adapter.policy import AdapterLogic  # noqa: E402
from radrv.services.controller.lowlevel import SimulatedController  # noqa: E402
from radrv.services.estimator.bayes import EstimatorLogic  # noqa: E402
from radrv.services.observer.tracker import ObserverLogic  # noqa: E402
from radrv.services.pipeline import PIPELINE  # noqa: E402
from radrv.services.verifier.logic import VerifierLogic  # noqa: E402
from upsession import records, up_session  # noqa: E402


def test_one_process_per_service_for_all_robots_with_shared_clock_and_seeds() -> None:
    """Five processes for any number of robots (a bridge each with --ros): the controller for the
    robots, each pipeline service for every robot that appears; robot i's world is seeded with the
    seed plus i, as when each robot had a process of its own."""
    from radrv.runtime.config import load_config
    from radrv.services.pipeline import Options, Pipeline

    launch = Launch(connect="tcp/127.0.0.1:1", scenario="drifting", speedup=3.0, epoch_ns=123, seed=10)
    robots = [f"r{i}" for i in range(1, 11)]
    cmds = service_commands(robots, launch)
    assert [label for label, _ in cmds] == ["controller[r1..r10]", *(f"{s}[all]" for s in PIPELINE)]
    for label, cmd in cmds:
        assert cmd[:3] == [sys.executable, "-m", "radrv.cli"]
        served = robots if label.startswith("controller") else [*robots, "*"]  # and any other
        assert cmd[cmd.index("--robots") + 1] == ",".join(served)
        assert cmd[cmd.index("--connect") + 1] == "tcp/127.0.0.1:1"
        assert cmd[cmd.index("--epoch-ns") + 1] == "123" and cmd[cmd.index("--speedup") + 1] == "3.0"
        assert ("--scenario" in cmd) == label.startswith("controller")
    [seed] = [c[c.index("--seed") + 1] for label, c in cmds if label.startswith("controller")]
    assert seed == "10"
    cfg, drifting = load_config(None), Options(scenario="drifting", seed=10)
    second = Pipeline(cfg, drifting).processor("controller", "r2", index=1)
    alone = Pipeline(cfg, Options(scenario="drifting", seed=11)).processor("controller", "r2")
    assert second.tick(0) == alone.tick(0) and second.tick(10**9) == alone.tick(10**9)
    ros = service_commands(["r1", "r2"], Launch(connect="x", ros=True))
    assert [label for label, _ in ros] == ["controller[r1,r2]", "bridge[r1]", "bridge[r2]", "observer[all]",
                                           "estimator[all]", "verifier[all]", "adapter[all]"]
    [(label, first), *rest] = service_commands(["r1"], launch, [("record", ("-o", "s.mcap"))])
    assert label == "record" and first[3:] == ["record", "--connect", "tcp/127.0.0.1:1", "-o", "s.mcap"]
    assert len(rest) == len(PER_ROBOT_SERVICES)


def alive(session: object) -> set[str]:
    return live_tokens(session, keys.alive("*", "*"))


def test_up_runs_all_reports_a_dead_child_and_stops(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))  # the verifier's artifact cache
    with up_session(tmp_path, "--robots", "2", "--speedup", "4", robots=("r1", "r2")) as ups:
        up, session, stderr = ups.proc, ups.session, ups.stderr
        state = query_state(session, "r2", "estimator")
        assert state is not None and state["service"] == "estimator" and state["robot"] == "r2"

        os.kill(ups.pids()["verifier[all]"], signal.SIGKILL)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not any(
                r["event"] == "child_exited" for r in records(stderr)):
            time.sleep(0.1)
        [dead] = [r for r in records(stderr) if r["event"] == "child_exited"]
        assert dead["child"] == "verifier[all]" and dead["returncode"] == -signal.SIGKILL
        # ... and restarted, after its backoff: its token is back
        deadline = time.monotonic() + 30
        both = {keys.alive("r1", "verifier"), keys.alive("r2", "verifier")}
        while time.monotonic() < deadline and not both <= alive(session):
            time.sleep(0.2)
        assert both <= alive(session)
        events = [(r["event"], r.get("child")) for r in records(stderr)]
        assert ("child_restarting", "verifier[all]") in events
        assert [c for e, c in events if e == "child_started"].count("verifier[all]") == 2

        # the status line: who serves which robot (one process of each service, both robots)
        def served_all() -> list[dict[str, object]]:
            return [r for r in records(stderr) if r["event"] == "owners"
                    and all(r[svc] == {"-": ["r1", "r2"]} for svc in PIPELINE)]
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not served_all():
            time.sleep(0.2)
        assert served_all(), [r for r in records(stderr) if r["event"] == "owners"]

        up.send_signal(signal.SIGTERM)
        assert up.wait(timeout=20) == 0
        # stopped in waves, the watchers first (the worlds, the adapters, the rest)
        waves = [r["returncodes"] for r in records(stderr) if r["event"] == "children_stopped"]
        assert [sorted(w) for w in waves[:2]] == [["controller[r1,r2]"], ["adapter[all]"]]
        codes = {label: code for wave in waves for label, code in wave.items()}
        assert len(codes) == 5 and set(codes.values()) == {0}, codes  # all clean, the restarted one too
        log = records(tmp_path / "logs" / "observer-all.log")
        assert log[-1]["event"] == "stopped" and log[-1]["handled"]["sensor/wrench"] > 0
        assert {keys.key(r, keys.WRENCH) for r in ("r1", "r2")} <= set(log[-1]["received"])
        inputs = {"observer": ObserverLogic.inputs, "estimator": EstimatorLogic.inputs,
                  "verifier": VerifierLogic.inputs, "adapter": AdapterLogic.inputs,
                  "controller": SimulatedController.inputs}
        wrench = keys.key("r1", keys.WRENCH)
        for log_file in (tmp_path / "logs").glob("*.log"):
            final = records(log_file)[-1]
            if final["event"] == "stopped":  # our own services never send what the wire contract rejects
                assert final["rejected"] == {} and final["errors"] == 0, (log_file.name, final)
                # ... and each receives only what it consumes: no force sample reaches the adapter
                service, robots = log_file.stem.split("-")
                served = ("r1", "r2") if robots == "all" else robots.split(",")
                consumed = {keys.key(r, t) for r in served for t in inputs[service]}
                assert set(final["received"]) <= consumed, (log_file.name, final["received"])
                assert (final["received"].get(wrench, 0) > 0) == (service == "observer"), final


def test_no_doubles_and_no_orphans(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A second ``up`` on the same router, or a second observer for the same robot, is refused; after
    SIGKILL of ``up`` no child outlives it for more than a few poll periods."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    with up_session(tmp_path) as ups:
        again = subprocess.run([sys.executable, "-m", "radrv.cli", "up", "--listen", ups.endpoint],
                               capture_output=True, text=True, timeout=60)
        assert again.returncode == 2 and "Address already in use" in again.stderr
        double = subprocess.run([sys.executable, "-m", "radrv.cli", "observer", "--robot", "r1", "--connect",
                                 ups.endpoint], capture_output=True, text=True, timeout=60)
        assert double.returncode == 2 and "the observer of robot r1 is already running" in double.stderr
        children = list(ups.pids().values())
        ups.proc.kill()
        ups.proc.wait()
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and any(_exists(pid) for pid in children):
            time.sleep(0.1)
        assert not [pid for pid in children if _exists(pid)]
        logs = (tmp_path / "logs").glob("*.log")
        gone = [r for f in logs for r in records(f) if r["event"] == "supervisor_gone"]
        assert len(gone) == len(children)


def _exists(pid: int) -> bool:
    """The process is there and not a zombie (a child of ``up``, reaped by init once ``up`` is gone)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"
    except (OSError, IndexError):
        return False


def test_replicas_share_the_robots_of_each_pipeline_service() -> None:
    """``--replicas 2``: two processes of each pipeline service for all the robots, each with its
    replica name, each discovering the robots; the world stays one process."""
    cmds = dict(service_commands(["r1", "r2", "r3"], Launch(connect="x", replicas=2)))
    replicas = [f"{s}#{k}[all]" for s in PIPELINE for k in (1, 2)]
    assert sorted(cmds) == sorted(["controller[r1..r3]", *replicas])
    for label, cmd in cmds.items():
        assert ("--replica" in cmd) == ("#" in label)
        if "#" in label:
            assert cmd[cmd.index("--replica") + 1] == label.split("#")[1][0]
