"""The verifier on real compiled artifacts of the shipped model: cache, staleness, what-if truth."""

from __future__ import annotations

import math
import shutil
from pathlib import Path
from typing import Any

import pytest
from msgspec.structs import replace
from radrv.runtime import keys
from radrv.runtime.artifact_source import shipped, verifier_artifacts
from radrv.runtime.config import Config, load_config
from radrv.runtime.messages import SPEED_MODES, Estimate, ModeBelief
from radrv.services.verifier.logic import ArtifactEvaluator, VerifierLogic, VerifierSettings

POINT = {"P2": 0.2, "P3": 0.3, "P4": 0.6, "P5": 0.5, "P6": 0.4, "P7": 0.6, "P8": 0.3, "P9": 0.7, "p10": 0.5}
# the compliant speed's: fewer suspected and confirmed snags
COMPLIANT = {**POINT, "P2": 0.05, "P9": 0.9, "P3": 0.5, "P4": 0.3}


def estimate(seq: int, nominal: dict[str, float], compliant: dict[str, float] | None = None,
             posteriors: tuple[Any, ...] = (), stamp_ns: int = 5) -> Estimate:
    """An estimate with a belief per speed mode (the compliant one the nominal's unless given)."""
    at = {"nominal": nominal, "compliant": nominal if compliant is None else compliant}
    return Estimate(robot="r1", stamp_ns=stamp_ns, seq=seq, modes=tuple(
        ModeBelief(mode=m, params=at[m], observations={}, posteriors=posteriors) for m in SPEED_MODES))


def section(tmp_path: Path, **over: Any) -> Config:
    """The default configuration with a small requirements file and a cache in ``tmp_path``."""
    props = tmp_path / "req.pctl"
    if not props.exists():
        props.write_text('"H1": P<=0.1 [ s!=9 U s=8 ];\n"esc": P=? [ s!=9 U s=2 ];\n')
    cfg = load_config()
    fields = {"properties": str(props), "cache_dir": str(tmp_path / "cache"), **over}
    return replace(cfg, verifier=replace(cfg.verifier, **fields))


def quiet(*_a: Any, **_k: Any) -> None:
    pass


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, Any, Path]:
    tmp = tmp_path_factory.mktemp("verifier")
    main, what_if, _ = verifier_artifacts(section(tmp), quiet)
    return main, what_if, tmp


def test_verdict_values_are_the_artifact_values(artifacts: tuple[Any, Any, Path]) -> None:
    main, what_if, _ = artifacts
    logic = VerifierLogic(ArtifactEvaluator(main), VerifierSettings(samples=500),
                          what_if=ArtifactEvaluator(what_if))
    est = estimate(1, POINT, COMPLIANT)
    [(topic, verdicts)] = logic.handle(keys.ESTIMATE, est)
    assert topic == keys.VERDICT and verdicts.stamp_ns == 5 and verdicts.estimate_seq == 1
    assert len(verdicts.verdicts) == len(SPEED_MODES) * len(main.properties)
    for mode, point in (("nominal", POINT), ("compliant", COMPLIANT)):
        expected = main.check(point)
        at = verdicts.at(mode)
        assert set(at) == set(expected)
        for v in at.values():
            assert v.mode == mode
            assert v.value == expected[v.name].value
            assert v.satisfied == expected[v.name].satisfied
    # the modes differ where their points do: the compliant abort risk is the lower
    assert verdicts.at("compliant")["H1"].value < verdicts.at("nominal")["H1"].value


def test_each_mode_s_verdict_is_the_artifact_at_that_mode_s_point(artifacts: tuple[Any, Any, Path]) -> None:
    """One value by hand: H1 (abort risk per attempt) at the compliant point, evaluated directly."""
    main, _, _ = artifacts
    logic = VerifierLogic(ArtifactEvaluator(main), VerifierSettings(samples=0))
    vs = logic.handle(keys.ESTIMATE, estimate(2, POINT, COMPLIANT))[0][1]
    direct = main.evaluate(COMPLIANT)["H1"]
    assert vs.at("compliant")["H1"].value == direct
    assert vs.at("nominal")["H1"].value == main.evaluate(POINT)["H1"] != direct
    # swapping the modes' points swaps their verdicts
    swapped = logic.handle(keys.ESTIMATE, estimate(3, COMPLIANT, POINT))[0][1]
    assert swapped.at("nominal")["H1"].value == direct


def test_the_what_if_confidences_of_the_shipped_artifacts(artifacts: tuple[Any, Any, Path]) -> None:
    from radrv.runtime.messages import BranchPosterior

    main, what_if, _ = artifacts
    decision = BranchPosterior(state=4, targets=(5, 6, 8), params=("P5", "P6", ""), alpha=(8.0, 6.0, 2.0))
    est = estimate(4, POINT, COMPLIANT, posteriors=(decision,))
    for floor in (0.0, 0.5, 1.0):
        logic = VerifierLogic(ArtifactEvaluator(main), VerifierSettings(samples=400, decision=("P5", "P6"),
                                                                        mitigation_floor=floor),
                              what_if=ArtifactEvaluator(what_if))
        logic.handle(keys.ESTIMATE, est)
        [(_, done)] = logic.tick(0)
        conf = {k: done.what_if[k] for k in ("confidence_hri", "confidence_autonomous")}
        assert all(0.0 <= c <= 1.0 for c in conf.values())
        if floor == 0.0:  # every success reaches nothing at all
            assert conf == {"confidence_hri": 1.0, "confidence_autonomous": 1.0}
        elif floor == 1.0:  # the abort share e >= min_abort keeps every success below 1
            assert conf == {"confidence_hri": 0.0, "confidence_autonomous": 0.0}
        else:
            assert 0.0 < conf["confidence_hri"] <= 1.0


def test_what_if_matches_the_closed_forms_per_snag(artifacts: tuple[Any, Any, Path]) -> None:
    """Hand-derived per-snag success (services/verifier/logic.py) at the configured model instance."""
    main, what_if, _ = artifacts
    logic = VerifierLogic(ArtifactEvaluator(main), VerifierSettings(samples=0, decision=("P5", "P6")),
                          what_if=ArtifactEvaluator(what_if))
    p = POINT
    got = logic.what_if(p)
    e = 1 - p["P5"] - p["P6"]
    instance = load_config().model
    # the attempt reaches s4 from s0 (a) or s1 (b) with k segments left: b = P4 + P3 b', a = P9 a' + P2 b'
    a = b = 0.0
    for _ in range(instance.trajectory_steps):
        a, b = p["P9"] * a + p["P2"] * b, p["P4"] + p["P3"] * b
    # the denominator of the ratio: reaching the decision, whatever it decides
    for p5, p6 in ((1 - e, 0.0), (0.0, 1 - e)):
        assert what_if.evaluate({**p, "P5": p5, "P6": p6})["snag"] == pytest.approx(a)
    assert got["abort_share"] == pytest.approx(e)
    # an abort ends the attempt, so the first snag's success is the decision's alone
    hri = (1 - e) * (1 - p["P8"]) / (1 - (1 - e) * p["P8"])
    autonomous = (1 - e) * (1 - (1 - p["P7"]) ** instance.retry_budget)
    assert got["mitigation_success_hri"] == pytest.approx(hri)
    assert got["mitigation_success_autonomous"] == pytest.approx(autonomous)
    # the floor keeps the abort share positive when the learned one vanishes
    floored = logic.what_if({**p, "P5": 0.6, "P6": 0.4})
    assert floored["abort_share"] == pytest.approx(0.01)
    assert floored["mitigation_success_hri"] < 1


def test_cache_is_reused_and_keyed_by_the_model(artifacts: tuple[Any, Any, Path], tmp_path: Path) -> None:
    _, _, tmp = artifacts
    events: list[str] = []
    _, _, info = verifier_artifacts(section(tmp), lambda _lvl, ev, **_k: events.append(ev))
    assert info["requirements"]["source"] == "cache" and info["what_if"]["source"] == "cache"
    assert events == []
    changed = tmp_path / "changed.pm"
    text = shipped("rad_snag_runtime.pm").read_text()
    changed.write_text(text.replace("const double P1 = 0.4;", "const double P1 = 0.4; // edited"))
    shutil.copy(tmp / "req.pctl", tmp_path / "req.pctl")
    sec = section(tmp_path, cache_dir=str(tmp / "cache"), model=str(changed))
    _, _, info2 = verifier_artifacts(sec, quiet)
    assert info2["requirements"]["source"] == "compiled"
    assert info2["requirements"]["model_hash"] != info["requirements"]["model_hash"]


def test_stale_artifact_is_recompiled(artifacts: tuple[Any, Any, Path], tmp_path: Path) -> None:
    main, _, tmp = artifacts
    stale = tmp_path / "stale.json"
    main.save(stale)
    raw = stale.read_text().replace(main.data.model_hash, "0" * 64)
    stale.write_text(raw)
    events: list[str] = []
    sec = section(tmp, artifact=str(stale), what_if_properties="none")
    got, what_if, info = verifier_artifacts(sec, lambda _lvl, ev, **_k: events.append(ev))
    assert "artifact_stale" in events and info["requirements"]["source"] == "cache"
    assert what_if is None
    fresh = section(tmp, artifact=info["requirements"]["path"], what_if_properties="none")
    _, _, info3 = verifier_artifacts(fresh, quiet)
    assert info3["requirements"]["source"] == "artifact"
    assert math.isclose(got.evaluate(POINT)["H1"], main.evaluate(POINT)["H1"])


def test_unwritable_cache_still_gives_an_artifact(tmp_path: Path) -> None:
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("")
    events: list[str] = []
    sec = section(tmp_path, cache_dir=str(blocker / "cache"), what_if_properties="none")
    artifact, _, info = verifier_artifacts(sec, lambda _lvl, ev, **_k: events.append(ev))
    assert info["requirements"]["source"] == "compiled" and "cache_unwritable" in events
    assert math.isfinite(artifact.evaluate(POINT)["H1"])


def test_the_shipped_verifier_is_checked_on_the_shipped_region_and_exact_outside_it(tmp_path: Path) -> None:
    """rad_snag.toml's box is where compile proved the chain well defined; a world with snags in
    8 % of its segments (P2 0.072) lies outside it, and the closed forms still equal the numeric
    checker there."""
    from fractions import Fraction

    from radrv.check.engine import Checker
    from radrv.check.linear import Exact
    from radrv.param.settings import shipped_settings
    from radrv.prism import build_dtmc, load_model, load_properties
    from radrv.runtime.artifact_source import MODEL, REQUIREMENTS

    cfg = section(tmp_path, properties="")
    main, _, _ = verifier_artifacts(cfg, quiet)
    box = shipped_settings().region
    assert main.region == {p: (float(r[0]), float(r[1])) for p, r in box.items() if r is not None}
    point = {"P2": "0.072", "P3": "0.3", "P4": "0.65", "P5": "0", "P6": "0.99", "P7": "0.7", "P8": "0.15",
             "P9": "0.92", "p10": "0.3"}
    logic = VerifierLogic(ArtifactEvaluator(main), VerifierSettings(samples=0))
    vs = logic.handle(keys.ESTIMATE, estimate(1, {k: float(v) for k, v in point.items()}, stamp_ns=1))[0][1]
    # the world's P2, and the policy's P5 = 0 and P6 = 0.99
    assert set(vs.outside_region) == {"P2", "P5", "P6"}
    model = load_model(str(shipped(MODEL)))
    exact = {k: Fraction(v) for k, v in point.items()}
    checker = Checker(build_dtmc(model, {**cfg.compile_constants(), **exact}), Exact())
    for prop in load_properties(str(shipped(REQUIREMENTS)), model):
        got = vs.at("nominal")[prop.name].value
        assert got == pytest.approx(float(checker.check(prop).value), rel=1e-12), prop.name


def test_statistics_of_several_estimates_together_are_each_exactly_as_alone(
        artifacts: tuple[Any, Any, Path]) -> None:
    """The child computes the questions waiting together in one vectorised call; every bit of each
    answer must be what that estimate alone gives (a replay compares them exactly)."""
    from radrv.runtime.messages import BranchPosterior

    main, _, _ = artifacts
    logic = VerifierLogic(ArtifactEvaluator(main), VerifierSettings(samples=700))
    posts = (BranchPosterior(state=0, targets=(1, 2, 3), params=("P2", "P3", ""), alpha=(3.0, 2.0, 9.0)),
             BranchPosterior(state=4, targets=(5, 6, 9), params=("P5", "P6", ""), alpha=(5.0, 4.0, 1.5)))
    ests = [estimate(s, POINT, COMPLIANT, posteriors=() if s == 2 else posts, stamp_ns=s)
            for s in (1, 2, 3, 4)]
    items = [(e, logic.points(e)) for e in ests]
    together = logic.statistics_many(items)
    alone = [logic.statistics(e, p) for e, p in items]
    assert together == alone
    nominal = [s.confidences["nominal"] for s in together]
    assert nominal[1] == {} and nominal[0] != nominal[2]  # no draws; each its own seed
    assert set(nominal[0]) == {"H1"} and 0 < nominal[0]["H1"] < 1
    assert set(together[0].confidences["compliant"]) == {"H1"}
