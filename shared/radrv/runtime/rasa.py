"""A Rasa server's NLU, as its documented HTTP API offers it: ``POST <url>/model/parse`` with
``{"text": ...}``, answered by ``{"text", "intent": {"name", "confidence"}, "entities": [...]}``.

This is the contract radrv relies on (tested against a local server answering that shape), not a
live Rasa. Any failure (refused, timed out, an answer of another shape) is one ``NluError`` saying
why; the caller falls back to the observer's keyword rules.
"""

from __future__ import annotations

import urllib.error
import urllib.request

import msgspec

from radrv.runtime.messages import Entity, Intent, Name, Text

MAX_ANSWER = 64 * 1024  # bytes of a parse result read at most


class NluError(Exception):
    """The NLU gave no usable answer."""


class _Entity(msgspec.Struct):
    entity: Name
    value: Text | int | float | bool | None = None
    start: int | None = None
    end: int | None = None


class _Parse(msgspec.Struct):
    text: Text
    intent: Intent | None = None
    entities: list[_Entity] = []


class RasaNlu:
    """``parse(text)`` through a Rasa server at ``url`` (e.g. http://localhost:5005)."""

    def __init__(self, url: str, timeout_s: float = 0.5) -> None:
        if not url.startswith(("http://", "https://")):
            raise ValueError(f"Rasa URL {url!r}: http:// or https://")
        self.endpoint = url.rstrip("/") + "/model/parse"
        self.timeout_s = timeout_s

    def parse(self, text: str) -> tuple[Intent | None, tuple[Entity, ...]]:
        request = urllib.request.Request(self.endpoint, data=msgspec.json.encode({"text": text}),
                                         headers={"Content-Type": "application/json"}, method="POST")
        try:
            with urllib.request.urlopen(request, timeout=self.timeout_s) as answer:
                body = answer.read(MAX_ANSWER + 1)
        except urllib.error.HTTPError as err:
            raise NluError(f"{self.endpoint}: HTTP {err.code} {err.reason}") from None
        except (urllib.error.URLError, TimeoutError, OSError) as err:
            raise NluError(f"{self.endpoint}: {getattr(err, 'reason', err)}") from None
        if len(body) > MAX_ANSWER:
            raise NluError(f"{self.endpoint}: an answer over {MAX_ANSWER} bytes")
        try:
            parsed = msgspec.json.decode(body, type=_Parse)
        except (msgspec.DecodeError, msgspec.ValidationError) as err:
            raise NluError(f"{self.endpoint}: not a Rasa parse result: {err}") from None
        entities = tuple(Entity(e.entity, str(e.value), e.start, e.end) for e in parsed.entities)
        return parsed.intent, entities
