"""Replicas share the robots: three estimator processes and ten robots, each robot owned by exactly
one live replica (rendezvous hashing over their liveliness tokens); SIGKILL one, and its robots are
taken over within the lease from the state it last handed on (not the priors), and no transition is
learnt by two owners."""

from __future__ import annotations

import io
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

import pytest

zenoh = pytest.importorskip("zenoh", reason="three real replicas")

from radrv.runtime import keys  # noqa: E402
from radrv.runtime.messages import Estimate, Transition, decode, encode  # noqa: E402
from radrv.runtime.router import Router, free_tcp_endpoint  # noqa: E402
from radrv.runtime.service import Log, zenoh_config  # noqa: E402
from radrv.runtime.supervise import Supervisor, live_tokens  # noqa: E402

ROBOTS = [f"r{i}" for i in range(1, 11)]
REPLICAS = ("a", "b", "c")


def owners(session: Any) -> dict[str, list[str]]:
    """Per robot, the replicas that answer for it (each robot's state queryable)."""
    out: dict[str, list[str]] = {}
    for robot in ROBOTS:
        replies = list(session.get(keys.state(robot, "estimator"), timeout=2.0))
        out[robot] = sorted(decode_state(r) for r in replies if r.ok is not None)
    return out


def decode_state(reply: Any) -> str:
    import json

    return str(json.loads(reply.ok.payload.to_bytes())["replica"])


def rendezvous(robot: str, members: set[str]) -> str:
    """The owner every replica must agree on: the highest sha256 of robot and replica."""
    import hashlib

    return max(members, key=lambda m: hashlib.sha256(f"{robot}/{m}".encode()).digest())


def wait(cond: Any, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.2)
    return cond()


def send(session: Any, seq: dict[str, int], rounds: int) -> None:
    """``rounds`` transitions s0 -> s0 (branch P9) for every robot, stamped now."""
    for _ in range(rounds):
        for robot in ROBOTS:
            msg = Transition(robot=robot, stamp_ns=time.time_ns(), seq=seq[robot], src=0, dst=0,
                             src_name="s0", dst_name="s0", cause="test")
            seq[robot] += 1
            session.put(keys.key(robot, keys.TRANSITION), encode(msg))
        time.sleep(0.05)


def counted(estimate: Estimate) -> int:
    """The segments (s0 -> s0, sent without a mode: nominal) the estimate has learnt from."""
    return estimate.belief("nominal").observations["s0"]


def test_three_estimator_replicas_share_ten_robots_and_take_over_a_killed_ones(tmp_path: Path) -> None:
    endpoint = free_tcp_endpoint()
    logs = io.StringIO()
    estimates: dict[str, list[Estimate]] = {r: [] for r in ROBOTS}

    def on_estimate(sample: Any) -> None:
        msg = decode(sample.payload.to_bytes(), Estimate)
        estimates[msg.robot].append(msg)

    with Router([endpoint]):
        session = zenoh.open(zenoh_config("client", [endpoint]))
        session.declare_subscriber(keys.key("*", keys.ESTIMATE), on_estimate)
        sup = Supervisor(Log("test", "-", logs), tmp_path)
        try:
            for name in REPLICAS:
                sup.start(name, [sys.executable, "-m", "radrv.cli", "estimator", "--robots", ",".join(ROBOTS),
                                 "--replica", name, "--connect", endpoint])
                time.sleep(0.5)  # they join one after the other: robots move to each as it comes
            tokens = {keys.alive(r, "estimator") for r in ROBOTS}
            alive = lambda: tokens <= live_tokens(session, keys.alive("*", "estimator"))  # noqa: E731
            assert wait(alive, 60), logs.getvalue()
            expected = {r: [rendezvous(r, set(REPLICAS))] for r in ROBOTS}
            assert wait(lambda: owners(session) == expected, 15), (owners(session), expected)
            before = owners(session)

            seq = dict.fromkeys(ROBOTS, 0)
            send(session, seq, 5)
            assert wait(lambda: all(e and counted(e[-1]) == 5 for e in estimates.values()), 10)
            victim = max(REPLICAS, key=lambda n: sum(o == [n] for o in before.values()))
            moved = [r for r, o in before.items() if o == [victim]]
            last_seq = {r: estimates[r][-1].seq for r in ROBOTS}
            os.kill(sup.children[victim].pid, signal.SIGKILL)
            killed_at = time.monotonic()
            # within the lease (1 s) and a tick, every robot is served again, by a live replica
            left = set(REPLICAS) - {victim}
            expected = {r: [rendezvous(r, left)] for r in ROBOTS}
            assert wait(lambda: owners(session) == expected, 10), (owners(session), expected)
            assert time.monotonic() - killed_at < 6
            assert all(expected[r] == before[r] for r in ROBOTS if r not in moved)  # only the dead one's
            # the new owner's first estimate continues the dead one's (its seq, its five
            # observations), not the priors
            def continued() -> bool:
                return all([counted(e) for e in estimates[r] if e.seq > last_seq[r]][:1] == [5]
                           for r in moved)
            assert wait(continued, 5), {r: estimates[r][-3:] for r in moved}
            send(session, seq, 3)
            assert wait(lambda: all(counted(e[-1]) == 8 for e in estimates.values()), 10)
        finally:
            sup.stop()
            session.close()
    for robot, got in estimates.items():
        seqs = [e.seq for e in got]
        # one estimate per seq: no transition was learnt twice, by two owners
        assert len(seqs) == len(set(seqs)), (robot, seqs)
        counts = [counted(e) for e in sorted(got, key=lambda e: e.seq)]
        assert counts == sorted(counts) and counts[-1] == 8, (robot, counts)
