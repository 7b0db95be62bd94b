"""Hostile files end in one clear line, never a traceback: damaged recordings, seeded."""

from __future__ import annotations

import io
import random
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest
from radrv.cli import main
from radrv.record.reader import Recording

SESSION = Path(__file__).parent / "data" / "sessions" / "escalation_abort.mcap"
VARIANTS = 12  # damaged copies: flipped bytes, cut (footer kept), zeroed ranges


def damaged(src: bytes, rng: random.Random, kind: int) -> bytes:
    b = bytearray(src)
    if kind == 0:
        for _ in range(20):
            j = rng.randrange(8, len(b) - 8)
            b[j] ^= rng.randrange(1, 256)
    elif kind == 1:
        b = b[:rng.randrange(100, len(b) - 100)] + src[-8:]  # the magic at the end: looks complete
    else:
        j = rng.randrange(8, len(b) - 2000)
        n = rng.randrange(10, 2000)
        b[j:j + n] = bytes(n)
    return bytes(b)


@pytest.mark.parametrize("command", ["info", "check", "recover"])
def test_damaged_recordings_end_in_one_line_never_a_traceback(tmp_path: Path, command: str) -> None:
    rng = random.Random(11)
    src = SESSION.read_bytes()
    outcomes, salvaged = [], []
    for i in range(VARIANTS):
        path = tmp_path / f"d{i}.mcap"
        path.write_bytes(damaged(src, rng, i % 3))
        args = {"info": ["info", str(path)], "check": ["replay", str(path), "--check"],
                "recover": ["recover", str(path), "-o", str(tmp_path / f"r{i}.mcap")]}[command]
        err = io.StringIO()
        with redirect_stdout(io.StringIO()), redirect_stderr(err):
            code = main(args)  # an exception escaping here is the failure
        outcomes.append(code)
        if code == 2:
            lines = err.getvalue().strip().splitlines()
            assert len(lines) == 1 and str(path) in lines[0], err.getvalue()
        if command == "recover" and code == 0:  # what it salvaged reads whole (perhaps nothing)
            with Recording(tmp_path / f"r{i}.mcap") as rec:
                salvaged.append(sum(1 for _ in rec.messages()))
    if command == "recover":
        assert max(salvaged) > 0
    else:
        assert 2 in outcomes, "no variant was damaged enough to be refused: the test says nothing"
