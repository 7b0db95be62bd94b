"""Hostile files end in one clear line, never a traceback, or are read as they should be: damaged
recordings, models, property files and artifacts (seeded), models with very long flat
expressions."""

from __future__ import annotations

import io
import random
from contextlib import redirect_stderr, redirect_stdout
from fractions import Fraction
from pathlib import Path

import pytest
from radrv.check.engine import Checker
from radrv.check.linear import Exact
from radrv.cli import main
from radrv.prism import build_dtmc, parse_model, parse_properties
from radrv.record.reader import Recording

SESSION = Path(__file__).parent / "data" / "sessions" / "escalation_abort.mcap"
# recover salvages whole chunks: a recording of several, so some survive the damage
CHUNKED = Path(__file__).parent / "data" / "sessions" / "drift.mcap"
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
    src = (CHUNKED if command == "recover" else SESSION).read_bytes()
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


@pytest.mark.parametrize("n", [10, 400, 5000])
def test_long_flat_expressions_are_read_and_mean_what_they_say(n: int) -> None:
    """Chains of n operators (+ -, * /, &, |) in a model: no recursion limit, and the exact value
    PRISM's left-to-right reading gives (computed here in Python)."""
    ints = " + ".join(str(k) for k in range(1, n + 1)) + f" - {n * (n + 1) // 2 - 1}"  # = 1
    halves = "1" + " / 2" * 40 + " * 2" * (40 - 3)  # = 1/8
    guard = " & ".join(["x=0"] * n) + " | " + " | ".join(["false"] * n)
    model = parse_model(f"""dtmc
const int N = {ints};
const double q = {halves};
module m
  x : [0..N] init 0;
  [] {guard} -> q:(x'=N) + 1-q:true;
  [] x=N -> true;
endmodule""", "long.pm")
    [prop] = parse_properties("P=? [ F<=1 x=1 ]", "long.pctl", model)
    result = Checker(build_dtmc(model, {}), Exact()).check(prop)
    assert result.value == Fraction(1, 8)


MODELS = Path(__file__).resolve().parents[1] / "shared" / "radrv" / "data" / "models"
MUTANTS = 150  # per file kind


def mutant(text: str, rng: random.Random) -> str:
    """``text`` with a few random edits: characters deleted, duplicated or replaced by PRISM's own
    punctuation, digits and keywords."""
    pieces = list(text)
    for _ in range(rng.randrange(1, 4)):
        i = rng.randrange(len(pieces))
        edit = rng.randrange(3)
        if edit == 0:
            del pieces[i:i + rng.randrange(1, 8)]
        elif edit == 1:
            pieces.insert(i, pieces[rng.randrange(len(pieces))])
        else:
            pieces[i] = rng.choice([";", ":", "(", ")", "[", "]", "'", "=", "+", "-", "*", "/", "0", "9",
                                    "1e9", " const int ", " true ", "..", "->", "&", "|", "!", "\"\"", "\n"])
    return "".join(pieces)


@pytest.mark.parametrize("kind", ["model", "properties", "artifact"])
def test_mutated_inputs_are_read_or_refused_in_one_line(tmp_path: Path, kind: str) -> None:
    """Mutants of the shipped model, property file and a compiled artifact: each is read, or refused
    with a RadrvError naming the file; nothing else escapes."""
    from radrv.errors import RadrvError
    from radrv.param.artifact import load_artifact
    from radrv.param.compile import compile_properties
    from radrv.param.settings import shipped_settings
    from radrv.prism import load_model, load_properties

    rng = random.Random(f"mutants-{kind}")
    shipped = shipped_settings()
    model_text, props_text = Path(shipped.model).read_text(), Path(shipped.properties).read_text()
    # the appendix's model at a point inside its region: every parameter at its region's low end
    point = {**shipped.constants, **{name: low for name, (low, _high) in shipped.region.items()}}
    if kind == "artifact":
        compiled = tmp_path / "a.json"
        compile_properties(shipped.model, shipped.properties, ["P2", "P3"],
                           {k: v for k, v in point.items() if k not in ("P2", "P3")}).save(compiled)
        source = compiled.read_text()
    else:
        source = model_text if kind == "model" else props_text
    refused = read = 0
    for i in range(MUTANTS):
        path = tmp_path / f"m{i}.{kind}"
        path.write_text(mutant(source, rng))
        try:
            if kind == "model":
                model = load_model(str(path))
                build_dtmc(model, point, max_states=20_000)
            elif kind == "properties":
                (tmp_path / "model.pm").write_text(model_text)
                load_properties(str(path), load_model(str(tmp_path / "model.pm")))
            else:
                load_artifact(path)
            read += 1
        except RadrvError as err:
            assert str(path) in str(err), str(err)
            refused += 1
    print(f"{kind}: {MUTANTS} mutants, {read} read, {refused} refused in one line")
    assert refused + read == MUTANTS and refused > MUTANTS // 3, (refused, read)
