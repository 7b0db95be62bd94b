"""One error type for everything a user can get wrong: the CLI prints it as one line, never a traceback."""

from __future__ import annotations


class Pos:
    """A place in a source file (1-based line and column): immutable, compared and hashed by value.

    A plain class, not a dataclass: every ``radrv`` command imports this module, and importing
    dataclasses (with inspect) would cost each start-up about 10 ms."""

    __slots__ = ("column", "file", "line")
    line: int
    column: int
    file: str | None

    def __init__(self, line: int, column: int, file: str | None = None) -> None:
        object.__setattr__(self, "line", line)
        object.__setattr__(self, "column", column)
        object.__setattr__(self, "file", file)

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError(f"a Pos cannot be changed (setting {name})")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Pos):
            return NotImplemented
        return (self.line, self.column, self.file) == (other.line, other.column, other.file)

    def __hash__(self) -> int:
        return hash((self.line, self.column, self.file))

    def __reduce__(self) -> tuple[type[Pos], tuple[int, int, str | None]]:
        return Pos, (self.line, self.column, self.file)

    def __repr__(self) -> str:
        return f"Pos(line={self.line!r}, column={self.column!r}, file={self.file!r})"

    def __str__(self) -> str:
        return f"{self.file or '<input>'}:{self.line}:{self.column}"


class RadrvError(Exception):
    """A user-facing error; ``str()`` is the whole one-line message, place first when known."""

    def __init__(self, message: str, pos: Pos | None = None) -> None:
        self.message = message
        self.pos = pos
        super().__init__(f"{pos}: {message}" if pos else message)
