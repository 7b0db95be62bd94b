"""The LALR table cache must never change a parse, and a broken cache must only cost time."""

from __future__ import annotations

from pathlib import Path

import pytest
from lark import Lark
from radrv.prism import lark_parser
from radrv.prism.tables import cache_dir, load_parser

MODEL = (Path(__file__).parent.parent / "models" / "rad_snag.pm").read_text()


@pytest.fixture
def fresh_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    return cache_dir()


def _model_parser() -> Lark:
    return load_parser(lark_parser.grammar(), "model", lark_parser.DropNewlines(),
                       propagate_positions=True, maybe_placeholders=False)


def test_cached_tables_parse_exactly_like_fresh_ones(
    fresh_cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    built = _model_parser()
    assert len(list(fresh_cache.glob("lalr-model-*.json"))) == 1

    def no_building(*args: object, **kwargs: object) -> None:
        raise AssertionError("the tables were built again instead of read from the cache")

    monkeypatch.setattr(Lark, "__init__", no_building)
    loaded = _model_parser()
    assert loaded is not built
    assert loaded.parse(MODEL) == built.parse(MODEL)


def test_a_corrupt_cache_falls_back_to_building(fresh_cache: Path) -> None:
    _model_parser()
    (cached,) = fresh_cache.glob("lalr-model-*.json")
    cached.write_text('{"data": {"truncated')
    assert _model_parser().parse(MODEL) == lark_parser.lark_parser("model").parse(MODEL)
