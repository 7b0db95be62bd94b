"""``replay --check`` reads ahead: each estimate it reads is shown to the verifier before the check
gets there, so its statistics are begun in the child; what the check finds stays the same."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import pytest
from radrv.record import check
from radrv.record.check import check_file
from radrv.services.pipeline import Pipeline
from radrv.services.verifier.logic import VerifierLogic

SESSION = Path(__file__).parent / "data" / "sessions" / "snag_hri.mcap"
COUNTS = ("inputs", "compared", "ticks", "rejected", "ignored", "trailing")


def test_estimates_are_shown_to_the_verifier_ahead_of_their_turn(monkeypatch: pytest.MonkeyPatch) -> None:
    events: list[tuple[str, int]] = []
    prefetch, handle = VerifierLogic.prefetch, VerifierLogic.handle

    def spy_prefetch(self: VerifierLogic, topic: Any, msg: Any) -> None:
        events.append(("prefetch", msg.seq))
        prefetch(self, topic, msg)

    def spy_handle(self: VerifierLogic, topic: Any, msg: Any) -> Any:
        events.append(("handle", msg.seq))
        return handle(self, topic, msg)

    monkeypatch.setattr(VerifierLogic, "prefetch", spy_prefetch)
    monkeypatch.setattr(VerifierLogic, "handle", spy_handle)
    out = check_file(SESSION, Pipeline.for_recording)
    assert out.difference is None
    handled = [seq for kind, seq in events if kind == "handle"]
    assert len(handled) > 5 and [seq for kind, seq in events if kind == "prefetch"] == handled
    assert all(events.index(("prefetch", s)) < events.index(("handle", s)) for s in handled)
    # more than one message ahead: some estimate is seen before the one before it is handled
    assert any(events.index(("prefetch", b)) < events.index(("handle", a))
               for a, b in itertools.pairwise(handled))


def test_reading_ahead_changes_nothing_the_check_finds(monkeypatch: pytest.MonkeyPatch) -> None:
    ahead = check_file(SESSION, Pipeline.for_recording)
    monkeypatch.setattr(check, "LOOKAHEAD_S", 0.0)
    monkeypatch.setattr(check, "LOOKAHEAD_MESSAGES", 0)
    step = check_file(SESSION, Pipeline.for_recording)
    assert ahead.difference is None and step.difference is None
    assert [getattr(ahead, c) for c in COUNTS] == [getattr(step, c) for c in COUNTS]
