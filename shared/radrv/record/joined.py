"""Where a replay starts a service from the state the recorder saw it in.

Whenever a service's liveliness token appears, and for every service already running when the
recording starts, the recorder asks the service for its ``ServiceState`` and records it on
``rad/<robot>/state/<service>``. The state is the processor's snapshot and the digests of the last
sample the service took on each input key and published on each output key; this module finds
those samples in the recording, so ``replay --check`` restores the processor from the snapshot,
hands it only the inputs after those, and takes the outputs up to those as already made.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass

import msgspec

from radrv.record.reader import Recording
from radrv.record.writer import LIVELINESS_STAGE, STATE_STAGE, Liveliness
from radrv.runtime import keys
from radrv.runtime.messages import ServiceState, digest

Life = tuple[str, str, int]  # (robot, service, n): the n-th appearance of its token (from 1)


@dataclass(frozen=True)
class Start:
    """A recorded state to start one life of a service from."""

    state: ServiceState
    handled: Mapping[str, int]  # input key -> index of the last recorded sample the state holds
    published: Mapping[str, int]  # output key -> index of the last recorded sample it published


def _stage(topic: str) -> str:
    parts = topic.split("/")
    return parts[2] if len(parts) == 4 and parts[0] == keys.ROOT else ""


def recorded_states(rec: Recording) -> dict[Life, tuple[tuple[int, int], ServiceState]]:
    """The first usable state record of each life of each service, with its (channel, sequence).

    A state answered with offloaded work in flight holds outputs still to come and is not usable."""
    topics = [c.topic for c in rec.summary.channels.values()
              if _stage(c.topic) in (LIVELINESS_STAGE, STATE_STAGE)]
    if not any(_stage(t) == STATE_STAGE for t in topics):
        return {}
    lives: Counter[tuple[str, str]] = Counter()
    found: dict[Life, tuple[tuple[int, int], ServiceState]] = {}
    for _schema, channel, message in rec.messages(topics=topics):
        robot, (stage, service) = keys.parse(channel.topic)
        try:
            if stage == LIVELINESS_STAGE:
                lives[(robot, service)] += msgspec.json.decode(message.data, type=Liveliness).alive
                continue
            state = msgspec.json.decode(message.data, type=ServiceState)
        except (msgspec.ValidationError, msgspec.DecodeError):
            continue
        life = (robot, service, lives[(robot, service)])
        if life[2] and not state.in_flight and life not in found:
            found[life] = ((channel.id, message.sequence), state)
    return found


def recorded_starts(rec: Recording) -> dict[Life, Start]:
    """Each life that has a usable recorded state, with where its last samples are in the recording
    (indices from 1 in log-time order, as ``replay --check`` counts them)."""
    states = recorded_states(rec)
    if not states:
        return {}
    wanted: dict[str, set[str]] = {}
    for _where, state in states.values():
        for key, d in (*state.last_input.items(), *state.last_output.items()):
            wanted.setdefault(key, set()).add(d)
    records = {where for where, _state in states.values()}
    seen: dict[tuple[str, str], list[int]] = {}  # (key, digest) -> indices
    at: dict[tuple[int, int], int] = {}  # a state record -> its index
    for index, (_schema, channel, message) in enumerate(rec.messages(), 1):
        if (channel.id, message.sequence) in records:
            at[(channel.id, message.sequence)] = index
        elif channel.topic in wanted and (d := digest(message.data)) in wanted[channel.topic]:
            seen.setdefault((channel.topic, d), []).append(index)

    def last_seen(samples: Mapping[str, str], state_at: int) -> dict[str, int]:
        """Each key's sample: the latest recorded before the state record, else the first after it
        (the recorder may have taken it after the answer); keys whose sample was never recorded are
        left out (it came before the recording)."""
        out = {}
        for key, d in samples.items():
            indices = seen.get((key, d), [])
            before = [i for i in indices if i < state_at]
            if before or indices:
                out[key] = before[-1] if before else indices[0]
        return out

    return {life: Start(state, last_seen(state.last_input, at[where]),
                        last_seen(state.last_output, at[where])) for life, (where, state) in states.items()}
