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


class Counting(Processor):
    """Records when it is ticked."""

    name = "counting"

    def __init__(self, period_s: float | None) -> None:
        self.tick_period_s = period_s
        self.ticks: list[int] = []

    def handle(self, topic: Topic, msg: Message) -> list[Output]:
        return []

    def tick(self, now_ns: int) -> list[Output]:
        self.ticks.append(now_ns)
        return []


def test_each_processor_ticks_on_its_own_period_over_the_grid() -> None:
    """As the service runner ticks them: every processor at the first step, then each at the first
    step at or after its next period; a period equal to a grid whose steps are rounded to whole ns
    (30 Hz) still ticks at every step; without a period, only the first."""
    adapter, every, once = Counting(0.1), Counting(1 / 30), Counting(None)
    bus = LocalBus([adapter, once])
    bus.run(2e7, lambda: False, 26)  # 0 .. 500 ms at 50 Hz
    assert adapter.ticks == [k * 100_000_000 for k in range(6)] and once.ticks == [0]
    LocalBus([every]).run(1e9 / 30, lambda: False, 300)
    assert len(every.ticks) == 300
    slow = Counting(0.25)  # not a multiple of the step: the first step at or after each multiple
    LocalBus([slow]).run(1e8, lambda: False, 11)
    assert slow.ticks == [0, 300_000_000, 500_000_000, 800_000_000, 1_000_000_000]
