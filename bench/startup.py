"""Service start-up: from ``exec`` to the service's liveliness token on the router, and ``--help``.

Each of controller, observer, estimator, verifier and adapter is started ``--repeat`` times with
``--robot r1`` against one router; the time until ``rad/r1/alive/<service>`` appears is its
start-up (imports, configuration, the verifier's artifact from a warm cache, the Zenoh session,
its declarations). The baseline, measured in the same run the same way: a bare Python process that
imports zenoh, opens a client session and declares a token. With ``--against REV`` the same
services of an earlier revision (a temporary git worktree) are measured in turn, so a change can
be held to "as fast as before".

    python bench/startup.py [--repeat 5] [--against a36932f]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from radrv.runtime import keys
from radrv.runtime.router import Router, free_tcp_endpoint
from radrv.runtime.service import zenoh_config
from radrv.runtime.supervise import live_tokens
from radrv.services.pipeline import SERVICES
from revision import remove_worktree, worktree

BARE = """import sys, time, zenoh
c = zenoh.Config()
c.insert_json5("mode", '"client"')
c.insert_json5("connect/endpoints", '["%s"]' % sys.argv[1])
c.insert_json5("scouting/multicast/enabled", "false")
s = zenoh.open(c)
t = s.liveliness().declare_token(sys.argv[2])
time.sleep(60)
"""


def time_to_token(session: Any, cmd: list[str], token: str, env: dict[str, str]) -> float:
    """Seconds from starting ``cmd`` until ``token`` is alive (the process is then stopped)."""
    import zenoh

    while live_tokens(session, token, timeout_s=0.5):  # the previous run's gone first
        time.sleep(0.1)
    seen = []

    def on_token(sample: Any) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            seen.append(time.monotonic())

    sub = session.liveliness().declare_subscriber(token, on_token)
    started = time.monotonic()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        while not seen and time.monotonic() - started < 60:
            if proc.poll() is not None:
                raise SystemExit(f"bench: {' '.join(cmd)} exited with {proc.returncode}: "
                                 f"{proc.stderr.read().decode()[-2000:] if proc.stderr else ''}")
            time.sleep(0.002)
        if not seen:
            raise SystemExit(f"bench: no {token} after 60 s")
        return seen[0] - started
    finally:
        proc.terminate()
        try:
            proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:  # reported, not timed: the start-up was measured
            proc.kill()
            proc.communicate()
            print(f"bench: warning: {' '.join(cmd)} did not stop within 10 s of SIGTERM (killed)",
                  file=sys.stderr, flush=True)
        sub.undeclare()


def help_time(cmd: list[str], env: dict[str, str]) -> float:
    started = time.monotonic()
    subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, check=True)
    return time.monotonic() - started


def measure(endpoint: str, session: Any, env: dict[str, str], repeat: int) -> dict[str, tuple[float, float]]:
    """Per service (and the bare client): median seconds to its token, median ``--help``."""
    out: dict[str, tuple[float, float]] = {}
    token = keys.alive("r1", "bare")
    bare = [sys.executable, "-c", BARE, endpoint, token]
    imports = [sys.executable, "-c", "import zenoh"]
    ready = statistics.median(time_to_token(session, bare, token, env) for _ in range(repeat))
    out["bare zenoh client"] = (ready, statistics.median(help_time(imports, env) for _ in range(repeat)))
    for svc in SERVICES:
        cmd = [sys.executable, "-m", "radrv.cli", svc, "--robot", "r1", "--connect", endpoint]
        ready = [time_to_token(session, cmd, keys.alive("r1", svc), env) for _ in range(repeat)]
        helps = [help_time([sys.executable, "-m", "radrv.cli", svc, "--help"], env) for _ in range(repeat)]
        out[svc] = (statistics.median(ready), statistics.median(helps))
        print(f"bench: {svc}: ready {out[svc][0]:.3f} s, --help {out[svc][1]:.3f} s", file=sys.stderr)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=5, help="starts per service (median; default 5)")
    parser.add_argument("--against", metavar="REV", help="also measure this git revision's services")
    args = parser.parse_args()
    import zenoh

    endpoint = free_tcp_endpoint()
    with tempfile.TemporaryDirectory(prefix="radrv-startup-") as tmp:
        env = {**os.environ, "XDG_CACHE_HOME": str(Path(tmp) / "cache")}
        with Router([endpoint]):
            session = zenoh.open(zenoh_config("client", [endpoint]))
            verifier = [sys.executable, "-m", "radrv.cli", "verifier", "--robot", "r1", "--connect", endpoint]
            time_to_token(session, verifier, keys.alive("r1", "verifier"), env)  # the artifact cache, warm
            now = measure(endpoint, session, env, args.repeat)
            before = None
            if args.against:
                base = worktree(args.against, Path(tmp) / "base")
                try:
                    before = measure(endpoint, session, {**base, "XDG_CACHE_HOME": env["XDG_CACHE_HOME"]},
                                     args.repeat)
                finally:
                    remove_worktree(Path(tmp) / "base")
            session.close()
    bare = now["bare zenoh client"][0]
    head = f"{'process':<20} {'ready s':>8} {'/ bare':>7} {'--help s':>9}"
    print(head + (f" {'ready ' + args.against:>16} {'now/then':>9}" if before else ""))
    for name, (ready, helped) in now.items():
        line = f"{name:<20} {ready:>8.3f} {ready / bare:>7.2f} {helped:>9.3f}"
        if before:
            line += f" {before[name][0]:>16.3f} {ready / before[name][0]:>9.2f}"
        print(line)
    if before:
        worst = max(now[s][0] / before[s][0] for s in SERVICES)
        print(f"goal start-up now / {args.against} <= 1.1 for every service: worst {worst:.2f}: "
              f"{'met' if worst <= 1.1 else 'NOT met'}")
    else:
        worst = max(now[s][0] / bare for s in SERVICES)
        print(f"start-up / bare zenoh client: worst {worst:.2f} (give --against REV for the goal)")


if __name__ == "__main__":
    main()
