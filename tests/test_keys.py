"""The key scheme: what each service subscribes to, and older recordings' keys under current names."""

from __future__ import annotations

import pytest
from radrv.runtime import keys
from radrv.runtime.messages import TOPIC_TYPES
from radrv.services.adapter.policy import AdapterLogic
from radrv.services.estimator.bayes import EstimatorLogic
from radrv.services.observer.tracker import ObserverLogic

zenoh = pytest.importorskip("zenoh", reason="the reference is Zenoh's own key-expression logic")


def delivered(exprs: list[str]) -> set[tuple[str, str]]:
    """The wire contract's topics of robot r1 that the key expressions deliver, by Zenoh's rules."""
    return {t for t in keys.TOPICS for e in exprs
            if zenoh.KeyExpr(e).intersects(zenoh.KeyExpr(keys.key("r1", t)))}


def test_every_topic_of_the_contract_has_its_message_type() -> None:
    assert set(TOPIC_TYPES) == set(keys.TOPICS) and len(keys.TOPICS) == len(set(keys.TOPICS))


@pytest.mark.parametrize("proc", [ObserverLogic, EstimatorLogic, AdapterLogic], ids=lambda c: c.name)
def test_subscriptions_deliver_exactly_the_inputs(proc: type) -> None:
    exprs = keys.subscriptions("r1", proc.inputs)
    assert delivered(exprs) == set(proc.inputs)


def test_the_observers_inputs_come_through_one_subscription_in_send_order() -> None:
    assert keys.subscriptions("r1", ObserverLogic.inputs) == ["rad/r1/sensor/*"]
    # the adapter takes one sensor topic only: never the force samples
    assert keys.subscriptions("r1", AdapterLogic.inputs) == [
        "rad/r1/verifier/verdict", "rad/r1/observer/event", "rad/r1/sensor/controller"]


def test_renamed_keys_of_older_recordings_read_under_their_current_names() -> None:
    assert keys.current("rad/r7/chat/utterance") == "rad/r7/sensor/utterance"
    assert keys.current("rad/r7/controller/state") == "rad/r7/sensor/controller"
    for unchanged in ("rad/r7/sensor/wrench", "rad/r7/alive/controller", "lab/r7/chat/utterance", "rad/x"):
        assert keys.current(unchanged) == unchanged
