"""Artifacts: the file round-trips, loading validates data (and never runs it), and the scalar,
vectorised and gradient evaluators agree with exact rational evaluation to 1e-12 relative."""

from __future__ import annotations

import json
import random
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import msgspec
import numpy as np
import pytest
from radrv import load_artifact
from radrv.errors import RadrvError
from radrv.param.compile import compile_properties
from radrv.param.settings import shipped_settings

MODELS = Path(__file__).resolve().parent.parent / "shared" / "radrv" / "data" / "models"


@pytest.fixture(scope="module")
def artifact_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    s = shipped_settings()
    path = tmp_path_factory.mktemp("artifact") / "rad_snag.json"
    compile_properties(s.model, s.properties, s.region, s.constants).save(path)
    return path


def points(artifact, n: int, seed: int) -> list[dict[str, Fraction]]:
    rng = random.Random(seed)
    return [
        {k: Fraction(lo) + Fraction(hi - lo) * Fraction(rng.randint(0, 10**6), 10**6) for k, (lo, hi) in
         artifact.region.items()}
        for _ in range(n)
    ]


def close(a: float, b: Fraction | float, rel: float = 1e-12) -> bool:
    return abs(a - float(b)) <= rel * max(abs(float(b)), 1e-300)


def test_scalar_and_vector_paths_match_exact(artifact_path: Path) -> None:
    a = load_artifact(artifact_path)
    pts = points(a, 40, seed=5)
    columns = {k: np.array([float(p[k]) for p in pts]) for k in a.parameters}
    many = a.evaluate_many(columns)
    for i, p in enumerate(pts):
        exact = a.exact(p)
        fast = a.evaluate({k: float(v) for k, v in p.items()})
        for key, value in exact.items():
            # the float point is the exact point rounded: compare against the rounded point's value
            assert close(fast[key], value, 1e-12), key
            assert close(float(many[key][i]), value, 1e-12), key


def test_region_corners_match_exact(artifact_path: Path) -> None:
    """The boundary of the region is inside it: corners (where branches reach their extremes) are
    held to the same 1e-12 relative."""
    a = load_artifact(artifact_path)
    rng = random.Random(11)
    for _ in range(24):
        corner = {k: Fraction(rng.choice((lo, hi))) for k, (lo, hi) in a.region.items()}
        floats = {k: float(v) for k, v in corner.items()}
        exact = a.exact({k: Fraction(v) for k, v in floats.items()})
        fast = a.evaluate(floats)
        for key, value in exact.items():
            assert close(fast[key], value, 1e-12), (key, corner)


def test_gradient_matches_exact_derivatives(artifact_path: Path) -> None:
    a = load_artifact(artifact_path)
    point = points(a, 1, seed=7)[0]
    grad = a.gradient({k: float(v) for k, v in point.items()})
    for key in ("H1", "H3", "H4_reward"):
        f = a.function(key)
        for name in a.parameters:
            assert close(grad[key][name], f.derivative(name).evaluate(point), 1e-10), (key, name)


def test_broadcasting_grid(artifact_path: Path) -> None:
    a = load_artifact(artifact_path)
    base = {k: (lo + hi) / 2 for k, (lo, hi) in a.region.items()}
    xs, ys = np.linspace(0.1, 0.9, 7), np.linspace(0.1, 0.9, 5)
    grid = a.evaluate_many({**base, "P7": xs[:, None], "P8": ys[None, :]})
    assert grid["H4"].shape == (7, 5)
    assert grid["H4"][3, 2] == pytest.approx(a.evaluate({**base, "P7": xs[3], "P8": ys[2]})["H4"], rel=1e-14)


def test_a_grid_over_two_parameters_matches_exact(artifact_path: Path) -> None:
    """Parameters that are one value over the whole grid are substituted exactly before the
    evaluator is built (the heatmap path): held to the same 1e-12 relative as every other path,
    also at the grid's corners, and equal to the general path (fixed values as whole arrays)."""
    from radrv.param import artifact as module

    a = load_artifact(artifact_path)
    base = {k: (lo + hi) / 2 for k, (lo, hi) in a.region.items()}
    (lo7, hi7), (lo8, hi8) = a.region["P7"], a.region["P8"]
    xs, ys = np.linspace(lo7, hi7, 9), np.linspace(lo8, hi8, 6)
    grid = a.evaluate_many({**base, "P7": xs[:, None], "P8": ys[None, :]})
    assert len(a._specialised) == 1
    general = a.evaluate_many({**{k: np.full((9, 6), v) for k, v in base.items()},
                               "P7": np.repeat(xs[:, None], 6, 1), "P8": np.repeat(ys[None, :], 9, 0)})
    for i, j in ((0, 0), (8, 5), (4, 2), (0, 5), (7, 1)):
        exact = a.exact({k: Fraction(v) for k, v in {**base, "P7": xs[i], "P8": ys[j]}.items()})
        for key, value in exact.items():
            assert close(float(grid[key][i, j]), value, 1e-12), (key, i, j)
            assert close(float(general[key][i, j]), value, 1e-12), (key, i, j)
    for k in range(module.SPECIALISED_KEPT + 3):  # a sweep of fixed values keeps a bounded few
        a.evaluate_many({**base, "P2": base["P2"] * (1 + k / 100), "P7": xs, "P8": ys[0]})
    assert len(a._specialised) == module.SPECIALISED_KEPT


def test_check_reports_bounds_and_margins(artifact_path: Path) -> None:
    a = load_artifact(artifact_path)
    base = {k: (lo + hi) / 2 for k, (lo, hi) in a.region.items()}
    verdicts = a.check(base)
    assert verdicts["H2"].satisfied and verdicts["H2"].margin == pytest.approx(0.1)
    assert verdicts["H5"].satisfied is False and verdicts["H5"].margin == pytest.approx(-0.95)
    h1 = verdicts["H1"]
    assert h1.op == "<=" and h1.bound == 0.1 and h1.margin == pytest.approx(0.1 - h1.value)


def test_missing_parameter_is_one_clear_error(artifact_path: Path) -> None:
    a = load_artifact(artifact_path)
    with pytest.raises(RadrvError, match="missing parameter 'P2'"):
        a.evaluate({"P3": 0.1})


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.update(version=99), "version 99"),
        (lambda d: d["properties"][0]["numerator"][0].__setitem__(1, "__import__('os')"), "exact rational"),
        (lambda d: d["properties"][0]["numerator"][0].__setitem__(0, [1, 2]), "non-negative exponents"),
        (lambda d: d["factors"][0][0][0].__setitem__(0, 10**9), "at most 100000"),
        (lambda d: d["properties"][0].update(kind="steady"), "unknown kind"),
        (lambda d: d.update(extra=1), "not a valid radrv artifact"),
        (lambda d: d["properties"][0]["factored"].update(scale="7"), "not the function its terms give"),
        (lambda d: d["properties"][0]["factored"]["numerator"].append([999, 1]), "no factor 999"),
        (lambda d: d["properties"][0]["denominator"][0].__setitem__(1, "1/0"), "exact rational"),
        (lambda d: d["parameters"][0].update(name="__import__('os')"), "is not a parameter name"),
        (lambda d: d["parameters"][1].update(name=d["parameters"][0]["name"]), "given twice"),
        (lambda d: d["parameters"][0].update(low="1", high="1/2"), "empty region 1:1/2"),
        (lambda d: d["parameters"][0].update(high="9" * 400), "high: 9999.* is beyond floating point"),
        (lambda d: d["properties"][0]["numerator"][0].__setitem__(1, "7" * 200_000),
         "a number of 200000 characters"),
        (lambda d: d["properties"][0].update(denominator=[[[0] * len(d["parameters"]), "0"]]),
         "coefficient 0"),
        (lambda d: d["factors"][0][0].__setitem__(1, "0"), "coefficient 0"),
    ],
)
def test_bad_files_are_refused(artifact_path: Path, tmp_path: Path, edit, message: str) -> None:
    data = json.loads(artifact_path.read_text())
    first = next(i for i, p in enumerate(data["properties"]) if p["numerator"])
    data["properties"].insert(0, data["properties"].pop(first))
    edit(data)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(RadrvError, match=message):
        load_artifact(bad)


def test_strings_from_the_file_stay_data(artifact_path: Path, tmp_path: Path, monkeypatch) -> None:
    """Property names and texts become result keys only: code in them is never run."""
    monkeypatch.chdir(tmp_path)
    hostile = "__import__('pathlib').Path('ran').touch()"
    data = json.loads(artifact_path.read_text())
    data["properties"][0].update(name=hostile, text=hostile + '"}; x = {"')
    path = tmp_path / "hostile.json"
    path.write_text(json.dumps(data))
    a = load_artifact(path)
    base = {k: (lo + hi) / 2 for k, (lo, hi) in a.region.items()}
    assert hostile in a.evaluate(base) and hostile in a.gradient(base)
    assert not (tmp_path / "ran").exists()


def test_coefficients_beyond_floating_point_are_one_clear_error() -> None:
    from radrv.param.evaluator import Product, point_function

    product = Product(Fraction(1), ((0, 1),), ())
    with pytest.raises(RadrvError, match=r"about 10\^400 is beyond floating point"):
        point_function(["k"], [product], [{(1,): Fraction(10**400), (0,): Fraction(1)}], ["x"])


def test_roundtrip_is_identical(artifact_path: Path, tmp_path: Path) -> None:
    a = load_artifact(artifact_path)
    again = tmp_path / "again.json"
    a.save(again)
    assert msgspec.json.decode(again.read_bytes()) == msgspec.json.decode(artifact_path.read_bytes())


def radrv(*args: str) -> subprocess.CompletedProcess[str]:
    command = [sys.executable, "-m", "radrv.cli", *args]
    return subprocess.run(command, capture_output=True, text=True, check=False)


def test_compile_and_eval_commands(tmp_path: Path) -> None:
    out = tmp_path / "a.json"
    props = tmp_path / "p.pctl"
    props.write_text('"esc": P<=0.5 [F s=2];\nR{"cost_s2"}=? [F s=9];\n')
    done = radrv("compile", str(MODELS / "rad_snag.pm"), str(props), "-param", "P2=0.06:0.07,P3=0.05:0.1",
                 "-const", "P4=0.88,P5=0.7,P6=0.05,P7=0.8,P8=0.05,P9=0.1,p10=0.8,C_S2=10,C_S8=5,R_S7=10,"
                 "BASE_REWARD_S3=20,MAX_COST=100,MAX_TIME_TRAJECTORY=2,MAX_TIME=2", "--json", "-o", str(out))
    assert done.returncode == 0, done.stderr
    assert "MAX_COST" in done.stderr  # the unused constant is a warning, as in PRISM
    doc = json.loads(done.stdout)
    assert doc["parameters"] == ["P2", "P3"]
    esc = doc["properties"][0]
    assert esc["kind"] == "reachability" and esc["bound"] == {"op": "<=", "value": 0.5}
    assert esc["expression"] == "(100*P2*P3 + 98*P2 - 99)/(88*P2 - 100)"
    assert doc["properties"][1]["kind"] == "reward"
    shown = radrv("eval", str(out), "--set", "P2=0.065,P3=0.07", "--json")
    assert shown.returncode == 0, shown.stderr
    record = json.loads(shown.stdout)["properties"][0]
    p2, p3 = 0.065, 0.07
    assert record["value"] == pytest.approx((100 * p2 * p3 + 98 * p2 - 99) / (88 * p2 - 100), rel=1e-14)
    assert record["satisfied"] is False
    only = radrv("compile", str(MODELS / "rad_snag.pm"), str(props), "--param", "P2,P3", "--property", "esc",
                 "--const", "P4=0.88,P5=0.7,P6=0.05,P7=0.8,P8=0.05,P9=0.1,p10=0.8,C_S2=10,C_S8=5,R_S7=10,"
                 "BASE_REWARD_S3=20,MAX_TIME_TRAJECTORY=2,MAX_TIME=2", "--json")
    assert [p["name"] for p in json.loads(only.stdout)["properties"]] == ["esc"]
    missing = radrv("eval", str(out), "--set", "P2=0.065")
    assert missing.returncode == 2 and "P3" in missing.stderr and "Traceback" not in missing.stderr


def test_high_degree_functions_compile_and_stay_accurate() -> None:
    """Horner chains of hundreds of steps (zeroconf n=1024 has degree 1024) are cut into
    temporaries, so the generated code stays shallow; values match exact evaluation."""
    from radrv.param.evaluator import Product, point_function

    geometric = {(k,): Fraction(1) for k in range(700)}  # Σ x^k, k < 700
    f = point_function(["g"], [Product(Fraction(1, 3), ((0, 1),), ())], [geometric], ["x"])
    x = Fraction(99, 100)
    exact = Fraction(1, 3) * (1 - x**700) / (1 - x)
    assert close(f({"x": 0.99})["g"], exact, 1e-12)
