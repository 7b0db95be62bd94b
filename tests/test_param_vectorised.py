"""The vectorised closed forms both ways (Horner's scheme, matrix products) against exact values,
and the choice between them."""

from __future__ import annotations

import random
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from radrv.param.artifact import STEP, Artifact
from radrv.param.compile import compile_properties
from radrv.param.settings import shipped_settings
from radrv.param.vectorised import ArrayFunction
from radrv.runtime.artifact_source import verifier_artifacts
from radrv.runtime.config import load_config

WAYS = ("matrices", "horner")


@pytest.fixture(scope="module")
def runtime_artifacts(tmp_path_factory: pytest.TempPathFactory) -> tuple[Artifact, Artifact]:
    """The verifier's requirements and what-if properties over the runtime model."""
    from msgspec.structs import replace

    cfg = load_config()
    cache = tmp_path_factory.mktemp("cache")
    main, what_if, _ = verifier_artifacts(replace(cfg, verifier=replace(cfg.verifier, cache_dir=str(cache))),
                                          lambda *_a, **_k: None)
    assert what_if is not None
    return main, what_if


@pytest.fixture(scope="module")
def runtime(runtime_artifacts: tuple[Artifact, Artifact]) -> Artifact:
    """The verifier's requirements over the runtime model: 9 parameters, 1 091 terms in 9 factors."""
    return runtime_artifacts[0]


@pytest.fixture(scope="module")
def what_if(runtime_artifacts: tuple[Artifact, Artifact]) -> Artifact:
    """The verifier's what-if properties: a few terms."""
    return runtime_artifacts[1]


@pytest.fixture(scope="module")
def paper() -> Artifact:
    """The paper's model and properties (5 parameters, a few dozen terms)."""
    s = shipped_settings()
    return compile_properties(s.model, s.properties, s.region, s.constants)


def exact_points(a: Artifact, n: int, seed: int) -> list[dict[str, Fraction]]:
    """Random float points of the region, and corners, as the exact rationals they are."""
    rng = random.Random(seed)
    pts = [{k: Fraction(rng.uniform(lo, hi)) for k, (lo, hi) in a.region.items()} for _ in range(n)]
    pts += [{k: Fraction(rng.choice((lo, hi))) for k, (lo, hi) in a.region.items()} for _ in range(8)]
    return pts


def relative_error(got: Any, exact: Fraction | float) -> float:
    return abs(float(got) - float(exact)) / max(abs(float(exact)), 1e-300)


@pytest.mark.parametrize("which", ["runtime", "paper"])
@pytest.mark.parametrize("way", WAYS)
def test_each_way_matches_exact_values(which: str, way: str, request: pytest.FixtureRequest) -> None:
    a: Artifact = request.getfixturevalue(which)
    pts = exact_points(a, 60, seed=3)
    columns = {k: np.array([float(p[k]) for p in pts]) for k in a.parameters}
    values = a.evaluate_many(columns, way)  # type: ignore[arg-type]
    worst = 0.0
    for i, p in enumerate(pts):
        for key, exact in a.exact(p).items():
            worst = max(worst, relative_error(values[key][i], exact))
    assert worst <= 1e-12


def test_horner_is_point_by_point_and_the_matrices_go_block_by_block(runtime: Artifact) -> None:
    """Horner's scheme is element-wise: a point's value does not depend on the others. The matrix
    products round by the shape of the call (BLAS picks its kernels by it), so their points go in
    blocks of a fixed size, each block alone (the verifier evaluates each estimate's draws in a
    call of their own for this reason): a block's values are those of its points on their own."""
    rng = np.random.default_rng(5)
    runtime.evaluate_many({k: np.full(2, lo) for k, (lo, _) in runtime.region.items()}, "matrices")
    block = runtime._arrays._bilinear.block
    n = 2 * block + 100
    columns = {k: rng.uniform(lo, hi, n) for k, (lo, hi) in runtime.region.items()}
    horner = runtime.evaluate_many(columns, "horner")
    for i in (0, 1, block, n - 1):
        one = runtime.evaluate_many({k: v[i : i + 1] for k, v in columns.items()}, "horner")
        assert all(horner[key][i] == one[key][0] for key in horner)
    matrices = runtime.evaluate_many(columns, "matrices")
    for lo, hi in ((0, block), (block, 2 * block), (2 * block, n)):
        alone = runtime.evaluate_many({k: v[lo:hi] for k, v in columns.items()}, "matrices")
        assert all(np.array_equal(matrices[key][lo:hi], alone[key]) for key in matrices)


def test_the_faster_way_is_taken(runtime: Artifact, paper: Artifact) -> None:
    """The estimate: matrix products for the runtime requirements' 3 750 operations over a
    confidence's 2 000 draws; Horner's scheme for a heatmap's two free parameters of the paper's
    model over a million points, and whenever a property is a program."""
    draws = {k: np.full(2000, (lo + hi) / 2) for k, (lo, hi) in runtime.region.items()}
    runtime.evaluate_many(draws)
    assert runtime._arrays.way(2000) == "matrices"
    fixed = {k: (lo + hi) / 2 for k, (lo, hi) in paper.region.items()}
    grid = np.linspace(0.1, 0.9, 1000)
    paper.evaluate_many({**fixed, "P7": grid[:, None], "P8": grid[None, :]})
    [specialised] = paper._specialised.values()
    assert specialised.way(1_000_000) == "horner"
    programmed = ArrayFunction(runtime._keys, runtime._products, runtime._factors, runtime.parameters,
                               lambda: runtime._fast, programmed=True)
    assert programmed.way(2000) == "horner"
    with pytest.raises(ValueError, match="program form"):
        programmed([draws[k] for k in runtime.parameters], 2000, "matrices")


def test_the_ways_are_chosen_before_compiling_when_the_additions_decide(runtime: Artifact) -> None:
    """A confidence's draws and a gradient of the runtime requirements go the matrix way without the
    straight-line function ever compiled (a confidence child needs none: ~25 ms of its start), and
    the choices are those the counted operations make."""
    from radrv.param.vectorised import _STEP_OP, _straight_per_point

    fresh = Artifact(runtime.data, verify=False)
    fresh.evaluate_many({k: np.full(2000, (lo + hi) / 2) for k, (lo, hi) in fresh.region.items()})
    fresh.gradient({k: (lo + hi) / 2 for k, (lo, hi) in fresh.region.items()})
    arrays, n = fresh._arrays, len(fresh.parameters)
    assert arrays.way(2000) == "matrices" and arrays.steps_by_matrices(n)
    assert "_fast" not in vars(fresh) and "_operations" not in vars(arrays)
    ops = arrays._operations  # counted now
    assert arrays._split().per_point(2000) < _straight_per_point(ops, 2000)
    assert arrays._split().per_point(n) < ops * _STEP_OP


@pytest.mark.parametrize(("which", "by_matrices"), [("runtime", True), ("paper", True), ("what_if", False)])
def test_gradients_match_exact_derivatives(which: str, by_matrices: bool, request: pytest.FixtureRequest
                                           ) -> None:
    """The complex steps as the points of one matrix-way call (thousands of operations) or one by
    one through the compiled function (a few terms): either way each partial derivative within
    1e-10 of the exact one (relative to its property's largest, at least 1), and the two ways
    within 1e-12 of each other."""
    a: Artifact = request.getfixturevalue(which)
    n = len(a.parameters)
    assert a._arrays.steps_by_matrices(n) is by_matrices
    for point in exact_points(a, 3, seed=5)[:5]:
        floats = {k: float(v) for k, v in point.items()}
        grad = a.gradient(floats)
        base = [floats[p] for p in a.parameters]
        matrices, one_by_one = a._steps_by_matrices(base), [a._step(base, k) for k in range(n)]
        for info in a.properties:
            if info.infinite:
                continue
            f = a.function(info.key)
            exact = {name: float(f.derivative(name).evaluate(point)) for name in a.parameters}
            scale = max(1.0, *map(abs, exact.values()))
            for k, name in enumerate(a.parameters):
                assert abs(grad[info.key][name] - exact[name]) <= 1e-10 * scale, (which, info.key, name)
                ways = [complex(steps[k][info.key]).imag / STEP for steps in (matrices, one_by_one)]
                assert abs(ways[0] - ways[1]) <= 1e-12 * scale, (which, info.key, name)


def test_a_pole_is_not_finite_either_way_and_the_points_beside_it_are(tmp_path: Path) -> None:
    """Steps to leave a self-loop of probability p: ``1 / (1 - p)``, a pole at p = 1."""
    model = tmp_path / "m.pm"
    model.write_text("dtmc\nconst double p;\nmodule m\n s : [0..1] init 0;\n"
                     " [] s=0 -> p : (s'=0) + (1-p) : (s'=1);\n [] s=1 -> (s'=1);\nendmodule\n"
                     "rewards \"steps\"\n s=0 : 1;\nendrewards\n")
    props = tmp_path / "m.pctl"
    props.write_text('R{"steps"}=? [ F s=1 ];\n')
    a = compile_properties(model, props, {"p": (Fraction(0), Fraction(1))}, {})
    for way in WAYS:
        [column] = a.evaluate_many({"p": np.array([0.5, 1.0, 0.75])}, way).values()  # type: ignore[arg-type]
        assert column[0] == 2.0 and not np.isfinite(column[1]) and column[2] == 4.0
