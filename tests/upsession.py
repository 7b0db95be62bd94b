"""Test helpers for a real ``radrv up`` session: start it, connect to its router, wait for its
services, stop it whatever happened (shared by tests/test_up.py and tests/test_faults.py)."""

from __future__ import annotations

import contextlib
import json
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import zenoh
from radrv.cli.up import ANY_OTHER, PER_ROBOT_SERVICES, label
from radrv.runtime import keys
from radrv.runtime.router import free_tcp_endpoint
from radrv.runtime.service import zenoh_config
from radrv.runtime.supervise import live_tokens
from radrv.services.pipeline import BRIDGE, WORLD


def child(service: str) -> str:
    """The child that serves robot r1's ``service`` in a one-robot session: a pipeline service
    serves every robot (``observer[all]``), the controller ``controller[r1]``."""
    return label(service, ["r1"] if service in (WORLD, BRIDGE) else ["r1", ANY_OTHER])


def log_of(log_dir: Path, service: str) -> Path:
    """That child's log in the session's log directory (``observer-all.log``)."""
    return log_dir / f"{child(service).replace('[', '-').rstrip(']')}.log"


def records(path: Path) -> list[dict[str, Any]]:
    """The JSON log records of a log file (other lines, e.g. tracebacks, skipped)."""
    return [json.loads(line) for line in path.read_text().splitlines() if line.startswith("{")]


def connect(endpoint: str, timeout_s: float = 60.0) -> Any:
    """A client session of the router at ``endpoint``, once it listens."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return zenoh.open(zenoh_config("client", [endpoint]))
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def wait_services(session: Any, robots: Sequence[str], timeout_s: float = 60.0) -> bool:
    """Every service of every robot holds its liveliness token (False: not within the timeout)."""
    wanted = {keys.alive(r, s) for r in robots for s in PER_ROBOT_SERVICES}
    deadline = time.monotonic() + timeout_s
    while live_tokens(session, keys.alive("*", "*")) < wanted:
        if time.monotonic() > deadline:
            return False
        time.sleep(0.2)
    return True


class UpSession:
    """A running ``radrv up`` (``proc``), its endpoint, its log (``stderr``) and a client ``session``."""

    def __init__(self, proc: subprocess.Popen[bytes], endpoint: str, stderr: Path, session: Any) -> None:
        self.proc, self.endpoint, self.stderr, self.session = proc, endpoint, stderr, session

    def pids(self) -> dict[str, int]:
        """The latest pid of each child, by label."""
        return {r["child"]: r["pid"] for r in records(self.stderr) if r["event"] == "child_started"}


@contextlib.contextmanager
def up_session(tmp_path: Path, *args: str, robots: Sequence[str] = ("r1",)) -> Iterator[UpSession]:
    """``radrv up --listen <free port> --log-dir tmp_path/logs ARGS``, with every service alive;
    stopped (SIGTERM, then SIGKILL) however the test ends."""
    endpoint = free_tcp_endpoint()
    stderr = tmp_path / "up.err"
    with open(stderr, "w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "radrv.cli", "up", "--listen", endpoint, "--log-dir",
                                 str(tmp_path / "logs"), *args], stderr=err)
    session = None
    try:
        session = connect(endpoint)
        assert wait_services(session, robots), stderr.read_text()[-3000:]
        yield UpSession(proc, endpoint, stderr, session)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if session is not None:
            session.close()
