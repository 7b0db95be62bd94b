"""The safety invariant, over random simulated sessions with faults injected.

Each session is the closed loop of a random shipped scenario and seed, under the paper's guard
(so the robot dresses at nominal speed much of the time, its verifier drawing no samples: point
values decide), or under the shipped defaults with the verifier's confidences (a fast set, then its
confidences, for every estimate), in which, at random times, the adapter loses one of its
dependencies (and gets it back), the adapter itself hangs for a while (it says nothing, and the
controller is not told), and verdicts and commands are dropped or delayed at random (delays keep
the order, as one Zenoh publisher's samples do). Invariant: the controller is never dressing at
nominal speed while

- a dependency has been lost (by the test's own record of the faults it injects) for longer than
  ``BOUND_S``, or
- the adapter has been hung for longer than ``BOUND_S``, or
- the verdict sets delivered to the adapter have said for longer than ``BOUND_S`` that a guard does
  not hold at nominal speed (``Guards``): the last complete set gave it a posterior probability
  below ``1 - delta`` (without confidences: its point value violates its bound, or it is missing),
  or a fast set since (``confidence_pending``) has a point value that violates it.

An adapter that ignores a lost dependency fails 11 of the 12 sessions under the paper's guard and 9
of the 12 with confidences; an adapter that decides by the point values where confidences are known,
or lets a fast set grant nominal speed, fails 3 of the 12 with confidences (tried, with the defaults
of this writing); a controller that holds a command past its validity failed 3 of the 12 under the
paper's guard (those whose adapter hangs while continuing; tried before the delta rule).

``BOUND_S`` is what the dropped and delayed messages cost: a lost "compliant" command is repeated
at the next re-issue (``reissue_s``) and may come ``MAX_DELAY_S`` late, and the controller, missing
every command, is compliant when the last one expires (``valid_for_s``).
"""

from __future__ import annotations

import functools
import random
from collections import deque
from dataclasses import dataclass

import pytest
from radrv.runtime import keys
from radrv.runtime.config import AdapterSection, load_config
from radrv.runtime.messages import SPEED_MODES, VerdictSet
from radrv.runtime.processor import Output, Processor, Topic, due, next_tick_ns
from radrv.services.adapter.rule import margin_of
from radrv.services.controller.scenario import SHIPPED
from radrv.services.pipeline import Options, Pipeline

# the paper's guard, under which the robot runs at nominal speed most of the time; the defaults
PRESETS = {"paper-guard": load_config("paper-guard"), "default": load_config()}
MAX_DELAY_S = 0.3
BOUND_S = max(c.adapter.valid_for_s + c.adapter.reissue_s for c in PRESETS.values()) + MAX_DELAY_S + 0.1
RATE_HZ = 50.0


class Guards:
    """Whether a guard does not hold at nominal speed, as far as the verdict sets handed to the
    adapter tell: a complete set says so by its confidences (by its point values when it has
    none), a fast one (``confidence_pending``) only by a point value that violates; a set for an
    older estimate than the newest seen can say so, never the contrary. Nothing holds before the
    first set."""

    def __init__(self, adapter: AdapterSection) -> None:
        self.guard, self.delta = adapter.guard, adapter.delta
        self.tripped = True
        self.newest = -1  # the newest estimate a set was seen for

    def fails(self, vs: VerdictSet) -> bool:
        nominal = vs.at(SPEED_MODES[0])
        for name in self.guard:
            v = nominal.get(name)
            margin = None if v is None else margin_of(v)
            if v is not None and v.confidence is not None:
                if v.confidence < 1 - self.delta:
                    return True
            elif margin is None or margin < 0:
                return True
        return False

    def handed(self, vs: VerdictSet) -> None:
        fails = self.fails(vs)
        if vs.confidence_pending or vs.estimate_seq < self.newest:
            self.tripped = self.tripped or fails
        else:
            self.tripped = fails
        self.newest = max(self.newest, vs.estimate_seq)


class Lossy(Processor):
    """A processor whose outputs on ``lossy`` topics are dropped with probability ``p`` or delayed
    (up to ``MAX_DELAY_S``, in order) with probability ``p``; ``hung``: it says nothing. It keeps
    the last verdict set it was handed (what the adapter knows). It ticks at every step, to let go
    of what it delayed, and ticks the processor inside on that one's own period."""

    tick_period_s = 1 / RATE_HZ

    def __init__(self, inner: Processor, lossy: tuple[Topic, ...], p: float, rng: random.Random,
                 guards: Guards | None = None) -> None:
        self.inner, self.lossy, self.p, self.rng = inner, lossy, p, rng
        self.name, self.inputs = inner.name, inner.inputs
        self.verdicts: VerdictSet | None = None
        self.guards = guards  # what the verdict sets handed over say of the guards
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
            if self.guards is not None:
                self.guards.handed(msg)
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


@dataclass
class Session:
    violations: list[str]  # of the invariant (empty: it held)
    nominal: int = 0  # steps dressing at nominal speed
    tripped: int = 0  # steps at which a guard did not hold at nominal, once a verdict set came


@functools.cache
def session(seed: int, preset: str = "paper-guard", confidences: bool = False) -> Session:
    """One random faulty session under a configuration (``PRESETS``). ``confidences``: the verifier
    draws posterior samples (a fast set, then its confidences, for each estimate)."""
    cfg = PRESETS[preset]
    rng = random.Random(seed)
    scenario = rng.choice([s for s in SHIPPED if s != "drifting"])
    pipeline = Pipeline(cfg, Options(scenario=scenario, seed=seed, rate_hz=RATE_HZ, confidences=confidences))
    loop = pipeline.closed_loop("r1")
    world = loop.world
    adapter = next(p for p in loop.bus.processors if p.name == "adapter")
    drop = rng.uniform(0.0, 0.5)
    guards = Guards(cfg.adapter)
    loop.bus.processors = [
        Lossy(p, (keys.VERDICT,), drop, rng) if p.name == "verifier" else
        Lossy(p, (keys.COMMAND,), drop, rng, guards) if p.name == "adapter" else p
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
    out = Session([])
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
        tripped_since = (tripped_since if tripped_since is not None else t) if guards.tripped else None
        out.tripped += guards.tripped and delivered.verdicts is not None
        if world._set_point()[0] == "nominal" and world.phase == "dressing":
            out.nominal += 1
            if lost_since is not None and t - lost_since > BOUND_S:
                out.violations.append(f"t={t:.2f}: nominal with a dependency lost {t - lost_since:.2f} s")
            if delivered.hung and t - hang[0] > BOUND_S:
                out.violations.append(f"t={t:.2f}: nominal with the adapter hung {t - hang[0]:.2f} s")
            if tripped_since is not None and t - tripped_since > BOUND_S:
                out.violations.append(f"t={t:.2f}: nominal with a guard not holding at nominal for "
                                      f"{t - tripped_since:.2f} s")
    return out


@pytest.mark.parametrize("seed", range(12))
def test_never_nominal_while_a_dependency_is_lost_or_a_guard_tripped(seed: int) -> None:
    s = session(seed)
    assert s.nominal > 0, "never at nominal speed: the session says nothing"
    assert s.violations == []


CONFIDENT = range(100, 112)


@pytest.mark.parametrize("seed", CONFIDENT)
def test_with_confidences_never_nominal_while_a_guard_is_unlikely_to_hold(seed: int) -> None:
    """The shipped defaults (guards H1 and H3), the verifier's confidences deciding."""
    assert session(seed, "default", confidences=True).violations == []


def test_the_sessions_with_confidences_put_the_rule_to_the_test() -> None:
    """Some of them dress at nominal speed a while and have a guard fail at nominal a while."""
    both = [seed for seed in CONFIDENT if min(session(seed, "default", True).nominal,
                                                session(seed, "default", True).tripped) > 5 * RATE_HZ]
    assert len(both) >= 2, both
