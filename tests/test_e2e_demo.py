"""``radrv demo`` as the README's quick start runs it: finishes by itself, summary tables at the end."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("zenoh", reason="eclipse-zenoh is needed for radrv demo")

from radrv.runtime.config import load_config
from radrv.runtime.instance import instance_of
from radrv.services.controller.scenario import load_scenario, model_params


@pytest.mark.parametrize("secure", [[], ["--secure"], ["--secure", "--ros"]],
                         ids=["plain", "secure", "secure-ros"])
def test_demo_runs_a_session_and_summarises_it(tmp_path: Path, secure: list[str]) -> None:
    """Secured (TLS, one identity per service, the router's rules) it runs as before; so it does
    with the robot speaking ROS 2 through the bridge, each under its own rules."""
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path)}  # a fresh install: the verifier compiles
    done = subprocess.run([sys.executable, "-m", "radrv.cli", "demo", "--episodes", "2", "--speedup", "15",
                           *secure], capture_output=True, text=True, timeout=120, env=env)
    assert done.returncode == 0, done.stderr
    out = done.stdout
    assert "== robot r1: 3 dressing attempts started" in out
    truth = model_params(load_scenario("snag_prone").truth)
    rows = {m[1]: m for m in re.finditer(r"^(P\d+|p10)\s+(\d\.\d{3})\s+(\S+)", out, re.M)}
    assert set(rows) == set(instance_of(load_config()).params)
    for p, m in rows.items():
        assert 0 <= float(m[2]) <= 1
        assert m[3] == ("(policy)" if p not in truth else f"{truth[p]:.3f}")  # the hidden truth, shown
    for name in ("H1", "H2", "H3", "H5"):
        assert re.search(rf"^{name}\s+\d+\s+\d+\s+\d+\s", out, re.M), name  # checks, held, violated
    assert re.search(r"^commands issued: \d+ .*decisions: ", out, re.M)
    # the session is recorded and drawn: the report beside the recording, its robot and its pictures
    page = Path(re.search(r"; report (\S+\.html) ", out)[1])
    text = page.read_text()
    assert page.with_suffix(".mcap").is_file() and "Robot r1" in text and text.count("<img ") == 3
