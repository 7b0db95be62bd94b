"""The bridge's cost: latency it adds to a 1 kHz ROS 2 force stream, against a raw Zenoh relay.

A router runs; a "robot" publishes ``geometry_msgs/WrenchStamped`` at ``--rate`` Hz exactly as an
rmw_zenoh node does (CDR, 33-byte attachment, the header stamped with the send time) for
``--seconds``. Two relays are timed in turn, each its own process between the robot and a watcher:
``radrv bridge`` (decode the attachment and CDR, check, convert, publish a radrv ``Wrench``) and a
raw Zenoh relay that re-puts the same bytes on another key (the same hops, no work), alternately,
``--repeat`` times each (the best run of each counts: the first run also warms the router up).
The watcher reads each sample's send time and reports p50 / p99 latency and the samples lost.
Ends with one ratio line: bridge p99 / relay p99.

    python bench/bridge.py [--rate 1000] [--seconds 10] [--repeat 2]
"""

from __future__ import annotations

import argparse
import os
import statistics
import struct
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RELAYED = "bench/relayed"


def relay(endpoint: str, key: str) -> None:
    """The baseline: every sample on ``key`` put again, byte for byte, on ``RELAYED``."""
    import zenoh
    from radrv.runtime.service import zenoh_config

    session = zenoh.open(zenoh_config("client", [endpoint]))
    pub = session.declare_publisher(RELAYED)
    held = [session.declare_subscriber(key, lambda s: pub.put(s.payload.to_bytes())),
            session.liveliness().declare_token("bench/relay_ready")]  # undeclared when dropped
    while held:
        time.sleep(1)


def wrench_payloads() -> tuple[str, str, Any]:
    """The robot's key for the bridge and for the relay (each hears only its own stream), and a
    function making the CDR of a sample stamped ``t_ns``."""
    from radrv.ros2.types import RosTypes
    from radrv.ros2.wire import RmwZenoh

    types = RosTypes("jazzy")
    key = RmwZenoh(types).key("/wrench", "geometry_msgs/msg/WrenchStamped")
    relay_key = RmwZenoh(types).key("/bench/wrench", "geometry_msgs/msg/WrenchStamped")
    t = types.store.types
    vec = t["geometry_msgs/msg/Vector3"]

    def cdr(t_ns: int) -> bytes:
        sec, nanosec = divmod(t_ns, 10**9)
        header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
                                          frame_id="ft")
        msg = t["geometry_msgs/msg/WrenchStamped"](header=header, wrench=t["geometry_msgs/msg/Wrench"](
            force=vec(x=0.0, y=0.0, z=8.0), torque=vec(x=0.0, y=0.0, z=0.0)))
        return types.serialize(msg, "geometry_msgs/msg/WrenchStamped")

    return key, relay_key, cdr


def run(session: Any, key: str, cdr: Any, watch: str, stamp_of: Any, rate: float,
        seconds: float) -> list[float]:
    """Publish for ``seconds`` at ``rate``; latencies (ms) of the samples that arrived on ``watch``."""
    latencies: list[float] = []
    lock = threading.Lock()

    def on_sample(sample: Any) -> None:
        got = time.time_ns()
        with lock:
            latencies.append((got - stamp_of(sample.payload.to_bytes())) / 1e6)

    sub = session.declare_subscriber(watch, on_sample)
    pub = session.declare_publisher(key)
    time.sleep(0.5)
    period = 1 / rate
    count = int(rate * seconds)
    start = time.monotonic()
    for i in range(count):
        while (wait := start + i * period - time.monotonic()) > 0:
            time.sleep(min(wait, 0.0005))
        now = time.time_ns()
        pub.put(cdr(now), attachment=struct.pack("<qqB", i + 1, now, 16) + bytes(16))
    time.sleep(1.0)
    sub.undeclare()
    pub.undeclare()
    with lock:
        return list(latencies)


def burst(session: Any, key: str, cdr: Any, watch: str, count: int) -> tuple[int, float]:
    """``count`` samples as fast as they can be put; how many arrive, at what rate (samples/s)."""
    arrived: list[float] = []
    sub = session.declare_subscriber(watch, lambda _s: arrived.append(time.monotonic()))
    pub = session.declare_publisher(key)
    time.sleep(0.5)
    start = time.monotonic()
    for i in range(count):
        now = time.time_ns()
        pub.put(cdr(now), attachment=struct.pack("<qqB", i + 1, now, 16) + bytes(16))
    deadline = time.monotonic() + 30
    while len(arrived) < count and time.monotonic() < deadline:
        time.sleep(0.1)
    sub.undeclare()
    pub.undeclare()
    return len(arrived), len(arrived) / (max(arrived) - start) if arrived else 0.0


def summary(name: str, latencies: list[float], sent: int) -> tuple[float, float]:
    qs = statistics.quantiles(latencies, n=100) if len(latencies) > 1 else [float("nan")] * 99
    p50, p99 = qs[49], qs[98]
    print(f"{name:>7}: {len(latencies)} of {sent} arrived ({sent - len(latencies)} lost), "
          f"p50 {p50:.2f} ms, p99 {p99:.2f} ms")
    return p50, p99


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rate", type=float, default=1000.0)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--repeat", type=int, default=2)
    p.add_argument("--burst", type=int, default=5_000,
                   help="samples put as fast as possible, for throughput (default %(default)s)")
    p.add_argument("--relay", metavar="ENDPOINT", help=argparse.SUPPRESS)  # the baseline's process
    args = p.parse_args()
    key, relay_key, cdr = wrench_payloads()
    if args.relay:
        relay(args.relay, relay_key)
        return 0

    import zenoh
    from radrv.runtime import keys
    from radrv.runtime.messages import Wrench, decode
    from radrv.runtime.router import Router, free_tcp_endpoint
    from radrv.runtime.service import zenoh_config
    from radrv.runtime.supervise import Supervisor, wait_for_tokens

    endpoint = free_tcp_endpoint()
    logs = Path(tempfile.mkdtemp(prefix="radrv-bench-bridge-"))
    sent = int(args.rate * args.seconds)
    runs: dict[str, list[tuple[float, float, int]]] = {"relay": [], "bridge": []}
    with Router([endpoint]):
        session = zenoh.open(zenoh_config("client", [endpoint]))
        sup = Supervisor(lambda *_a, **_k: None, logs)
        try:
            sup.start("relay", [sys.executable, __file__, "--relay", endpoint])
            sup.start("bridge", [sys.executable, "-m", "radrv.cli", "bridge", "--robot", "r1",
                                 "--connect", endpoint])
            ready = {"bench/relay_ready", keys.alive("r1", "bridge")}
            if wait_for_tokens(session, "bench/*", {"bench/relay_ready"}, 30, sup) or wait_for_tokens(
                    session, keys.alive("r1", "*"), ready - {"bench/relay_ready"}, 30, sup):
                print(f"the relay or the bridge did not start; logs in {logs}")
                return 1

            # the header stamp is the send time: CDR header, 4 bytes in (sec, nanosec as uint32)
            def raw_stamp(data: bytes) -> int:
                sec, nanosec = struct.unpack_from("<II", data, 4)
                return sec * 10**9 + nanosec

            def radrv_stamp(data: bytes) -> int:
                return decode(data, Wrench).stamp_ns

            watched = {"relay": (relay_key, RELAYED, raw_stamp),
                       "bridge": (key, keys.key("r1", keys.WRENCH), radrv_stamp)}
            for _ in range(args.repeat):
                for name, (put, watch, stamp_of) in watched.items():
                    latencies = run(session, put, cdr, watch, stamp_of, args.rate, args.seconds)
                    runs[name].append((*summary(name, latencies, sent), sent - len(latencies)))
            for name, (put, watch, _stamp_of) in watched.items():
                arrived, rate = burst(session, put, cdr, watch, args.burst)
                print(f"{name:>7}: {arrived} of {args.burst} samples put at once arrived, at {rate:,.0f} "
                      "samples/s")
        finally:
            sup.stop()
            session.close()
    results = {name: min(r, key=lambda x: x[1]) for name, r in runs.items()}
    lost = max(r[2] for r in runs["bridge"])
    (p50r, p99r, _), (p50b, p99b, _) = results["relay"], results["bridge"]
    print(f"best runs: relay p50 {p50r:.2f} / p99 {p99r:.2f} ms, bridge p50 {p50b:.2f} / p99 {p99b:.2f} ms; "
          f"added by the bridge: p50 {p50b - p50r:+.2f} ms, p99 {p99b - p99r:+.2f} ms "
          f"({args.rate:g} Hz WrenchStamped, {args.seconds:g} s; logs in {logs})")
    ratio = p99b / p99r
    met = ratio <= 2 and lost == 0
    print(f"bridge p99 / raw relay p99 = {ratio:.2f}, {lost} lost; goal <= 2 and no loss: "
          f"{'met' if met else 'not met'}")
    sys.stdout.flush()
    os._exit(0)  # Zenoh's threads may hold the interpreter at exit


if __name__ == "__main__":
    raise SystemExit(main())
