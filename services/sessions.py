"""Recorded sessions from the simulator: the closed loop in-process, every message written to MCAP.

The pipeline's ``ClosedLoop`` runs the world and every service in virtual time, ticked at the force
sample period; each message gets the virtual time of the step it was published in as its log time
(plus its rank within the step, in ns, so log-time order is bus order); the verifier's artifacts
are attached. Same configuration and seed, same messages.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from radrv.record.artifacts import attach_artifacts
from radrv.record.metadata import session_metadata
from radrv.record.writer import SessionWriter
from radrv.runtime import keys
from radrv.runtime.config import Config
from radrv.runtime.messages import encode
from radrv.services.pipeline import Options, Pipeline


@dataclass
class SessionSummary:
    """What happened, for the generator's checks that a session shows what its name promises."""

    messages: int = 0
    seconds: float = 0.0
    transitions: Counter[tuple[int, int]] = field(default_factory=Counter)
    commands: Counter[str] = field(default_factory=Counter)
    modes: Counter[str] = field(default_factory=Counter)
    outcomes: list[str] = field(default_factory=list)


def simulate(path: str | Path, cfg: Config, scenario: str, seed: int, episodes: int, robot: str = "r1",
             extra_metadata: dict[str, dict[str, str]] | None = None) -> SessionSummary:
    """Run ``episodes`` dressing attempts and record them to ``path``."""
    loop = Pipeline(cfg, Options(scenario=scenario)).closed_loop(robot, seed, record=True)
    writer = SessionWriter(str(path))
    meta = session_metadata(cfg, None, robot, [keys.all_keys(robot)])
    writer.add_metadata({**meta, **(extra_metadata or {})})
    summary = SessionSummary()

    def write(now_ns: int) -> None:
        for rank, (topic, msg) in enumerate(loop.bus.log):
            writer.write(keys.key(robot, topic), encode(msg), now_ns + rank)
            _note(summary, topic, msg)
        loop.bus.log.clear()

    finished = loop.run(episodes, write)
    if len(finished) < episodes:
        raise RuntimeError(f"{scenario} seed {seed}: {episodes} episodes did not finish in "
                           f"{loop.seconds:.0f} s of virtual time")
    attach_artifacts(writer, cfg, round(loop.steps * loop.period_ns))
    writer.close()
    summary.messages = writer.count
    summary.seconds = loop.seconds
    summary.outcomes = [r.outcome for r in finished]
    return summary


def _note(summary: SessionSummary, topic: tuple[str, str], msg: Any) -> None:
    if topic == keys.TRANSITION:
        summary.transitions[(msg.src, msg.dst)] += 1
    elif topic == keys.COMMAND:
        summary.commands[msg.action] += 1
    elif topic == keys.CONTROLLER_STATE:
        summary.modes[msg.mode] += 1
