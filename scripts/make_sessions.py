"""Regenerate tests/data/sessions/: small recorded sessions made by the simulator, one per behaviour.

Each session is a scenario, a seed, a number of dressing attempts and a few configuration overrides,
plus what it must show (e.g. "the user freed the garment": an observed s5 -> s7). The simulator and
the logic change as the project grows, so the given seed is a starting point: seeds are tried in
order until the session shows what it must; the seed used is in the file's ``simulation`` metadata.
Each file must stay under 1 MB (force at 50 Hz keeps them small).

    python scripts/make_sessions.py [--out DIR] [--only NAME ...]
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from radrv.record.metadata import with_overrides
from radrv.runtime.config import load_config
from radrv.services.sessions import SessionSummary, simulate

MAX_BYTES = 1_000_000
SEED_TRIES = 40
# one complete verdict set per estimate: the adapter reads the confidences, and a deferred set's
# arrival (a tick in-process, the child's answer live) would make its timing the driver's
BASE: dict[str, Any] = {"simulation": {"force_rate_hz": 50.0}, "verifier": {"defer_confidence": False}}


def _freed_by_user(s: SessionSummary) -> bool:
    return s.transitions[(4, 5)] > 0 and s.transitions[(5, 7)] > 0


def _recovered_autonomously(s: SessionSummary) -> bool:
    return s.transitions[(4, 6)] > 0 and s.transitions[(6, 7)] > 0


def _escalated_and_aborted(s: SessionSummary) -> bool:
    escalations = s.transitions[(0, 2)] + s.transitions[(1, 2)]
    return escalations > 0 and s.transitions[(2, 8)] > 0 and "abort" in s.outcomes


def _uneventful(s: SessionSummary) -> bool:
    snags = sum(n for (src, dst), n in s.transitions.items() if dst in (1, 2, 4))
    return snags == 0 and all(o == "complete" for o in s.outcomes)


def _drifted(s: SessionSummary) -> bool:
    return len(s.outcomes) >= 6  # the drifting scenario changes its truth from the fifth attempt


@dataclass(frozen=True)
class Spec:
    name: str
    scenario: str
    seed: int
    episodes: int
    shows: str  # what the session must show, in words (stored in the metadata)
    check: Callable[[SessionSummary], bool]
    overrides: dict[str, Any] = field(default_factory=dict)


SESSIONS = (
    Spec("nominal", "nominal", 3, 2, "two uneventful dressing attempts, both complete", _uneventful),
    Spec("snag_hri", "snag_prone", 2, 2, "a snag the user frees when asked (s4 -> s5 -> s7)", _freed_by_user),
    # A pessimistic abort share at s4 makes the what-if favour the robot's own recovery attempts.
    Spec("autonomous_recovery", "unhelpful_user", 2, 2,
         "an autonomous recovery that succeeds (s4 -> s6 -> s7)", _recovered_autonomously,
         {"verifier": {"min_abort": 0.3}}),
    Spec("escalation_abort", "snag_prone", 0, 2,
         "an unnoticed escalation and the abort it causes (s2 -> s8)", _escalated_and_aborted),
    Spec("drift", "drifting", 0, 6,
         "nominal attempts, then frequent snags from the fifth attempt", _drifted),
)


def make(spec: Spec, out: Path) -> tuple[int, SessionSummary]:
    cfg = with_overrides(with_overrides(load_config(None), BASE, "BASE"), spec.overrides, spec.name)
    path = out / f"{spec.name}.mcap"
    for seed in range(spec.seed, spec.seed + SEED_TRIES):
        meta = {"simulation": {"scenario": spec.scenario, "seed": str(seed), "episodes": str(spec.episodes),
                               "shows": spec.shows, "generator": "scripts/make_sessions.py"}}
        summary = simulate(path, cfg, spec.scenario, seed, spec.episodes, extra_metadata=meta)
        if spec.check(summary):
            size = path.stat().st_size
            if size >= MAX_BYTES:
                raise SystemExit(f"{path}: {size} bytes, over the {MAX_BYTES} limit")
            return seed, summary
    path.unlink()
    last = spec.seed + SEED_TRIES - 1
    raise SystemExit(f"{spec.name}: no seed in {spec.seed}..{last} shows {spec.shows!r}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "tests/data/sessions"))
    parser.add_argument("--only", nargs="+", choices=[s.name for s in SESSIONS])
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for spec in SESSIONS:
        if args.only and spec.name not in args.only:
            continue
        seed, summary = make(spec, out)
        size = (out / f"{spec.name}.mcap").stat().st_size
        print(f"{spec.name:20} {spec.scenario:15} seed {seed:3}  {summary.seconds:6.1f} s  "
              f"{summary.messages:6} messages  {size / 1024:6.1f} KiB  "
              f"outcomes {', '.join(summary.outcomes)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
