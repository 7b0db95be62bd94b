"""The safety invariant, over random simulated sessions with faults injected.

Each session is the closed loop of a random shipped scenario and seed, under the paper's guard
(so the robot dresses at nominal speed much of the time), in which, at random times, the adapter
loses one of its dependencies (and gets it back), the adapter itself hangs for a while (it says
nothing, and the controller is not told), and verdicts and commands are dropped or delayed at
random (delays keep the order, as one Zenoh publisher's samples do). Invariant: the controller is
never dressing at nominal speed while

- a dependency has been lost (by the test's own record of the faults it injects) for longer than
  ``BOUND_S``, or
- the adapter has been hung for longer than ``BOUND_S``, or
- the last verdict set delivered to the adapter has said for longer than ``BOUND_S`` that a guard
  is violated beyond the enter margin.

An adapter that ignores a lost dependency fails every one of these sessions; a controller that
holds a command past its validity fails 3 of the 12 (those whose adapter hangs while continuing;
tried).

``BOUND_S`` is what the dropped and delayed messages cost: a lost "compliant" command is repeated
at the next re-issue (``reissue_s``) and may come ``MAX_DELAY_S`` late, and the controller, missing
every command, is compliant when the last one expires (``valid_for_s``).
"""

from __future__ import annotations

import random
from collections import deque

import pytest
from radrv.runtime import keys
from radrv.runtime.config import load_config
from radrv.runtime.messages import VerdictSet
from radrv.runtime.processor import Output, Processor, Topic, due, next_tick_ns
from radrv.services.adapter.policy import margin_of
from radrv.services.controller.scenario import SHIPPED
from radrv.services.pipeline import Options, Pipeline

CFG = load_config("paper-guard")  # a guard under which the robot runs at nominal speed most of the time
MAX_DELAY_S = 0.3
BOUND_S = CFG.adapter.valid_for_s + CFG.adapter.reissue_s + MAX_DELAY_S + 0.1
RATE_HZ = 50.0


class Lossy(Processor):
    """A processor whose outputs on ``lossy`` topics are dropped with probability ``p`` or delayed
    (up to ``MAX_DELAY_S``, in order) with probability ``p``; ``hung``: it says nothing. It keeps
    the last verdict set it was handed (what the adapter knows). It ticks at every step, to let go
    of what it delayed, and ticks the processor inside on that one's own period."""

    tick_period_s = 1 / RATE_HZ

    def __init__(self, inner: Processor, lossy: tuple[Topic, ...], p: float, rng: random.Random) -> None:
        self.inner, self.lossy, self.p, self.rng = inner, lossy, p, rng
        self.name, self.inputs = inner.name, inner.inputs
        self.verdicts: VerdictSet | None = None
        self.hung = False
        self.now = 0
        self.held: deque[tuple[int, Output]] = deque()  # (due, output), dues never decreasing
        self.inner_due = 0.0  # the inner processor's next tick

    def _filter(self, outputs: list[Output]) -> list[Output]:
        out = []
        for o in outputs:
            if self.hung or (o[0] in self.lossy and self.rng.random() < self.p):
                continue
            due = self.now
            if o[0] in self.lossy and self.rng.random() < self.p:
                due += round(self.rng.uniform(0, MAX_DELAY_S) * 1e9)
            if self.held or due > self.now:
                self.held.append((max(due, self.held[-1][0]) if self.held else due, o))
            else:
                out.append(o)
        return out

    def handle(self, topic: Topic, msg: object) -> list[Output]:
        if isinstance(msg, VerdictSet):
            self.verdicts = msg
        return self._filter(self.inner.handle(topic, msg))

    def tick(self, now_ns: int) -> list[Output]:
        self.now = now_ns
        released = []
        while self.held and self.held[0][0] <= now_ns:
            released.append(self.held.popleft()[1])
        if not due(now_ns, self.inner_due):
            return released
        self.inner_due = next_tick_ns(now_ns, self.inner.tick_period_s)
        return released + self._filter(self.inner.tick(now_ns))


def session(seed: int) -> list[str]:
    """One random faulty session; the violations of the invariant (empty: it held)."""
    rng = random.Random(seed)
    scenario = rng.choice([s for s in SHIPPED if s != "drifting"])
    pipeline = Pipeline(CFG, Options(scenario=scenario, seed=seed, rate_hz=RATE_HZ, confidences=False))
    loop = pipeline.closed_loop("r1")
    world = loop.world
    adapter = next(p for p in loop.bus.processors if p.name == "adapter")
    drop = rng.uniform(0.0, 0.5)
    loop.bus.processors = [
        Lossy(p, (keys.VERDICT,), drop, rng) if p.name == "verifier" else
        Lossy(p, (keys.COMMAND,), drop, rng) if p.name == "adapter" else p
        for p in loop.bus.processors]
    delivered = next(p for p in loop.bus.processors if p.name == "adapter")
    assert isinstance(delivered, Lossy)
    period = 1e9 / RATE_HZ
    faults = sorted(rng.uniform(10, 170) for _ in range(4))  # seconds: loss, back, loss, back
    services = [rng.choice(adapter.watches) for _ in range(2)]
    hang_start = rng.uniform(10, 160)
    hang = (hang_start, hang_start + rng.uniform(0.5, 10))  # the adapter hung, from, to
    tripped_since: float | None = None
    lost_since: float | None = None  # of the fault injected now (the test's record, not the adapter's)
    nominal = 0
    violations: list[str] = []
    for k in range(round(180 * RATE_HZ)):  # three simulated minutes
        now = round(k * period)
        t = now / 1e9
        while faults and faults[0] <= t:
            index = 4 - len(faults)
            back = index % 2 == 1
            loop.bus.publish(adapter.dependency(services[index // 2], back, now))
            lost_since = None if back else t
            faults.pop(0)
        delivered.hung = hang[0] <= t < hang[1]
        loop.bus.tick(now)
        violated = delivered.verdicts is not None and any(
            margin_of(v) is not None and margin_of(v) < -CFG.adapter.enter_margin
            for v in delivered.verdicts.verdicts if v.name in CFG.adapter.guard)
        tripped_since = (tripped_since if tripped_since is not None else t) if violated else None
        if world._set_point()[0] == "nominal" and world.phase == "dressing":
            nominal += 1
            if lost_since is not None and t - lost_since > BOUND_S:
                violations.append(f"t={t:.2f}: nominal with a dependency lost {t - lost_since:.2f} s")
            if delivered.hung and t - hang[0] > BOUND_S:
                violations.append(f"t={t:.2f}: nominal with the adapter hung {t - hang[0]:.2f} s")
            if tripped_since is not None and t - tripped_since > BOUND_S:
                violations.append(f"t={t:.2f}: nominal with a guard violated {t - tripped_since:.2f} s")
    assert nominal > 0, "never at nominal speed: the session says nothing"
    return violations


@pytest.mark.parametrize("seed", range(12))
def test_never_nominal_while_a_dependency_is_lost_or_a_guard_tripped(seed: int) -> None:
    assert session(seed) == []
