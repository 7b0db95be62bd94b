"""``radrv demo``: a whole simulated dressing session over the real multi-process setup, shown live.

It is ``radrv up`` on a private port plus a watcher subscribed to ``rad/**``: the watcher only reads
the wire (as any Zenoh tool could), shows the current abstract state, estimates, verdicts and the
last command with its reason, stops the session after ``--episodes`` dressing attempts, and ends
with estimates against the scenario's hidden truth, the verdict history and the commands issued.
The session is recorded (``--record``, else in the log directory) and ``radrv report`` drawn beside it.
Estimates and verdicts are shown per speed mode: what the robot would face dressing at that speed.
"""

from __future__ import annotations

import argparse
import queue
import shutil
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from radrv.runtime.instance import label
from radrv.runtime.messages import (
    SPEED_MODES,
    Command,
    Conformance,
    ControllerState,
    Estimate,
    Message,
    TrajectoryProgress,
    Transition,
    Verdict,
    VerdictSet,
)

LIVE_PERIOD_S = 0.25
DRAIN_S = 1.0  # after the world stops, how long the last messages get to arrive


@dataclass
class RobotView:
    """Everything the watcher learnt about one robot from the wire."""

    state: str = "-"
    episode: int = 0
    completed: int = 0  # trajectories completed
    mode: str = "-"
    estimate: Estimate | None = None
    verdicts: VerdictSet | None = None
    command: Command | None = None
    transitions: Counter[str] = field(default_factory=Counter)
    nonconforming: Counter[str] = field(default_factory=Counter)  # steps the verified model cannot make
    commands: Counter[str] = field(default_factory=Counter)  # decisions: a new action or cause
    sent: int = 0  # commands on the wire, re-issues included
    reasons: dict[str, str] = field(default_factory=dict)  # action -> its latest reason
    # per speed mode and property, over the complete verdict sets: held, value, confidence
    verdict_history: dict[str, dict[str, list[bool | None]]] = field(default_factory=dict)
    values: dict[str, dict[str, list[float | None]]] = field(default_factory=dict)
    confidences: dict[str, dict[str, list[float | None]]] = field(default_factory=dict)
    outside_region: Counter[str] = field(default_factory=Counter)  # parameters outside the checked box
    messages: list[tuple[tuple[str, str], Message]] = field(default_factory=list)


class Watcher:
    """Folds decoded messages into per-robot views (kept apart from I/O so tests can use it)."""

    def __init__(self, keep_messages: bool = False) -> None:
        self.robots: dict[str, RobotView] = {}
        self.keep_messages = keep_messages
        self.count = 0

    def add(self, robot: str, topic: tuple[str, str], msg: Message) -> None:
        view = self.robots.setdefault(robot, RobotView())
        self.count += 1
        if self.keep_messages:
            view.messages.append((topic, msg))
        if isinstance(msg, Transition):
            view.state = f"s{msg.dst} {msg.dst_name}"
            view.transitions[f"s{msg.src}->s{msg.dst}"] += 1
        elif isinstance(msg, Conformance):
            expected = "/".join(f"s{e}" for e in msg.expected) or "nothing"
            view.nonconforming[f"s{msg.src}->s{msg.dst} (model expected {expected})"] += 1
        elif isinstance(msg, ControllerState):
            view.mode, view.episode = msg.mode, msg.episode
        elif isinstance(msg, TrajectoryProgress):
            view.episode = max(view.episode, msg.episode)
            if msg.complete:
                view.completed += 1
        elif isinstance(msg, Estimate):
            view.estimate = msg
        elif isinstance(msg, VerdictSet):
            view.verdicts = msg
            if msg.confidence_pending:
                return  # the same verdicts follow with their confidences: count those
            view.outside_region.update(msg.outside_region)
            for v in msg.verdicts:
                view.verdict_history.setdefault(v.mode, {}).setdefault(v.name, []).append(v.satisfied)
                view.values.setdefault(v.mode, {}).setdefault(v.name, []).append(v.value)
                view.confidences.setdefault(v.mode, {}).setdefault(v.name, []).append(v.confidence)
        elif isinstance(msg, Command):
            prev = view.command
            view.sent += 1
            if prev is None or (prev.action, prev.property) != (msg.action, msg.property):
                view.commands[msg.action] += 1
            view.command = msg
            view.reasons[msg.action] = msg.reason

    def episodes_started(self, robot: str) -> int:
        view = self.robots.get(robot)
        return view.episode if view else 0


def _fmt(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _mode_key(mode: str) -> int:
    """Speed modes in their order (fastest first), any other after them."""
    return SPEED_MODES.index(mode) if mode in SPEED_MODES else len(SPEED_MODES)


def _verdict_text(v: Verdict) -> str:
    """``H1 0.030✓ (P 0.97)``: the value at the mode's estimate, whether its bound holds there, and
    the posterior probability that it holds (once computed)."""
    held = "✓" if v.satisfied else "✗" if v.satisfied is False else ""
    confidence = "" if v.confidence is None else f" (P {v.confidence:.2f})"
    return f"{v.name} {_fmt(v.value)}{held}{confidence}"


def live_lines(watcher: Watcher, episodes: int, elapsed_s: float) -> list[str]:
    """The live panel: one block per robot, its estimates and verdicts a line per speed mode."""
    lines = [f"radrv demo  {elapsed_s:5.1f} s  messages {watcher.count}"]
    for robot, v in sorted(watcher.robots.items()):
        lines.append(f"[{robot}] episode {min(v.episode + 1, episodes)}/{episodes}  mode {v.mode:<10} "
                     f"state {v.state}")
        if v.estimate:
            width = max(len(b.mode) for b in v.estimate.modes) if v.estimate.modes else 0
            for belief in sorted(v.estimate.modes, key=lambda b: _mode_key(b.mode)):
                params = "  ".join(f"{k}={p:.2f}" for k, p in sorted(belief.params.items()))
                lines.append(f"  estimate #{v.estimate.seq} {belief.mode + ':':<{width + 1}} {params}")
        if v.verdicts:
            by_mode: dict[str, list[Verdict]] = {}
            for x in v.verdicts.verdicts:
                if x.name[:2] in ("H1", "H2", "H3", "H4", "H5") and "_" not in x.name:
                    by_mode.setdefault(x.mode, []).append(x)
            width = max((len(m) for m in by_mode), default=0)
            for mode in sorted(by_mode, key=_mode_key):
                shown = "  ".join(map(_verdict_text, by_mode[mode]))
                lines.append(f"  verdicts {mode + ':':<{width + 1}} {shown}")
            what_if = v.verdicts.what_if
            choices = [(c, what_if[f"mitigation_success_{c}"], what_if.get(f"confidence_{c}"))
                       for c in ("hri", "autonomous") if f"mitigation_success_{c}" in what_if]
            if choices:
                lines.append("  at a snag: " + "  ".join(
                    f"{c} {_fmt(x)}" + ("" if p is None else f" (P {p:.2f})") for c, x, p in choices))
        if v.command:
            lines.append(f"  command #{v.command.seq} {v.command.action}: {v.command.reason}")
    return lines


def summary_lines(watcher: Watcher, truth: dict[str, float], compliant_truth: dict[str, float]) -> list[str]:
    """The closing tables: each speed mode's estimates against the hidden truth at that mode's speed,
    the verdict history per mode, commands."""
    out: list[str] = []
    for robot, v in sorted(watcher.robots.items()):
        out.append(f"== robot {robot}: {v.episode + 1} dressing attempts started, "
                   f"{v.completed} trajectories completed ==")
        out.append("")
        beliefs = {b.mode: b for b in v.estimate.modes} if v.estimate else {}
        nominal, compliant = beliefs.get("nominal"), beliefs.get("compliant")
        out.append(f"{'param':<6} {'nominal':>9} {'truth':>9} {'compliant':>10} {'truth@compliant':>16}  "
                   "observations (nominal/compliant)")
        # each parameter's state, as the estimate's posteriors name them
        state_of = {p: post.state for b in beliefs.values() for post in b.posteriors for p in post.params}
        names = {p for b in beliefs.values() for p in b.params} | set(truth) | set(compliant_truth)
        for p in sorted(names):
            t, tc = truth.get(p), compliant_truth.get(p)
            seen = [b.observations.get(label(state_of[p]), 0) if p in state_of else 0
                    for b in (nominal, compliant) if b is not None]
            n = "/".join(str(k) for k in seen) if len(set(seen)) > 1 else (str(seen[0]) if seen else "0")
            out.append(f"{p:<6} {_fmt(nominal.params.get(p) if nominal else None):>9} "
                       f"{_fmt(t) if t is not None else '(policy)':>9} "
                       f"{_fmt(compliant.params.get(p) if compliant else None):>10} "
                       f"{_fmt(tc) if tc is not None else '(policy)':>16}  {n}")
        for mode in sorted(v.verdict_history, key=_mode_key):
            out.append("")
            out.append(f"verdicts at {mode} speed:")
            out.append(f"{'verdict':<15} {'checks':>6} {'held':>5} {'violated':>8} {'first':>8} {'last':>8} "
                       f"{'P(holds)':>8}")
            for name, hist in v.verdict_history[mode].items():
                vals, conf = v.values[mode][name], v.confidences[mode][name]
                bounded = any(h is not None for h in hist)
                held = str(sum(1 for h in hist if h)) if bounded else "-"
                violated = str(sum(1 for h in hist if h is False)) if bounded else "-"
                first, last = _fmt(vals[0]), _fmt(vals[-1])
                out.append(f"{name:<15} {len(hist):>6} {held:>5} {violated:>8} {first:>8} {last:>8} "
                           f"{_fmt(conf[-1], 2):>8}")
        if v.outside_region:
            params = ", ".join(f"{p} x{n}" for p, n in sorted(v.outside_region.items()))
            out.append(f"estimates outside the region compile checked (evaluated exactly all the same): "
                       f"{params}")
        out.append("")
        if v.nonconforming:
            total = sum(v.nonconforming.values())
            out.append(f"conformance: {total} observed steps the verified model cannot make "
                       f"(docs/runtime.md):")
            out.extend(f"  {step} x{n}" for step, n in v.nonconforming.most_common())
        else:
            out.append("conformance: every observed step is one the verified model can make")
        out.append("")
        decisions = ", ".join(f"{a} x{n}" for a, n in v.commands.most_common()) or "none"
        out.append(f"commands issued: {v.sent} (standing commands are re-sent before they expire); "
                   f"decisions: {decisions}")
        for action, reason in v.reasons.items():
            out.append(f"  last {action}: {reason}")
        out.append("")
    return out


@dataclass(frozen=True)
class DemoOptions:
    episodes: int = 6
    speedup: float = 6.0
    scenario: str = "snag_prone"
    robots: int = 1
    seed: int = 1
    config: str | None = None
    listen: str | None = None
    timeout_s: float = 150.0
    keep_messages: bool = False
    record: str | None = None  # where the recorder writes every message (None: the log directory)
    secure: bool = False  # as radrv up --secure; the watcher is the read-only viewer
    ros: bool = False  # as radrv up --ros: the robot speaks ROS 2, through the bridge
    replicas: int = 1  # as radrv up --replicas
    user: str | None = None  # as radrv up --user: the estimator keeps this person's beliefs


@dataclass
class DemoResult:
    watcher: Watcher
    finished: bool  # every robot reached the episode count
    dead: list[str]  # children that died during the session
    log_dir: Path
    duration_s: float
    recording: Path


def run_session(opts: DemoOptions, out: IO[str] | None = None, live: bool = False) -> DemoResult:
    """Router, services and watcher; returns when every robot started ``episodes + 1`` attempts
    (so ``episodes`` are over), on timeout, or when a child dies."""

    from radrv.cli.up import (
        Launch,
        of_service,
        open_router,
        recorder,
        robot_ids,
        start_session,
        stop_session,
        wait_alive,
    )
    from radrv.runtime import keys
    from radrv.runtime.identity import read_identity, tls_endpoint
    from radrv.runtime.router import free_tcp_endpoint
    from radrv.runtime.service import Log, open_session
    from radrv.runtime.supervise import Supervisor
    from radrv.services.access import VIEWER
    from radrv.services.pipeline import WORLD

    endpoint = opts.listen or free_tcp_endpoint()
    robots = robot_ids(opts.robots)
    log_dir = Path(tempfile.mkdtemp(prefix="radrv-demo-"))
    log_file = open(log_dir / "demo.log", "w")  # noqa: SIM115 - closed when the session ends
    log = Log("demo", "-", log_file)
    recording = Path(opts.record) if opts.record else log_dir / "session.mcap"
    secrets = Path(tempfile.mkdtemp(prefix="radrv-demo-credentials-")) if opts.secure else None
    if secrets is not None:
        endpoint = tls_endpoint(endpoint)
    launch = Launch(connect=endpoint, config=opts.config, scenario=opts.scenario, speedup=opts.speedup,
                    seed=opts.seed, credentials_dir=None if secrets is None else str(secrets), ros=opts.ros,
                    replicas=opts.replicas, user=opts.user)
    watcher = Watcher(opts.keep_messages)
    inbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
    start = time.monotonic()
    dead: list[str] = []
    finished = False
    from radrv.runtime.config import load_config

    router = open_router([endpoint], secrets, launch, load_config(opts.config))
    try:
        viewer = None if secrets is None else read_identity(secrets / f"{VIEWER}.credentials")
        session = open_session("client", [endpoint], [], viewer)
        sub = session.declare_subscriber(keys.all_keys(), inbox.put)
        supervisor = Supervisor(log, log_dir)
        try:
            extra = [recorder(str(recording), launch, opts.scenario)]
            start_session(supervisor, session, robots, launch, extra)
            if not wait_alive(session, robots, timeout_s=60.0, supervisor=supervisor,
                              services=launch.services()):
                dead = supervisor.check() or ["(start-up timed out)"]
            shown = 0
            next_draw = 0.0
            while not dead and time.monotonic() - start < opts.timeout_s:
                _fold(inbox, watcher, 0.05)
                dead = supervisor.check()
                if all(watcher.episodes_started(r) >= opts.episodes for r in robots):
                    finished = True
                    break
                if live and out is not None and time.monotonic() >= next_draw:
                    shown = _draw(out, live_lines(watcher, opts.episodes, time.monotonic() - start), shown)
                    next_draw = time.monotonic() + LIVE_PERIOD_S
            # the world stops first; what it caused still flows through the pipeline and is shown
            supervisor.stop(only=of_service(list(supervisor.children), WORLD))
            drain_until = time.monotonic() + DRAIN_S
            while time.monotonic() < drain_until:
                _fold(inbox, watcher, 0.05)
        finally:
            stop_session(supervisor)
            sub.undeclare()
            session.close()
            log_file.close()
    finally:
        router.close()
        if secrets is not None:
            shutil.rmtree(secrets, ignore_errors=True)
    return DemoResult(watcher, finished, dead, log_dir, time.monotonic() - start, recording)


def _fold(inbox: queue.SimpleQueue[Any], watcher: Watcher, wait_s: float) -> None:
    """Decode and fold every queued sample (waiting up to ``wait_s`` for the first)."""
    from radrv.runtime.service import decode_sample

    try:
        sample = inbox.get(timeout=wait_s)
    except queue.Empty:
        return
    while True:
        decoded = decode_sample(sample)
        if decoded is not None:
            watcher.add(*decoded)
        try:
            sample = inbox.get_nowait()
        except queue.Empty:
            return


def _draw(out: IO[str], lines: list[str], shown: int) -> int:
    """Redraw the live panel in place on a terminal (cursor up over the previous one)."""
    if shown:
        out.write(f"\x1b[{shown}F")
    for line in lines:
        out.write("\x1b[2K" + line + "\n")
    out.flush()
    return len(lines)


def add_arguments(parser: argparse.ArgumentParser, name: str) -> None:
    d = DemoOptions()
    parser.add_argument("--episodes", type=int, default=d.episodes,
                        help="dressing attempts to run (default %(default)s)")
    parser.add_argument("--speedup", type=float, default=d.speedup,
                        help="simulated seconds per wall second (default %(default)s)")
    parser.add_argument("--scenario", default=d.scenario, help="simulation scenario (default %(default)s)")
    parser.add_argument("--robots", type=int, default=d.robots, help="robots in the session (default 1)")
    parser.add_argument("--seed", type=int, default=d.seed, help="simulation seed (default %(default)s)")
    parser.add_argument("--config", metavar="FILE",
                        help="TOML configuration passed to every service, or a shipped preset (paper-guard)")
    parser.add_argument("--listen", metavar="ENDPOINT",
                        help="router endpoint (default: a free loopback port, so it never clashes)")
    parser.add_argument("--timeout", type=float, default=d.timeout_s, help="give up after this many seconds")
    parser.add_argument("--record", metavar="FILE.mcap",
                        help="where to record the session (default: session.mcap in the log directory); "
                        "its report is written beside it")
    parser.add_argument("--secure", action="store_true",
                        help="as radrv up --secure: TLS, one identity per service, the router's access "
                        "rules; the demo watches as the read-only viewer")
    parser.add_argument("--ros", action="store_true",
                        help="as radrv up --ros: the simulated robot speaks ROS 2 and a bridge translates")
    parser.add_argument("--replicas", type=int, default=1, metavar="K",
                        help="as radrv up --replicas: K processes of each pipeline service share the robots")
    from radrv.cli.up import user_argument

    user_argument(parser)


def run(args: argparse.Namespace) -> int:
    from radrv.errors import RadrvError
    from radrv.services.controller.scenario import load_scenario, model_params

    if args.episodes < 1 or args.speedup <= 0 or args.robots < 1 or args.replicas < 1:
        raise RadrvError("--episodes, --robots and --replicas must be at least 1, --speedup positive")
    scenario = load_scenario(args.scenario)
    from radrv.cli.up import check_user
    from radrv.runtime.config import load_config

    check_user(load_config(args.config), args.user, args.robots, args.replicas)
    opts = DemoOptions(episodes=args.episodes, speedup=args.speedup, scenario=args.scenario,
                       robots=args.robots, seed=args.seed, config=args.config, listen=args.listen,
                       timeout_s=args.timeout, record=args.record, secure=args.secure,
                       ros=args.ros, replicas=args.replicas, user=args.user)
    out = sys.stdout
    print(f"radrv demo: scenario {scenario.name} ({scenario.description}), {opts.episodes} episodes, "
          f"speed-up {opts.speedup:g}; starting router and services ...", file=out, flush=True)
    result = run_session(opts, out, live=out.isatty())
    if not out.isatty():
        print("\n".join(live_lines(result.watcher, opts.episodes, result.duration_s)), file=out)
    print("", file=out)
    compliant = load_config(args.config).adapter.compliant_speed
    # the truth in force at the end: a drifting scenario's estimates should follow the drift
    last_episode = max((v.episode for v in result.watcher.robots.values()), default=0)
    truth = scenario.truth_at(last_episode)
    if truth != scenario.truth_at(0):
        print(f"(the hidden truth drifted during the session; shown as in episode {last_episode + 1})",
              file=out)
    lines = summary_lines(result.watcher, model_params(truth, 1.0, scenario.speed_exponent),
                          model_params(truth, compliant, scenario.speed_exponent))
    print("\n".join(lines), file=out)
    print(f"session took {result.duration_s:.1f} s; service logs in {result.log_dir}", file=out)
    if result.recording.is_file():
        from radrv.cli.report import make_report

        page, _ = make_report(result.recording, result.recording.with_suffix(".html"), scenario=args.scenario)
        print(f"recording {result.recording}; report {page} (open it in a browser)", file=out)
    if result.dead:
        print(f"radrv demo: error: services died: {', '.join(result.dead)} (see their logs)", file=sys.stderr)
        return 1
    if not result.finished:
        print(f"radrv demo: error: the session did not finish {opts.episodes} episodes in "
              f"{opts.timeout_s:g} s", file=sys.stderr)
        return 1
    return 0
