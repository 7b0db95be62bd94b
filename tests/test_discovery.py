"""``--robots r0,*``: a service serves r0 from the start and every robot that appears (its
controller's token, or data for it), with one processor each and one subscription for all, and
retires a robot that appeared once it is gone (never a given one); a retired robot that comes back
continues from its saved state. Bad robot ids in keys are refused, and the service goes on."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

zenoh = pytest.importorskip("zenoh", reason="a real router and service")

from radrv.runtime import keys  # noqa: E402
from radrv.runtime.config import load_config  # noqa: E402
from radrv.runtime.messages import Estimate, Transition, decode, encode  # noqa: E402
from radrv.runtime.router import Router, free_tcp_endpoint  # noqa: E402
from radrv.runtime.service import Discovery, Log, ServiceRunner, zenoh_config  # noqa: E402
from radrv.runtime.supervise import Supervisor, live_tokens  # noqa: E402
from radrv.services.pipeline import Pipeline  # noqa: E402


def wait(cond: Any, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.1)
    return bool(cond())


def transition(robot: str, seq: int) -> bytes:
    """A segment done with no snag (s0 -> s0), stamped now."""
    return encode(Transition(robot=robot, stamp_ns=time.time_ns(), seq=seq, src=0, dst=0, src_name="s0",
                             dst_name="s0", cause="test"))


def served(session: Any) -> set[str]:
    return {keys.parse_token(t)[0] for t in live_tokens(session, keys.alive("*", "estimator"))}


def test_an_estimator_for_every_robot_adopts_and_retires_them(tmp_path: Path) -> None:
    endpoint = free_tcp_endpoint()
    logs = io.StringIO()
    estimates: dict[str, list[Estimate]] = {}

    def on_estimate(sample: Any) -> None:
        msg = decode(sample.payload.to_bytes(), Estimate)
        estimates.setdefault(msg.robot, []).append(msg)

    def counted(robot: str) -> int:
        return int(estimates[robot][-1].belief("nominal").observations["s0"]) if estimates.get(robot) else -1

    pipeline = Pipeline(load_config(None))
    discovery = Discovery(pipeline.estimator, keys.ANNOUNCERS, tmp_path, retire_after_s=1.0, given=("r0",))
    with Router([endpoint]):
        session = zenoh.open(zenoh_config("client", [endpoint]))
        session.declare_subscriber(keys.key("*", keys.ESTIMATE), on_estimate)
        liveliness = session.liveliness()
        # r1's controller and r2's bridge are there before the estimator starts
        tokens = {"r1": liveliness.declare_token(keys.alive("r1", "controller")),
                  "r2": liveliness.declare_token(keys.alive("r2", "bridge"))}
        runner = ServiceRunner(discovery, connect=[endpoint], log=Log("estimator", "*", logs))
        runner.start()
        try:
            assert wait(lambda: served(session) == {"r0", "r1", "r2"}, 10), logs.getvalue()
            seq = {"r1": 0, "r2": 0, "r3": 0}
            for robot in ("r1", "r2", "r3"):  # r3: data, no token (its controller not seen yet)
                for _ in range(3):
                    session.put(keys.key(robot, keys.TRANSITION), transition(robot, seq[robot]))
                    seq[robot] += 1
            # one processor per robot: each counts its own three, none another's
            assert wait(lambda: all(counted(r) == 3 for r in seq), 10), (estimates, logs.getvalue())
            assert served(session) == {"r0", "r1", "r2", "r3"}
            # a made-up robot id in a key is refused (and stays so), the service goes on
            session.put("rad/bad.id/observer/transition", transition("r1", 0))
            # r1's controller goes: r1 is retired once silent for retire_after_s; r3 has no token
            # and is silent too; r2's bridge stays; r0 (given, no controller yet) is served all along
            tokens.pop("r1").undeclare()
            assert wait(lambda: served(session) == {"r0", "r2"}, 10), logs.getvalue()
            saved = json.loads((tmp_path / "estimator-r1.json").read_text())
            assert saved  # its state, kept for its return
            # r1 comes back: adopted again, from its saved state (its three, not the priors)
            tokens["r1"] = liveliness.declare_token(keys.alive("r1", "controller"))
            assert wait(lambda: "r1" in served(session), 10)
            session.put(keys.key("r1", keys.TRANSITION), transition("r1", seq["r1"]))
            assert wait(lambda: counted("r1") == 4, 10), (estimates["r1"][-3:], logs.getvalue())
        finally:
            runner.stop()
            session.close()
    events = [json.loads(line) for line in logs.getvalue().splitlines()]
    names = [(e.get("robot"), e["event"]) for e in events]
    assert names.count(("r1", "robot_adopted")) == 2 and names.count(("r1", "robot_retired")) == 1
    assert ("r3", "robot_retired") in names
    assert ("r2", "robot_retired") not in names and ("r0", "robot_retired") not in names
    refused = [e for e in events if e["event"] == "robot_refused"]
    assert len(refused) == 1 and "bad.id" in refused[0]["robot"]
    counters = runner.counters
    # every robot's samples are counted, the retired robots' too, and the refused one as rejected
    assert sum(counters.handled.values()) == 10 and counters.errors == 0
    assert counters.rejected == {"observer/transition": 1}
    assert counters.received["rad/bad.id/observer/transition"] == 1


def test_only_the_pipeline_services_discover_robots() -> None:
    for service in ("controller", "bridge"):
        result = subprocess.run(
            [sys.executable, "-m", "radrv.cli", service, "--robots", "*"], capture_output=True, text=True,
            timeout=60)
        assert result.returncode != 0
        assert "--robots '*'" in result.stderr or "unrecognized" in result.stderr, result.stderr


def test_a_second_discovering_service_refuses_to_start(tmp_path: Path) -> None:
    endpoint = free_tcp_endpoint()
    logs = io.StringIO()
    with Router([endpoint]):
        session = zenoh.open(zenoh_config("client", [endpoint]))
        token = session.liveliness().declare_token(keys.alive("r1", "controller"))
        sup = Supervisor(Log("test", "-", logs), tmp_path)
        cmd = [sys.executable, "-m", "radrv.cli", "estimator", "--robots", "*", "--connect", endpoint]
        try:
            sup.start("first", cmd)
            assert wait(lambda: served(session) == {"r1"}, 60), logs.getvalue()
            second = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
            assert second.returncode != 0 and "already running" in second.stderr, second.stderr
        finally:
            sup.stop()
            token.undeclare()
            session.close()


def test_the_announcers_are_the_services_that_speak_for_a_robot() -> None:
    from radrv.services.pipeline import BRIDGE, WORLD

    assert keys.ANNOUNCERS == (WORLD, BRIDGE)
