"""docker-compose.yml and its secured overlay cannot rot: their service commands are run here,
locally, against an embedded router (the secured one opened from the very ``router.json5`` the
compose router loads), and must form a working session; ``docker-compose config`` must accept them."""

from __future__ import annotations

import contextlib
import io
import json
import queue
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

zenoh = pytest.importorskip("zenoh", reason="eclipse-zenoh is needed to run the compose services")
yaml = pytest.importorskip("ruamel.yaml", reason="ruamel.yaml (a rosbags dependency) parses the compose file")

from radrv.cli.up import PER_ROBOT_SERVICES, wait_alive  # noqa: E402
from radrv.record.reader import Recording  # noqa: E402
from radrv.runtime import keys  # noqa: E402
from radrv.runtime.identity import read_identity, tls_endpoint  # noqa: E402
from radrv.runtime.messages import Command, VerdictSet  # noqa: E402
from radrv.runtime.router import Router, free_tcp_endpoint  # noqa: E402
from radrv.runtime.service import Log, decode_sample, open_session  # noqa: E402
from radrv.runtime.supervise import Supervisor, wait_for_tokens  # noqa: E402
from radrv.services.access import issue_credentials  # noqa: E402
from radrv.services.pipeline import PIPELINE  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = ROOT / "docker-compose.yml"
SECURE = ROOT / "docker-compose.secure.yml"
ROS = ROOT / "docker-compose.ros.yml"
HOSTS = ROOT / "docker-compose.hosts.yml"
ROUTER_ENDPOINT = "tcp/router:7447"
SECURE_ENDPOINT = "tls/router:7447"
CREDENTIALS = "./deploy/credentials"  # made by radrv credentials, never in the repository


def compose(path: Path = COMPOSE) -> dict[str, Any]:
    return yaml.YAML(typ="safe").load(path.read_text())


def radrv_services(overlay: Path | None = None) -> dict[str, dict[str, Any]]:
    """The radrv containers, with ``overlay`` merged as compose merges it (its command replaces the
    base's, its volumes are added, its new services join)."""
    services = {name: svc for name, svc in compose()["services"].items() if "build" in svc}
    for name, over in (compose(overlay)["services"] if overlay else {}).items():
        if name in services:
            services[name] = {**services[name], "command": over["command"],
                              "volumes": [*services[name].get("volumes", []), *over.get("volumes", [])]}
        elif "build" in over:
            services[name] = over
    return services


def local_command(svc: dict[str, Any], endpoint: str, writable: Path | None = None,
                  credentials: Path | None = None) -> list[str]:
    """The container's command as a local process: router endpoint and mounted paths mapped (a
    read-write mount to ``writable`` when given, so a test writes nothing into the repo; the
    credentials' mounts to ``credentials``)."""
    mounts = {}
    for volume in svc.get("volumes", []):
        host, _, rest = volume.partition(":")
        inside = rest.split(":")[0]
        if host.startswith(CREDENTIALS) and credentials is not None:
            mounts[inside] = str(credentials / host.removeprefix(CREDENTIALS + "/"))
        elif host.startswith("."):
            read_only = rest.endswith(":ro")
            mounts[inside] = str((ROOT / host).resolve()) if read_only or writable is None else str(writable)
    args = []
    for arg in svc["command"]:
        arg = endpoint if arg in (ROUTER_ENDPOINT, SECURE_ENDPOINT) else arg
        for inside, outside in mounts.items():
            if arg == inside:
                arg = outside
            elif arg.startswith(inside + "/"):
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
        # as radrv up runs them: the robot's controller, the pipeline for every robot that appears
        robots = ["--robot", "r1"] if name == "controller-r1" else ["--robots", "r1,*"]
        assert cmd[1:3] == robots, name
        config = cmd[cmd.index("--config") + 1]
        assert Path(local_command(svc, "x")[-1]).is_file(), f"{name}: {config} is not mounted from the repo"


def test_the_secured_overlay_is_the_base_over_tls_each_service_with_its_own_identity_only() -> None:
    """As ``radrv up --secure`` runs them: the same commands on tls/, plus the service's own
    credentials; each container mounts its own identity and the authority's certificate, never
    another's key, and no container the authority's key."""
    base, secure = radrv_services(), radrv_services(SECURE)
    assert set(compose(SECURE)["services"]) == {"router", *base}
    for name, svc in secure.items():
        user = "recorder" if name == "recorder" else svc["command"][0]
        plain = [SECURE_ENDPOINT if a == ROUTER_ENDPOINT else a for a in base[name]["command"]]
        assert svc["command"] == [*plain, "--credentials", f"/credentials/{user}.credentials"], name
        mounted = {v.split(":")[0].removeprefix(CREDENTIALS + "/") for v in svc["volumes"]
                   if v.startswith(CREDENTIALS)}
        assert mounted == {f"{user}.credentials", f"{user}.pem", f"{user}.key", "ca.pem"}, name
    router = compose(SECURE)["services"]["router"]
    mounted = {v.split(":")[0].removeprefix(CREDENTIALS + "/") for v in router["volumes"]}
    assert mounted == {"router.json5", "users.txt", "router.pem", "router.key", "ca.pem"}
    assert router["command"] == ["-c", "/credentials/router.json5"]
    assert router["working_dir"] == "/credentials"


@contextlib.contextmanager
def compose_router(tmp_path: Path, secure: bool,
                   monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[str, Any]]:
    """The compose router on a free port (endpoint, and the credentials directory if secure):
    secured, it is opened from the ``router.json5`` that ``radrv credentials`` made, as zenohd
    would, from that directory."""
    if not secure:
        endpoint = free_tcp_endpoint()
        with Router([endpoint]):
            yield endpoint, None
        return
    credentials = tmp_path / "credentials"
    issue_credentials(credentials)
    endpoint = tls_endpoint(free_tcp_endpoint())
    with monkeypatch.context() as m:
        m.chdir(credentials)
        conf = zenoh.Config.from_file(str(credentials / "router.json5"))
        conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
        router = zenoh.open(conf)
    try:
        yield endpoint, credentials
    finally:
        router.close()


def test_the_hosts_overlay_splits_robots_and_services_over_two_connected_routers() -> None:
    """As tests/test_routers.py runs them: the controller a client of the robots' router, every
    other service of the services' router, which connects to the robots'."""
    overlay = compose(HOSTS)["services"]
    robots_router = overlay["router-robots"]["command"]
    port = robots_router[robots_router.index("--listen") + 1].rsplit(":", 1)[1]
    robots_endpoint = f"tcp/router-robots:{port}"
    router = overlay["router"]["command"]
    assert router[router.index("--connect") + 1] == robots_endpoint
    for name, svc in radrv_services(HOSTS).items():
        connect = svc["command"][svc["command"].index("--connect") + 1]
        assert connect == (robots_endpoint if name.startswith("controller") else ROUTER_ENDPOINT), name


def test_the_ros_overlay_is_radrv_up_ros() -> None:
    """The simulated robot speaks ROS 2 and a bridge translates, as ``radrv up --ros`` runs them."""
    from radrv.cli.up import Launch, service_commands

    services = radrv_services(ROS)
    up = {label.split("[")[0]: cmd[3:] for label, cmd in service_commands(["r1"], Launch("x", ros=True))}
    commands = sorted(svc["command"][0] for svc in services.values() if svc["command"][0] != "record")
    assert commands == sorted(up)
    assert "--ros" in services["controller-r1"]["command"] and "--ros" in up["controller"]
    for svc in PIPELINE:
        assert services[svc]["command"][1:3] == ["--robots", "r1,*"], svc
        assert up[svc][up[svc].index("--robots") + 1] == "r1,*", svc
    assert services["bridge-r1"]["command"][:3] == ["bridge", "--robot", "r1"]


@pytest.mark.parametrize("overlay", [None, SECURE, ROS], ids=["plain", "secure", "ros"])
def test_compose_commands_run_a_session_locally(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                overlay: Path | None) -> None:
    secure = overlay == SECURE
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))  # the verifier's artifact cache
    logs = io.StringIO()
    inbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
    with compose_router(tmp_path, secure, monkeypatch) as (endpoint, credentials):
        viewer = None if credentials is None else read_identity(credentials / "viewer.credentials")
        session = open_session("client", [endpoint], [], viewer)
        session.declare_subscriber(keys.all_keys(), inbox.put)
        supervisor = Supervisor(Log("test", "-", logs), tmp_path)
        try:
            services = radrv_services(overlay)

            def command(name: str) -> list[str]:
                return local_command(services.pop(name), endpoint, tmp_path, credentials)

            # the recorder first, as `radrv up --record` does: in compose it joins whenever it is up,
            # and here it must hear the first verdicts
            supervisor.start("recorder", command("recorder"))
            missing = wait_for_tokens(session, keys.ready("record"), [keys.ready("record")], 40, supervisor)
            assert not missing, logs.getvalue()
            for name in list(services):
                supervisor.start(name, command(name))
            robot = ("controller", "bridge", *PIPELINE) if overlay == ROS else PER_ROBOT_SERVICES
            alive = wait_alive(session, ["r1"], timeout_s=40, supervisor=supervisor, services=robot)
            assert alive, logs.getvalue()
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
    failed = {label: (tmp_path / f"{label}.log").read_text()[-4000:] for label, rc in codes.items() if rc}
    assert not failed, (codes, logs.getvalue(), failed)  # a killed one's log ends with its stacks
    with Recording(tmp_path / "session.mcap") as rec:  # the compose recorder wrote the session
        counts = {ch.topic: rec.summary.statistics.channel_message_counts.get(cid, 0)
                  for cid, ch in rec.summary.channels.items()}
    assert counts.get("rad/r1/verifier/verdict", 0) > 0 and counts.get("rad/r1/adapter/command", 0) > 0


@pytest.mark.skipif(shutil.which("docker-compose") is None,
                    reason="docker-compose is not installed (Debian package docker-compose)")
def test_docker_compose_accepts_the_files() -> None:
    for files in ([COMPOSE], [COMPOSE, SECURE], [COMPOSE, ROS], [COMPOSE, HOSTS]):
        done = subprocess.run(["docker-compose", *(a for f in files for a in ("-f", str(f))), "config", "-q"],
                              capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, done.stderr
