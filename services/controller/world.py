"""The simulated dressing world: the garment's force on the sensor, snags, and the user.

All randomness comes from one seeded ``random.Random``, drawn in a fixed order, so a session is
reproducible bit for bit. The world decides what happens (the hidden truth of the scenario); the
low-level controller (``lowlevel.py``) decides what the robot does about it.
"""

from __future__ import annotations

import math
import random
from typing import Literal, NamedTuple

from radrv.runtime.config import SimulationSection
from radrv.runtime.messages import Entity, Intent
from radrv.services.controller.scenario import Scenario, Truth, snag_rate

_TAU, _sqrt, _log, _cos, _sin = math.tau, math.sqrt, math.log, math.cos, math.sin  # per sample: one lookup

# What a segment brings, drawn when it starts:
#   clear: nothing | catch: a snag catches (visible build-up) | escalate: an escalation, unnoticed
#   before (s0 -> s2) or out of a caught snag (s1 -> s2) | stay: a caught snag stays mild |
#   tighten: a caught snag tightens until the robot stops
SegmentKind = Literal["clear", "catch", "escalate", "stay", "tighten"]


class SegmentPlan(NamedTuple):
    kind: SegmentKind
    at_fraction: float  # where in the segment it happens
    by_pain: bool  # an escalation the user reports (else it hits the force limit)
    discomfort_at: float | None  # where the user reports mild discomfort, if they do


class HriAnswer(NamedTuple):
    kind: Literal["help_given", "cannot_help", "silence"]
    delay_s: float


_PHRASES: dict[str, tuple[str, ...]] = {
    "pain": ("ouch, that hurts", "it hurts", "that's painful"),
    "stop": ("stop!", "please stop", "stop it now"),
    "discomfort": ("this is a bit uncomfortable", "it's too tight", "it pinches a little"),
    "help_given": ("done, it's free now", "I freed it", "fixed it, go on"),
    "cannot_help": ("sorry, I can't reach it", "I cannot do that", "I'm unable to move my arm"),
}


class Said(NamedTuple):
    text: str
    intent: Intent | None
    entities: tuple[Entity, ...]


class DressingWorld:
    """Force signal and hidden events of one simulated session."""

    def __init__(self, scenario: Scenario, cfg: SimulationSection, rng: random.Random) -> None:
        self.scenario = scenario
        self.cfg = cfg
        self.rng = rng
        self.truth: Truth = scenario.truth_at(0)
        self.excess = 0.0  # snag force on top of the garment's drag (N)
        self._target = 0.0
        self._rate = 0.0  # N/s towards the target
        self._noise = 0.0
        self._gains: dict[float, tuple[float, float]] = {}  # per step size: (decay, noise scale)
        self._random = rng.random
        self._spare: float | None = None  # the second of the last pair of normal deviates
        self._baseline_n = cfg.baseline_n

    def begin_episode(self, episode: int) -> None:
        self.truth = self.scenario.truth_at(episode)

    # -- force -----------------------------------------------------------------------------------
    def ramp(self, level_n: float, over_s: float) -> None:
        """Move the snag force to ``level_n`` linearly within ``over_s`` seconds."""
        self._target = level_n
        self._rate = abs(level_n - self.excess) / max(over_s, 1e-9)

    def step(self, dt: float) -> float:
        """Advance by ``dt`` seconds; returns the force magnitude the sensor reads."""
        target = self._target
        if self.excess != target:  # settled, most of the time
            step = self._rate * dt
            if abs(target - self.excess) <= step:
                self.excess = target
            else:
                self.excess += math.copysign(step, target - self.excess)
        gains = self._gains.get(dt)
        if gains is None:  # a run steps by one or two sizes: the same numbers, computed once
            a = math.exp(-dt / self.cfg.noise_tau_s)
            gains = self._gains[dt] = (a, math.sqrt(1 - a * a) * self.cfg.noise_n)
        a, scale = gains
        z = self._spare  # a standard normal deviate: Box-Muller in pairs, as ``random.gauss`` draws them
        if z is None:
            x2pi = self._random() * _TAU
            g2rad = _sqrt(-2.0 * _log(1.0 - self._random()))
            z, self._spare = _cos(x2pi) * g2rad, _sin(x2pi) * g2rad
        else:
            self._spare = None
        self._noise = noise = a * self._noise + scale * z
        force = self._baseline_n + self.excess + noise
        return force if force > 0.0 else 0.0

    @property
    def settled(self) -> bool:
        return self.excess == self._target

    # -- hidden events -------------------------------------------------------------------------
    def plan_segment(self, caught: bool, speed: float) -> SegmentPlan:
        """What the next segment brings, given whether a snag is already caught (s1) or not (s0)."""
        t, rng = self.truth, self.rng
        u = rng.random()
        if caught:
            kind: SegmentKind = ("stay" if u < t.monitor_stay else
                                 "tighten" if u < t.monitor_stay + t.confirm else "escalate")
        else:
            snag = snag_rate(t, speed, self.scenario.speed_exponent)
            kind = "catch" if u < snag * t.detectable else "escalate" if u < snag else "clear"
        at = rng.uniform(0.1, 0.6)
        by_pain = rng.random() < t.pain_escalation
        discomfort_at = rng.uniform(0.05, 0.95) if rng.random() < t.discomfort else None
        return SegmentPlan(kind, at, by_pain, discomfort_at)

    def hri_answer(self) -> HriAnswer:
        t, rng = self.truth, self.rng
        delay = rng.uniform(self.cfg.user_delay_min_s, self.cfg.user_delay_max_s)
        if rng.random() < t.hri_success:
            return HriAnswer("help_given", delay)
        if rng.random() < t.no_answer:
            return HriAnswer("silence", self.cfg.hri_timeout_s)
        return HriAnswer("cannot_help", delay)

    def attempt_succeeds(self) -> bool:
        return self.rng.random() < self.truth.autonomous_success

    def stays_home(self) -> bool:
        return self.rng.random() < self.truth.stay_home

    def say(self, intent: str) -> Said:
        """What the user says for ``intent``: plain text, or a Rasa-style parse result of it."""
        text = self.rng.choice(_PHRASES[intent])
        if self.rng.random() < self.cfg.rasa_fraction:
            confidence = round(self.rng.uniform(0.7, 0.99), 3)
            entities = (Entity("body_part", "arm"),) if intent in ("pain", "discomfort") else ()
            return Said(text, Intent(intent, confidence), entities)
        return Said(text, None, ())
