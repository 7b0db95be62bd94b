"""Processors restored from their snapshots go on exactly as if they had never stopped.

The closed loop of a snag-prone session, run once uninterrupted and once with the observer and the
adapter replaced half-way by fresh ones restored from a JSON round trip of their snapshots (what
the state file holds): every message of the two runs is the same. The estimator's restore is held
by tests/test_service_estimator_state.py and tests/test_faults.py (it publishes its restored
estimate at once, by design, so a lockstep run would differ by that message).
"""

from __future__ import annotations

import json

import pytest
from radrv.runtime.config import load_config
from radrv.runtime.processor import Output
from radrv.services.pipeline import Options, Pipeline

STEPS = 50 * 240  # four simulated minutes at 50 Hz


def run(swap: str | None) -> list[Output]:
    """The session; with ``swap``, that processor is replaced by a restored one at the first step of
    the second half in which the observer is at a snag (the state a restart must not lose)."""
    # a world seed whose second half has a snag (compliant dressing, the default from the first
    # attempts on, snags four times less often than nominal speed)
    options = Options(scenario="snag_prone", seed=8, rate_hz=50.0, confidences=False)
    pipeline = Pipeline(load_config(), options)
    bus = pipeline.closed_loop("r1", record=True).bus
    observer = next(p for p in bus.processors if p.name == "observer")
    for k in range(STEPS):
        if swap is not None and k >= STEPS // 2 and observer.snapshot()["state"] in (4, 5, 6):
            i, old = next((i, p) for i, p in enumerate(bus.processors) if p.name == swap)
            fresh = pipeline.processor(swap, "r1")
            fresh.restore(json.loads(json.dumps(old.snapshot())))
            bus.processors[i] = fresh
            swap = None
        bus.tick(k * 20_000_000)
    assert swap is None, "the second half had no snag to restart at"
    return bus.log


@pytest.mark.parametrize("swapped", ["observer", "adapter"])
def test_a_restored_processor_goes_on_as_if_it_had_never_stopped(swapped: str) -> None:
    whole, resumed = run(None), run(swapped)
    assert len(resumed) == len(whole)
    first = next((i for i, (a, b) in enumerate(zip(whole, resumed, strict=True)) if a != b), None)
    assert first is None, (first, whole[first], resumed[first])
    kinds = {topic for topic, _ in whole}
    assert len(kinds) >= 8  # a session with snags, mitigations and verdicts, not an idle one


def test_a_snapshot_from_another_model_is_refused() -> None:
    pipeline = Pipeline(load_config(), Options(rate_hz=50.0))
    observer = pipeline.processor("observer", "r1")
    snap = json.loads(json.dumps(observer.snapshot()))
    with pytest.raises(ValueError, match="not a state of the model"):
        observer.restore({**snap, "state": 42})
