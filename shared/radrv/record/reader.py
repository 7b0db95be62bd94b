"""Reading recordings back: one place that opens MCAP files and turns their failures into user errors."""

from __future__ import annotations

import contextlib
import mmap
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO

from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import Attachment, Channel, Message, Schema
from mcap.summary import Summary

from radrv.errors import RadrvError
from radrv.record.scan import Item, ScanError, scan

MAGIC = b"\x89MCAP0\r\n"  # starts and ends every complete MCAP file


class OutOfOrder(Exception):
    """A recording's file order is not its log-time order (``Recording.sorted_file_order``)."""


class Recording:
    """A finished MCAP file, opened for indexed reading (summary, metadata, messages by log time)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._file: IO[bytes] = self.path.open("rb")
        except OSError as err:
            raise RadrvError(f"cannot open {path}: {err.strerror}") from err
        try:
            self._reader = SeekingReader(self._file)
        except Exception as err:  # the mcap library's own errors: the file is not MCAP at all
            self._file.close()
            raise RadrvError(f"{path}: not an MCAP recording ({err})") from err
        if not _ends_with_magic(self._file):
            self.close()
            raise RadrvError(
                f"{path}: the MCAP file ends without its footer (a recording cut short?); "
                f"salvage it with `radrv recover {path} -o FIXED.mcap`"
            )
        try:
            with self._reading("not a readable MCAP file"):
                summary = self._reader.get_summary()
        except RadrvError:
            self.close()
            raise
        if summary is None:
            self.close()
            raise RadrvError(f"{path}: the MCAP file has no summary section; rewrite it with `radrv recover`")
        self.summary: Summary = summary

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._file.close()

    @contextlib.contextmanager
    def _reading(self, what: str = "damaged MCAP data") -> Iterator[None]:
        """Whatever the MCAP library raises on a damaged file (its own errors, zstd's, a bad UTF-8
        string, a short read) becomes one line naming the file: a reader of hostile files must
        not end in a traceback."""
        try:
            yield
        except Exception as err:  # the third-party parser's failures on bad bytes, all of them
            if isinstance(err, RadrvError):
                raise
            raise RadrvError(f"{self.path}: {what} ({type(err).__name__}: {str(err)[:200]}); salvage what "
                             f"is readable with `radrv recover {self.path} -o FIXED.mcap`") from err

    @property
    def library(self) -> str:
        with self._reading():
            return self._reader.get_header().library

    def attachments(self) -> list[Attachment]:
        with self._reading():
            return list(self._reader.iter_attachments())

    def metadata(self) -> dict[str, dict[str, str]]:
        with self._reading():
            return {m.name: dict(m.metadata) for m in self._reader.iter_metadata()}

    def scan(self) -> Iterator[Item]:
        """``(topic, log time, data)`` of every message in file order, parsed from the file mapped
        into memory (``radrv.record.scan``): the fast way through a whole recording."""
        with self._reading(), mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ) as mapped:
            failure = ""
            try:
                yield from scan(mapped)
            except Exception as err:  # its traceback holds views of the map, which would keep it open
                failure = f"{type(err).__name__}: {err}"
            if failure:
                raise ScanError(failure)

    def messages(
        self, topics: Iterable[str] | None = None, start_ns: int | None = None, end_ns: int | None = None,
        in_log_time_order: bool = True,
    ) -> Iterator[tuple[Schema | None, Channel, Message]]:
        """Messages in log-time order, optionally of some channels, in ``[start_ns, end_ns)``.
        ``in_log_time_order=False``: in file order, read straight through one chunk at a time, which
        keeps each channel's order as written at a fraction of the cost (no merge of the chunks by
        time), for readers that keep channels apart. (The seeking reader, unordered, would open
        every chunk before it yields a message.)"""
        with self._reading():
            if not in_log_time_order:
                self._file.seek(0)
                yield from NonSeekingReader(self._file).iter_messages(
                    topics=None if topics is None else list(topics), start_time=start_ns, end_time=end_ns,
                    log_time_order=False)
                return
            yield from self._reader.iter_messages(
                topics=None if topics is None else list(topics),
                start_time=start_ns,
                end_time=end_ns,
                log_time_order=in_log_time_order,
            )


def sorted_file_order(rec: Recording) -> Iterator[Item]:
    """``(topic, log time, data)`` of the messages in log-time order, read straight through
    (``Recording.scan``): a recorder writes them as they come, so file order is log-time order,
    and then the same order ``messages()`` merges the chunks into (ties in file order). Raises
    ``OutOfOrder`` at the first message logged before the one before it: a caller that must see
    log-time order starts again with ``messages()``."""
    last = -1
    for item in rec.scan():
        if item[1] < last:
            raise OutOfOrder(f"{rec.path}: message at {item[1]} ns after one at {last} ns")
        last = item[1]
        yield item


def _ends_with_magic(file: IO[bytes]) -> bool:
    file.seek(0, 2)
    size = file.tell()
    if size < 2 * len(MAGIC):
        return False
    file.seek(size - len(MAGIC))
    ok = file.read(len(MAGIC)) == MAGIC
    file.seek(0)
    return ok
