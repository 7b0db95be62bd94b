"""``radrv estimator --state FILE``: beliefs survive a restart of the process."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

zenoh = pytest.importorskip("zenoh", reason="eclipse-zenoh is needed for the estimator service")

from radrv.runtime import keys  # noqa: E402
from radrv.runtime.messages import Transition, encode  # noqa: E402
from radrv.runtime.router import Router, free_tcp_endpoint  # noqa: E402
from radrv.runtime.service import query_state, zenoh_config  # noqa: E402


def start(endpoint: str, state: Path) -> subprocess.Popen[str]:
    cmd = ["estimator", "--robot", "r1", "--connect", endpoint, "--state", str(state)]
    return subprocess.Popen([sys.executable, "-m", "radrv.cli", *cmd], stderr=subprocess.DEVNULL, text=True)


def wait_state(session: Any, timeout_s: float = 20) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        state = query_state(session, "r1", "estimator", timeout_s=0.5)
        if state is not None:
            return state
    raise AssertionError("estimator did not answer")


def test_beliefs_survive_a_restart(tmp_path: Path) -> None:
    endpoint, path = free_tcp_endpoint(), tmp_path / "beliefs.json"
    with Router([endpoint]):
        session = zenoh.open(zenoh_config("client", [endpoint]))
        proc = start(endpoint, path)
        try:
            wait_state(session)
            for seq, dst in enumerate((0, 0, 1)):  # two segments without a snag, then a suspicion
                session.put(keys.key("r1", keys.TRANSITION), encode(Transition(  # stamped now: the
                    robot="r1", stamp_ns=time.time_ns(), seq=seq, src=0, dst=dst,  # service refuses
                    src_name="dressingProcess", dst_name="x", cause="test")))  # what is far from it
            deadline = time.monotonic() + 10
            while (before := wait_state(session)["snapshot"])["beliefs"]["nominal"]["s0"]["count"] < 3:
                assert time.monotonic() < deadline, before
                time.sleep(0.1)
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(timeout=10) == 0
            saved = json.loads(path.read_text())
            assert saved["beliefs"] == before["beliefs"] and saved["shared"] == before["shared"]
            # the nominal speed's (a transition's mode unless it says): the compliant one's untouched
            assert before["beliefs"]["compliant"]["s0"]["count"] == 0
            proc = start(endpoint, path)
            after = wait_state(session)["snapshot"]
            assert after["beliefs"] == before["beliefs"] and after["shared"] == before["shared"]
            # ... and the restored estimate is published at once, as the next in the sequence
            deadline = time.monotonic() + 10
            while (after := wait_state(session)["snapshot"])["seq"] == before["seq"]:
                assert time.monotonic() < deadline, after
                time.sleep(0.05)
            assert after["seq"] == before["seq"] + 1 and after["beliefs"] == before["beliefs"]
            assert after["params"] == before["params"]
        finally:
            proc.send_signal(signal.SIGTERM)
            proc.wait(timeout=10)
            session.close()


def test_a_broken_state_file_is_a_one_line_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('{"beliefs": {}}')
    done = subprocess.run([sys.executable, "-m", "radrv.cli", "estimator", "--state", str(bad),
                           "--connect", "tcp/127.0.0.1:1"], capture_output=True, text=True, timeout=30)
    assert done.returncode == 2
    [line] = done.stderr.strip().splitlines()
    assert line == (f"radrv estimator: error: state file {bad}: cannot restore the estimator's state: "
                    "no 'nominal'")
