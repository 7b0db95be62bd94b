"""Closed-loop sessions on every core: each session depends on its seed alone, so they run in forked
workers and come back in seed order, the same results whatever the number of workers.

Forked, the workers inherit the caller's pipeline as built (artifacts loaded, evaluators compiled)
instead of building it again; only the seeds go to them and only the results come back.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

T = TypeVar("T")

_JOB: Callable[[int], Any] | None = None  # what a forked worker runs: the parent's, inherited


def available_cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _call(seed: int) -> Any:
    assert _JOB is not None
    return _JOB(seed)


def map_sessions(job: Callable[[int], T], seeds: Sequence[int], workers: int) -> list[T]:
    """``[job(s) for s in seeds]``, on up to ``workers`` processes (1: in this one)."""
    global _JOB
    workers = max(1, min(workers, len(seeds)))
    if workers == 1:
        return [job(s) for s in seeds]
    _JOB = job
    try:
        with multiprocessing.get_context("fork").Pool(workers) as pool:
            return pool.map(_call, seeds, chunksize=1)
    finally:
        _JOB = None
