"""The numbers of a recorded session, per robot: what ``radrv report`` tabulates and ``--json`` prints.

Outcomes are counted from the observer's transitions by the model's roles (which state is the abort,
the completion, HRI, ...), so they follow the model the session ran with, not fixed state numbers.
"""

from __future__ import annotations

import hashlib
from collections import Counter
from collections.abc import Callable, Mapping
from typing import Any

from radrv.record.session import RobotData, Session
from radrv.runtime.instance import Instance
from radrv.runtime.messages import SPEED_MODES

# the hidden truth of a simulated session in one episode: (at nominal speed, at compliant speed)
TruthAt = Callable[[int], tuple[dict[str, float], dict[str, float]]]


def _rate(good: int, total: int) -> float | None:
    return good / total if total else None


def decisions(data: RobotData) -> list[tuple[int, int]]:
    """(index of the command, times it was sent) for each decision: a new action or cause; the
    re-sends of a standing command before it expires are not decisions."""
    out: list[tuple[int, int]] = []
    prev: tuple[str, str] | None = None
    for i, cmd in enumerate(data.commands):
        if (cmd.action, cmd.property) != prev:
            out.append((i, 1))
            prev = (cmd.action, cmd.property)
        else:
            out[-1] = (out[-1][0], out[-1][1] + 1)
    return out


def mode_intervals(data: RobotData) -> list[tuple[int, int, str]]:
    """(from ns, to ns, mode): each controller state holds until the next, the last until the
    robot's last message."""
    states = data.states
    end = data.last_ns or 0
    return [(s.stamp_ns, states[i + 1].stamp_ns if i + 1 < len(states) else max(end, s.stamp_ns), s.mode)
            for i, s in enumerate(states)]


def robot_summary(data: RobotData, instance: Instance, truth: TruthAt | None) -> dict[str, Any]:
    roles = instance.roles
    into: Counter[int] = Counter()
    pairs: Counter[tuple[int, int]] = Counter()
    causes: Counter[str] = Counter()
    for t in data.transitions:
        pairs[(t.src, t.dst)] += 1
        if t.src != t.dst:
            into[t.dst] += 1
        if t.dst == roles["abort"] and t.src != t.dst:
            causes[t.cause] += 1
    hri, auto, mitigated = roles["hri"], roles["autonomous"], roles["mitigated"]
    hri_ok, auto_ok = pairs[(hri, mitigated)], pairs[(auto, mitigated)]
    spans = mode_intervals(data)
    duration_ns = (data.last_ns or 0) - (data.first_ns or 0)
    compliant_ns = sum(b - a for a, b, mode in spans if mode == "compliant")
    decided = Counter(data.commands[i].action for i, _ in decisions(data))
    verdict_sets = list(data.verdicts.values())
    # per speed mode, the sets in which each property's bound is violated at that mode's estimate
    violated: dict[str, Counter[str]] = {mode: Counter() for mode in SPEED_MODES}
    for vs in verdict_sets:
        for v in vs.verdicts:
            if v.satisfied is False:
                violated.setdefault(v.mode, Counter())[v.name] += 1
    final = {b.mode: dict(b.params) for b in data.estimates[-1].modes} if data.estimates else {}
    out: dict[str, Any] = {
        "robot": data.robot,
        "duration_s": duration_ns / 1e9,
        "attempts": data.episodes,
        "completions": into[roles["complete"]],
        "trajectories_completed": data.completed,
        "aborts": into[roles["abort"]],
        "abort_causes": dict(causes),
        "escalations": into[roles["escalation"]],
        "mitigations": {
            "hri": {"chosen": into[hri], "succeeded": hri_ok, "success_rate": _rate(hri_ok, into[hri])},
            "autonomous": {"chosen": into[auto], "attempts": into[auto] + pairs[(auto, auto)],
                           "succeeded": auto_ok, "success_rate": _rate(auto_ok, into[auto])},
        },
        "commands": len(data.commands),
        "decisions": dict(decided),
        "time_compliant_s": compliant_ns / 1e9,
        "compliant_share": _rate(compliant_ns, duration_ns),
        "transitions": len(data.transitions),
        "estimates": len(data.estimates),
        "verdict_sets": len(verdict_sets),
        "violations": {mode: dict(counts) for mode, counts in violated.items()},
        "conformance_violations": len(data.conformance),
        "final_estimate": final,  # per speed mode, every parameter's last estimate
    }
    if truth is not None:  # in the last episode, at each speed mode's speed
        nominal, compliant = truth(max(0, data.episodes - 1))
        out["truth"] = nominal
        out["truth_compliant"] = compliant
    return out


def session_summary(session: Session, instance: Instance, truth: TruthAt | None = None) -> dict[str, Any]:
    """Everything a script wants from a session: per robot outcomes, and what it ran with."""
    meta = session.metadata
    config_json = meta.get("config", {}).get("json", "")
    return {
        "file": str(session.path),
        "messages": session.messages,
        "duration_s": (session.end_ns - session.start_ns) / 1e9,
        "config": {"source": meta.get("config", {}).get("source", "(not recorded)"),
                   "sha256": hashlib.sha256(config_json.encode()).hexdigest() if config_json else None},
        "model": {k: meta.get("model", {}).get(k) for k in ("path", "hash")},
        "simulation": dict(meta.get("simulation", {})),
        "rejected": dict(session.rejected_count),
        "service_rejected": _service_counts(session.service_counters, "rejected"),
        "service_dropped": _service_counts(session.service_counters, "dropped"),
        "robots": [robot_summary(data, instance, truth) for data in session.robots.values()],
    }


def _service_counts(counters: Mapping[tuple[str, str], Mapping[str, Any]], which: str) -> dict[str, int]:
    """Per service and robot, the samples its last recorded state says it refused (or dropped)."""
    out: dict[str, int] = {}
    for (robot, service), c in sorted(counters.items()):
        n = sum(int(v) for v in dict(c.get(which, {})).values())
        if n:
            out[f"{service}/{robot}"] = n
    return out
