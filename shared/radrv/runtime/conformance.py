"""Whether each observed abstract step is one the verified model can make: the conformance monitor.

The observer sees the abstract state ``s`` only; the model's states also hold counters (segments
done, failed attempts, ...). The monitor keeps the set of model states consistent with every step
observed so far. A step ``s_i -> s_j`` maps that set through the chain's transitions into states
with ``s = j``; when there are none, the model cannot explain the step (an edge it lacks, or a dwell
its counters do not allow, such as more trajectory segments than ``MAX_TIME_TRAJECTORY``): a
violation. The set then starts again from every model state with ``s = j``, so one violation does
not hide the next.

The chain (``radrv.runtime.instance``) is built with the parameters left open (rational
functions), so a branch exists when its probability is not identically zero: the structure holds
for every parameter value.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Shape:
    """The chain's structure, seen through the abstract state variable."""

    abstract: tuple[int, ...]  # the abstract state of each model state
    successors: tuple[tuple[int, ...], ...]  # model states reachable in one step, per model state
    initial: frozenset[int]

    def states_at(self, abstract: int) -> frozenset[int]:
        return frozenset(k for k, a in enumerate(self.abstract) if a == abstract)


class ConformanceMonitor:
    """Follows the observed abstract steps through the model's states (see the module's text)."""

    def __init__(self, shape: Shape) -> None:
        self.shape = shape
        self.possible = shape.initial
        self.violations = 0

    def step(self, dst: int) -> tuple[int, ...] | None:
        """Observe a step to ``dst``: ``None`` if the model can make it, else the abstract states it
        could have gone to instead (sorted)."""
        succ, abstract = self.shape.successors, self.shape.abstract
        reached = frozenset(j for i in self.possible for j in succ[i] if abstract[j] == dst)
        if reached:
            self.possible = reached
            return None
        self.violations += 1
        expected = tuple(sorted({abstract[j] for i in self.possible for j in succ[i]}))
        self.possible = self.shape.states_at(dst)
        return expected
