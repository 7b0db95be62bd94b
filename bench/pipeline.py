"""Pipeline latency and loss at 1 kHz force samples, next to raw Zenoh over the same hops, one run.

Pipeline: the simulated controller publishes force samples (and trajectory, state, chat) at
``--rate`` per robot; observer -> estimator -> verifier -> adapter -> controller close the loop,
one process per service for all the robots (as ``radrv up`` runs them), all clients of one router
process. With more than one robot, the same pipeline with one robot is measured first: the fleet's
p99 is also compared with it. A sink process subscribes to
verdicts and commands and measures, for each, ``arrival - stamp_ns``: the stamp is the time of the
sample that triggered it (propagated by every stage), so this is sample-to-verdict latency (4 hops)
and, for commands caused by a verdict (same stamp), sample-to-command latency (5 hops).

Raw chain, same router, after the pipeline or, with ``--together``, at the same time (the machine is
shared and its load changes from minute to minute; together, both chains see the same): one source
process publishes every robot's Wrench-sized JSON samples on the same schedule; four relay
processes (one per hop, like the services) re-publish each sample from the Zenoh callback; the sink
measures after 4 hops and after 5 hops.
Only a few samples in a thousand make a transition, so past the
observer the pipeline's hops carry a few messages per second, and an idle process answers slower
than a busy one (wake-ups, scheduling on a shared machine). A second raw chain (robot r1's source)
has the pipeline's traffic: its first relay forwards one sample in K (``--sparse-every``, about the
force samples per verdict stamp, which the run prints), the next two relay all; it is measured
after 4 hops like the verdicts.

Loss: for the pipeline, every link's published count (upstream's counters) against the handled +
rejected count of its subscriber, after the controller stopped and the queues drained; for the raw
chain, samples sent against samples received at the last hop.

    python bench/pipeline.py --robots 1 --duration 10
    python bench/pipeline.py --robots 10 --duration 10
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgspec
from radrv.runtime import keys
from radrv.runtime.service import Log
from radrv.runtime.supervise import Supervisor, serve_until_signal, wait_for_tokens
from radrv.services.pipeline import PIPELINE, WORLD


def _label(topic: tuple[str, str]) -> str:
    """A topic as the services' counters name it."""
    return "/".join(topic)


# (publisher, topic, subscriber) of every pipeline link whose loss is counted
LINKS = (
    (WORLD, _label(keys.WRENCH), "observer"),
    (WORLD, _label(keys.TRAJECTORY), "observer"),
    (WORLD, _label(keys.CONTROLLER_STATE), "observer"),
    (WORLD, _label(keys.UTTERANCE), "observer"),
    ("observer", _label(keys.TRANSITION), "estimator"),
    ("estimator", _label(keys.ESTIMATE), "verifier"),
    ("verifier", _label(keys.VERDICT), "adapter"),
    ("observer", _label(keys.EVENT), "adapter"),
    (WORLD, _label(keys.CONTROLLER_STATE), "adapter"),
)
MEASURED = (keys.TRANSITION, keys.ESTIMATE, keys.VERDICT, keys.COMMAND)  # the sink's series, per robot
RAW_HOPS = 5


class Stamped(msgspec.Struct):
    stamp_ns: int
    seq: int = 0


def _session(endpoint: str) -> Any:
    import zenoh
    from radrv.runtime.service import zenoh_config

    return zenoh.open(zenoh_config("client", [endpoint]))


def _quiet(*_args: Any, **_kw: Any) -> None:
    pass


# -- child roles --------------------------------------------------------------------------------

def role_relay(endpoint: str, key_in: str, key_out: str, every: str = "1") -> None:
    """Raw Zenoh hop: re-publish every sample (or one in ``every``) from the callback, nothing else.
    ``key_in`` may have ``*`` for the robot: each sample goes to ``key_out`` with the robot it came
    from in place of the ``*``."""
    import itertools

    import zenoh

    session = _session(endpoint)
    held: list[Any] = []

    def start() -> None:
        pubs: dict[str, Any] = {}
        counter, k = itertools.count(), int(every)

        def relay(sample: Any) -> None:
            if k > 1 and next(counter) % k:
                return
            robot = str(sample.key_expr).split("/")[1]
            out = key_out.replace("*", robot)
            pub = pubs.get(out)
            if pub is None:
                pub = pubs[out] = session.declare_publisher(
                    out, congestion_control=zenoh.CongestionControl.BLOCK)
            pub.put(sample.payload.to_bytes())

        held.append(session.declare_subscriber(key_in, relay))

    serve_until_signal(start, session.close, _quiet)


def role_source(endpoint: str, key_out: str, rate: float, duration: float, robots: str) -> None:
    """Wrench-sized JSON samples for every robot (``key_out`` with ``*`` for the robot), stamped
    with their scheduled time, like the simulated controller's (one process for all robots)."""
    import zenoh
    from radrv.runtime.messages import Vector3, Wrench, encode

    session = _session(endpoint)
    names = robots.split(",")
    pubs = [(r, session.declare_publisher(key_out.replace("*", r),
                                          congestion_control=zenoh.CongestionControl.BLOCK)) for r in names]
    time.sleep(1.0)  # let the chain's subscriptions propagate
    period = 1e9 / float(rate)
    t0 = time.time_ns()
    n = int(float(duration) * float(rate))
    for k in range(n):
        due = t0 + round(k * period)
        while (now := time.time_ns()) < due:
            time.sleep(min(0.0005, (due - now) / 1e9))
        for robot, pub in pubs:
            msg = Wrench(robot=robot, stamp_ns=due, force=Vector3(1.0, 2.0, 8.0),
                         torque=Vector3(0.0, 0.1, 0.0), frame_id=str(k))
            pub.put(encode(msg))
    print(json.dumps({"sent": n * len(pubs)}), flush=True)
    time.sleep(1.0)
    session.close()


def role_sink(endpoint: str, keys_json: str, out_path: str, epoch_ns: str = "0", speedup: str = "1") -> None:
    """Arrival minus stamp for every sample on the given keys, written as JSON on SIGTERM.

    Stamps in sped-up simulated time are mapped back to the wall time they were made at."""
    wanted: dict[str, str] = json.loads(keys_json)  # key expression -> series name
    series: dict[str, list[tuple[int, int]]] = {name: [] for name in wanted.values()}
    lock = threading.Lock()
    decoder = msgspec.json.Decoder(Stamped)
    session = _session(endpoint)
    epoch, scale = int(epoch_ns), float(speedup)

    def subscriber(name: str) -> Any:
        def on_sample(sample: Any) -> None:
            now = time.time_ns()
            stamp = decoder.decode(sample.payload.to_bytes()).stamp_ns
            made = epoch + round((stamp - epoch) / scale)
            with lock:
                series[name].append((made, now - made))
        return on_sample

    subs = [session.declare_subscriber(k, subscriber(name)) for k, name in wanted.items()]
    serve_until_signal(lambda: None, lambda: [sub.undeclare() for sub in subs], _quiet)
    session.close()
    with lock:
        Path(out_path).write_text(json.dumps(series))


# -- orchestration ------------------------------------------------------------------------------

def supervisor(log_dir: Path, name: str) -> Supervisor:
    """Child processes of one phase, their logs in ``log_dir``."""
    return Supervisor(Log("bench", name, open(log_dir / f"bench-{name}.log", "w")), log_dir)


def me(*args: str) -> list[str]:
    return [sys.executable, os.path.abspath(__file__), *args]


def percentiles(values: list[int]) -> tuple[float, float, int]:
    """(p50, p99) in milliseconds and the count."""
    if not values:
        return float("nan"), float("nan"), 0
    xs = sorted(values)
    def pick(q: float) -> float:
        return xs[min(len(xs) - 1, round(q * (len(xs) - 1)))] / 1e6
    return pick(0.50), pick(0.99), len(xs)


def p99_interval(values: list[int], level: float = 0.95) -> tuple[float, float]:
    """A distribution-free interval for the 99th percentile, in milliseconds: order statistics
    ``x(l) <= x(u)`` with ``P(x(l) <= p99 <= x(u)) >= level``, from the number of values below the
    true p99 being Binomial(n, 0.99); an end beyond the data is infinite (too few values to bound it)."""
    n = len(values)
    if not n:
        return float("nan"), float("nan")
    xs = sorted(values)
    # the binomial distribution's CDF, summed in log space from both ends of the central mass
    logs = [math.lgamma(n + 1) - math.lgamma(k + 1) - math.lgamma(n - k + 1)
            + k * math.log(0.99) + (n - k) * math.log(0.01) for k in range(n + 1)]
    cdf, acc = [], 0.0
    for lp in logs:
        acc += math.exp(lp)
        cdf.append(acc)
    tail = (1 - level) / 2
    lo = max((k for k in range(n + 1) if cdf[k] <= tail), default=-1)  # P(B <= lo) <= tail
    hi = min((k for k in range(n + 1) if cdf[k] >= 1 - tail), default=n)  # P(B <= hi) >= 1 - tail
    low = xs[lo] / 1e6 if lo >= 0 else float("-inf")  # x(lo+1), 0-based: lo
    high = xs[hi] / 1e6 if hi < n else float("inf")  # x(hi+1)
    return low, high


def window(series: list[tuple[int, int]], lo_ns: int, hi_ns: int) -> list[int]:
    """Latency of the first arrival per stamp (a deferred confidence re-sends a verdict's stamp)."""
    first: dict[int, int] = {}
    for stamp, lat in series:
        if lo_ns <= stamp <= hi_ns:
            first[stamp] = min(lat, first.get(stamp, lat))
    return list(first.values())


def wait_tokens(session: Any, tokens: list[str], timeout_s: float) -> None:
    missing = wait_for_tokens(session, keys.alive("*", "*"), tokens, timeout_s)
    if missing:
        raise SystemExit(f"bench: not alive after {timeout_s:g} s: {sorted(missing)}")


def run_pipeline(endpoint: str, robots: list[str], args: argparse.Namespace, log_dir: Path,
                 on_start: Callable[[], None], duration: float) -> dict[str, Any]:
    from radrv.cli.up import ANY_OTHER, Launch, service_command

    procs = supervisor(log_dir, "pipeline")
    sink_out = log_dir / "pipeline-sink.json"
    keys_map = {keys.key(r, topic): f"{r}:{topic[1]}" for r in robots for topic in MEASURED}
    launch = Launch(connect=endpoint, config=args.config, scenario=args.scenario, seed=1,
                    speedup=args.speedup)
    procs.start("pipeline-sink", me("sink", endpoint, json.dumps(keys_map), str(sink_out),
                                    str(launch.epoch_ns), str(args.speedup)))
    session = _session(endpoint)
    # downstream first: every subscriber exists before its publisher starts, so counters from zero
    # compare exactly
    for stage in (("adapter", "verifier"), ("estimator", "observer"), (WORLD,)):
        for svc in stage:
            if svc == WORLD:
                cmd = [*service_command(svc, robots, launch), "--rate", str(args.rate / args.speedup)]
            else:  # the robots and any other, one subscription per input for all, as radrv up runs it
                cmd = service_command(svc, [*robots, ANY_OTHER], launch)
            procs.start(svc, cmd)
        wait_tokens(session, [keys.alive(r, svc) for r in robots for svc in stage], 120)
    on_start()
    start_ns = time.time_ns()
    time.sleep(args.warmup + duration)
    end_ns = time.time_ns()
    cpu_by = {name: cpu_seconds(child.pid) for name, child in procs.children.items()}  # so far
    procs.stop(only={WORLD})  # the source stops; the pipeline drains
    counters = settled_counters(session, robots)
    session.close()
    world = _stopped_counters(log_dir / f"{WORLD}.log")  # all its robots' together
    procs.stop()
    processes = len(procs.children) + 1  # and the router

    def total(svc: str, kind: str, topic: str) -> int:
        if svc == WORLD:
            return int(world[kind].get(topic, 0))
        return sum(counters[(r, svc)][kind].get(topic, 0) for r in robots)

    lost, checked, lossy = 0, 0, []
    for pub, topic, sub in LINKS:  # every robot's messages on the link, from both ends' counters
        sent = total(pub, "published", topic)
        got = total(sub, "handled", topic) + total(sub, "rejected", topic)
        lost += sent - got
        checked += sent
        if sent != got:
            lossy.append(f"{pub}->{sub} {topic}: {sent} sent, {got} received")
    series = json.loads(sink_out.read_text())
    lo = start_ns + int(args.warmup * 1e9)
    # every verdict stamp, measured or not: the pipeline's rate past the observer
    wrenches = total(WORLD, "published", _label(keys.WRENCH))
    per_verdict = wrenches / max(
        1, len({s for r in robots for s, _ in series[f"{r}:verdict"]}))
    verdicts = [x for r in robots for x in window(series[f"{r}:verdict"], lo, end_ns)]
    # a command caused by a verdict carries its stamp (a state change's or a re-issue's do not)
    commands = []
    for r in robots:
        caused = {s for s, _ in series[f"{r}:verdict"]}
        commands += window([(s, lat) for s, lat in series[f"{r}:command"] if s in caused], lo, end_ns)
    if wrenches < 0.9 * args.rate * len(robots) * (args.warmup + duration):
        print(f"bench: warning: only {wrenches} force samples: the controllers fell behind {args.rate:g} Hz",
              file=sys.stderr)
    stages = {t: percentiles([x for r in robots for x in window(series[f"{r}:{t}"], lo, end_ns)])
              for t in ("transition", "estimate")}
    return {"verdict": percentiles(verdicts), "verdict_p99_interval": p99_interval(verdicts),
            "command": percentiles(commands), "lost": lost,
            "samples_per_verdict": per_verdict,
            "messages": checked, "wrench": wrenches, "dead": procs.failed(), "stages": stages, "lossy": lossy,
            "processes": processes, "cpu_s": sum(cpu_by.values()), "cpu_by": cpu_by}


def _stat(pid: int) -> list[str]:
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()


def cpu_seconds(pid: int) -> float:
    """User and system CPU time of a live process and its live children (the verifier's
    confidence child), threads included (Linux)."""
    total = 0.0
    pids = [pid]
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                if int(_stat(int(proc.name))[1]) == pid:
                    pids.append(int(proc.name))
            except (OSError, IndexError):
                continue
    for p in pids:
        try:
            fields = _stat(p)
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return total


def settled_counters(session: Any, robots: list[str], tries: int = 10) -> dict[tuple[str, str], Any]:
    """Every pipeline service's counters once the queues have drained: two readings a second apart
    that agree (the verifier's confidences follow its first verdicts by up to seconds; read too early,
    a link would show more received than sent)."""
    from radrv.runtime.service import query_state

    def read() -> dict[tuple[str, str], Any]:
        return {(r, s): query_state(session, r, s, timeout_s=5.0)["counters"]
                for r in robots for s in PIPELINE}

    def traffic(counters: dict[tuple[str, str], Any]) -> list[Any]:
        return [{k: c[k] for k in ("published", "handled", "rejected")} for c in counters.values()]

    last = read()
    for _ in range(tries):
        time.sleep(1.0)
        now = read()
        if traffic(now) == traffic(last):
            return now
        last = now
    return last


def _stopped_counters(log: Path) -> dict[str, Any]:
    for line in reversed(log.read_text().splitlines()):
        if line.startswith("{") and json.loads(line).get("event") == "stopped":
            return json.loads(line)
    raise SystemExit(f"bench: {log} has no final counters (did the controller crash?)")


class RawChain:
    """Raw Zenoh over the same hops, running at the same time as the pipeline (same machine load)."""

    def __init__(self, endpoint: str, robots: list[str], args: argparse.Namespace, log_dir: Path) -> None:
        self.endpoint, self.robots, self.args = endpoint, robots, args
        self.procs = supervisor(log_dir, "raw")
        self.sink_out = log_dir / "raw-sink.json"
        self.sources: list[subprocess.Popen[bytes]] = []
        self.start_ns = 0
        keys_map = {"raw/sparse/hop4": "sparse"}
        for r in robots:
            keys_map[f"raw/{r}/hop4"] = f"{r}:hop4"
            keys_map[f"raw/{r}/hop5"] = f"{r}:hop5"
        self.procs.start("raw-sink", me("sink", endpoint, json.dumps(keys_map), str(self.sink_out)))
        for hop in range(1, RAW_HOPS):  # one process per hop for all robots, like the services
            self.procs.start(f"relay{hop}", me("relay", endpoint, f"raw/*/hop{hop}", f"raw/*/hop{hop + 1}"))
        self.procs.start("sparse-relay1", me("relay", endpoint, f"raw/{robots[0]}/hop1", "raw/sparse/hop2",
                                             str(args.sparse_every)))
        for hop in (2, 3):
            self.procs.start(f"sparse-relay{hop}", me("relay", endpoint, f"raw/sparse/hop{hop}",
                                                      f"raw/sparse/hop{hop + 1}"))

    def start_sources(self) -> None:
        """The sources' clock starts with the pipeline's controllers (each waits 1 s first)."""
        a = self.args
        self.start_ns = time.time_ns()
        self.sources = [self.procs.start("source", me("source", self.endpoint, "raw/*/hop1", str(a.rate),
                                                      str(a.warmup + a.duration), ",".join(self.robots)),
                                         stdout=subprocess.PIPE)]

    def finish(self) -> dict[str, Any]:
        a = self.args
        sent = 0
        for src in self.sources:
            out, _ = src.communicate(timeout=a.warmup + a.duration + 60)
            sent += json.loads(out.decode().strip().splitlines()[-1])["sent"]
        time.sleep(1.0)
        self.procs.stop()
        series = json.loads(self.sink_out.read_text())
        lo = self.start_ns + int((1.0 + a.warmup) * 1e9)
        hop4 = [x for r in self.robots for x in window(series[f"{r}:hop4"], lo, time.time_ns())]
        hop5 = [x for r in self.robots for x in window(series[f"{r}:hop5"], lo, time.time_ns())]
        sparse = window(series["sparse"], lo, time.time_ns())
        received = sum(len(series[f"{r}:hop5"]) for r in self.robots)
        return {"hop4": percentiles(hop4), "hop5": percentiles(hop5), "sparse": percentiles(sparse),
                "lost": sent - received, "sent": sent, "dead": self.procs.failed()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=1, help="robots, each with a pipeline (default 1)")
    parser.add_argument("--rate", type=float, default=1000.0, help="force samples per second per robot")
    parser.add_argument("--duration", type=float, default=10.0, help="measured seconds per phase")
    parser.add_argument("--one-duration", type=float,
                        help="measured seconds of the one-robot phase (default: --duration x robots)")
    parser.add_argument("--warmup", type=float, default=2.0, help="seconds ignored at the start")
    parser.add_argument("--scenario", default="snag_prone", help="simulation scenario (default snag_prone)")
    parser.add_argument("--config", help="the services' configuration file (default: the built-in one)")
    parser.add_argument("--together", action="store_true",
                        help="run the raw chains at the same time as the pipeline, so both see the same "
                        "machine load (for one robot; ten robots and their raw chains saturate two cores)")
    parser.add_argument("--sparse-every", type=int, default=300,
                        help="the sparse raw chain's first relay forwards one sample in this many (the "
                        "pipeline makes a verdict stamp every ~300 force samples; the run prints its own)")
    parser.add_argument("--speedup", type=float, default=10.0,
                        help="simulated time per wall time: more snags and transitions per measured second "
                        "at the same wall-clock sample rate (the controller samples at rate/speedup per "
                        "simulated second)")
    args = parser.parse_args()

    from radrv.runtime.router import free_tcp_endpoint

    robots = [f"r{i + 1}" for i in range(args.robots)]
    endpoint = free_tcp_endpoint()
    log_dir = Path(tempfile.mkdtemp(prefix="radrv-bench-"))
    router = supervisor(log_dir, "router")
    router.start("router", [sys.executable, "-m", "radrv.cli", "router", "--listen", endpoint])
    time.sleep(1.0)
    try:
        print(f"bench: {args.robots} robot(s), {args.rate:g} Hz force samples (wall clock), world at "
              f"{args.speedup:g}x, {args.duration:g} s per phase, logs in {log_dir}", flush=True)
        one = None
        if len(robots) > 1:  # the same pipeline for one robot: what the fleet is compared with too,
            # for as many robot-seconds, so both p99s rest on as many verdicts (the p99 of a few dozen
            # is their maximum)
            one_s = args.one_duration if args.one_duration is not None else args.duration * len(robots)
            (log_dir / "one").mkdir()
            one = run_pipeline(endpoint, robots[:1], args, log_dir / "one", lambda: None, one_s)
            print(f"bench: one robot first, {one_s:g} s: sample -> verdict p99 {one['verdict'][1]:.3f} ms "
                  f"of {one['verdict'][2]} verdicts", flush=True)
        if args.together:
            raw_chain = RawChain(endpoint, robots, args, log_dir)  # idle until the pipeline runs
            pipe = run_pipeline(endpoint, robots, args, log_dir, raw_chain.start_sources, args.duration)
        else:
            pipe = run_pipeline(endpoint, robots, args, log_dir, lambda: None, args.duration)
            raw_chain = RawChain(endpoint, robots, args, log_dir)
            time.sleep(2.0 + 0.2 * len(robots))  # relays declared before the sources start
            raw_chain.start_sources()
        raw = raw_chain.finish()
    finally:
        router.stop(grace_s=10.0)
    p50v, p99v, nv = pipe["verdict"]
    p50c, p99c, nc = pipe["command"]
    r50_4, r99_4, n4 = raw["hop4"]
    r50_5, r99_5, n5 = raw["hop5"]
    print(f"{'chain':<44} {'p50 ms':>8} {'p99 ms':>8} {'samples':>8}")
    for topic, hops in (("transition", 2), ("estimate", 3)):
        p50, p99, n = pipe["stages"][topic]
        print(f"{f'pipeline: sample -> {topic} ({hops} hops)':<44} {p50:>8.3f} {p99:>8.3f} {n:>8}")
    print(f"{'pipeline: sample -> verdict (4 hops)':<44} {p50v:>8.3f} {p99v:>8.3f} {nv:>8}")
    print(f"{'pipeline: sample -> command (5 hops)':<44} {p50c:>8.3f} {p99c:>8.3f} {nc:>8}")
    print(f"{'raw Zenoh relays: 4 hops':<44} {r50_4:>8.3f} {r99_4:>8.3f} {n4:>8}")
    print(f"{'raw Zenoh relays: 5 hops':<44} {r50_5:>8.3f} {r99_5:>8.3f} {n5:>8}")
    s50, s99, ns = raw["sparse"]
    label = f"raw, 1 in {args.sparse_every} past hop 1: 4 hops"
    print(f"{label:<44} {s50:>8.3f} {s99:>8.3f} {ns:>8}")
    print(f"pipeline: {pipe['samples_per_verdict']:.0f} force samples per verdict stamp")
    print(f"pipeline loss: {pipe['lost']} of {pipe['messages']} messages on its links "
          f"({pipe['wrench']} force samples); raw loss: {raw['lost']} of {raw['sent']}")
    seconds = args.warmup + args.duration
    print(f"pipeline: {pipe['processes']} processes for {args.robots} robot(s); CPU {pipe['cpu_s']:.1f} s in "
          f"{seconds:g} s: {100 * pipe['cpu_s'] / seconds / args.robots:.1f} % of a core per robot")
    print("  % of a core: " + ", ".join(f"{name} {100 * cpu / seconds:.0f}"
                                         for name, cpu in pipe["cpu_by"].items()))
    for line in pipe["lossy"]:
        print(f"  lost: {line}")
    for phase in (pipe, raw):
        if phase["dead"]:
            print(f"bench: processes failed: {', '.join(phase['dead'])}", file=sys.stderr)
    # the verdict chain is the measured one: every estimate gives a verdict, while only a few verdicts
    # change the standing command (the command row is shown for reference)
    if raw["lost"] or raw["dead"] or pipe["dead"] or not (nv and n4 and ns):
        print("goal p99 ratio <= 2.0: not measured (a chain lost messages, failed or timed nothing); "
              "see the rows above")
        return 1
    ratio, like = p99v / r99_4, p99v / s99
    fleet = p99v / one["verdict"][1] if one is not None else 1.0
    verdict = "met" if ratio <= 2.0 and fleet <= 2.0 and pipe["lost"] == 0 else "NOT met"
    print(f"p99 pipeline / raw = {ratio:.2f} (sample->verdict against every sample over 4 raw hops); "
          f"against raw with the pipeline's traffic {like:.2f}")
    def interval(phase: dict[str, Any]) -> str:
        low, high = phase["verdict_p99_interval"]
        return f"{phase['verdict'][1]:.3f} ms, 95% interval {low:.3f}-{high:.3f}, of {phase['verdict'][2]}"

    print(f"sample -> verdict p99: {interval(pipe)}" + (f"; one robot: {interval(one)}" if one else ""))
    against_one = f", {fleet:.2f} against one robot's ({one['verdict'][1]:.3f} ms)" if one else ""
    print(f"goal p99 ratio <= 2.0 (against every sample{', and against one robot' if one else ''}) with "
          f"no loss at {args.rate:g} Hz x {args.robots} robot(s): {ratio:.2f}{against_one}: {verdict}")
    return 0


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] in ("relay", "source", "sink"):
        role, rest = sys.argv[1], sys.argv[2:]
        if role == "relay":
            role_relay(*rest)
        elif role == "source":
            role_source(rest[0], rest[1], float(rest[2]), float(rest[3]), rest[4])
        else:
            role_sink(*rest)
        sys.exit(0)
    sys.exit(main())
