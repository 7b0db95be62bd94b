"""One runtime update — every property evaluated at a new parameter point — radrv's compiled
artifact against Storm's instantiate-and-check and against a numpy linear solve of the
instantiated chain; then vectorised throughput over a 1000x1000 heatmap grid, and a verifier's
confidence (the runtime requirements at 2 000 draws) by matrix products against Horner's scheme.

The three properties are the paper's P=?[F s=2], P=?[F s=7], P=?[F s=8] (first configuration of
Appendix A, parameters P2,P4,P5,P7,P8). Storm: ``stormpy.pars.ModelInstantiator`` on the
parametric model, then ``model_checking`` per property. numpy: the chain's transition values are
instantiated (from their own compiled straight-line functions) into a dense matrix and
``numpy.linalg.solve`` answers all three reachability systems at once. Ends with one ratio line.

    python bench/evaluate.py [--updates 20000]
"""

from __future__ import annotations

import argparse
import random
import tempfile
import time
from collections.abc import Callable
from fractions import Fraction
from pathlib import Path

import msgspec
from radrv.threads import one_blas_thread

one_blas_thread()  # as the radrv command does, before numpy is imported

import numpy as np  # noqa: E402
from radrv import load_artifact  # noqa: E402
from radrv.param.compile import compile_properties  # noqa: E402
from radrv.param.evaluator import straight_line  # noqa: E402
from radrv.param.ratfunc import Ring  # noqa: E402
from radrv.param.settings import shipped_settings  # noqa: E402
from radrv.prism import build_dtmc, load_model, parse_const_assignments, parse_param_ranges  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
MODEL = ROOT / "shared" / "radrv" / "data" / "models" / "rad_snag.pm"
PARAM = "P2=0.06:0.07,P4=0.087:0.88,P5=0.6:0.7,P7=0.07:0.8,P8=0.04:0.05"
CONST = (
    "P3=0.1,P6=0.05,P9=0.1,p10=0.8,C_S2=10,C_S8=5,R_S7=10,BASE_REWARD_S3=20,MAX_TIME_TRAJECTORY=2,MAX_TIME=2"
)
PROPS = ["P=? [F s=2]", "P=? [F s=7]", "P=? [F s=8]"]


def per_call(fn: Callable[[dict[str, float]], object], points: list[dict[str, float]]) -> float:
    """Seconds per call, best of three passes over the points."""
    best = float("inf")
    for _ in range(3):
        start = time.perf_counter()
        for p in points:
            fn(p)
        best = min(best, (time.perf_counter() - start) / len(points))
    return best


def storm_update(names: list[str]) -> Callable[[dict[str, float]], object] | None:
    try:
        import stormpy
        import stormpy.pars
    except ImportError:
        return None
    prog = stormpy.parse_prism_program(str(MODEL))
    prog, _ = stormpy.instantiate_constants(prog, CONST)
    props = stormpy.parse_properties(";".join(PROPS), prog)
    model = stormpy.build_model[stormpy.RationalFunction](prog, props)
    inst = stormpy.pars.ModelInstantiator(model)
    variables = {v.name: v for v in model.collect_all_parameters()}
    coeff = stormpy.RationalFunctionCoefficient

    def update(point: dict[str, float]) -> object:
        dtmc = inst.instantiate({variables[n]: coeff(point[n]) for n in names})
        init = dtmc.initial_states[0]
        return [stormpy.model_checking(dtmc, p).get_value(init) for p in props]

    return update


def numpy_update(names: list[str]) -> Callable[[dict[str, float]], object]:
    """Dense (I - P) x = b per target on the states that may reach it (Prob0 states and the target
    removed, as any solver must to make the system non-singular); the structure is precomputed."""
    from radrv.check.graph import prob0

    ring = Ring(names)
    model = load_model(str(MODEL))
    dtmc = build_dtmc(model, parse_const_assignments(CONST), parameters=ring.gens())
    n = dtmc.num_states
    entries = [(s, t, ring.coerce(p)) for s, row in enumerate(dtmc.rows) for t, p in row.items()]
    values = straight_line([(f.numerator_terms(), f.denominator_terms()) for _, _, f in entries], len(names))
    rows = np.array([s for s, _, _ in entries])
    cols = np.array([t for _, t, _ in entries])
    init = dtmc.initial[0]
    systems = []
    for target in (dtmc.sat(e) for e in _targets(model)):
        unknown = sorted(set(range(n)) - target - prob0(dtmc.rows, None, target))
        systems.append((np.ix_(unknown, unknown), np.ix_(unknown, sorted(target)), unknown.index(init)))

    def update(point: dict[str, float]) -> object:
        p = np.zeros((n, n))
        p[rows, cols] = values(*[point[k] for k in names])
        out = []
        for inner, into, pos in systems:
            a = np.eye(len(inner[0])) - p[inner]
            out.append(np.linalg.solve(a, p[into].sum(axis=1))[pos])
        return out

    return update


def _targets(model: object) -> list[object]:
    from radrv.prism import parse_properties

    return [p.expr.path.right for p in parse_properties(";".join(PROPS), None, model)]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--updates", type=int, default=20000, help="points per timing pass")
    args = parser.parse_args()
    region = parse_param_ranges(PARAM)
    names = list(region)
    with tempfile.TemporaryDirectory() as tmp:
        props = Path(tmp) / "p.pctl"
        props.write_text("".join(p + ";\n" for p in PROPS))
        path = Path(tmp) / "a.json"
        compile_properties(MODEL, props, region, parse_const_assignments(CONST)).save(path)
        artifact = load_artifact(path)
    rng = random.Random(1)
    points = [
        {k: rng.uniform(float(lo), float(hi)) for k, (lo, hi) in region.items()} for _ in range(args.updates)
    ]

    mine = per_call(artifact.evaluate, points)
    print(f"radrv artifact.evaluate (3 properties): {mine * 1e6:8.2f} µs per update")
    solve = numpy_update(names)
    check = points[0]
    expected = artifact.exact({k: Fraction(v) for k, v in check.items()})
    got = solve(check)
    assert all(abs(g - float(expected[k])) < 1e-9 for g, k in zip(got, PROPS, strict=True)), (got, expected)
    numpy_t = per_call(solve, points[: max(200, args.updates // 20)])
    print(f"numpy instantiate + linalg.solve:        {numpy_t * 1e6:8.2f} µs per update")
    storm = storm_update(names)
    storm_t = per_call(storm, points[: max(200, args.updates // 20)]) if storm else None
    if storm_t is not None:
        print(f"Storm instantiate + model_checking:      {storm_t * 1e6:8.2f} µs per update")

    s = shipped_settings()
    full = compile_properties(s.model, s.properties, s.region, s.constants)
    fpoints = [
        {k: rng.uniform(float(lo), float(hi)) for k, (lo, hi) in s.region.items()} for _ in range(2000)
    ]
    print(
        f"radrv, all {len(full.properties)} properties of rad_snag.pctl ({len(full.parameters)} parameters): "
        f"{per_call(full.evaluate, fpoints) * 1e6:.2f} µs per update; "
        f"gradient {per_call(full.gradient, fpoints[:300]) * 1e6:.1f} µs"
    )

    grid = np.linspace(0.0, 1.0, 1000)
    fixed = {"P2": 0.9, "P4": 0.7, "P5": 0.65}
    start = time.perf_counter()
    artifact.evaluate_many({**fixed, "P7": grid[:, None], "P8": grid[None, :]})
    grid_t = time.perf_counter() - start
    print(f"vectorised 1000x1000 grid (P7 x P8): {grid_t:.3f} s = {1e6 / grid_t / 1e6:.1f} M points/s "
          "(the fixed parameters substituted exactly first)")
    # baseline: the general path, every parameter an array over the whole grid
    whole = {k: np.full((1000, 1000), v) for k, v in fixed.items()}
    start = time.perf_counter()
    gx, gy = np.repeat(grid[:, None], 1000, 1), np.repeat(grid[None, :], 1000, 0)
    artifact.evaluate_many({**whole, "P7": gx, "P8": gy})
    general_t = time.perf_counter() - start
    print(f"the same grid through the general path: {general_t:.3f} s = {1 / general_t:.1f} M points/s")

    draws_t = confidence_draws()

    storm_part = f"Storm {storm_t * 1e6:.0f} µs, {storm_t / mine:.0f}x faster" if storm_t else "Storm n/a"
    print(
        f"evaluate: radrv {mine * 1e6:.2f} µs per update vs {storm_part} (goal >= 100x), "
        f"numpy solve {numpy_t / mine:.0f}x slower than radrv; grid {1 / grid_t:.1f} M points/s, "
        f"{general_t / grid_t:.1f}x the general path (goal >= 10 M points/s); a confidence's draws "
        f"{draws_t['horner'] / draws_t['matrices']:.1f}x faster by matrices than by Horner's scheme"
    )


def confidence_draws(repeat: int = 30) -> dict[str, float]:
    """A verifier's confidence: the runtime requirements (9 parameters, 1 091 terms) at 2 000
    points of their region (as many as its posterior draws), each way of ``evaluate_many``, the
    runs interleaved; best seconds per way."""
    from radrv.runtime.artifact_source import verifier_artifacts
    from radrv.runtime.config import load_config

    with tempfile.TemporaryDirectory() as cache:
        cfg = load_config()
        cfg = msgspec.structs.replace(cfg, verifier=msgspec.structs.replace(cfg.verifier, cache_dir=cache))
        requirements, _, _ = verifier_artifacts(cfg, lambda *_a, **_k: None)
    rng = np.random.default_rng(3)
    draws = {k: rng.uniform(lo, hi, 2000) for k, (lo, hi) in requirements.region.items()}
    best = {"matrices": float("inf"), "horner": float("inf")}
    for _ in range(repeat):
        for way in best:
            start = time.perf_counter()
            requirements.evaluate_many(draws, way)
            best[way] = min(best[way], time.perf_counter() - start)
    print(f"a confidence's 2000 draws of the runtime requirements ({len(requirements.parameters)} "
          f"parameters): matrices {best['matrices'] * 1e3:.2f} ms, "
          f"Horner's scheme {best['horner'] * 1e3:.2f} ms "
          f"(the way evaluate_many takes for them: {requirements._arrays.way(2000)})")
    return best


if __name__ == "__main__":
    main()
