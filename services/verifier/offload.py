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
from multiprocessing.connection import Connection
from typing import Any

from radrv.runtime.messages import Estimate, decode, encode
from radrv.services.verifier.logic import Statistics

# Below the services' priority: on a busy machine the statistics wait, not the next verdicts.
CHILD_NICENESS = 19


class ConfidenceProcess:
    """``(estimate, point) -> (confidences, gradients)`` computed by a forked copy of ``logic``.

    Fork before any Zenoh session is opened (the service wiring does): the child is then a plain
    copy of a single-threaded process. It ends when the pipe closes, that is with its parent.
    """

    def __init__(self, logic: Any) -> None:
        ctx = multiprocessing.get_context("fork")
        self._conn, child_end = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(logic, child_end, self._conn), daemon=True,
                                 name="verifier-confidence")
        self._proc.start()
        child_end.close()
        self._lock = threading.Lock()  # one request in flight: answers pair with their questions
        self._users = 1  # the verifiers sharing it (``share``); it ends when the last one closes

    def share(self) -> ConfidenceProcess:
        """One more verifier uses it (each closes it once)."""
        self._users += 1
        return self

    def __call__(self, msg: Estimate, point: dict[str, float]) -> Statistics:
        with self._lock:
            try:
                self._conn.send((encode(msg), point))
                ok, reply = self._conn.recv()
            except (EOFError, OSError) as err:
                raise RuntimeError(f"the confidence process is gone ({type(err).__name__})") from err
        if not ok:
            raise RuntimeError(f"in the confidence process: {reply}")
        statistics: Statistics = reply
        return statistics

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


def _serve(logic: Any, conn: Connection, parent_end: Connection) -> None:
    parent_end.close()  # else the child keeps its own pipe open and never sees the parent go
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group: the parent decides
    os.nice(CHILD_NICENESS)
    if hasattr(os, "SCHED_IDLE"):  # Linux: runs only on a core nothing else wants
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    while True:
        try:
            payload, point = conn.recv()
        except (EOFError, OSError):
            return
        try:
            conn.send((True, logic.statistics(decode(payload, Estimate), point)))
        except Exception as err:  # reported to the parent, which logs and counts it
            conn.send((False, f"{type(err).__name__}: {err}"))
