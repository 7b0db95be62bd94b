"""Raw inputs to model-level events: force magnitude thresholds with dwell times, and chat intents.

Force: the magnitude is low-pass filtered (first order, discretised with the real sample spacing, so
any sample rate gives the same response) and compared with a baseline that follows the garment's
normal drag slowly while no snag is suspected. Thresholds and dwell times apply to that excess.
Chat: a Rasa-style parse result is used as given (above a confidence threshold); plain text goes
through a small keyword classifier.
"""

from __future__ import annotations

import math
import re
from typing import Any, NamedTuple

from radrv.runtime.config import ObserverSection
from radrv.runtime.messages import Utterance

INTENTS = ("pain", "discomfort", "stop", "help_given", "cannot_help", "affirm", "deny")


class ForceEvent(NamedTuple):
    kind: str  # snag_suspected, snag_detected, hard_limit, snag_cleared
    excess_n: float


class _Dwell:
    """Fires once when a condition has held for ``dwell_ns``; re-arms when it stops holding."""

    def __init__(self, dwell_s: float) -> None:
        self.dwell_ns = round(dwell_s * 1e9)
        self.since: int | None = None

    def holds(self, cond: bool, t_ns: int) -> bool:
        if not cond:
            self.since = None
            return False
        if self.since is None:
            self.since = t_ns
        return t_ns - self.since >= self.dwell_ns


class ForceTagger:
    """Excess-force state machine; each event fires once per snag, ``snag_cleared`` re-arms them all."""

    def __init__(self, cfg: ObserverSection) -> None:
        self.cfg = cfg
        self.tau_s = 1.0 / (2 * math.pi * cfg.force_cutoff_hz)
        self.filtered: float | None = None
        self.baseline: float | None = None
        self.last_ns: int | None = None
        self.out_of_order = 0  # samples stamped before the previous one: dropped, counted
        self.fired: set[str] = set()
        self._suspect = _Dwell(cfg.suspicion_dwell_s)
        self._detect = _Dwell(cfg.mitigation_dwell_s)
        self._clear = _Dwell(cfg.clear_dwell_s)
        # below every threshold that fires, with nothing fired, a sample can only re-arm the dwells
        self._quiet_below = min(cfg.suspicion_n, cfg.mitigation_n, cfg.hard_limit_n)
        self._gains_dt_ns = -1  # the step the filters' gains were computed for
        self._timing = False  # a dwell may be timing (else every one is re-armed already)
        self._gains = (0.0, 0.0)

    def state(self) -> dict[str, Any]:
        """Everything a restart needs to go on filtering and timing dwells (JSON-serialisable)."""
        return {"filtered": self.filtered, "baseline": self.baseline, "last_ns": self.last_ns,
                "fired": sorted(self.fired), "dwells": [d.since for d in self._dwells()],
                "out_of_order": self.out_of_order}

    def restore(self, state: dict[str, Any]) -> None:
        for name in ("filtered", "baseline"):
            if state[name] is not None and not math.isfinite(state[name]):
                raise ValueError(f"snapshot force.{name}: {state[name]} is not finite")
        self.filtered, self.baseline = state["filtered"], state["baseline"]
        self.last_ns = None if state["last_ns"] is None else int(state["last_ns"])
        self.fired = set(state["fired"])
        self.out_of_order = int(state.get("out_of_order", 0))
        for dwell, since in zip(self._dwells(), state["dwells"], strict=True):
            dwell.since = None if since is None else int(since)
        self._timing = True

    def _dwells(self) -> tuple[_Dwell, _Dwell, _Dwell]:
        return self._suspect, self._detect, self._clear

    @property
    def excess(self) -> float:
        return 0.0 if self.filtered is None or self.baseline is None else self.filtered - self.baseline

    def update(self, t_ns: int, magnitude: float) -> list[ForceEvent]:
        """One force sample (a thousand a second per robot: the observer's hot path)."""
        filtered, baseline, last_ns, cfg = self.filtered, self.baseline, self.last_ns, self.cfg
        if last_ns is None or filtered is None or baseline is None:
            filtered = baseline = magnitude
        else:
            if t_ns < last_ns:  # dropped: the filter and the dwells go on from the last good one
                self.out_of_order += 1
                return []
            dt_ns = t_ns - last_ns
            if dt_ns != self._gains_dt_ns:  # the filters' gains for this step (samples come evenly)
                dt = dt_ns / 1e9
                self._gains = (1 - math.exp(-dt / self.tau_s), 1 - math.exp(-dt / cfg.baseline_tau_s))
                self._gains_dt_ns = dt_ns
            fast, slow = self._gains
            filtered += fast * (magnitude - filtered)
            if not self.fired and filtered - baseline < cfg.suspicion_n:
                baseline += slow * (filtered - baseline)
        self.filtered, self.baseline, self.last_ns = filtered, baseline, t_ns
        excess = filtered - baseline
        fired = self.fired
        if not fired and excess < self._quiet_below:  # most samples: no condition holds, all re-arm
            if self._timing:
                self._suspect.since = self._detect.since = self._clear.since = None
                self._timing = False
            return []
        self._timing = True  # a dwell may have started
        events: list[ForceEvent] = []
        for kind, cond in (("snag_suspected", self._suspect.holds(excess >= cfg.suspicion_n, t_ns)),
                           ("snag_detected", self._detect.holds(excess >= cfg.mitigation_n, t_ns)),
                           ("hard_limit", excess >= cfg.hard_limit_n)):
            if cond and kind not in fired:
                fired.add(kind)
                events.append(ForceEvent(kind, excess))
        if self._clear.holds(bool(fired) and excess < cfg.clear_n, t_ns):
            fired.clear()
            events.append(ForceEvent("snag_cleared", excess))
        return events


_KEYWORDS: tuple[tuple[str, re.Pattern[str]], ...] = tuple(
    (intent, re.compile(pattern)) for intent, pattern in (
        # Order matters: "I can't free it" is cannot_help, not help_given; "stop, it hurts" is stop.
        ("stop", r"\b(stop|halt)\b"),
        ("pain", r"\b(hurts?|hurting|pain(ful)?|ouch|ow)\b"),
        ("cannot_help", r"\b(can'?t|cannot|can not|unable|not able)\b"),
        ("help_given", r"\b(done|freed|free now|it'?s free|fixed|sorted|got it)\b"),
        ("discomfort", r"\b(uncomfortable|discomfort|tight|pinch(es|ing)?)\b"),
        ("deny", r"\b(no|nope)\b"),
        ("affirm", r"\b(yes|yeah|ok(ay)?|sure)\b"),
    ))


class Intent(NamedTuple):
    name: str  # one of INTENTS, or "unclear"
    confidence: float


def classify(utt: Utterance, threshold: float) -> Intent:
    """The intent of an utterance: the NLU's if it parsed one, else the first matching keyword rule."""
    if utt.intent is not None:
        conf = utt.intent.confidence
        if not (math.isfinite(conf) and 0 <= conf <= 1):
            raise ValueError(f"intent.confidence: {conf} is not in [0, 1]")
        name = utt.intent.name.strip().lower()
        return Intent(name, conf) if name in INTENTS and conf >= threshold else Intent("unclear", conf)
    text = utt.text.lower()
    for name, pattern in _KEYWORDS:
        if pattern.search(text):
            return Intent(name, 1.0)
    return Intent("unclear", 0.0)
