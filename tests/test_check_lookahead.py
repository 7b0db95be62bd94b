"""``replay --check`` reads ahead: each estimate it reads is shown to the verifier before the check
gets there, so its statistics are begun in the child; what the check finds stays the same."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import pytest
from radrv.record import check
from radrv.record.check import check_file
from radrv.runtime import keys
from radrv.runtime.messages import SPEED_MODES, BranchPosterior, Estimate, ModeBelief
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


def test_a_verifier_restarted_in_the_check_gets_a_working_confidence_child() -> None:
    """The check closes a restarted service's old processor; the verifiers' shared child must not
    go with it while a new verifier needs one (it did: every later question raised)."""
    from radrv.runtime.config import load_config

    pipeline = Pipeline.for_recording(load_config(None), {}, frozenset())
    first = pipeline.processor("verifier", "r1")
    first.close()
    second = pipeline.processor("verifier", "r1")
    try:
        assert second.statistics_backend is not None and not second.statistics_backend.closed
        msg = _estimate()
        second.prefetch(keys.ESTIMATE, msg)
        points = second.points(msg)
        assert second.statistics_backend(msg, points) == second.statistics(msg, points)
    finally:
        second.close()


def _estimate() -> Estimate:
    post = BranchPosterior(state=0, targets=(1, 2, 3), params=("P2", "P3", ""), alpha=(3.0, 2.0, 9.0))
    params = {"P2": 0.2, "P3": 0.3, "P4": 0.6, "P5": 0.5, "P6": 0.4, "P7": 0.6, "P8": 0.3, "P9": 0.7,
              "p10": 0.5}
    return Estimate(robot="r1", stamp_ns=5, seq=4, modes=tuple(
        ModeBelief(mode=mode, params=params, observations={}, posteriors=(post,)) for mode in SPEED_MODES))
