"""``replay --check`` reads a recording straight through when its file order is its log-time order
(as a recorder writes it) and merges the chunks by time when it is not: the same result both ways."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import msgspec
import pytest
from mcap_rewrite import Record, rewrite
from radrv.record.check import check_file
from radrv.record.reader import OutOfOrder, Recording, sorted_file_order
from radrv.services.pipeline import Pipeline

SESSION = Path(__file__).parent / "data" / "sessions" / "snag_hri.mcap"


def swap_two_estimates(records: list[Record]) -> list[Record]:
    """The second estimate written before the first command that preceded it: file order out of
    log-time order, log times untouched."""
    estimates = [i for i, r in enumerate(records) if r.topic.endswith("/estimator/estimate")]
    i = estimates[1]
    j = next(k for k in range(i - 1, -1, -1) if records[k].log_time < records[i].log_time)
    out = list(records)
    out[j], out[i] = out[i], out[j]
    return out


def test_file_order_is_taken_only_while_it_is_log_time_order(tmp_path: Path) -> None:
    with Recording(SESSION) as rec:
        merged = [(c.topic, m.log_time, m.data) for _s, c, m in rec.messages()]
        straight = list(sorted_file_order(rec))
    assert straight == merged  # a recorder's file: the same messages in the same order
    shuffled = tmp_path / "shuffled.mcap"
    rewrite(SESSION, shuffled, swap_two_estimates)
    with Recording(shuffled) as rec:
        assert [(c.topic, m.log_time, m.data) for _s, c, m in rec.messages()] == merged
        with pytest.raises(OutOfOrder):
            for _ in sorted_file_order(rec):
                pass


def test_a_file_written_out_of_order_is_checked_in_log_time_order(tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    shuffled = tmp_path / "shuffled.mcap"
    rewrite(SESSION, shuffled, swap_two_estimates)
    reads: list[str] = []
    messages, scan = Recording.messages, Recording.scan

    def spy_messages(self: Recording, *args: object, in_log_time_order: bool = True, **kw: object) -> object:
        reads.append("merged" if in_log_time_order else "file order")
        return messages(self, *args, in_log_time_order=in_log_time_order, **kw)

    def spy_scan(self: Recording) -> object:
        reads.append("scan")
        return scan(self)

    monkeypatch.setattr(Recording, "messages", spy_messages)
    monkeypatch.setattr(Recording, "scan", spy_scan)
    straight = check_file(SESSION, Pipeline.for_recording)
    assert reads == ["scan"]  # straight through, once
    merged = check_file(shuffled, Pipeline.for_recording)
    assert reads == ["scan", "scan", "merged"]  # started straight, then again merged by time
    assert straight.difference is None and merged.difference is None
    assert straight.ticks > 0  # the adapter's re-issued commands: outputs a tick explains
    counts = ("inputs", "compared", "ticks", "rejected", "ignored")
    assert [getattr(merged, c) for c in counts] == [getattr(straight, c) for c in counts]


def recorded_before_its_cause(by_ns: int) -> Callable[[list[Record]], list[Record]]:
    """The observer's first snag suspicion recorded ``by_ns`` before the force sample that made it
    (the sample's log time, less ``by_ns``), written in log-time order."""
    def edit(records: list[Record]) -> list[Record]:
        i = next(k for k, r in enumerate(records)
                 if r.topic.endswith("/observer/event") and b'"snag_suspected"' in r.data)
        cause = max(k for k in range(i) if records[k].topic.endswith("/sensor/wrench"))
        moved = records[i]._replace(log_time=records[cause].log_time - by_ns)
        out = [r for k, r in enumerate(records) if k != i]
        out.insert(next(k for k, r in enumerate(out) if r.log_time > moved.log_time), moved)
        return out
    return edit


def test_an_output_recorded_just_before_its_cause_still_reproduces(tmp_path: Path) -> None:
    """The recorder hears an input and the service's answer to it over different paths, and the
    answer may come first; within EARLY_S it waits for the inputs after it. One recorded a second
    before its cause is a difference, reported at its place."""
    from radrv.record.check import EARLY_S

    near, far = tmp_path / "near.mcap", tmp_path / "far.mcap"
    rewrite(SESSION, near, recorded_before_its_cause(20_000))
    rewrite(SESSION, far, recorded_before_its_cause(int(10 * EARLY_S * 1e9)))
    exact = check_file(SESSION, Pipeline.for_recording)
    swapped = check_file(near, Pipeline.for_recording)
    assert swapped.difference is None, swapped.difference.describe()
    assert (swapped.inputs, swapped.compared) == (exact.inputs, exact.compared)
    late = check_file(far, Pipeline.for_recording).difference
    assert late is not None and late.key.endswith("/observer/event") and late.reproduced is None
    assert b'"snag_suspected"' in msgspec.json.encode(late.recorded)
