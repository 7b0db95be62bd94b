"""Fuzzing every input key of every service, seeded and bounded, through the service runner's own
decoding (no network): each malformed sample is refused, none reaches the logic, and what the
logic makes of the valid samples around them is exactly what it makes without them."""

from __future__ import annotations

import io
import itertools
import random
from collections import Counter
from pathlib import Path
from typing import Any

import msgspec
import pytest
from radrv.record.reader import Recording
from radrv.runtime import keys
from radrv.runtime.config import load_config
from radrv.runtime.messages import MAX_PAYLOAD, encode
from radrv.runtime.processor import Processor
from radrv.runtime.service import Log, ScaledClock, ServiceRunner
from radrv.services.pipeline import PIPELINE, Options, Pipeline

SESSION = Path(__file__).parent / "data" / "sessions" / "snag_hri.mcap"
SAMPLES = 300  # recorded inputs per service, at most (the estimator's 17 transitions are all there is)
FUZZ = 600  # malformed samples per service, spread over the gaps between the recorded ones
SERVICES = (*PIPELINE, "controller")


class FollowingClock(ScaledClock):
    """The service's clock at the stamp of the last valid sample: the valid stream is on time."""

    def __init__(self) -> None:
        super().__init__()
        self.now = 0

    def __call__(self) -> int:
        return self.now


def processor(name: str) -> Processor:
    built = Pipeline(load_config(None), Options(scenario="snag_prone", seed=1, confidences=False))
    return built.controller("r1") if name == "controller" else built.processor(name, "r1")


def recorded_inputs(proc: Processor) -> list[tuple[str, bytes, int]]:
    """(key, payload, stamp) of the first SAMPLES recorded messages the service takes."""
    wanted = {keys.key("r1", t) for t in proc.inputs}
    out = []
    with Recording(SESSION) as rec:
        for _s, channel, message in rec.messages(topics=sorted(wanted)):
            out.append((channel.topic, message.data, msgspec.json.decode(message.data)["stamp_ns"]))
            if len(out) == SAMPLES:
                break
    return out


_WRONG: tuple[Any, ...] = ("x", [], {}, True, [1, 2], {"a": 1})  # (null: some fields are optional)


def malformed(payload: bytes, stamp: int, rng: random.Random) -> bytes:
    """One sample no service may take: random bytes, cut JSON, a field of the wrong JSON type, a
    stamp a year off, another robot, an unknown schema version, or too large."""
    kind = rng.randrange(8)
    if kind == 0:
        return rng.randbytes(rng.randrange(0, 200))
    if kind == 1:
        return payload[:rng.randrange(1, len(payload) - 1)]
    data = msgspec.json.decode(payload)
    if kind == 2:
        field = rng.choice(sorted(data))
        right = type(data[field])
        data[field] = rng.choice([w for w in _WRONG if type(w) is not right and
                                  not (isinstance(w, bool) and right is int)])
    elif kind == 3:
        data["stamp_ns"] = stamp + rng.choice([1, -1]) * 365 * 86400 * 10**9
    elif kind == 4:
        data["robot"] = rng.choice(["r2", "", "r" * 100])
    elif kind == 5:
        data["v"] = rng.choice([0, 2, -1, 2**40])
    elif kind == 6:
        return payload + b" " * MAX_PAYLOAD
    else:
        data["stamp_ns"] = rng.choice([-1, 2**64, 1.5, "now"])
    return msgspec.json.encode(data)


def run(name: str, fuzz: random.Random | None) -> tuple[list[bytes], ServiceRunner, int]:
    """The outputs (encoded) for the recorded inputs, with malformed samples between them if
    ``fuzz``; the runner; how many malformed samples were sent."""
    proc = processor(name)
    clock = FollowingClock()
    runner = ServiceRunner(proc, "r1", clock=clock, log=Log(name, "r1", io.StringIO()), skew_s=(0.5, 10.0))
    runner.publish = lambda lane, outputs: None  # type: ignore[method-assign]  # no network: handle_payload returns
    outputs: list[bytes] = []
    sent = 0
    inputs = recorded_inputs(proc)
    assert len(inputs) > 10, name
    for i, (key, payload, stamp) in enumerate(inputs):
        clock.now = stamp
        if proc.tick_period_s is not None:  # the controller: its world runs up to the input
            outputs += [encode(m) for _, m in proc.tick(stamp)]
        outputs += [encode(m) for _, m in runner.handle_payload(key, payload)]
        for _ in range((FUZZ // len(inputs) + (i < FUZZ % len(inputs))) if fuzz else 0):
            bad_key = fuzz.choice([keys.key("r1", t) for t in proc.inputs])
            assert runner.handle_payload(bad_key, malformed(payload, stamp, fuzz)) == []
            sent += 1
    return outputs, runner, sent


@pytest.mark.parametrize("name", SERVICES)
def test_malformed_samples_on_every_input_key_are_refused_and_change_nothing(name: str) -> None:
    clean, _, _ = run(name, None)
    fuzzed, runner, sent = run(name, random.Random(f"fuzz-{name}"))
    assert sent == FUZZ
    assert sum(runner.counters.rejected.values()) == sent  # every one refused, before the logic
    assert runner.counters.errors == 0
    assert fuzzed == clean and clean, f"{name}: the valid samples' outputs changed"


EXTREMES = 300  # samples with extreme values per service
EXTREME_FLOATS = (1e300, -1e300, 0.0, -0.0, 5e-324, 1.7976931348623157e308, -1.0)
EXTREME_INTS = (0, -1, 2**63 - 1, -(2**63))


def extreme(payload: bytes, rng: random.Random) -> bytes:
    """The sample with one to three of its numbers or strings at an extreme a schema may still
    accept (forces of 10^300, the largest int64, the smallest float, empty or long strings); its
    stamp, version and robot kept."""
    data = msgspec.json.decode(payload)

    def change(value: Any) -> Any:
        if isinstance(value, bool):
            return not value
        if isinstance(value, float):
            return rng.choice(EXTREME_FLOATS)
        if isinstance(value, int):
            return rng.choice(EXTREME_INTS)
        if isinstance(value, str):
            return rng.choice(["", "é" * 4000, "x" * 200])
        if isinstance(value, list):
            return [change(v) for v in value] if value and rng.random() < 0.5 else value * rng.choice([0, 50])
        if isinstance(value, dict):
            return {k: change(v) if rng.random() < 0.5 else v for k, v in value.items()}
        return value

    fields = [f for f in sorted(data) if f not in ("stamp_ns", "v", "robot")]
    for field in rng.sample(fields, min(len(fields), rng.randint(1, 3))):
        data[field] = change(data[field])
    return msgspec.json.encode(data)


def first_of_each_key(proc: Processor) -> dict[str, bytes]:
    """The first recorded message on each of the service's input keys."""
    wanted = {keys.key("r1", t) for t in proc.inputs}
    first: dict[str, bytes] = {}
    with Recording(SESSION) as rec:
        for _s, channel, message in rec.messages(topics=sorted(wanted)):
            first.setdefault(channel.topic, message.data)
    assert set(first) == wanted, wanted - set(first)
    return first


@pytest.mark.parametrize("name", SERVICES)
def test_extreme_values_the_schema_accepts_neither_crash_nor_stop_a_service(name: str) -> None:
    """300 samples with extreme values between the recorded ones, on every input key in turn
    (made from the key's first recorded message): each is refused, or handled
    into outputs that are themselves valid wire messages (finite numbers: they decode again);
    the logic never raises; every valid sample after them is still handled; and nothing the
    controller or the adapter says leaves the controller's envelope."""
    from radrv.runtime.messages import TOPIC_TYPES, Command, ControllerState, decode

    proc = processor(name)
    clock = FollowingClock()
    runner = ServiceRunner(proc, "r1", clock=clock, log=Log(name, "r1", io.StringIO()), skew_s=(0.5, 10.0))
    runner.publish = lambda lane, outputs: None  # type: ignore[method-assign]
    rng = random.Random(f"extreme-{name}")
    sim = load_config(None).simulation
    inputs = recorded_inputs(proc)
    models = first_of_each_key(proc)
    cycle = itertools.cycle(sorted(models))
    sent: Counter[str] = Counter()
    for i, (key, payload, stamp) in enumerate(inputs):
        clock.now = stamp
        if proc.tick_period_s is not None:
            proc.tick(stamp)
        extremes = EXTREMES // len(inputs) + (i < EXTREMES % len(inputs))
        samples = [(key, payload)]
        for k in itertools.islice(cycle, extremes):  # every input key in turn, stamped now
            samples.append((k, extreme(msgspec.json.encode({**msgspec.json.decode(models[k]),
                                                            "stamp_ns": stamp}), rng)))
            sent[k] += 1
        for k, sample in samples:
            handled = sum(runner.counters.handled.values())
            outputs = runner.handle_payload(k, sample)
            if sample is payload:
                assert sum(runner.counters.handled.values()) == handled + 1, f"{name}: a valid sample refused"
            for topic, msg in outputs:
                again = decode(encode(msg), TOPIC_TYPES[topic])  # finite, within the schema
                if isinstance(again, ControllerState | Command):
                    assert again.speed_scale <= sim.max_speed_scale, again
                    assert again.force_limit_n <= sim.nominal_force_limit_n, again
    counted = runner.counters
    assert sum(sent.values()) == EXTREMES and set(sent) == {keys.key("r1", t) for t in proc.inputs}
    assert counted.errors == 0, (name, counted.errors)
    assert sum(counted.handled.values()) + sum(counted.rejected.values()) == len(inputs) + EXTREMES
