"""The closed loop's fast path (plain force samples handed to the observer directly) changes nothing:
the same sessions as the generic bus loop, which ticks every step and delivers every Wrench."""

from __future__ import annotations

import json
from dataclasses import asdict
from typing import Any

import msgspec
import pytest
from radrv.runtime import keys
from radrv.runtime.config import load_config
from radrv.runtime.messages import SPEED_MODES, Message
from radrv.runtime.processor import Output, Processor, Topic
from radrv.services.pipeline import ClosedLoop, Options, Pipeline

CFG = load_config()


class Listener(Processor):
    """Every message but the force samples, in the order the bus delivers them."""

    name = "listener"
    inputs = tuple(t for t in keys.TOPICS if t != keys.WRENCH)

    def __init__(self) -> None:
        self.heard: list[Any] = []

    def handle(self, topic: Topic, msg: Message) -> list[Output]:
        self.heard.append(["/".join(topic), msgspec.to_builtins(msg)])
        return []


def _outcome(loop: ClosedLoop, episodes: int, direct: bool) -> dict[str, Any]:
    """Everything a session leaves behind; ``direct=False`` forces the generic loop (a step hook)."""
    listener = Listener()
    loop.bus.processors.append(listener)
    records = loop.run(episodes) if direct else loop.run(episodes, lambda _now: None)
    world, observer, _estimator, verifier, adapter, _ = loop.bus.processors
    return json.loads(json.dumps({
        "records": [asdict(r) for r in records], "steps": loop.steps,
        "estimates": {m: loop.estimator.params(m) for m in SPEED_MODES},
        "observer": observer.snapshot(), "adapter": adapter.snapshot(), "commands": adapter.seq,
        "verdicts": verifier.snapshot()["last"], "world": world.snapshot(), "samples": world.samples,
        "messages": listener.heard,
    }, default=str))


@pytest.mark.parametrize(("scenario", "policy", "rate", "seed"), [
    ("snag_prone", "adaptive", 50.0, 0), ("snag_prone", "adaptive", 50.0, 7),
    ("snag_prone", "fixed", 50.0, 1), ("unhelpful_user", "adaptive", 50.0, 2), ("nominal", "none", 50.0, 3),
    ("drifting", "adaptive", 100.0, 4), ("snag_prone", "adaptive", 30.0, 5),
])
def test_the_fast_path_runs_the_very_same_session(scenario: str, policy: str, rate: float, seed: int) -> None:
    pipeline = Pipeline(CFG, Options(scenario=scenario, policy=policy, confidences=False, rate_hz=rate))
    loop = pipeline.closed_loop("eval", seed)
    advance, fast = loop.world.advance, [0]

    def counted(*args: Any) -> Any:
        before = loop.world.samples
        out = advance(*args)
        fast[0] += loop.world.samples - before
        return out

    loop.world.advance = counted  # type: ignore[method-assign]
    direct = _outcome(loop, 4, direct=True)
    assert fast[0] > 0.9 * direct["steps"]  # the fast path took nearly every sample
    generic = _outcome(pipeline.closed_loop("eval", seed), 4, direct=False)
    assert len(direct["messages"]) > 100 and direct == generic
    assert direct["records"] and direct["samples"] + 1 == direct["steps"]  # one sample per step
    assert direct["observer"]["transitions"] > 10
    assert direct["commands"] > 0 or policy == "none"
