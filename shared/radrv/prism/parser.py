"""Parse PRISM models and property files (grammar: prism.lark) into the AST of radrv.prism.ast.

The hand-written radrv.prism.fast_parser reads the input; where it gives up (a syntax error, or a
case it leaves to the grammar) lark's parser (radrv.prism.lark_parser, imported only then) reads
it again, so syntax errors are lark's one-line RadrvErrors at file:line:column. Both build the
same items, assembled here; semantic checks live in radrv.prism.semantics and run from
``parse_model`` / ``parse_properties``.
"""

from __future__ import annotations

import functools
import os
from typing import Any

from radrv.errors import Pos, RadrvError
from radrv.prism import ast, fast_parser
from radrv.prism.modules import expand_renamed_modules

_TYPES_OF_MODEL = {"dtmc": "dtmc", "probabilistic": "dtmc"}


def _items(text: str, start: str, file: str | None) -> list[Any]:
    """The file's items, by the fast parser, or by lark's where the fast one gives up."""
    try:
        return fast_parser.parse(text, start, file)
    except fast_parser.Unparsed:
        from radrv.prism import lark_parser

        return lark_parser.parse(text, start, file)


def _assemble_model(items: list, text: str, file: str | None) -> ast.Model:
    parts: dict[str, list] = {k: [] for k in ("constants", "formulas", "labels", "globals", "rewards")}
    modules: list = []
    model_type: str | None = None
    init: ast.Expr | None = None
    for item in items:  # refused before anything else in the file is looked at
        if isinstance(item, tuple) and item[0] == "type" and item[1] not in _TYPES_OF_MODEL:
            raise RadrvError(f"only DTMC models are supported, not '{item[1]}'", item[2])
    for item in items:
        if isinstance(item, ast.Constant):
            parts["constants"].append(item)
        elif isinstance(item, ast.Formula):
            parts["formulas"].append(item)
        elif isinstance(item, ast.Label):
            parts["labels"].append(item)
        elif isinstance(item, ast.RewardStruct):
            parts["rewards"].append(item)
        elif isinstance(item, ast.Module) or item[0] == "renamed":
            modules.append(item)
        elif item[0] == "global":
            parts["globals"].append(item[1])
        elif item[0] == "type":
            if model_type is not None:
                raise RadrvError("model type given twice", item[2])
            model_type = _TYPES_OF_MODEL[item[1]]
        elif item[0] == "init":
            if init is not None:
                raise RadrvError("second init...endinit block", item[2])
            init = item[1]
    if model_type is None:
        raise RadrvError("missing model type: the model must say 'dtmc'", Pos(1, 1, file))
    return ast.Model(
        type=model_type,
        constants=tuple(parts["constants"]),
        formulas=tuple(parts["formulas"]),
        labels=tuple(parts["labels"]),
        globals=tuple(parts["globals"]),
        modules=expand_renamed_modules(modules, tuple(parts["formulas"])),
        rewards=tuple(parts["rewards"]),
        init=init,
        file=file,
        source=text,
    )


@functools.lru_cache(maxsize=16)
def parse_model(text: str, file: str | None = None) -> ast.Model:
    """Parse and check a PRISM DTMC model; renamed modules come back expanded. The same text is
    parsed once per process (the tree is immutable): a verifier reads its model for each role."""
    from radrv.prism.semantics import check_model

    model = _assemble_model(_items(text, "model", file), text, file)
    check_model(model)
    return model


def _normalise(text: str) -> str:
    lines = [line.split("//", 1)[0] for line in text.splitlines()]
    return " ".join(" ".join(lines).split())


def _source_span(text: str, span: tuple[int, int, int, int]) -> str:
    """The text from (line, column) to (end line, end column), end excluded."""
    lines = text.splitlines()
    sl, sc, el, ec = span
    if sl == el:
        return lines[sl - 1][sc - 1 : ec - 1]
    chunk = [lines[sl - 1][sc - 1 :], *lines[sl : el - 1], lines[el - 1][: ec - 1]]
    return "\n".join(chunk)


def parse_properties(
    text: str, file: str | None = None, model: ast.Model | None = None
) -> list[ast.Property]:
    """Parse a property file; its ``const``/``label``/``formula`` definitions are substituted in.

    With ``model`` given, identifiers and labels are checked against it (and the file's own
    definitions). Constants the file declares without a value stay as identifiers: they must be
    given with --const when checking.
    """
    from radrv.prism.semantics import check_properties

    props: list[tuple[str | None, str, ast.Expr, Pos]] = []
    definitions: list[ast.Constant | ast.Label | ast.Formula] = []
    for item in _items(text, "properties", file):
        if isinstance(item, tuple):
            _, name, expr, pos, span = item
            props.append((name, _normalise(_source_span(text, span)), expr, pos))
        else:
            definitions.append(item)
    return check_properties(props, definitions, model, file)


def _read(path: str | os.PathLike[str], what: str) -> str:
    try:
        with open(path, encoding="utf-8") as f:
            return f.read()
    except OSError as err:
        raise RadrvError(f"cannot read {what} file {path}: {err.strerror}") from None
    except UnicodeDecodeError:
        raise RadrvError(f"cannot read {what} file {path}: it is not UTF-8 text") from None


def load_model(path: str | os.PathLike[str]) -> ast.Model:
    """Read and parse a model file; errors name the file."""
    return parse_model(_read(path, "model"), str(path))


def load_properties(path: str | os.PathLike[str], model: ast.Model | None = None) -> list[ast.Property]:
    """Read and parse a property file against ``model``."""
    return parse_properties(_read(path, "property"), str(path), model)
