"""The controller's own loop under a flood on its input: the worst gap between its force samples.

A router and the simulated controller run as processes (force at ``--rate`` Hz); a watcher
subscribes to the force samples and records their arrival times. After ``--quiet`` seconds a
flooder publishes ``--messages`` messages on the controller's command key as fast as it can
(``--kind``: ``garbage``, bytes that are no JSON, or ``stale``, well-formed commands for another
robot: both are rejected). The worst gap between consecutive samples while quiet is the baseline;
during the flood it should stay within a few periods. Ends with one ratio line.

    python bench/flood.py [--messages 50000] [--kind garbage|stale] [--rate 100]
"""

from __future__ import annotations

import argparse
import itertools
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    import zenoh
    from radrv.runtime import keys
    from radrv.runtime.messages import Command, encode
    from radrv.runtime.router import free_tcp_endpoint
    from radrv.runtime.service import zenoh_config
    from radrv.runtime.supervise import Supervisor, wait_for_tokens

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--messages", type=int, default=50_000)
    p.add_argument("--kind", choices=("garbage", "stale"), default="garbage")
    p.add_argument("--rate", type=float, default=100.0)
    p.add_argument("--quiet", type=float, default=3.0, help="seconds before the flood (the baseline)")
    args = p.parse_args()

    endpoint = free_tcp_endpoint()
    logs = Path(tempfile.mkdtemp(prefix="radrv-flood-"))
    sup = Supervisor(lambda *_a, **_k: None, logs)
    py = [sys.executable, "-m", "radrv.cli"]
    sup.start("router", [*py, "router", "--listen", endpoint])
    time.sleep(1.5)
    session = zenoh.open(zenoh_config("client", [endpoint]))
    arrivals: list[float] = []
    lock = threading.Lock()

    def on_sample(_sample: object) -> None:
        with lock:
            arrivals.append(time.monotonic())

    sub = session.declare_subscriber(keys.key("r1", keys.WRENCH), on_sample)
    sup.start("controller", [*py, "controller", "--robot", "r1", "--connect", endpoint,
                             "--rate", str(args.rate)])
    missing = wait_for_tokens(session, keys.alive("r1", "*"), {keys.alive("r1", "controller")}, 30.0, sup)
    if missing:
        print(f"the controller did not start; logs in {logs}")
        return 1
    time.sleep(args.quiet)
    flood_start = time.monotonic()
    pub = session.declare_publisher(keys.key("r1", keys.COMMAND))
    stale = encode(Command(robot="r9", stamp_ns=0, seq=0, action="continue", reason="flood",
                           speed_scale=1.0, force_limit_n=30.0, valid_for_s=1.0))
    payload = b"\x00not json" * 8 if args.kind == "garbage" else stale
    for _ in range(args.messages):
        pub.put(payload)
    flood_end = time.monotonic()
    time.sleep(2.0)  # the controller works its queue off
    settled = time.monotonic()
    sub.undeclare()
    session.close()
    sup.stop()
    with lock:
        times = list(arrivals)

    def worst_gap(lo: float, hi: float) -> float:
        inside = [t for t in times if lo <= t <= hi]
        return max((b - a for a, b in itertools.pairwise(inside)), default=float("nan"))

    quiet = worst_gap(flood_start - args.quiet + 0.5, flood_start)
    flood = worst_gap(flood_start, settled)
    period_ms = 1000 / args.rate
    spent = flood_end - flood_start
    print(f"flood: {args.messages} {args.kind} messages on the command key in {spent:.2f} s "
          f"({args.messages / spent:,.0f} msg/s); force at {args.rate:g} Hz "
          f"({period_ms:.0f} ms period); logs in {logs}")
    print(f"worst force-sample gap: quiet {quiet * 1000:.1f} ms, during the flood and after "
          f"{flood * 1000:.1f} ms")
    ratio = flood / quiet
    print(f"worst gap flood / quiet = {ratio:.2f}; goal <= 3 (the loop keeps its period): "
          f"{'met' if ratio <= 3 else 'not met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
