"""Program form: a property kept as the straight-line program of its elimination. It must be the
same function as the closed form where both exist (the paper's model, ij5), equal Storm's exact
value where only it exists (ij7, whose closed form is ~10^10 terms), survive the file, and be
refused when a file's program is not one."""

from __future__ import annotations

import json
import random
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import msgspec
import pytest
from radrv import load_artifact
from radrv.errors import RadrvError
from radrv.param.compile import compile_properties
from radrv.param.program import Builder, Node, run
from radrv.param.settings import shipped_settings

DATA = Path(__file__).parent / "data"
STABLE = 'P=? [F "stable"]'


@pytest.fixture(scope="module")
def paper() -> tuple:
    s = shipped_settings()
    closed = compile_properties(s.model, s.properties, s.region, s.constants)
    program = compile_properties(s.model, s.properties, s.region, s.constants, form="program")
    return s, closed, program


def points(region: dict, n: int, seed: int) -> list[dict[str, Fraction]]:
    rng = random.Random(seed)
    return [{p: Fraction(rng.randint(int(lo * 1000) + 1, int(hi * 1000) - 1), 1000) if hi > lo
             else Fraction(lo) for p, (lo, hi) in region.items()} for _ in range(n)]


def test_the_paper_model_in_program_form_is_its_closed_form(paper: tuple) -> None:
    s, closed, program = paper
    assert any(p.program is not None for p in program.data.properties)
    for point in points(s.region, 5, 3):
        assert program.exact(point) == closed.exact(point)  # the same rational function, exactly
        floats = {k: float(v) for k, v in point.items()}
        got, want = program.evaluate(floats), closed.evaluate(floats)
        assert all(got[k] == pytest.approx(want[k], rel=1e-12, abs=1e-15) for k in want)
        dg, dc = program.gradient(floats), closed.gradient(floats)
        assert all(dg[k][p] == pytest.approx(dc[k][p], rel=1e-9, abs=1e-12) for k in dc for p in dc[k])


def test_a_program_survives_the_file_and_a_broken_one_is_refused(paper: tuple, tmp_path: Path) -> None:
    s, _, program = paper
    path = tmp_path / "a.json"
    program.save(path)
    again = load_artifact(path)
    point = {k: float(v) for k, v in points(s.region, 1, 5)[0].items()}
    assert again.evaluate(point) == program.evaluate(point)
    key = next(p.key for p, spec in zip(again.properties, again.data.properties, strict=True) if spec.program)
    with pytest.raises(RadrvError, match="program form"):
        again.function(key)
    good = path.read_text()
    doc = json.loads(good)
    i = next(i for i, p in enumerate(doc["properties"]) if p.get("program"))
    nregs = len(doc["parameters"]) + len(doc["properties"][i]["program"]["constants"])
    infinite = json.loads(good)
    infinite["properties"][i]["infinite"] = True  # and its program still there, unchecked
    path.write_bytes(msgspec.json.encode(infinite))
    with pytest.raises(RadrvError, match="infinite, and yet a function"):
        load_artifact(path)
    for edit, message in [
        (lambda prog: prog["instructions"][0].__setitem__(1, nregs + 5), "not yet computed"),
        (lambda prog: prog["instructions"][0].__setitem__(0, "**"), "not one of"),
        (lambda prog: prog["constants"].__setitem__(0, "1e5"), "exact rational"),
        (lambda prog: prog.__setitem__("output", 10**9), "no register"),
    ]:
        broken = json.loads(good)
        edit(broken["properties"][i]["program"])
        path.write_bytes(msgspec.json.encode(broken))
        with pytest.raises(RadrvError, match=message):
            load_artifact(path)


def test_the_builder_shares_what_is_the_same_and_folds_what_is_free() -> None:
    b = Builder(2)
    x, y = Node(b, 0), Node(b, 1)
    assert (x * y) == (y * x) and (x + y) == (y + x) and (x - y) != (y - x)
    assert (x * 1) == x and (0 + y) == y and (x * 0).is_zero() and (b.const(2) * 3).constant_value() == 6
    assert ((x + y) - (y + x)).is_zero() and ((x * y) / (y * x)).constant_value() == 1
    zero = b.const(0)
    assert not (zero / zero).is_constant()  # 0/0 is not folded into anything
    f = (x + 1) / (y - x)
    prog = b.program(f * f - 2)
    value = run(prog, [Fraction(1, 3), Fraction(1, 2)])
    assert value == ((Fraction(1, 3) + 1) / Fraction(1, 6)) ** 2 - 2
    assert run(prog, [1 / 3, 1 / 2], float) == pytest.approx(float(value), rel=1e-15)


@pytest.mark.filterwarnings("ignore:.*deadlock state")
@pytest.mark.parametrize("name", ["ij5", "ij7"])
def test_israeli_jalfon_in_program_form_equals_storms_exact_value(name: str, tmp_path: Path) -> None:
    """ij7's closed form is out of any expander's reach; its program is 23 824 operations."""
    from test_check_storm import storm_results

    n = int(name[2:])
    params = [f"x{i}" for i in range(1, n + 1)]
    props = tmp_path / "p.pctl"
    props.write_text(STABLE + ";\n")
    artifact = compile_properties(DATA / f"{name}.pm", props, params, form="program")
    rng = random.Random(15)
    for _ in range(3):
        point = {p: Fraction(rng.randint(1, 999), 1000) for p in params}
        constants = ",".join(f"{p}={float(v)}" for p, v in point.items())  # k/1000 prints exactly
        _, _, (expected,) = storm_results(DATA / f"{name}.pm", constants, [STABLE])
        assert artifact.exact(point)[STABLE] == expected, point
        value = artifact.evaluate({p: float(v) for p, v in point.items()})[STABLE]
        assert value == pytest.approx(float(expected), rel=1e-12)


def test_compile_form_program_from_the_command_line(tmp_path: Path) -> None:
    props = tmp_path / "p.pctl"
    props.write_text(STABLE + ";\n")
    out = tmp_path / "ij7.artifact.json"
    done = subprocess.run([sys.executable, "-m", "radrv.cli", "compile", str(DATA / "ij7.pm"), str(props),
                           "--param", ",".join(f"x{i}" for i in range(1, 8)), "--form", "program",
                           "-o", str(out), "--json"], capture_output=True, text=True, check=True)
    (prop,) = json.loads(done.stdout)["properties"]
    assert prop["expression"].startswith("a straight-line program of")
    assert load_artifact(out).data.properties[0].program is not None


def test_a_divisor_that_is_zero_everywhere_is_refused_in_program_form_too(tmp_path: Path) -> None:
    props = tmp_path / "p.pctl"
    props.write_text(f"{STABLE} / ({STABLE} - {STABLE});\n")
    params = [f"x{i}" for i in range(1, 6)]
    for form in ("closed", "program"):
        with pytest.raises(RadrvError, match="division by zero"):
            compile_properties(DATA / "ij5.pm", props, params, form=form)
