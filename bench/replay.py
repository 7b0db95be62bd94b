"""Replay throughput: ``--fast`` replay over Zenoh and ``--check`` in-process, against the raw reader.

All read the same recording in the same run: the raw ``mcap`` reader iterating its messages (the
baseline: nothing is decoded or sent), radrv's own straight-through parse that ``--check`` reads
with (for comparison), ``radrv replay --fast``'s path (read, select, publish
reliably to a loopback router; the time runs until a subscriber has received every message), and
``radrv replay --check``'s (read, decode, run observer, estimator, verifier and adapter, compare).
The recording is a simulated session at 100 Hz force (``--episodes`` dressing attempts), or FILE.
Ends with one ratio line.

    python bench/replay.py [FILE.mcap] [--episodes 4] [--repeat 3]
"""

from __future__ import annotations

import argparse
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

from radrv.threads import one_blas_thread

one_blas_thread()  # as the radrv command does, before numpy is imported


def interleaved(repeat: int, runs: dict[str, Callable[[], object]]) -> dict[str, float]:
    """Best seconds of each run over ``repeat`` rounds, one of each per round: the machine's
    speed drifts from minute to minute, and each ratio is then between runs of the same minutes."""
    best = dict.fromkeys(runs, float("inf"))
    for _ in range(repeat):
        for name, run in runs.items():
            best[name] = min(best[name], timed(run))
    return best


def timed(run: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    run()
    return time.perf_counter() - t0


def raw_read(path: Path) -> int:
    from mcap.reader import make_reader

    with path.open("rb") as f:
        return sum(1 for _ in make_reader(f).iter_messages())


def scanned(path: Path) -> int:
    """radrv's own straight-through parse (``Recording.scan``, what ``--check`` reads with)."""
    from radrv.record.reader import Recording

    with Recording(path) as rec:
        return sum(1 for _ in rec.scan())


def fast_replay(path: Path, endpoint: str) -> float:
    """What ``radrv replay FILE --fast`` does after connecting; seconds until all were received."""
    import zenoh
    from radrv.record import replay
    from radrv.runtime import keys
    from radrv.runtime.service import zenoh_config

    items, origin = replay.recording_source(path)
    expected = raw_read(path)
    got = [0]
    done = threading.Event()

    def on_sample(_sample: object) -> None:
        got[0] += 1
        if got[0] == expected:
            done.set()

    sink = zenoh.open(zenoh_config("client", [endpoint]))
    sub = sink.declare_subscriber(keys.all_keys(), on_sample)
    try:
        with replay.ZenohPublisher([endpoint]) as pub:
            time.sleep(0.5)  # routing settles; not timed below
            t0 = time.perf_counter()
            sent = replay.play(replay.select(items(), replay.Selection(), origin), pub.put, None)
            if not done.wait(60):
                raise SystemExit(f"only {got[0]} of {sent} replayed messages arrived")
            return time.perf_counter() - t0
    finally:
        sub.undeclare()
        sink.close()


def check(path: Path) -> int:
    """What ``radrv replay FILE --check`` does; the messages it compared."""
    from radrv.record.check import check_file
    from radrv.services.pipeline import Pipeline

    out = check_file(path, Pipeline.for_recording)
    if out.difference is not None:
        raise SystemExit(out.difference.describe())
    return out.compared


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("file", nargs="?", help="a recording (default: simulate one)")
    parser.add_argument("--episodes", type=int, default=4, help="dressing attempts of the simulated session")
    parser.add_argument("--repeat", type=int, default=3, help="runs per measurement; the best counts")
    args = parser.parse_args()

    from radrv.runtime.config import load_config
    from radrv.runtime.router import Router, free_tcp_endpoint
    from radrv.services.sessions import simulate

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(args.file) if args.file else Path(tmp) / "session.mcap"
        if not args.file:
            summary = simulate(path, load_config(None), "snag_prone", 7, args.episodes)
            print(f"simulated session: snag_prone, {args.episodes} attempts, {summary.seconds:.0f} s, "
                  f"{summary.messages} messages, {path.stat().st_size / 1024:.0f} KiB")
        n = raw_read(path)
        best = interleaved(args.repeat, {"raw": lambda: raw_read(path), "scan": lambda: scanned(path),
                                         "check": lambda: check(path)})
        endpoint = free_tcp_endpoint()
        with Router([endpoint]):
            fast, raw_again = float("inf"), float("inf")
            for _ in range(args.repeat):  # the raw reader again beside it, for the same reason
                fast = min(fast, fast_replay(path, endpoint))
                raw_again = min(raw_again, timed(lambda: raw_read(path)))
    raw_s, scan_s, check_s = best["raw"], best["scan"], best["check"]
    rows = [("raw mcap reader (iter_messages)", raw_s), ("radrv's reader (Recording.scan)", scan_s),
            ("replay --fast (published and received)", fast),
            ("replay --check (logic in-process)", check_s)]
    print(f"{n} messages, best of {args.repeat}")
    for name, seconds in rows:
        print(f"  {name:42} {n / seconds:12,.0f} msg/s  {seconds * 1e3:9.1f} ms")
    print(f"ratio to the raw reader: --fast {raw_again / fast:.3f}x ({fast / raw_again:.1f} times slower), "
          f"--check {raw_s / check_s:.3f}x ({check_s / raw_s:.1f} times slower)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
