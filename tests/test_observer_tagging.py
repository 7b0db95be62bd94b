"""Force tagging (filter, baseline, thresholds, dwell) and the chat intent classifier."""

from __future__ import annotations

import math
import random

import pytest
from radrv.runtime.config import ObserverSection
from radrv.runtime.messages import Intent, Utterance
from radrv.services.observer.tagging import ForceTagger, classify

CFG = ObserverSection()
TAU = 1 / (2 * math.pi * CFG.force_cutoff_hz)


def run(signal, rate_hz: float, seconds: float) -> list[tuple[float, str]]:
    """Feed signal(t) to a fresh tagger; returns (time, kind) of every event."""
    tagger = ForceTagger(CFG)
    events = []
    for k in range(round(seconds * rate_hz) + 1):
        t_ns = round(k * 1e9 / rate_hz)
        for ev in tagger.update(t_ns, signal(t_ns / 1e9)):
            events.append((t_ns / 1e9, ev.kind))
    return events


def step(at_s: float, height: float, until_s: float = math.inf):
    return lambda t: 8.0 + (height if at_s <= t < until_s else 0.0)


@pytest.mark.parametrize("rate_hz", [100.0, 1000.0])
def test_suspicion_fires_after_the_filter_delay_plus_dwell(rate_hz: float) -> None:
    # A 6 N step through a first-order filter crosses 3 N after -tau*ln(1 - 3/6); then the dwell.
    # The discrete filter holds each sample over the interval before it: up to one sample early.
    events = run(step(1.0, 6.0), rate_hz, 3.0)
    assert [k for _, k in events] == ["snag_suspected"]
    expected = 1.0 + -TAU * math.log(1 - 3 / 6) + CFG.suspicion_dwell_s
    assert expected - 1 / rate_hz <= events[0][0] <= expected + 1 / rate_hz


def test_a_blip_shorter_than_the_dwell_is_ignored() -> None:
    assert run(step(1.0, 6.0, until_s=1.1), 100.0, 3.0) == []


def test_detection_then_clearing_rearms() -> None:
    # 13 N for 1 s: suspected, then confirmed; back to baseline: cleared; a second snag fires again.
    signal = lambda t: 8.0 + (13.0 if 1 <= t < 2 or 4 <= t < 5 else 0.0)  # noqa: E731
    kinds = [k for _, k in run(signal, 100.0, 6.0)]
    assert kinds == ["snag_suspected", "snag_detected", "snag_cleared"] * 2


def test_hard_limit_fires_at_once_without_suspicion() -> None:
    events = run(step(1.0, 40.0, until_s=1.15), 100.0, 2.0)
    assert events[0][1] == "hard_limit" and events[0][0] < 1.0 + CFG.suspicion_dwell_s
    assert "snag_suspected" not in [k for t, k in events if t < 1.0 + CFG.suspicion_dwell_s]


def test_noise_and_slow_baseline_drift_raise_no_event() -> None:
    rng = random.Random(1)
    # 0.4 N noise and the drag creeping from 8 N to 11 N over a minute: the baseline follows.
    assert run(lambda t: 8.0 + 3.0 * t / 60 + rng.gauss(0, 0.4), 100.0, 60.0) == []


def test_a_sample_stamped_before_the_previous_is_dropped_and_counted_not_poisoning_the_next() -> None:
    tagger = ForceTagger(CFG)
    tagger.update(10, 8.0)
    before = tagger.state()
    assert tagger.update(5, 80.0) == [] and tagger.out_of_order == 1  # a hard-limit force, ignored
    assert {**tagger.state(), "out_of_order": 0} == {**before, "out_of_order": 0}
    t = 10
    events = []
    for _ in range(100):  # the next ones are taken: a real snag still shows
        t += 10_000_000
        events += [e.kind for e in tagger.update(t, 8.0 + 20.0)]
    assert "snag_detected" in events and tagger.out_of_order == 1


def utt(text: str, intent: str | None = None, conf: float = 0.9) -> Utterance:
    parsed = None if intent is None else Intent(intent, conf)
    return Utterance(robot="r1", stamp_ns=0, text=text, intent=parsed)


@pytest.mark.parametrize(("text", "intent"), [
    ("ouch, that hurts", "pain"),
    ("please stop, it hurts", "stop"),
    ("sorry, I can't free it", "cannot_help"),
    ("done, it's free now", "help_given"),
    ("it's a bit too tight", "discomfort"),
    ("yes", "affirm"),
    ("no", "deny"),
    ("what a lovely day", "unclear"),
])
def test_keyword_classifier(text: str, intent: str) -> None:
    assert classify(utt(text), 0.6).name == intent


def test_nlu_parse_results_are_used_above_the_threshold_only() -> None:
    assert classify(utt("mmh", "help_given", 0.8), 0.6) == ("help_given", 0.8)
    assert classify(utt("mmh", "help_given", 0.5), 0.6).name == "unclear"
    assert classify(utt("mmh", "order_pizza", 0.99), 0.6).name == "unclear"
    with pytest.raises(ValueError, match="confidence"):
        classify(utt("mmh", "pain", 1.5), 0.6)
