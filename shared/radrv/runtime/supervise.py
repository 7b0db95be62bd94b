"""Process control, written once: the signal-wait loop of every long-running process, supervised
child processes, and waiting for liveliness tokens.

Used by the services, ``radrv up``, ``radrv demo`` and the benchmarks.
"""

from __future__ import annotations

import faulthandler
import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Collection, Sequence
from pathlib import Path
from types import FrameType
from typing import IO, Any

STOP_GRACE_S = 5.0
# A child still there after the grace is asked for its threads' stacks (into its log) first, so a
# hang says where it was: this long before the kill
DUMP_WAIT_S = 0.5
DUMP_SIGNAL = signal.SIGUSR1
_POLL_S = 0.5
# Restarts of a dead child: after 0.5 s, doubling each time it dies again within STABLE_S of its
# start; the MAX_RESTARTS-th such quick death gives up on it, loudly.
RESTART_DELAY_S = 0.5
STABLE_S = 30.0
MAX_RESTARTS = 5
# Set by the Supervisor for its children: a child whose parent is no longer this process (the
# supervisor was killed, the child re-parented) stops within a poll period: no orphans.
SUPERVISOR_ENV = "RADRV_SUPERVISOR_PID"

LogFn = Callable[..., None]


def serve_until_signal(start: Callable[[], None], stop: Callable[[], None], log: LogFn,
                       healthy: Callable[[], bool] = lambda: True) -> int:
    """``start()``, then wait for SIGINT/SIGTERM (exit 0), until ``healthy()`` fails or the
    supervisor that started this process is gone (exit 1); ``stop()`` always, and the previous
    signal handlers restored."""
    done = threading.Event()

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        log("info", "signal", signal=signal.Signals(signum).name)
        done.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    # a supervisor about to kill asks for the stacks; registered to the process's end, so a hang
    # in the interpreter's exit says where too
    faulthandler.register(DUMP_SIGNAL, all_threads=True)
    try:
        start()
        while not done.wait(_POLL_S):
            if supervisor_gone():
                log("error", "supervisor_gone", supervisor=os.environ[SUPERVISOR_ENV], action="stopping")
                return 1
            if not healthy():
                return 1
    finally:
        stop()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0


def supervisor_gone() -> bool:
    """Started by a Supervisor that is no longer this process's parent."""
    supervisor = os.environ.get(SUPERVISOR_ENV)
    return supervisor is not None and os.getppid() != int(supervisor)


class Supervisor:
    """Starts, watches and stops a set of child processes; says so when one dies.

    Children run in a process group of their own, so a Ctrl-C at the terminal reaches only the
    supervisor, which decides the shutdown order. Not in a session of their own: Linux schedules
    each session as one group (autogroup), which would give the router's many threads the share of
    one process (measured: ten robots' pipeline queued for seconds behind the router). A child
    stops by itself when the supervisor is gone (``SUPERVISOR_ENV``), however it ended. With
    ``log_dir`` each child's stderr (and stdout, unless asked for) goes to ``<label>.log`` there.
    """

    def __init__(self, log: LogFn, log_dir: Path | None = None) -> None:
        self.log = log
        self.log_dir = log_dir
        self.children: dict[str, subprocess.Popen[bytes]] = {}
        self._files: list[IO[bytes]] = []
        self._reported: set[str] = set()
        self._commands: dict[str, tuple[list[str], int | None]] = {}
        self._started: dict[str, float] = {}  # monotonic start time of each child's current run
        self._quick_deaths: dict[str, int] = {}  # deaths within STABLE_S of a start, in a row
        self._due: dict[str, float] = {}  # label -> when to restart it
        self.given_up: set[str] = set()

    def start(self, label: str, cmd: list[str], stdout: int | None = None) -> subprocess.Popen[bytes]:
        """Start ``cmd`` as ``label``; ``stdout=subprocess.PIPE`` to read what it prints."""
        err: IO[bytes] | None = None
        if self.log_dir is not None:  # appended to: a restarted child's log follows its last words
            err = open(self.log_dir / f"{label.replace('[', '-').rstrip(']')}.log", "ab")  # noqa: SIM115
            self._files.append(err)
        env = {**os.environ, "PYTHONUNBUFFERED": "1", SUPERVISOR_ENV: str(os.getpid())}
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=stdout if stdout is not None else err,
                                stderr=err, process_group=0, env=env)
        self.children[label] = proc
        self._commands[label] = (cmd, stdout)
        self._started[label] = time.monotonic()
        self._reported.discard(label)
        self.log("info", "child_started", child=label, pid=proc.pid)
        return proc

    def check(self) -> list[str]:
        """Labels of children that exited since the last check (each logged once)."""
        dead = []
        for label, proc in self.children.items():
            rc = proc.poll()
            if rc is not None and label not in self._reported:
                self._reported.add(label)
                dead.append(label)
                self.log("error", "child_exited", child=label, pid=proc.pid, returncode=rc)
        return dead

    def restart_dead(self) -> list[str]:
        """Restart the children that died (``check`` reports them), each after its backoff; give up
        on one that keeps dying at once. Returns the labels restarted now."""
        now = time.monotonic()
        for label in self.check():
            quick = now - self._started[label] < STABLE_S
            self._quick_deaths[label] = self._quick_deaths.get(label, 0) + 1 if quick else 1
            if self._quick_deaths[label] > MAX_RESTARTS:
                self.given_up.add(label)
                self.log("error", "child_given_up", child=label, deaths=self._quick_deaths[label],
                         within_s=STABLE_S)
                continue
            delay = RESTART_DELAY_S * 2 ** (self._quick_deaths[label] - 1)
            self._due[label] = now + delay
            self.log("warning", "child_restarting", child=label, in_s=delay)
        restarted = [label for label, at in self._due.items() if at <= now]
        for label in restarted:
            del self._due[label]
            cmd, stdout = self._commands[label]
            self.start(label, cmd, stdout)
        return restarted

    def alive(self) -> int:
        return sum(1 for p in self.children.values() if p.poll() is None)

    def failed(self) -> list[str]:
        """Children that exited with a non-zero status (killed ones included)."""
        return [label for label, p in self.children.items() if p.poll() not in (None, 0)]

    def stop(self, grace_s: float = STOP_GRACE_S,
             only: Collection[str] | None = None) -> dict[str, int | None]:
        """SIGTERM to all (or the ``only`` labels), SIGKILL to those still there after ``grace_s``
        (each asked for its stacks ``DUMP_WAIT_S`` before); returns the exit codes."""
        chosen = {label: p for label, p in self.children.items() if only is None or label in only}
        for label in chosen:
            self._due.pop(label, None)
        for proc in chosen.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for label, proc in chosen.items():
            try:
                proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.send_signal(DUMP_SIGNAL)
                try:
                    proc.wait(DUMP_WAIT_S)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
                self.log("warning", "child_killed", child=label, pid=proc.pid, after_s=grace_s,
                         returncode=proc.returncode,  # -9 unless it ended while dumping
                         stacks="in its log" if self.log_dir else "on its stderr")
        self._reported.update(chosen)  # stopped on purpose: not a death to report
        if only is None:
            for f in self._files:
                f.close()
        codes = {label: p.returncode for label, p in chosen.items()}
        self.log("info", "children_stopped", returncodes=codes)
        return codes


def live_tokens(session: Any, key_expr: str, timeout_s: float = 1.0) -> set[str]:
    """The liveliness tokens under ``key_expr`` right now."""
    return {str(r.ok.key_expr) for r in session.liveliness().get(key_expr, timeout=timeout_s)
            if r.ok is not None}


def wait_for_tokens(session: Any, key_expr: str, tokens: Sequence[str] | set[str], timeout_s: float,
                    supervisor: Supervisor | None = None) -> set[str]:
    """Block until every token of ``tokens`` is alive under ``key_expr``, ``timeout_s`` passed, or
    (with a supervisor) a child died; returns the tokens still missing (empty: all there)."""
    missing = set(tokens)
    deadline = time.monotonic() + timeout_s
    while missing and time.monotonic() < deadline:
        missing -= live_tokens(session, key_expr)
        if not missing or (supervisor is not None and supervisor.check()):
            break
        time.sleep(0.05)
    return missing
