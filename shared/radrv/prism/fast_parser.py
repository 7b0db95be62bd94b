"""A hand-written parser of prism.lark's language: recursive descent, precedence climbing for
expressions, over radrv.prism.tokenizer's tokens. It exists for start-up time: importing lark and
loading its tables costs a fresh ``radrv`` process about 60 ms, this module and its tokenizer
about 1.5 ms.

It builds exactly the items the lark parser builds (radrv.prism.lark_parser), positions included,
or gives up (``Unparsed``) and leaves the input to lark, which then parses it or reports the syntax
error. It gives up on every syntax error, on a grammar keyword used as a name (lark's contextual
lexer reads such a word as the keyword wherever its LALR state could take that keyword, which
is hard to mirror exactly), on a reward index that is not an integer and on nesting too deep for
recursion. Where the grammar has an LALR conflict, it takes lark's choice (shift): a step bound is
the longest sum (``F<=T -x>0`` bounds by T-x), and a string after ``rewards`` is the structure's
name unless an operator that can follow it in a guard comes next (``-`` is not one).
"""

from __future__ import annotations

from typing import Any

from radrv.errors import Pos
from radrv.prism import ast, nodes
from radrv.prism.tokenizer import Token, tokenize


class Unparsed(Exception):
    """The input is left to the lark parser (a syntax error, or a case this parser does not mirror)."""


# binary operators by level, loosest first; "!" is a prefix at level NEG, between & and =
_LEVEL = {"=>": 0, "<=>": 1, "|": 2, "&": 3, "=": 5, "!=": 5, "<": 6, "<=": 6, ">": 6, ">=": 6,
          "+": 7, "-": 7, "*": 8, "/": 8}
_NEG, _SUM = 4, 7
_CHAINS = frozenset({2, 3, 7, 8})  # flat rules of the grammar: built by nodes.chain
_REL_OPS = frozenset({"<", "<=", ">", ">="})
_FUNCS = frozenset({"min", "max", "floor", "ceil", "round", "pow", "mod", "log"})
_MODEL_TYPES = frozenset({"dtmc", "probabilistic", "mdp", "nondeterministic", "ctmc", "stochastic", "pta"})
_PAREN_DEPTH = {"(": 1, ")": -1}
_DEFINITIONS = frozenset({"const", "formula", "label"})
_CONST_TYPES = frozenset({"int", "double", "bool"})
# what can follow a string that starts a guard; after 'rewards' anything else makes it the name
_AFTER_GUARD_ATOM = frozenset({"^", "*", "/", "+", "<", "<=", ">", ">=", "=", "!=", "&", "|", "<=>", "=>",
                               "?", ":"})


class _Parser:
    def __init__(self, tokens: list[Token], file: str | None) -> None:
        self.toks = tokens
        self.i = 0
        self.file = file

    # -- tokens
    def peek(self, ahead: int = 0) -> str:
        return self.toks[self.i + ahead][0]

    def take(self, kind: str) -> Token:
        tok = self.toks[self.i]
        if tok[0] != kind:
            raise Unparsed
        self.i += 1
        return tok

    def accept(self, kind: str) -> bool:
        if self.toks[self.i][0] != kind:
            return False
        self.i += 1
        return True

    def pos(self, tok: Token) -> Pos:
        return Pos(tok[2], tok[3], self.file)

    # -- expressions
    def expr(self) -> ast.Expr:
        first = self.toks[self.i]
        cond = self.binary(0)
        if not self.accept("?"):
            return cond
        then = self.binary(0)
        self.take(":")
        return ast.Ite(self.pos(first), cond, then, self.expr())

    def binary(self, lowest: int) -> ast.Expr:
        """The operators of level ``lowest`` and tighter; a node's position is its first token's."""
        first = self.toks[self.i]
        if first[0] == "!":
            if lowest > _NEG:
                raise Unparsed
            self.i += 1
            left: ast.Expr = ast.Unary(self.pos(first), "!", self.binary(_NEG))
        else:
            left = self.unary()
        while (level := _LEVEL.get(self.peek())) is not None and level >= lowest:
            rest = []
            while _LEVEL.get(op := self.peek()) == level:
                self.i += 1
                rest.append((op, self.binary(level + 1)))
            if level in _CHAINS:
                left = nodes.chain(self.pos(first), left, rest)
            else:
                for op, right in rest:
                    left = ast.Binary(self.pos(first), op, left, right)
        return left

    def unary(self) -> ast.Expr:
        tok = self.toks[self.i]
        if tok[0] == "-":
            self.i += 1
            return ast.Unary(self.pos(tok), "-", self.unary())
        base = self.atom()
        if not self.accept("^"):
            return base
        return ast.Call(self.pos(tok), "pow", (base, self.unary()))

    def atom(self) -> ast.Expr:
        tok = self.toks[self.i]
        kind, text = tok[0], tok[1]
        self.i += 1
        if kind == "NUMBER":
            return ast.Literal(self.pos(tok), nodes.number(text))
        if kind == "IDENT":
            return ast.Ident(self.pos(tok), text)
        if kind == "(":
            inner = self.expr()
            self.take(")")
            return inner
        if kind == "true" or kind == "false":
            return ast.Literal(self.pos(tok), kind == "true")
        if kind == "STRING":
            return ast.LabelRef(self.pos(tok), nodes.unquote(text))
        if kind in _FUNCS:
            self.take("(")
            args = [self.expr()]
            while self.accept(","):
                args.append(self.expr())
            self.take(")")
            return ast.Call(self.pos(tok), kind, tuple(args))
        if kind in ("P", "Pmin", "Pmax"):
            bound = self.query_bound()
            self.take("[")
            path = self.path()
            self.take("]")
            return ast.ProbQuery(self.pos(tok), kind, path, bound)
        if kind in ("R", "Rmin", "Rmax"):
            return self.reward_query(tok)
        if kind == "S":
            self.query_bound()
            self.take("[")
            self.expr()
            self.take("]")
            return ast.Unsupported(self.pos(tok), "S (steady-state) query")
        raise Unparsed

    # -- queries
    def sum(self) -> ast.Expr:
        return self.binary(_SUM)

    def query_bound(self) -> ast.Bound | None:
        if self.accept("="):
            self.take("?")
            return None
        op = self.peek()
        if op not in _REL_OPS:
            raise Unparsed
        self.i += 1
        return ast.Bound(op, self.sum())

    def step_bound(self) -> ast.Expr | None:
        op = self.peek()
        if op != "<=" and op != "<":
            return None
        self.i += 1
        return nodes.step_bound(op, self.sum())

    def path(self) -> ast.Until | ast.Globally | ast.Next:
        tok = self.toks[self.i]
        if tok[0] == "F" or tok[0] == "G":
            self.i += 1
            bound = self.step_bound()
            operand = self.expr()
            if tok[0] == "F":
                return ast.Until(self.pos(tok), None, operand, bound)
            return ast.Globally(self.pos(tok), operand, bound)
        if tok[0] == "X":
            self.i += 1
            return ast.Next(self.pos(tok), self.expr())
        left = self.binary(0)
        self.take("U")
        bound = self.step_bound()
        return ast.Until(self.pos(tok), left, self.expr(), bound)

    def reward_query(self, tok: Token) -> ast.RewardQuery:
        kind, reward = tok[0], None
        if self.accept("{"):
            index = self.toks[self.i]
            self.i += 1
            if index[0] == "STRING":
                reward = nodes.unquote(index[1])
            elif index[0] == "NUMBER" and index[1].isdigit():
                reward = int(index[1])
            else:
                raise Unparsed  # lark's tree then says what is wrong (a non-integer index)
            self.take("}")
        if self.peek() in ("min", "max"):
            kind = "R" + self.toks[self.i][1]
            self.i += 1
        bound = self.query_bound()
        self.take("[")
        path = self.reward_path()
        self.take("]")
        return ast.RewardQuery(self.pos(tok), kind, reward, path, bound)

    def reward_path(self) -> ast.ReachReward | ast.Cumulative | ast.Unsupported:
        tok = self.toks[self.i]
        self.i += 1
        pos = self.pos(tok)
        if tok[0] == "F":
            return ast.ReachReward(pos, self.expr())
        if tok[0] == "C":
            if self.accept("<="):
                return ast.Cumulative(pos, self.sum())
            return ast.Unsupported(pos, "C (total reward)")
        if tok[0] == "I":
            self.take("=")
            self.sum()
            return ast.Unsupported(pos, "I=k (instantaneous reward)")
        if tok[0] == "S":
            return ast.Unsupported(pos, "S (steady-state reward)")
        raise Unparsed

    # -- declarations
    def constant(self) -> ast.Constant:
        self.take("const")
        ctype = "int"  # an untyped constant is an int in PRISM
        if self.peek() in _CONST_TYPES:
            ctype = self.peek()
            self.i += 1
        name = self.take("IDENT")
        value = self.expr() if self.accept("=") else None
        self.take(";")
        return ast.Constant(name[1], ctype, value, self.pos(name))

    def definition(self) -> ast.Constant | ast.Formula | ast.Label:
        """``const ...;``, ``formula NAME = expr;`` or ``label "name" = expr;`` (models, property files)."""
        kind = self.peek()
        if kind == "const":
            return self.constant()
        self.i += 1
        name = self.take("STRING" if kind == "label" else "IDENT")
        self.take("=")
        value = self.expr()
        self.take(";")
        if kind == "label":
            return ast.Label(nodes.unquote(name[1]), value, self.pos(name))
        return ast.Formula(name[1], value, self.pos(name))

    def variable(self) -> ast.Variable:
        name = self.take("IDENT")
        self.take(":")
        low = high = None
        if self.accept("["):
            vtype, low = "int", self.expr()
            self.take("..")
            high = self.expr()
            self.take("]")
        else:
            vtype = self.take("bool")[0]
        init = self.expr() if self.accept("init") else None
        self.take(";")
        return ast.Variable(name[1], vtype, low, high, init, self.pos(name))

    def module(self) -> Any:
        self.take("module")
        name = self.take("IDENT")
        if self.accept("="):
            base = self.take("IDENT")
            self.take("[")
            pairs = [self.renaming()]
            while self.accept(","):
                pairs.append(self.renaming())
            self.take("]")
            self.take("endmodule")
            return ("renamed", name[1], base[1], tuple(pairs), self.pos(name), self.pos(base))
        variables = []
        while self.peek() == "IDENT":
            variables.append(self.variable())
        commands = []
        while self.peek() == "[":
            commands.append(self.command())
        self.take("endmodule")
        return ast.Module(name[1], tuple(variables), tuple(commands), self.pos(name))

    def renaming(self) -> tuple[str, str, Pos]:
        old = self.take("IDENT")
        self.take("=")
        return (old[1], self.take("IDENT")[1], self.pos(old))

    def action(self) -> str | None:
        """``[name]`` or ``[]`` (None)."""
        self.take("[")
        name = self.take("IDENT")[1] if self.peek() == "IDENT" else None
        self.take("]")
        return name

    def command(self) -> ast.Command:
        tok = self.toks[self.i]
        action = self.action()
        guard = self.expr()
        self.take("->")
        if self.peek() == "true" and self.peek(1) == ";":
            updates: tuple[ast.Update, ...] = (nodes.certain_update((), self.pos(self.toks[self.i])),)
            self.i += 1
        else:
            listed = [self.update()]
            while self.accept("+"):
                listed.append(self.update())
            updates = tuple(listed)
        self.take(";")
        return ast.Command(action, guard, updates, self.pos(tok))

    def update(self) -> ast.Update:
        tok = self.toks[self.i]
        if tok[0] == "(" and self.peek(1) == "PRIMED":
            return nodes.certain_update(self.assignments(), self.pos(tok))
        prob = self.expr()
        self.take(":")
        assignments = () if self.accept("true") else self.assignments()
        return ast.Update(prob, assignments, self.pos(tok))

    def assignments(self) -> tuple[ast.Assignment, ...]:
        out = [self.assignment()]
        while self.accept("&"):
            out.append(self.assignment())
        return tuple(out)

    def assignment(self) -> ast.Assignment:
        self.take("(")
        var = self.take("PRIMED")
        self.take("=")
        value = self.expr()
        self.take(")")
        return ast.Assignment(var[1][:-1], value, self.pos(var))

    def rewards(self) -> ast.RewardStruct:
        tok = self.take("rewards")
        name = None
        if self.peek() == "STRING" and self.peek(1) not in _AFTER_GUARD_ATOM:
            name = nodes.unquote(self.toks[self.i][1])
            self.i += 1
        items = []
        while self.peek() != "endrewards":
            first = self.toks[self.i]
            action = (self.action() or "") if first[0] == "[" else None  # "": [] (unlabelled commands)
            guard = self.expr()
            self.take(":")
            value = self.expr()
            self.take(";")
            items.append(ast.RewardItem(action, guard, value, self.pos(first)))
        self.i += 1
        return ast.RewardStruct(name, tuple(items), self.pos(tok))

    # -- files
    def model(self) -> list[Any]:
        items: list[Any] = []
        while (kind := self.peek()) != "EOF":
            tok = self.toks[self.i]
            if kind in _MODEL_TYPES:
                self.i += 1
                items.append(("type", kind, self.pos(tok)))
            elif kind in _DEFINITIONS:
                items.append(self.definition())
            elif kind == "global":
                self.i += 1
                items.append(("global", self.variable()))
            elif kind == "module":
                items.append(self.module())
            elif kind == "init":
                self.i += 1
                init = self.expr()
                self.take("endinit")
                items.append(("init", init, self.pos(tok)))
            elif kind == "rewards":
                items.append(self.rewards())
            else:
                raise Unparsed
        return items

    def properties(self) -> list[Any]:
        items: list[Any] = []
        while (kind := self.peek()) != "EOF":
            if kind == "NL" or kind == ";":
                self.i += 1
            elif kind in _DEFINITIONS:
                items.append(self.definition())
            else:
                items.append(self.property())
                if self.peek() not in ("NL", ";", "EOF"):
                    raise Unparsed
        return items

    def property(self) -> tuple[str, str | None, ast.Expr, Pos, tuple[int, int, int, int]]:
        first = self.toks[self.i]
        name = None
        if first[0] == "STRING" and self.peek(1) == ":":
            name = nodes.unquote(first[1])
            self.i += 2
        start = self.i
        value = self.expr()
        return ("property", name, value, self.pos(first), self.span(start, self.i))

    def span(self, start: int, end: int) -> tuple[int, int, int, int]:
        """Where tokens ``start:end`` are written, less parentheses around them all (as lark's
        positions have it): (line, column, end line, end column after the last character)."""
        toks = self.toks
        while toks[start][0] == "(" and toks[end - 1][0] == ")":
            depth, close = 0, start
            for close in range(start, end):
                depth += _PAREN_DEPTH.get(toks[close][0], 0)
                if not depth:
                    break
            if close != end - 1:
                break
            start, end = start + 1, end - 1
        last = toks[end - 1]
        return toks[start][2], toks[start][3], last[2], last[3] + len(last[1])


def parse(text: str, start: str, file: str | None) -> list[Any]:
    """The items of a model (``start="model"``) or a property file (``"properties"``), exactly as
    radrv.prism.lark_parser.parse returns them; raises Unparsed where that parser must decide."""
    tokens = tokenize(text, newlines=start == "properties")
    if tokens is None:
        raise Unparsed
    parser = _Parser(tokens, file)
    try:
        return parser.model() if start == "model" else parser.properties()
    except RecursionError:
        raise Unparsed from None
