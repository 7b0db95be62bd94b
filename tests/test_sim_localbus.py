"""The Processor base and LocalBus: in-process runs end like live ones, every hook has a default."""

from __future__ import annotations

import pytest
from radrv.runtime.config import EstimatorSection, load_config
from radrv.runtime.instance import instance_of
from radrv.runtime.messages import Message
from radrv.runtime.processor import LocalBus, Output, Processor, Topic
from radrv.services.estimator.bayes import EstimatorLogic


class Quiet(Processor):
    """A processor with nothing to do: every optional hook is the base's."""

    def __init__(self, name: str, closed: list[str], fails: bool = False) -> None:
        self.name = name
        self.closed = closed
        self.fails = fails

    def handle(self, topic: Topic, msg: Message) -> list[Output]:
        return []


class Closing(Quiet):
    """... with a close() that records the call and, if ``fails``, raises."""

    def close(self) -> None:
        self.closed.append(self.name)
        if self.fails:
            raise OSError(f"{self.name}: disk full")


def test_close_calls_each_processors_close_in_order_even_after_a_failure() -> None:
    closed: list[str] = []
    bus = LocalBus([Closing("a", closed, fails=True), Quiet("b", closed), Closing("c", closed)])
    with pytest.raises(OSError, match="a: disk full"):
        bus.close()
    assert closed == ["a", "c"]


def test_the_base_declares_every_hook_with_a_default() -> None:
    quiet = Quiet("q", [])
    assert quiet.inputs == () and quiet.tick_period_s is None
    assert quiet.tick(5) == [] and quiet.offload() == [] and quiet.snapshot() == {}
    quiet.close()
    with pytest.raises(ValueError, match="the q keeps no state to restore"):
        quiet.restore({})
    with pytest.raises(NotImplementedError):
        Processor().handle(("a", "b"), None)  # type: ignore[arg-type]


def test_run_ticks_on_the_grid_until_done_or_the_step_limit() -> None:
    est = EstimatorLogic("r1", EstimatorSection(), instance_of(load_config()))  # priors at its first tick
    bus = LocalBus([est], record=True)
    seen: list[int] = []
    assert bus.run(2.5e6, lambda: len(seen) >= 3, 10, seen.append) == 3
    assert seen == [0, 2_500_000, 5_000_000] and len(bus.log) == 1
    assert bus.run(1e6, lambda: False, 4) == 4
