"""The verifier's Monte Carlo confidences and gradients in a child process, off the next estimate's path.

The draws take milliseconds of Python and numpy, which in the service's own process hold the GIL
that the Zenoh callback and the worker need for the next estimate's fast verdicts (measured: a
helper thread in-process tripled the verifier hop's median). A child forked from the warmed-up
logic runs the same ``statistics`` code (the gradients too, a few ms) on the same seeded draws,
so the numbers are identical; the parent's helper thread only waits on a pipe, which releases the
GIL.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
from collections import deque
from multiprocessing.connection import Connection
from typing import Any

from radrv.runtime.messages import Estimate, decode, encode
from radrv.services.verifier.logic import Statistics

# Below the services' priority: on a busy machine the statistics wait, not the next verdicts.
CHILD_NICENESS = 19
# Questions submitted ahead of their call and not yet collected, at most: a few in flight keep the
# child busy; more would only fill the pipes (and a probe's copy that never collects its own).
AHEAD = 8
Question = tuple[bytes, tuple[tuple[str, float], ...]]  # an encoded estimate and its point


class ConfidenceProcess:
    """``(estimate, point) -> (confidences, gradients)`` computed by a forked copy of ``logic``.

    Fork before any Zenoh session is opened (the service wiring does): the child is then a plain
    copy of a single-threaded process. It ends when the pipe closes, that is with its parent.
    Work ``submit``-ted is started at once and collected by the call with the same arguments, so
    a caller that knows its next jobs (``replay --check``) has them computed on another core while
    it goes on; answers come back in the order the questions went. Questions waiting together
    are computed together (``statistics_many``: one vectorised call for all their draws), so a
    child that falls behind catches up.
    """

    def __init__(self, logic: Any) -> None:
        ctx = multiprocessing.get_context("fork")
        self._conn, child_end = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(logic, child_end, self._conn), daemon=True,
                                 name="verifier-confidence")
        self._proc.start()
        child_end.close()
        self._sending = threading.Lock()  # a question and its place in ``_asked`` go together
        self._receiving = threading.Lock()  # one reader of the answers
        self._asked: deque[Question] = deque()  # sent, not yet answered, in the order sent
        self._answers: dict[Question, Any] = {}  # answered, not yet collected
        self._users = 1  # the verifiers sharing it (``share``); it ends when the last one closes

    def share(self) -> ConfidenceProcess:
        """One more verifier uses it (each closes it once)."""
        self._users += 1
        return self

    @property
    def closed(self) -> bool:
        """Its last verifier closed it: the child is gone."""
        return self._conn.closed

    def submit(self, msg: Estimate, point: dict[str, float]) -> None:
        """Start on it now; a call with the same arguments collects it. Never waits for the child
        (beyond ``AHEAD`` questions in flight it does nothing: the call will ask)."""
        question = _question(msg, point)
        with self._sending:
            if question in self._asked or question in self._answers:
                return
            full = len(self._asked) + len(self._answers) >= AHEAD
            if full and self._answers and self._receiving.acquire(blocking=False):  # no call reading
                try:  # the oldest answer nobody collected gives its place (a call for it asks again)
                    self._answers.pop(next(iter(self._answers)))
                finally:
                    self._receiving.release()
            if len(self._asked) + len(self._answers) < AHEAD:
                self._ask(question)

    def __call__(self, msg: Estimate, point: dict[str, float]) -> Statistics:
        question = _question(msg, point)
        with self._sending:
            if question not in self._asked and question not in self._answers:
                self._ask(question)
        with self._receiving:
            try:
                while question not in self._answers:  # answers to earlier questions are kept
                    self._answers[self._asked[0]] = self._conn.recv()
                    self._asked.popleft()
            except (EOFError, OSError) as err:
                raise RuntimeError(f"the confidence process is gone ({type(err).__name__})") from err
            ok, reply = self._answers.pop(question)
        if not ok:
            raise RuntimeError(f"in the confidence process: {reply}")
        statistics: Statistics = reply
        return statistics

    def _ask(self, question: Question) -> None:
        self._asked.append(question)
        try:
            self._conn.send(question)
        except (EOFError, OSError) as err:
            raise RuntimeError(f"the confidence process is gone ({type(err).__name__})") from err

    def close(self) -> None:
        """One verifier is done with it: the last one ends the child (a robot retired from a process
        leaves it to the others)."""
        self._users -= 1
        if self._users > 0 or self._conn.closed:
            return
        self._conn.close()
        self._proc.join(2.0)
        if self._proc.is_alive():
            self._proc.kill()


def _question(msg: Estimate, point: dict[str, float]) -> Question:
    return encode(msg), tuple(point.items())


def _serve(logic: Any, conn: Connection, parent_end: Connection) -> None:
    parent_end.close()  # else the child keeps its own pipe open and never sees the parent go
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group: the parent decides
    os.nice(CHILD_NICENESS)
    if hasattr(os, "SCHED_IDLE"):  # Linux: runs only on a core nothing else wants
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    while True:
        try:
            questions = [conn.recv()]
            while len(questions) < AHEAD and conn.poll():  # those waiting are computed together
                questions.append(conn.recv())
        except (EOFError, OSError):
            return
        try:
            answers = [(True, s) for s in logic.statistics_many([_item(q) for q in questions])]
        except Exception:  # one at a time, so each question gets its own answer or error
            answers = [_answer(logic, q) for q in questions]
        try:
            for answer in answers:
                conn.send(answer)
        except (EOFError, OSError):  # the parent is gone, or closed with questions it no longer needs
            return


def _item(question: Question) -> tuple[Estimate, dict[str, float]]:
    payload, point = question
    return decode(payload, Estimate), dict(point)


def _answer(logic: Any, question: Question) -> tuple[bool, Any]:
    try:
        return True, logic.statistics(*_item(question))
    except Exception as err:  # reported to the parent, which logs and counts it
        return False, f"{type(err).__name__}: {err}"
