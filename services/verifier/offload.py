"""The verifier's Monte Carlo confidences and gradients in a child process, off the next estimate's path.

The draws take milliseconds of Python and numpy, which in the service's own process hold the GIL
that the Zenoh callback and the worker need for the next estimate's fast verdicts (measured: a
helper thread in-process tripled the verifier hop's median). A child forked from the warmed-up
logic runs the same ``statistics`` code (the gradients too, a few ms) on the same seeded draws,
so the numbers are identical; the parent's helper thread only waits on a pipe, which releases the
GIL.
"""

from __future__ import annotations

import contextlib
import itertools
import multiprocessing
import os
import signal
import threading
from collections import deque
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any

from radrv.runtime.messages import Estimate, decode, encode
from radrv.services.verifier.logic import Points, Statistics

# Below the services' priority: on a busy machine the statistics wait, not the next verdicts.
CHILD_NICENESS = 19
# Bytes of the questions sent to the child and not yet read back, at most (but always one): about
# thirty estimates, so the child is not left idle while this process is busy elsewhere, and about
# half a pipe's 64 KiB, so a send never waits (this process never waits on a full pipe while the
# child waits on the other).
AHEAD_BYTES = 1 << 15
# Questions submitted and not yet sent, at most (``replay --check`` submits what it reads ahead).
BACKLOG = 4096
# Answers read back and not yet collected, at most: the oldest gives way (a probe's copy, or a
# service not alive then, may never collect its own; a call for it asks again).
KEPT = 64
# Questions a call that would wait for the child takes back at once, at most.
STOLEN = 2
# an encoded estimate and its points (per speed mode, the parameters' values)
Question = tuple[bytes, tuple[tuple[str, tuple[tuple[str, float], ...]], ...]]


class ConfidenceProcess:
    """``(estimate, points) -> Statistics`` computed by a forked copy of ``logic``.

    Fork before any Zenoh session is opened (the service wiring does): the child is then a plain
    copy of a single-threaded process. It ends when the pipe closes, that is with its parent.
    Work ``submit``-ted is queued and sent as the child has room, and collected by the call with
    the same arguments, so a caller that knows its next jobs (``replay --check``) has them computed
    on another core while it goes on; answers come back in the order the questions went.
    Each answer is sent as soon as it is computed.
    """

    def __init__(self, logic: Any, steal: bool = False) -> None:
        """A child computing with a copy of ``logic``, for that verifier (``share`` adds others).
        ``steal``: a call that would wait for the child computes the question the child would
        come to last here instead (``replay --check``, whose own core would otherwise idle; a live
        service keeps its statistics off its process, for the GIL's sake)."""
        self._start(lambda: logic, logic if steal else None, users=1)

    @classmethod
    def building(cls, build: Callable[[], Any]) -> ConfidenceProcess:
        """A child that builds its logic itself with ``build`` (loads and compiles the artifacts on
        its own core while this process does the same for its verifier), for verifiers that
        ``share`` it later."""
        child = cls.__new__(cls)
        child._start(build, None, users=0)
        return child

    def _start(self, build: Callable[[], Any], here: Any | None, users: int) -> None:
        self._logic = here  # computes a question here instead of waiting (None: never)
        ctx = multiprocessing.get_context("fork")
        self._conn, child_end = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(build, child_end, self._conn), daemon=True,
                                 name="verifier-confidence")
        self._proc.start()
        child_end.close()
        self._sending = threading.Lock()  # a question and its place in ``_asked`` go together
        self._receiving = threading.Lock()  # one reader of the answers
        self._backlog: dict[Question, None] = {}  # submitted, not yet sent, in the order submitted
        self._asked: deque[Question] = deque()  # sent, not yet read back, in the order sent
        self._in_flight = 0  # their bytes
        self._answers: dict[Question, Any] = {}  # read back, not yet collected, oldest first
        self._users = users  # the verifiers sharing it; it ends when the last one closes

    def share(self, steal: Any | None = None) -> ConfidenceProcess:
        """One more verifier uses it (each closes it once); ``steal``: its logic, to compute here
        the question a call would otherwise wait for."""
        self._users += 1
        self._logic = self._logic or steal
        return self

    @property
    def closed(self) -> bool:
        """Its last verifier closed it: the child is gone."""
        return self._conn.closed

    def submit(self, msg: Estimate, points: Points) -> None:
        """Start on it as soon as the child has room; a call with the same arguments collects it.
        Never waits for the child."""
        question = _question(msg, points)
        with self._sending:
            if self._known(question) or len(self._backlog) >= BACKLOG:
                return
            self._backlog[question] = None
            if self._receiving.acquire(blocking=False):  # no call reading: take what has come back
                try:
                    while self._asked and self._conn.poll():
                        self._read()
                finally:
                    self._receiving.release()
            self._send_backlog()

    def __call__(self, msg: Estimate, points: Points) -> Statistics:
        question = _question(msg, points)
        with self._sending:
            if question in self._backlog:  # wanted now: sent ahead of the rest
                del self._backlog[question]
            if question not in self._asked and question not in self._answers:
                self._ask(question)
        with self._receiving:
            while question not in self._answers:  # answers to other questions are kept
                if self._logic is not None and not self._conn.poll() and self._steal():
                    continue
                self._read()
                with self._sending:
                    self._send_backlog()
            ok, reply = self._answers.pop(question)
        if not ok:
            raise RuntimeError(f"in the confidence process: {reply}")
        statistics: Statistics = reply
        return statistics

    def _steal(self) -> bool:
        """The last questions not yet sent (up to ``STOLEN``), answered here (holding
        ``_receiving``); False: none."""
        with self._sending:
            questions = list(itertools.islice(reversed(self._backlog), STOLEN))[::-1]
            for question in questions:
                del self._backlog[question]
        self._answers.update((q, _answer(self._logic, q)) for q in questions)
        return bool(questions)

    def _known(self, question: Question) -> bool:
        return question in self._backlog or question in self._asked or question in self._answers

    def _send_backlog(self) -> None:
        while self._backlog:
            question = next(iter(self._backlog))
            if self._asked and self._in_flight + len(question[0]) > AHEAD_BYTES:
                return
            del self._backlog[question]
            self._ask(question)

    def _ask(self, question: Question) -> None:
        self._asked.append(question)
        self._in_flight += len(question[0])
        try:
            self._conn.send(question)
        except (EOFError, OSError) as err:
            raise RuntimeError(f"the confidence process is gone ({type(err).__name__})") from err

    def _read(self) -> None:
        """One answer back, kept for its call (holding ``_receiving``)."""
        try:
            answer = self._conn.recv()
        except (EOFError, OSError) as err:
            raise RuntimeError(f"the confidence process is gone ({type(err).__name__})") from err
        question = self._asked.popleft()
        self._in_flight -= len(question[0])
        self._answers[question] = answer
        if len(self._answers) > KEPT:
            self._answers.pop(next(iter(self._answers)))

    def close(self) -> None:
        """One verifier is done with it: the last one ends the child (a robot retired from a process
        leaves it to the others). Killed, not asked to finish: nothing it computes is wanted now."""
        self._users -= 1
        if self._users > 0 or self._conn.closed:
            return
        _hurry(self._proc.pid)
        self._proc.kill()
        self._proc.join()
        with self._receiving:  # a call waiting for an answer has seen the pipe end, and let go
            self._conn.close()


def _hurry(pid: int) -> None:
    """An ordinary process again (at nice 0 where that is allowed): under SCHED_IDLE on a busy
    machine a child waits for a core even to die (measured with three busy processes on two cores:
    a kill took 0.5-3.5 s; 0.2 s at nice 19, 10 ms at nice 0)."""
    if not hasattr(os, "sched_setscheduler"):
        return
    with contextlib.suppress(OSError):
        os.sched_setscheduler(pid, os.SCHED_OTHER, os.sched_param(0))
    with contextlib.suppress(OSError):
        os.setpriority(os.PRIO_PROCESS, pid, 0)


def _question(msg: Estimate, points: Points) -> Question:
    return encode(msg), tuple((mode, tuple(point.items())) for mode, point in points.items())


def _serve(build: Callable[[], Any], conn: Connection, parent_end: Connection) -> None:
    parent_end.close()  # else the child keeps its own pipe open and never sees the parent go
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group: the parent decides
    os.nice(CHILD_NICENESS)
    if hasattr(os, "SCHED_IDLE"):  # Linux: runs only on a core nothing else wants
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    logic = build()
    logic.warm_statistics()  # here, not in the parent's start-up
    while True:
        try:
            question = conn.recv()
        except (EOFError, OSError):
            return
        answer = _answer(logic, question)  # each as soon as it is done: the parent may be waiting
        try:
            conn.send(answer)
        except (EOFError, OSError):  # the parent is gone, or closed with questions it no longer needs
            return


def _item(question: Question) -> tuple[Estimate, Points]:
    payload, points = question
    return decode(payload, Estimate), {mode: dict(point) for mode, point in points}


def _answer(logic: Any, question: Question) -> tuple[bool, Any]:
    try:
        return True, logic.statistics(*_item(question))
    except Exception as err:  # reported to the parent, which logs and counts it
        return False, f"{type(err).__name__}: {err}"
