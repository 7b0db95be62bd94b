"""Build the radrv image and run docker-compose.yml under podman, then check that the loop closes.

    python scripts/podman_compose.py [--hosts] [--keep]

For a machine with podman but no Docker engine and no reachable container registry (docs/containers.md):

1. the base image ``localhost/debian-python:bookworm``, if missing, from Debian packages by mmdebstrap
   (the rootfs tarball cached under /var/tmp/radrv-podman, never in the repository);
2. ``podman build --build-arg BASE=localhost/debian-python:bookworm -t radrv:0.1.0 .``;
3. ``podman-compose up`` of docker-compose.yml (with ``--hosts`` also docker-compose.hosts.yml: two
   routers) and a generated override, in a temporary directory: each ``eclipse/zenoh`` router (its
   image cannot be pulled) runs ``radrv router`` from the project's image with the same endpoints,
   the services' router is published on a free loopback port, the recorder writes to the
   temporary directory;
4. a Zenoh client on that port waits for every service of robot r1 to hold its liveliness token,
   then for verdicts and adapter commands of r1;
5. ``podman-compose stop`` (every container must exit 0), ``down``, and no container of the project
   may be left. ``--keep`` leaves the deployment running instead.

Exit 0 only if all of that held; the last line is a summary with the counts and durations.
Needs root (rootful podman), podman, runc, mmdebstrap and podman-compose (PATH or /opt/podman-compose).
"""

from __future__ import annotations

import argparse
import os
import queue
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = ROOT / "docker-compose.yml"
HOSTS = ROOT / "docker-compose.hosts.yml"
IMAGE = "radrv:0.1.0"
BASE = "localhost/debian-python:bookworm"
CACHE = Path(os.environ.get("RADRV_PODMAN_CACHE", "/var/tmp/radrv-podman"))
PROJECT = "radrv-podman"
ROBOT = "r1"
ROUTER_IMAGE = "eclipse/zenoh"
BASE_PACKAGES = ("python3", "python3-venv", "python3-pip", "ca-certificates")
HOST_CA = Path("/etc/ssl/certs/ca-certificates.crt")
# crun cannot set the default ulimits on these machines, and needs cgroups it does not have
CONTAINERS_CONF = '[containers]\ndefault_ulimits = []\n\n[engine]\nruntime = "runc"\n'

LABELS = {"verdicts": "verdicts", "commands": "commands", "closed": "commands after a verdict"}
FIRST = {"verdicts": "up to first verdict", "commands": "up to first command", "closed": "up to loop closed"}
T0 = time.monotonic()


def say(text: str) -> None:
    print(f"[{time.monotonic() - T0:7.1f}s] {text}", flush=True)


@contextmanager
def step(key: str, name: str, durations: dict[str, float]) -> Iterator[None]:
    """Say ``name`` and how long it took, kept in ``durations[key]`` for the summary."""
    say(f"{name} ...")
    start = time.monotonic()
    yield
    durations[key] = time.monotonic() - start
    say(f"{name}: done in {durations[key]:.1f}s")


def run(cmd: Sequence[str], *, timeout: float, check: bool = True, quiet: bool = False,
        **kwargs: Any) -> subprocess.CompletedProcess[str]:
    """Run ``cmd``; the end of its output is shown if it failed, or unless ``quiet``."""
    done = subprocess.run(list(cmd), text=True, capture_output=True, timeout=timeout,
                          stdin=subprocess.DEVNULL, **kwargs)
    out = (done.stdout + done.stderr).strip()
    if out and (done.returncode != 0 or not quiet):
        print("\n".join("    " + line for line in out.splitlines()[-40:]), flush=True)
    if check and done.returncode != 0:
        raise SystemExit(f"failed ({done.returncode}): {' '.join(cmd)}")
    return done


def podman_compose() -> str:
    for found in (shutil.which("podman-compose"), "/opt/podman-compose/bin/podman-compose"):
        if found and Path(found).is_file():
            return found
    raise SystemExit("podman-compose not found: python3 -m venv /opt/podman-compose && "
                     "/opt/podman-compose/bin/pip install podman-compose")


def build_base(durations: dict[str, float]) -> None:
    if run(["podman", "image", "exists", BASE], timeout=60, check=False, quiet=True).returncode == 0:
        say(f"base image {BASE} exists")
        return
    with step("base", "base image (mmdebstrap + podman import)", durations):
        tarball = CACHE / "debian-python-bookworm.tar"
        if not tarball.is_file():
            CACHE.mkdir(parents=True, exist_ok=True)
            part = tarball.with_suffix(".part.tar")
            include = f"--include={','.join(BASE_PACKAGES)}"
            run(["mmdebstrap", "--variant=minbase", include, "bookworm", str(part)], timeout=1200, quiet=True)
            part.rename(tarball)
        else:
            say(f"rootfs cached at {tarball}")
        run(["podman", "import", str(tarball), BASE], timeout=300, quiet=True)


def build_image(base: str, durations: dict[str, float]) -> None:
    cmd = ["podman", "build", "--network", "host", "--build-arg", f"BASE={base}", "-t", IMAGE]
    if HOST_CA.is_file():  # the host's trust store for pip, e.g. behind a TLS-intercepting proxy
        cmd += ["-v", f"{HOST_CA}:/etc/ssl/certs/ca-certificates.crt:ro"]
    old = image_id(IMAGE)
    with step("build", f"image {IMAGE} (podman build on {base})", durations):
        done = run([*cmd, str(ROOT)], timeout=1800, quiet=True)
        cached = sum(line.startswith("--> Using cache") for line in done.stdout.splitlines())
        say(f"  {cached} of its steps from the layer cache")
    if old and old != image_id(IMAGE):  # the image it replaced, untagged now: 665 MB each
        run(["podman", "rmi", old], timeout=120, quiet=True, check=False)


def image_id(name: str) -> str:
    done = run(["podman", "image", "inspect", "--format", "{{.Id}}", name], timeout=60, quiet=True,
               check=False)
    return done.stdout.strip() if done.returncode == 0 else ""


def load_services(files: Sequence[Path]) -> dict[str, dict[str, Any]]:
    """The services as compose merges ``files`` (enough for image and command: the later wins)."""
    from ruamel.yaml import YAML

    services: dict[str, dict[str, Any]] = {}
    for path in files:
        for name, svc in (YAML(typ="safe").load(path.read_text()).get("services") or {}).items():
            services[name] = {**services.get(name, {}), **svc}
    return services


def router_command(zenohd_args: Sequence[str]) -> list[str]:
    """A zenohd router's arguments as ``radrv router``'s."""
    out = ["router"]
    args = iter(zenohd_args)
    for arg in args:
        if arg in ("--listen", "-l", "--connect", "-e"):
            out += ["--listen" if arg in ("--listen", "-l") else "--connect", next(args)]
        elif arg != "--no-multicast-scouting":  # radrv's sessions never scout by multicast
            raise SystemExit(f"cannot map the zenohd argument {arg!r} onto radrv router")
    return out


def flow(items: Sequence[str]) -> str:
    return "[" + ", ".join(f'"{item}"' for item in items) + "]"


def write_override(services: dict[str, dict[str, Any]], port: int, work: Path) -> tuple[Path, list[str]]:
    """The override compose file (and the routers it replaces): routers from the project's image,
    the services' router on loopback ``port``, the recorder's output in ``work``."""
    lines = ["# generated by scripts/podman_compose.py; not for committing", "services:"]
    routers = [name for name, svc in services.items() if str(svc.get("image", "")).startswith(ROUTER_IMAGE)]
    for name in routers:
        command = router_command(services[name]["command"])
        lines += [f"  {name}:", f"    image: {IMAGE}", f"    command: {flow(command)}"]
        if name == "router":  # the one the services are clients of
            inside = command[command.index("--listen") + 1].rsplit(":", 1)[1]
            lines.append(f"    ports: !override {flow([f'127.0.0.1:{port}:{inside}'])}")
    if "recorder" in services:
        recordings = work / "recordings"
        recordings.mkdir()
        os.chown(recordings, 1000, 1000)  # the image's radrv user
        volumes = [f"{ROOT / 'deploy'}:/config:ro", f"{recordings}:/recordings"]
        lines += ["  recorder:", f"    volumes: !override {flow(volumes)}"]
    path = work / "docker-compose.podman.yml"
    path.write_text("\n".join(lines) + "\n")
    return path, routers


def robot_services(services: dict[str, dict[str, Any]]) -> list[str]:
    """The radrv services of ``ROBOT`` (their subcommands), whose liveliness tokens must appear."""
    out = []
    for svc in services.values():
        command = svc.get("command", [])
        if "--robot" in command and command[command.index("--robot") + 1] == ROBOT:
            out.append(command[0])
    return sorted(out)


def project_containers() -> list[str]:
    done = run(["podman", "ps", "-a", "--filter", f"label=io.podman.compose.project={PROJECT}",
                "--format", "{{.Names}} {{.State}} {{.ExitCode}}"], timeout=60, quiet=True)
    return [line for line in done.stdout.splitlines() if line.strip()]


def still_running(containers: list[str]) -> bool:
    """Every container still running; how often each was restarted (a service that started before
    its router was listening exits and is restarted by compose's policy)."""
    fields = "{{.Name}} {{.State.Status}} {{.RestartCount}}"
    done = run(["podman", "inspect", "--format", fields, *containers], timeout=60, quiet=True, check=False)
    states = [line.split() for line in done.stdout.splitlines() if line.strip()]
    restarted = [f"{name} x{n}" for name, _, n in states if n != "0"]
    say(f"  restarted: {', '.join(restarted)}" if restarted else "  no container restarted")
    stopped = [name for name, status, _ in states if status != "running"]
    if stopped or len(states) != len(containers):
        say(f"  not running: {', '.join(stopped) or done.stderr.strip()}")
    return not stopped and len(states) == len(containers)


def watch(endpoint: str, services: list[str], t_up: float, up_s: float, loop_s: float,
          durations: dict[str, float], counts: dict[str, int]) -> bool:
    """Every service of the robot alive, then verdicts and adapter commands of the robot."""
    from radrv.runtime import keys
    from radrv.runtime.messages import Command, VerdictSet
    from radrv.runtime.service import decode_sample, open_session

    inbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
    session = None
    while session is None:  # the router container may still be starting
        try:
            session = open_session("client", [endpoint], [])
        except ConnectionError as err:
            if time.monotonic() - t_up > up_s:
                say(f"cannot reach the router at {endpoint}: {err}")
                return False
            time.sleep(1.0)
    try:
        for topic in (keys.VERDICT, keys.COMMAND):
            session.declare_subscriber(keys.key(ROBOT, topic), inbox.put)
        with step("alive", f"services of {ROBOT} alive ({', '.join(services)})", durations):
            wanted = {keys.alive(ROBOT, s) for s in services}
            seen: set[str] = set()
            while wanted - seen and time.monotonic() - t_up < up_s:
                replies = session.liveliness().get(keys.alive(ROBOT, "*"), timeout=1.0)
                now = {str(r.ok.key_expr) for r in replies if r.ok is not None}
                for token in sorted(now - seen):
                    say(f"  alive: {token}")
                seen |= now
                time.sleep(0.5)
            if wanted - seen:
                say(f"not alive after {up_s:.0f}s: {', '.join(sorted(wanted - seen))}")
                return False
        durations["up to alive"] = time.monotonic() - t_up
        first: dict[str, float] = {}  # kind: when first seen
        with step("loop", f"loop closes (verdicts, then adapter commands, of {ROBOT})", durations):
            deadline = time.monotonic() + loop_s
            # on for 5 s after a command that followed a verdict: the counts then say the loop keeps going
            while time.monotonic() < (min(deadline, first["closed"] + 5) if "closed" in first else deadline):
                try:
                    decoded = decode_sample(inbox.get(timeout=0.5))
                except queue.Empty:
                    continue
                message = decoded[2] if decoded is not None else None
                if isinstance(message, VerdictSet):
                    kinds = ["verdicts"]
                    detail = ", ".join(f"{v.name}={v.satisfied}" for v in message.verdicts)
                elif isinstance(message, Command):
                    kinds = ["commands", *(["closed"] if "verdicts" in first else [])]
                    detail = f"{message.action}: {message.reason}"
                else:
                    continue
                for kind in kinds:
                    counts[kind] += 1
                    if kind not in first:
                        first[kind] = time.monotonic()
                        durations[FIRST[kind]] = first[kind] - t_up
                        say(f"  first of the {LABELS[kind]}: {detail}")
        say(f"  seen {counts['verdicts']} verdict sets, {counts['commands']} commands "
            f"({counts['closed']} after the first verdicts)")
        return counts["verdicts"] > 0 and counts["closed"] > 0
    finally:
        session.close()


def stop(compose: list[str], durations: dict[str, float], work: Path) -> bool:
    """``stop`` (every container must exit 0), ``down``, and no container of the project left."""
    with step("stop", "podman-compose stop", durations):
        run([*compose, "stop"], timeout=300, cwd=ROOT, quiet=True, check=False)
    stopped = project_containers()
    bad = [c for c in stopped if not c.endswith(" 0")]
    say(f"  not exited 0: {'; '.join(bad)}" if bad else f"  all {len(stopped)} containers exited 0")
    clean = not bad
    with step("down", "podman-compose down", durations):
        clean &= run([*compose, "down"], timeout=300, cwd=ROOT, quiet=True, check=False).returncode == 0
    left = project_containers()
    say(f"  containers left: {'; '.join(left)}" if left else f"  no container of {PROJECT} left")
    recording = work / "recordings" / "session.mcap"
    if recording.is_file():
        from radrv.record.reader import Recording

        with Recording(recording) as rec:
            stats = rec.summary.statistics
            say(f"  the recorder wrote {stats.message_count} messages ({recording.stat().st_size} bytes)")
    return clean and not left


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hosts", action="store_true", help="also docker-compose.hosts.yml: two routers")
    parser.add_argument("--keep", action="store_true", help="leave the deployment running (no stop, no down)")
    parser.add_argument("--base", default=BASE,
                        help=f"the Dockerfile's BASE (default {BASE}, made by mmdebstrap if missing)")
    parser.add_argument("--up-timeout", type=float, default=180.0, help="seconds for the services to come up")
    parser.add_argument("--loop-timeout", type=float, default=120.0, help="seconds for verdicts and commands")
    args = parser.parse_args(argv)

    from radrv.runtime.router import free_tcp_endpoint

    if os.geteuid() != 0:
        raise SystemExit("run as root: rootful podman (docs/containers.md)")
    for tool in ("podman", "runc", *(["mmdebstrap"] if args.base == BASE else [])):
        if shutil.which(tool) is None:
            raise SystemExit(f"{tool} is not installed: apt-get install -y podman runc mmdebstrap")
    compose_bin = podman_compose()
    durations: dict[str, float] = {}
    counts = dict.fromkeys(LABELS, 0)
    files = [COMPOSE, *([HOSTS] if args.hosts else [])]
    work = Path(tempfile.mkdtemp(prefix="radrv-podman-"))
    os.chmod(work, 0o755)
    (work / "containers.conf").write_text(CONTAINERS_CONF)
    os.environ["CONTAINERS_CONF"] = str(work / "containers.conf")
    if left := project_containers():
        say(f"containers of {PROJECT} left from an earlier run: removing them")
        run(["podman", "rm", "-f", "-t", "5", *(c.split()[0] for c in left)], timeout=120)
    if args.base == BASE:
        build_base(durations)
    build_image(args.base, durations)

    services = load_services(files)
    endpoint = free_tcp_endpoint()
    override, routers = write_override(services, int(endpoint.rsplit(":", 1)[1]), work)
    say(f"override {override}: {', '.join(routers)} as `radrv router`, router published at {endpoint}")
    compose = [compose_bin, "-p", PROJECT, *(a for f in [*files, override] for a in ("-f", str(f)))]
    ok = clean = False
    containers: list[str] = []
    try:
        t_up = time.monotonic()
        with step("up", f"podman-compose up ({' + '.join(f.name for f in files)})", durations):
            run([*compose, "up", "-d", "--no-build"], timeout=300, cwd=ROOT, quiet=True)
        containers = [c.split()[0] for c in project_containers()]
        say(f"  {len(containers)} containers: {', '.join(containers)}")
        ok = watch(endpoint, robot_services(services), t_up, args.up_timeout, args.loop_timeout,
                   durations, counts)
        ok &= still_running(containers)
        if not ok:
            subprocess.run([*compose, "logs", "--tail", "20"], timeout=120, cwd=ROOT, check=False)
    finally:
        if args.keep and containers:
            clean = True
            say(f"left running; stop: CONTAINERS_CONF={work / 'containers.conf'} {' '.join(compose)} down"
                f" && rm -r {work}")
        else:
            clean = stop(compose, durations, work)
            shutil.rmtree(work, ignore_errors=True)
        timing = ", ".join(f"{k} {v:.1f}s" for k, v in durations.items())
        print(f"SUMMARY {'OK' if ok and clean else 'FAILED'}: {'hosts' if args.hosts else 'plain'}, "
              f"{len(containers)} containers, verdicts={counts['verdicts']} commands={counts['commands']} "
              f"commands_after_verdict={counts['closed']}, "
              f"stop {'skipped (--keep)' if args.keep else 'clean' if clean else 'NOT clean'}; {timing}; "
              f"total {time.monotonic() - T0:.1f}s", flush=True)
    return 0 if ok and clean else 1


if __name__ == "__main__":
    sys.exit(main())
