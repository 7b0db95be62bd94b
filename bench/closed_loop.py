"""Closed-loop evaluation speed: dressing attempts simulated per second by ``radrv evaluate``.

The same command (the snag-prone scenario, the adaptive policy, 50 Hz force, the observer's tagging
on every sample) as a fresh process each time, whole processes timed (start-up included, so use
enough sessions): this revision on every core, this revision on one worker, and with
``--against REV`` an earlier revision (a temporary git worktree) in the same run. Each is also
checked to print the same summary as this revision on one worker where the revisions agree on the
results, so speed never comes from simulating something else. Every process runs as an installed
package does, its modules' bytecode cached (a private ``PYTHONPYCACHEPREFIX``, each command run
once untimed first), even under ``PYTHONDONTWRITEBYTECODE``.

    python bench/closed_loop.py [--sessions 40] [--repeat 3] [--against REV]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from revision import remove_worktree, worktree

Summary = dict[str, object]  # what radrv evaluate --json prints


def run(env: dict[str, str], sessions: int, extra: list[str]) -> tuple[float, Summary]:
    """(seconds, the JSON summary) of one ``radrv evaluate`` process."""
    cmd = [sys.executable, "-m", "radrv.cli", "evaluate", "--scenario", "snag_prone", "--policy", "adaptive",
           "--sessions", str(sessions), "--json", *extra]
    start = time.perf_counter()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return time.perf_counter() - start, json.loads(done.stdout)


def best(env: dict[str, str], sessions: int, extra: list[str], repeat: int) -> tuple[float, Summary]:
    run(env, 1, ["--episodes", "1", *extra])  # untimed: its bytecode cached
    runs = [run(env, sessions, extra) for _ in range(repeat)]
    return min(t for t, _ in runs), runs[0][1]


def cached(env: dict[str, str], cache: Path) -> dict[str, str]:
    """``env`` writing and reading bytecode under ``cache``."""
    out = {k: v for k, v in env.items() if k != "PYTHONDONTWRITEBYTECODE"}
    out["PYTHONPYCACHEPREFIX"] = str(cache)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sessions", type=int, default=40,
                        help="sessions per run (default 40, 6 attempts each)")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each (best; default 3)")
    parser.add_argument("--against", metavar="REV", help="also time this git revision (sequential then)")
    args = parser.parse_args()
    rows: list[tuple[str, float, Summary]] = []
    with tempfile.TemporaryDirectory(prefix="radrv-closed-loop-") as tmp:
        env = cached(dict(os.environ), Path(tmp) / "pycache")
        t, out = best(env, args.sessions, [], args.repeat)
        rows.append(("this revision, every core", t, out))
        t, one = best(env, args.sessions, ["--workers", "1"], args.repeat)
        rows.append(("this revision, one worker", t, one))
        if args.against:
            where = Path(tmp) / "base"
            base = cached(worktree(args.against, where), Path(tmp) / "pycache-base")
            try:
                t, then = best(base, args.sessions, [], args.repeat)
            finally:
                remove_worktree(where)
            rows.append((f"revision {args.against}", t, then))
    attempts = args.sessions * int(out["episodes_per_session"])  # type: ignore[call-overload]
    print(f"{'':<34}{'seconds':>9}{'attempts/s':>12}  same summary as one worker")
    for label, seconds, summary in rows:
        print(f"{label:<34}{seconds:>9.2f}{attempts / seconds:>12.1f}  {summary == one}")
    if any(summary != one for _, _, summary in rows[:2]):
        sys.exit("the number of workers changed the results")
    baseline = rows[-1][1]
    ratio = baseline / rows[0][1]
    against = f"revision {args.against}" if args.against else "one worker"
    print(f"closed loop: {attempts / rows[0][1]:.1f} attempts/s, {ratio:.2f}x {against} (goal >= 10x the "
          "attempts per second before issue 15)")


if __name__ == "__main__":
    main()
