"""docker-compose.yml cannot rot: its service commands are run here, locally, against an embedded
router, and must form a working session; ``docker-compose config`` must accept the file."""

from __future__ import annotations

import io
import queue
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

zenoh = pytest.importorskip("zenoh", reason="eclipse-zenoh is needed to run the compose services")
yaml = pytest.importorskip("ruamel.yaml", reason="ruamel.yaml (a rosbags dependency) parses the compose file")

from radrv.cli.up import PER_ROBOT_SERVICES, wait_alive  # noqa: E402
from radrv.record.reader import Recording  # noqa: E402
from radrv.runtime import keys  # noqa: E402
from radrv.runtime.messages import Command, VerdictSet  # noqa: E402
from radrv.runtime.router import Router, free_tcp_endpoint  # noqa: E402
from radrv.runtime.service import Log, decode_sample, zenoh_config  # noqa: E402
from radrv.runtime.supervise import Supervisor, wait_for_tokens  # noqa: E402
from radrv.services.recorder.service import ready_token  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = ROOT / "docker-compose.yml"
ROUTER_ENDPOINT = "tcp/router:7447"


def compose() -> dict[str, Any]:
    return yaml.YAML(typ="safe").load(COMPOSE.read_text())


def radrv_services() -> dict[str, dict[str, Any]]:
    return {name: svc for name, svc in compose()["services"].items() if "build" in svc}


def local_command(svc: dict[str, Any], endpoint: str, writable: Path | None = None) -> list[str]:
    """The container's command as a local process: router endpoint and mounted paths mapped (a
    read-write mount to ``writable`` when given, so a test writes nothing into the repo)."""
    mounts = {}
    for volume in svc.get("volumes", []):
        host, _, rest = volume.partition(":")
        if host.startswith("."):
            read_only = rest.endswith(":ro")
            inside = rest.split(":")[0]
            mounts[inside] = str((ROOT / host).resolve()) if read_only or writable is None else str(writable)
    args = []
    for arg in svc["command"]:
        arg = endpoint if arg == ROUTER_ENDPOINT else arg
        for inside, outside in mounts.items():
            if arg.startswith(inside + "/"):
                arg = outside + arg[len(inside):]
        args.append(arg)
    return [sys.executable, "-m", "radrv.cli", *args]


def test_compose_has_the_router_and_every_service_of_a_robot_as_clients() -> None:
    services = compose()["services"]
    assert services["router"]["image"].startswith("eclipse/zenoh:")
    radrv = radrv_services()
    recorder = radrv.pop("recorder")
    assert recorder["command"][0] == "record"
    assert recorder["command"][recorder["command"].index("--connect") + 1] == ROUTER_ENDPOINT
    assert sorted(svc["command"][0] for svc in radrv.values()) == sorted(PER_ROBOT_SERVICES)
    for name, svc in radrv.items():
        cmd = svc["command"]
        assert cmd[cmd.index("--connect") + 1] == ROUTER_ENDPOINT, name
        assert cmd[cmd.index("--robot") + 1] == "r1", name
        config = cmd[cmd.index("--config") + 1]
        assert Path(local_command(svc, "x")[-1]).is_file(), f"{name}: {config} is not mounted from the repo"


def test_compose_commands_run_a_session_locally(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))  # the verifier's artifact cache
    endpoint = free_tcp_endpoint()
    logs = io.StringIO()
    inbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
    with Router([endpoint]):
        session = zenoh.open(zenoh_config("client", [endpoint]))
        session.declare_subscriber(keys.all_keys(), inbox.put)
        supervisor = Supervisor(Log("test", "-", logs), tmp_path)
        try:
            services = radrv_services()
            # the recorder first, as `radrv up --record` does: in compose it joins whenever it is up,
            # and here it must hear the first verdicts
            supervisor.start("recorder", local_command(services.pop("recorder"), endpoint, writable=tmp_path))
            missing = wait_for_tokens(session, ready_token(), [ready_token()], 40, supervisor)
            assert not missing, logs.getvalue()
            for name, svc in services.items():
                supervisor.start(name, local_command(svc, endpoint, writable=tmp_path))
            assert wait_alive(session, ["r1"], timeout_s=40, supervisor=supervisor), logs.getvalue()
            seen: set[type] = set()
            deadline = time.monotonic() + 40
            while seen != {VerdictSet, Command} and time.monotonic() < deadline:
                try:
                    decoded = decode_sample(inbox.get(timeout=0.5))
                except queue.Empty:
                    continue
                if decoded is not None and isinstance(decoded[2], VerdictSet | Command):
                    seen.add(type(decoded[2]))
            assert seen == {VerdictSet, Command}, "no verdicts or commands from the compose services"
            time.sleep(1.0)  # what we just saw is still on its way to the recorder, another client
            assert supervisor.check() == []
        finally:
            codes = supervisor.stop()
            session.close()
    assert set(codes.values()) == {0}, (codes, logs.getvalue())
    with Recording(tmp_path / "session.mcap") as rec:  # the compose recorder wrote the session
        counts = {ch.topic: rec.summary.statistics.channel_message_counts.get(cid, 0)
                  for cid, ch in rec.summary.channels.items()}
    assert counts.get("rad/r1/verifier/verdict", 0) > 0 and counts.get("rad/r1/adapter/command", 0) > 0


@pytest.mark.skipif(shutil.which("docker-compose") is None,
                    reason="docker-compose is not installed (Debian package docker-compose)")
def test_docker_compose_accepts_the_file() -> None:
    done = subprocess.run(["docker-compose", "-f", str(COMPOSE), "config", "-q"], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr
