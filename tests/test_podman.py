"""The image really built and docker-compose.yml really run under podman (scripts/podman_compose.py):
every service of r1 up, its verdicts and the adapter's commands seen, a clean stop. Minutes, root,
podman, runc, mmdebstrap and podman-compose: run with ``-m slow`` (docs/containers.md)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "podman_compose.py"
SUMMARY = re.compile(r"(\d+) containers, verdicts=(\d+) commands=(\d+) commands_after_verdict=(\d+), "
                     r"stop clean")

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(shutil.which("podman") is None, reason="podman is not installed"),
    pytest.mark.skipif(os.geteuid() != 0, reason="rootful podman: run as root"),
]


def compose_services(*names: str) -> set[str]:
    from ruamel.yaml import YAML

    return {svc for name in names for svc in YAML(typ="safe").load((ROOT / name).read_text())["services"]}


@pytest.mark.parametrize("hosts", [False, True], ids=["plain", "hosts"])
def test_the_compose_deployment_closes_the_loop_under_podman(hosts: bool) -> None:
    done = subprocess.run([sys.executable, str(SCRIPT), *(["--hosts"] if hosts else [])],
                          capture_output=True, text=True, timeout=1800)
    summary = [line for line in done.stdout.splitlines() if line.startswith("SUMMARY")]
    assert done.returncode == 0 and summary, done.stdout[-6000:] + done.stderr[-3000:]
    found = SUMMARY.search(summary[-1])
    assert found, summary[-1]
    containers, verdicts, _, closed = map(int, found.groups())
    files = ("docker-compose.yml", *(["docker-compose.hosts.yml"] if hosts else []))
    assert containers == len(compose_services(*files)), summary[-1]
    assert verdicts > 0 and closed > 0, summary[-1]
