"""Supervised children that do not stop when asked."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

from radrv.runtime.supervise import Supervisor

HANGS_AT_STOP = """
import sys, time
from radrv.runtime.supervise import serve_until_signal

def stuck_in_stop() -> None:
    time.sleep(60)

serve_until_signal(lambda: print("ready", flush=True), stuck_in_stop, lambda *a, **k: None)
"""


def test_a_child_stuck_in_its_stop_leaves_its_stacks_in_its_log_before_the_kill(tmp_path: Path) -> None:
    events: list[tuple[str, dict[str, Any]]] = []
    sup = Supervisor(lambda _level, event, **fields: events.append((event, fields)), tmp_path)
    proc = sup.start("stuck", [sys.executable, "-c", HANGS_AT_STOP], stdout=subprocess.PIPE)
    assert proc.stdout is not None and proc.stdout.readline() == b"ready\n"
    codes = sup.stop(grace_s=0.5)
    assert codes == {"stuck": -9}
    killed = [fields for event, fields in events if event == "child_killed"]
    assert killed and killed[0]["child"] == "stuck" and killed[0]["stacks"] == "in its log"
    assert killed[0]["returncode"] == -9
    log = (tmp_path / "stuck.log").read_text()
    assert "most recent call first" in log and "stuck_in_stop" in log  # where it hung
