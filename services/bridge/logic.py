"""The bridge's logic: radrv's side of a ROS 2 robot, through a topic map (``radrv.ros2``).

In: each sample of a ROS ``in`` route becomes the radrv message of its key, stamped with the
robot's time. A sample that cannot be one (bad CDR, a truncated rmw_zenoh attachment, a NaN force) is
refused with the reason; one stamped further from this host's clock than the skew bounds is refused
too and the offset kept for the state query, never used for ageing. A type hash other than the one
expected is said once per key. With an NLU (Rasa), a plain-text utterance is parsed off the input
path (offloaded) and published with its intent; when the NLU fails it is published as it came, the
observer's keyword rules read it, and the failure is counted and said. Out: commands and verdicts as
the map's ``out`` routes, and when the adapter turns to the user (HRI) the map's prompt, once per
decision.
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Callable
from typing import Any

import msgspec
from radrv.ros2.codec import RosCodec
from radrv.runtime import keys
from radrv.runtime.messages import Command, Entity, Intent, Message, Utterance
from radrv.runtime.processor import Job, Output, Processor, RawSample, Topic

Nlu = Callable[[str], tuple[Intent | None, tuple[Entity, ...]]]  # text -> intent, entities (or raises)


class BridgeLogic(Processor):
    name = "bridge"

    def __init__(self, robot: str, codec: RosCodec, skew_ns: tuple[int, int], nlu: Nlu | None = None) -> None:
        """``skew_ns``: how far ahead and behind this host's clock a robot's stamp may be."""
        self.robot, self.codec, self.nlu = robot, codec, nlu
        self.max_ahead_ns, self.max_behind_ns = skew_ns
        routes = codec.map.outputs
        wanted: list[Topic] = [r.topic for r in routes]
        if codec.map.prompt is not None:
            wanted.append(keys.COMMAND)
        self.inputs = tuple(dict.fromkeys(wanted))
        self.raw_inputs = codec.listen(codec.map.inputs)
        self._raw: list[RawSample] = []
        self._jobs: list[Job] = []
        self._notices: deque[str] = deque()  # an offloaded job says them too
        self._action = ""  # the adapter's last action, for the prompt
        self.prompts = 0
        self.stamps: Counter[str] = Counter()  # where received stamps came from
        self.skew_ms: dict[str, float] = {}  # per ROS key, the last offset of a stamp from this clock
        self.skewed: Counter[str] = Counter()  # refused for it
        self.foreign: dict[str, str] = {}  # per ROS key, a type hash other than expected
        self.nlu_parsed = self.nlu_failed = 0

    def tokens(self, zid: str) -> list[str]:
        return self.codec.tokens(zid, self.codec.map.outputs, self.codec.map.inputs, prompt=True)

    # -- radrv -> robot ---------------------------------------------------------------------------
    def handle(self, topic: Topic, msg: Message) -> list[Output]:
        for route in self.codec.map.outputs:
            if route.topic == topic:
                self._raw.append(self.codec.sample(route, msg))
        prompt = self.codec.map.prompt
        if isinstance(msg, Command):
            if prompt is not None and msg.action == "hri" and self._action != "hri":
                self._raw.append(self.codec.text(prompt.ros_topic, prompt.text, msg.stamp_ns))
                self.prompts += 1
            self._action = msg.action
        return []

    # -- robot -> radrv ---------------------------------------------------------------------------
    def handle_raw(self, key: str, payload: bytes, attachment: bytes | None, now_ns: int) -> list[Output]:
        got = self.codec.receive(key, payload, attachment, self.robot, now_ns)
        if got.foreign_hash and key not in self.foreign:
            self.foreign[key] = got.foreign_hash
            self._notices.append(f"{key}: the robot's {got.route.ros_type} has type hash {got.foreign_hash}, "
                                 f"not this radrv's: its definition differs (read as ours)")
        offset = got.message.stamp_ns - now_ns
        self.skew_ms[key] = offset / 1e6
        if not -self.max_behind_ns <= offset <= self.max_ahead_ns:
            self.skewed[key] += 1
            raise ValueError(f"stamp {offset / 1e9:+.3f} s from this host's clock (accepted: "
                             f"{self.max_ahead_ns / 1e9:g} s ahead, {self.max_behind_ns / 1e9:g} behind): "
                             "is the robot's clock synchronised?")
        self.stamps[got.stamp_from] += 1
        msg = got.message
        if self.nlu is not None and isinstance(msg, Utterance) and msg.intent is None:
            self._jobs.append(lambda: self._understood(msg))
            return []
        return [(got.route.topic, msg)]

    def _understood(self, msg: Utterance) -> list[Output]:
        """The utterance with the NLU's intent, or as it came when the NLU fails (offloaded)."""
        assert self.nlu is not None
        try:
            intent, entities = self.nlu(msg.text)
        except Exception as err:  # whatever the NLU does, the words still reach the observer
            self.nlu_failed += 1
            self._notices.append(f"NLU failed ({err}); the observer's keyword rules read the utterance "
                                 f"({self.nlu_failed} so far)")
            return [(keys.UTTERANCE, msg)]
        self.nlu_parsed += 1
        return [(keys.UTTERANCE, msgspec.structs.replace(msg, intent=intent, entities=entities))]

    def offload(self) -> list[Job]:
        out, self._jobs = self._jobs, []
        return out

    def raw_outputs(self) -> list[RawSample]:
        out, self._raw = self._raw, []
        return out

    def notices(self) -> list[str]:
        out = []
        while self._notices:
            out.append(self._notices.popleft())
        return out

    def snapshot(self) -> dict[str, Any]:
        return {"flavour": self.codec.flavour.name, "namespace": self.codec.namespace,
                "stamps": dict(self.stamps), "skew_ms": self.skew_ms, "skewed": dict(self.skewed),
                "foreign_type_hashes": self.foreign, "prompts": self.prompts,
                "nlu": {"parsed": self.nlu_parsed, "failed": self.nlu_failed} if self.nlu else None}
