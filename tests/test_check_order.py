"""``replay --check`` reads a recording straight through when its file order is its log-time order
(as a recorder writes it) and merges the chunks by time when it is not: the same result both ways."""

from __future__ import annotations

from pathlib import Path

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
        straight = [(c.topic, m.log_time, m.data) for _s, c, m in sorted_file_order(rec)]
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
    reads: list[bool] = []
    messages = Recording.messages

    def spy(self: Recording, *args: object, in_log_time_order: bool = True, **kw: object) -> object:
        reads.append(in_log_time_order)
        return messages(self, *args, in_log_time_order=in_log_time_order, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(Recording, "messages", spy)
    straight = check_file(SESSION, Pipeline.for_recording)
    assert reads == [False]  # straight through, once
    merged = check_file(shuffled, Pipeline.for_recording)
    assert reads == [False, False, True]  # started straight, then again merged by time
    assert straight.difference is None and merged.difference is None
    counts = ("inputs", "compared", "ticks", "rejected", "ignored")
    assert [getattr(merged, c) for c in counts] == [getattr(straight, c) for c in counts]
