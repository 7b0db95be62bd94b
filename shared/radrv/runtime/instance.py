"""The model instance the runtime watches, as data: abstract states, branch table, observer rules.

Observer, estimator and verifier agree through one ``Instance`` on which observed step ``s_i ->
s_j`` is evidence for which parameter. That table is read off the built parametric chain (the
verifier's model, constants and open parameters): a branch whose probability is one parameter is
evidence for it, and the one other branch of a state is its complement; a state whose rows name no
parameter (deterministic, or numbers) is not learnt. A model variant thus brings its own table.
The names of the abstract states, their roles and the observer's event -> transition rules come
from the observation file (``radrv/data/models/rad_snag.observe.toml`` by default): they say how
the world is seen, which the chain cannot.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any, NamedTuple

from radrv.errors import RadrvError
from radrv.runtime.artifact_source import properties_by_role, settings_from, shipped
from radrv.runtime.config import Config
from radrv.runtime.conformance import Shape
from radrv.tomlfile import read_toml

OBSERVATION = "rad_snag.observe.toml"  # the shipped observation file, for both shipped models
ROLES = ("decision", "hri", "autonomous", "home", "abort", "complete", "escalation", "mitigated")


class Branch(NamedTuple):
    dst: int
    param: str  # "" for the complement branch


class Rule(NamedTuple):
    path: tuple[int, ...]  # the abstract states the event moves through, one step each
    cause: str  # the steps' cause; "" for the event's own


@dataclass(frozen=True)
class Instance:
    model: Path  # the PRISM file it was built from
    names: Mapping[int, str]  # abstract state -> name
    branches: Mapping[int, tuple[Branch, ...]]  # learnt states' branches, in model order
    params: tuple[str, ...]  # every parameter the branches name, in that order
    shape: Shape  # the chain's structure, for the conformance monitor
    initial: int  # the abstract state the model starts in
    dressing: frozenset[int]  # states in which trajectory segments advance
    decision: tuple[str, str]  # the parameters of "HRI now" and "autonomous now" at the decision
    rules: Mapping[tuple[str, int], Rule]  # (event, state) -> what it does
    variable: str  # the model variable the abstract state is
    roles: Mapping[str, int]  # decision, hri, autonomous, home, abort, complete, escalation, mitigated

    def name(self, state: int) -> str:
        return self.names.get(state, label(state))

    def branch_index(self, src: int, dst: int) -> int | None:
        """Index of src -> dst among src's branches, or None if it is not learnable evidence."""
        for i, branch in enumerate(self.branches.get(src, ())):
            if branch.dst == dst:
                return i
        return None

    def state_of_param(self, param: str) -> int:
        for state, branches in self.branches.items():
            if any(b.param == param for b in branches):
                return state
        raise KeyError(param)

    def check_priors(self, priors: Mapping[str, float], where: str = "estimator.priors") -> None:
        """The estimator's priors name exactly this instance's parameters, and each state's sum <= 1
        (``where``: the configuration key an error names)."""
        unknown = sorted(set(priors) - set(self.params))
        if unknown:
            raise RadrvError(f"{where}: unknown parameter {unknown[0]!r} "
                             f"(the model's branches have: {', '.join(self.params)})")
        missing = [p for p in self.params if p not in priors]
        if missing:
            raise RadrvError(f"{where}: missing parameter {missing[0]!r}")
        for state, branches in self.branches.items():
            given = [priors[b.param] for b in branches if b.param]
            if any(not 0 <= p <= 1 for p in given) or sum(given) > 1 + 1e-12:
                raise RadrvError(f"{where}: the branches of {self.name(state)} ({label(state)}) "
                                 "must be in [0, 1] and sum to at most 1")


def label(state: int) -> str:
    """``s3`` for 3: the short label used in ModeBelief.observations and in reasons."""
    return f"s{state}"


@functools.cache
def _cached(model: str, constants: tuple[tuple[str, int | Fraction], ...], parameters: tuple[str, ...],
            observation: str) -> Instance:
    return build_instance(Path(model), dict(constants), parameters, Path(observation))


def instance_of(cfg: Config) -> Instance:
    """The instance the configuration's verifier checks, seen through its observation file; built
    once per process for the same inputs (every robot's services share it)."""
    settings = settings_from(cfg, properties_by_role(cfg.verifier)["requirements"])
    observation = cfg.model.observation or str(shipped(OBSERVATION))
    return _cached(str(settings.model), tuple(sorted(settings.constants.items())), settings.parameters,
                   observation)


def build_instance(model: Path, constants: Mapping[str, int | Fraction], parameters: Sequence[str],
                   observation: Path) -> Instance:
    """The instance of ``model`` with ``constants`` fixed and ``parameters`` open, seen through the
    observation file ``observation``."""
    from radrv.param.ratfunc import Ring
    from radrv.prism import build_dtmc, load_model

    seen = _read_observation(observation)
    dtmc = build_dtmc(load_model(str(model)), dict(constants), parameters=Ring(list(parameters)).gens())
    variable = seen["variable"]
    if variable not in dtmc.variables:
        raise RadrvError(f"{observation}: variable: the model {model} has no variable {variable!r} "
                         f"(it has {', '.join(dtmc.variables)})")
    column = dtmc.variables.index(variable)
    abstract = tuple(state[column] for state in dtmc.states)
    unnamed = sorted(set(abstract) - set(seen["names"]))
    if unnamed:
        raise RadrvError(f"{observation}: states: no name for {variable} = {unnamed[0]}, a state of {model}")
    shape = Shape(abstract=abstract, successors=tuple(tuple(row) for row in dtmc.rows),
                  initial=frozenset(dtmc.initial))
    branches = _branch_table(dtmc.rows, abstract, set(parameters), model)
    params = tuple(b.param for bs in branches.values() for b in bs if b.param)
    decision = _decision(seen, branches, observation)
    initial = {abstract[i] for i in dtmc.initial}
    if len(initial) != 1:
        raise RadrvError(f"{model}: the initial states differ in {variable} ({sorted(initial)})")
    return Instance(model=model, names=seen["names"], branches=branches, params=params, shape=shape,
                    initial=initial.pop(), dressing=seen["dressing"], decision=decision, rules=seen["rules"],
                    variable=variable, roles=seen["roles"])


def _branch_table(rows: Sequence[Mapping[int, Any]], abstract: Sequence[int], parameters: set[str],
                  model: Path) -> dict[int, tuple[Branch, ...]]:
    """Per abstract state, its branches: the same in every model state with a parametric row."""
    table: dict[int, tuple[Branch, ...]] = {}
    for i, row in enumerate(rows):
        named = [(abstract[j], _parameter(p, parameters)) for j, p in row.items()]
        if not any(param for _, param in named):
            continue  # deterministic, or fixed numbers: nothing to learn
        if sum(not param for _, param in named) > 1 or len({dst for dst, _ in named}) < len(named):
            where = abstract[i]
            raise RadrvError(f"{model}: the branches of s={where} are not one parameter each and a "
                             f"complement ({', '.join(str(p) for p in row.values())}): not learnable")
        found = tuple(Branch(dst, param) for dst, param in named)
        if table.setdefault(abstract[i], found) != found:
            raise RadrvError(f"{model}: s={abstract[i]} has different branches in different model states "
                             f"({table[abstract[i]]} and {found}): one branch table cannot learn it")
    return dict(sorted(table.items()))


def _parameter(probability: Any, parameters: set[str]) -> str:
    """The parameter this branch probability is, or "" (a complement, or anything else)."""
    ring = getattr(probability, "ring", None)
    if ring is None:
        return ""
    for name in parameters:
        if probability == ring.gen(name):
            return name
    return ""


def _decision(seen: dict[str, Any], branches: Mapping[int, tuple[Branch, ...]],
              where: Path) -> tuple[str, str]:
    roles = seen["roles"]
    state, hri, autonomous = roles["decision"], roles["hri"], roles["autonomous"]
    by_dst = {b.dst: b.param for b in branches.get(state, ())}
    if not by_dst.get(hri) or not by_dst.get(autonomous):
        raise RadrvError(f"{where}: roles: the decision state's branches to hri and autonomous must each "
                         "be one parameter of the model")
    return by_dst[hri], by_dst[autonomous]


def _read_observation(path: Path) -> dict[str, Any]:
    """The observation file, checked: every name a state, every (event, state) ruled once."""
    data = read_toml(path, "the observation file")

    def field(table: dict[str, Any], key: str, kind: type, where: str) -> Any:
        value = table.get(key)
        if not isinstance(value, kind):
            raise RadrvError(f"{path}: {where}{key}: expected a {kind.__name__}")
        return value

    states = field(data, "states", dict, "")
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in states.values()) or \
            len(set(states.values())) < len(states):
        raise RadrvError(f"{path}: states: each name needs its own integer value")

    def state(name: object, where: str) -> int:
        if name not in states:
            raise RadrvError(f"{path}: {where}: {name!r} is not a state (known: {', '.join(states)})")
        return int(states[str(name)])

    roles = field(data, "roles", dict, "")
    dressing = frozenset(state(n, "roles.dressing") for n in field(roles, "dressing", list, "roles."))
    single = {k: state(field(roles, k, str, "roles."), f"roles.{k}") for k in ROLES}
    rules: dict[tuple[str, int], Rule] = {}
    for k, rule in enumerate(field(data, "rule", list, "")):
        where = f"rule[{k}]"
        on = field(rule, "on", str, f"{where}.")
        path_ = tuple(state(n, f"{where}.to") for n in field(rule, "to", list, f"{where}."))
        cause = rule.get("cause", "")
        unknown = sorted(set(rule) - {"on", "from", "to", "cause"})
        if unknown or not path_ or not isinstance(cause, str):
            raise RadrvError(f"{path}: {where}: needs on, from, a non-empty to and an optional cause "
                             f"string{f' (unknown key {unknown[0]!r})' if unknown else ''}")
        for src in field(rule, "from", list, f"{where}."):
            key = (on, state(src, f"{where}.from"))
            if key in rules:
                raise RadrvError(f"{path}: {where}: a second rule for {on!r} in {src}")
            rules[key] = Rule(path_, cause)
    names = {v: k for k, v in states.items()}
    return {"variable": field(data, "variable", str, ""), "names": dict(sorted(names.items())),
            "dressing": dressing, "roles": single, "rules": rules}
