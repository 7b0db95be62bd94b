"""The verifier on real compiled artifacts of the paper's model: cache, staleness, what-if truth."""

from __future__ import annotations

import math
import shutil
from pathlib import Path
from typing import Any

import msgspec
import pytest
from radrv.runtime import keys
from radrv.runtime.artifact_source import shipped, verifier_artifacts
from radrv.runtime.config import load_config
from radrv.runtime.messages import Estimate
from radrv.services.verifier.logic import ArtifactEvaluator, VerifierLogic, VerifierSettings

POINT = {"P2": 0.2, "P3": 0.3, "P4": 0.6, "P5": 0.5, "P6": 0.4, "P7": 0.6, "P8": 0.3, "P9": 0.7, "p10": 0.5}


def section(tmp_path: Path, **over: Any) -> Any:
    props = tmp_path / "req.pctl"
    if not props.exists():
        props.write_text('"H1": P<=0.1 [ F s=8 ];\n"esc": P=? [ F s=2 ];\n')
    base = load_config().verifier
    return msgspec.structs.replace(base, properties=str(props), cache_dir=str(tmp_path / "cache"), **over)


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
    est = Estimate(robot="r1", stamp_ns=5, seq=1, params=POINT, observations={})
    [(topic, verdicts)] = logic.handle(keys.ESTIMATE, est)
    expected = main.check(POINT)
    assert topic == keys.VERDICT and verdicts.stamp_ns == 5 and verdicts.estimate_seq == 1
    for v in verdicts.verdicts:
        assert v.value == expected[v.name].value
        assert v.satisfied == expected[v.name].satisfied


def test_what_if_matches_the_closed_forms_per_snag(artifacts: tuple[Any, Any, Path]) -> None:
    """Hand-derived per-snag success (services/verifier/logic.py) with MAX_TIME_TRAJECTORY = 2."""
    main, what_if, _ = artifacts
    logic = VerifierLogic(ArtifactEvaluator(main), VerifierSettings(samples=0),
                          what_if=ArtifactEvaluator(what_if))
    p = POINT
    got = logic.what_if(p)
    e = 1 - p["P5"] - p["P6"]
    max_time = load_config().verifier.constants["MAX_TIME"]
    # a fresh attempt reaches s4 via s0 -> s1 -> s4, or restarts after an escalation first
    restart = (1 - p["P2"] - p["P9"]) * (1 + p["P9"]) + p["P2"] * (1 - p["P3"] - p["P4"])
    q = p["P2"] * p["P4"] / (1 - restart)
    assert got["snag_probability"] == pytest.approx(q)
    assert got["abort_share"] == pytest.approx(e)
    hri = (1 - e) * (1 - p["P8"]) / (1 - (1 - e) * p["P8"] - e * q)
    autonomous = (1 - e) * (1 - (1 - p["P7"]) ** max_time) / (1 - e * q)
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
    text = shipped("rad_snag.pm").read_text()
    changed.write_text(text.replace("const double P1 = 0.4;", "const double P1 = 0.4; // edited"))
    shutil.copy(tmp / "req.pctl", tmp_path / "req.pctl")
    sec = msgspec.structs.replace(section(tmp_path), cache_dir=str(tmp / "cache"), model=str(changed))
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
    sec = msgspec.structs.replace(section(tmp), artifact=str(stale), what_if_properties="none")
    got, what_if, info = verifier_artifacts(sec, lambda _lvl, ev, **_k: events.append(ev))
    assert "artifact_stale" in events and info["requirements"]["source"] == "cache"
    assert what_if is None
    fresh = msgspec.structs.replace(sec, artifact=info["requirements"]["path"])
    _, _, info3 = verifier_artifacts(fresh, quiet)
    assert info3["requirements"]["source"] == "artifact"
    assert math.isclose(got.evaluate(POINT)["H1"], main.evaluate(POINT)["H1"])


def test_unwritable_cache_still_gives_an_artifact(tmp_path: Path) -> None:
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("")
    events: list[str] = []
    sec = msgspec.structs.replace(section(tmp_path), cache_dir=str(blocker / "cache"),
                                  what_if_properties="none")
    artifact, _, info = verifier_artifacts(sec, lambda _lvl, ev, **_k: events.append(ev))
    assert info["requirements"]["source"] == "compiled" and "cache_unwritable" in events
    assert math.isfinite(artifact.evaluate(POINT)["H1"])
