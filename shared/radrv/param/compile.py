"""Compile a model's properties into an artifact: build the parametric chain, check it is well
defined on the declared region, compute each property's closed form (or, in program form, the
straight-line program of its elimination), record it as data."""

from __future__ import annotations

import functools
import hashlib
import os
import warnings as warnings_module
from collections.abc import Callable, Mapping, Sequence
from fractions import Fraction
from typing import TYPE_CHECKING, Any

from radrv.errors import RadrvError
from radrv.param.artifact import (
    FORMAT,
    VERSION,
    Artifact,
    ArtifactFile,
    BoundSpec,
    Factored,
    FactorRef,
    ParameterSpec,
    PropertySpec,
    encode_program,
    encode_terms,
    rational_text,
)
from radrv.param.eliminate import DEFAULT_ORDER
from radrv.param.engine import Engine, Infinite, Result
from radrv.param.program import Node
from radrv.prism import ast
from radrv.prism.select import select_properties

if TYPE_CHECKING:
    from radrv.param.ratfunc import RatFunc

Region = Mapping[str, tuple[Fraction, Fraction] | None]
Constants = Mapping[str, bool | int | Fraction]


def compile_properties(
    model_path: str | os.PathLike[str],
    properties_path: str | os.PathLike[str],
    parameters: Sequence[str] | Region,
    constants: Constants | None = None,
    *,
    select: Sequence[str] | None = None,
    order: str = DEFAULT_ORDER,
    kind: str = "fmpz",
    progress: Callable[..., None] | None = None,
    max_states: int | None = None,
    form: str = "closed",
) -> Artifact:
    """The artifact of ``properties_path``'s properties (all, or those named/numbered in
    ``select``) on ``model_path`` with ``parameters`` left open (a name list, or name -> (low,
    high) region / None) and every other undefined constant fixed by ``constants``; more than
    ``max_states`` reachable states (default the builder's) is an error. ``form="program"``:
    every property solved by elimination is kept as its straight-line program (for chains whose
    closed form is too large to expand)."""
    from radrv.prism.builder import MAX_STATES, build_dtmc
    from radrv.prism.parser import load_model, load_properties

    model = load_model(str(model_path))
    region = _region(parameters)
    constants = dict(constants or {})
    warnings = _check_names(model, list(region), constants)
    props = select_properties(load_properties(str(properties_path), model), select)
    artifact, _ = compile_model(
        model,
        props,
        region,
        constants,
        order=order,
        kind=kind,
        progress=progress,
        build=functools.partial(build_dtmc, max_states=max_states or MAX_STATES),
        warnings=warnings,
        model_name=str(model_path),
        form=form,
    )
    return artifact


def compile_model(
    model: ast.Model,
    props: Sequence[ast.Property],
    region: Region,
    constants: Constants,
    *,
    build: Callable[..., Any],
    order: str = DEFAULT_ORDER,
    kind: str = "fmpz",
    progress: Callable[..., None] | None = None,
    warnings: Sequence[str] = (),
    model_name: str = "",
    form: str = "closed",
) -> tuple[Artifact, list[Result]]:
    """The artifact and the exact results for already parsed inputs (``build`` is the builder)."""
    from radrv.param.ratfunc import Ring
    from radrv.param.welldefined import well_definedness

    ring = Ring(list(region), kind)
    with warnings_module.catch_warnings(record=True) as caught:  # the builder's notes (deadlocks)
        warnings_module.simplefilter("always")
        dtmc = build(model, dict(constants), parameters=ring.gens(), progress=progress)
    engine = Engine(dtmc, ring, order, form)
    declared = {n: r for n, r in region.items() if r is not None}
    notes = list(warnings) + [str(w.message) for w in caught]
    notes += well_definedness(engine.rows, ring, declared, lambda s: _describe(dtmc, s))
    results = [engine.result(p) for p in props]
    table: dict[tuple, dict[tuple[int, ...], Fraction]] = {}  # shared factors, in first-use order
    data = ArtifactFile(
        format=FORMAT,
        version=VERSION,
        model=os.path.basename(model_name) if model_name else (model.file or ""),
        model_hash=model_hash(model.source, constants),
        parameters=[
            ParameterSpec(n, rational_text(r[0]), rational_text(r[1])) if r else ParameterSpec(n)
            for n, r in region.items()
        ],
        constants={k: _constant_text(v) for k, v in constants.items()},
        properties=[_spec(p, r, table, engine) for p, r in zip(props, results, strict=True)],
        factors=[encode_terms(t) for t in table.values()],
        warnings=notes,
    )
    return Artifact(data, verify=False), results


def model_hash(source: str, constants: Constants) -> str:
    """sha256 of the model text and the fixed constants (name=value lines, sorted)."""
    text = source + "\n" + "\n".join(f"{k}={_constant_text(v)}" for k, v in sorted(constants.items()))
    return hashlib.sha256(text.encode()).hexdigest()


def _region(parameters: Sequence[str] | Region) -> dict[str, tuple[Fraction, Fraction] | None]:
    region = dict(parameters) if isinstance(parameters, Mapping) else dict.fromkeys(parameters)
    for name, box in region.items():
        if box is not None and not box[0] <= box[1]:
            raise RadrvError(f"parameter {name}: empty range {box[0]}:{box[1]} (low must not exceed high)")
    return region


def _check_names(model: ast.Model, parameters: list[str], constants: Constants) -> list[str]:
    """Errors for misused names; warnings (as PRISM gives) for constants the model does not have."""
    declared = {c.name: c for c in model.constants}
    for name in parameters:
        if name not in declared:
            raise RadrvError(f"parameter {name} is not a constant of the model")
        if declared[name].value is not None:
            raise RadrvError(
                f"parameter {name} is defined in the model; only undefined constants can be parameters",
                declared[name].pos,
            )
        if name in constants:
            raise RadrvError(f"{name} is given both as a parameter and as a constant")
    return [
        f"constant {name} is not declared in the model; its value is ignored"
        for name in constants
        if name not in declared
    ]


def _spec(
    prop: ast.Property, result: Result, table: dict[tuple, dict[tuple[int, ...], Fraction]], engine: Engine
) -> PropertySpec:
    bound = BoundSpec(result.bound[0], rational_text(result.bound[1])) if result.bound else None
    base = {"text": prop.text, "kind": result.kind, "name": prop.name, "bound": bound}
    if isinstance(result.value, Infinite):
        return PropertySpec(**base, infinite=True, expression="inf")
    value = result.value
    if isinstance(value, Node):
        assert engine.program is not None
        program = engine.program.program(value)
        text = f"a straight-line program of {len(program.instructions)} operations (not expanded)"
        return PropertySpec(**base, expression=text, program=encode_program(program))
    return PropertySpec(
        **base,
        expression=value.python(),
        numerator=encode_terms(value.numerator_terms()),
        denominator=encode_terms(value.denominator_terms()),
        factored=_factored(value, table),
    )


def _factored(value: RatFunc, table: dict[tuple, dict[tuple[int, ...], Fraction]]) -> Factored:
    """The function as a product of irreducible factors, registering new factors in ``table``."""
    scale, top, bottom = value.factorization()

    def refs(factors: list[tuple[dict[tuple[int, ...], Fraction], int]]) -> list[FactorRef]:
        out = []
        for terms, e in factors:
            key = tuple(sorted(terms.items()))
            table.setdefault(key, terms)
            out.append(FactorRef(list(table).index(key), e))
        return out

    return Factored(rational_text(scale), refs(top), refs(bottom))


def _constant_text(value: bool | int | Fraction) -> str:
    if isinstance(value, bool):
        return "1" if value else "0"
    return rational_text(Fraction(value))


def _describe(dtmc: Any, s: int) -> str:
    values = ",".join(f"{v}={x}" for v, x in zip(dtmc.variables, dtmc.states[s], strict=True))
    return f"({values})"
