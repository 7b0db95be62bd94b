"""PRISM's tokens, by one compiled regular expression: the lexical part of prism.lark, for the fast parser.

A token is (kind, text, line, column). Kinds: the text itself for symbols and for the grammar's
keywords, "IDENT", "PRIMED" (``x'``), "NUMBER", "STRING", "NL" (a newline that ends a property)
and "EOF". Any other character makes the input one this tokenizer does not read (``None``): the
lark parser then reports it.
"""

from __future__ import annotations

import re

Token = tuple[str, str, int, int]

# the words prism.lark spells out; a word that is one of them is never an IDENT here (lark's lexer
# reads it as the keyword wherever its parser state could take that keyword, so the fast parser
# leaves every such use to lark)
KEYWORDS = frozenset({
    "dtmc", "probabilistic", "mdp", "nondeterministic", "ctmc", "stochastic", "pta", "const", "int",
    "double", "bool", "formula", "label", "global", "init", "endinit", "module", "endmodule",
    "rewards", "endrewards", "true", "false", "min", "max", "floor", "ceil", "round", "pow", "mod",
    "log", "Pmin", "Pmax", "P", "Rmin", "Rmax", "R", "S", "F", "G", "X", "U", "C", "I",
})

_TOKEN = re.compile(
    r"(?P<skip>[ \t\f\r]+|//[^\n]*)"
    r"|(?P<NL>\n)"
    r"|(?P<PRIMED>[A-Za-z_][A-Za-z0-9_]*')"
    r"|(?P<IDENT>[A-Za-z_][A-Za-z0-9_]*)"
    r"|(?P<NUMBER>\d+(?:\.\d+)?(?:[eE][+-]?\d+)?)"
    r'|(?P<STRING>"(?:[^"\\\n]|\\.)*")'
    r"|(?P<symbol><=>|=>|<=|>=|!=|->|\.\.|[-+*/^<>=!&|?:;,()\[\]{}])"
    r"|(?P<other>.)"
)
_OPEN, _CLOSE = frozenset("([{"), frozenset(")]}")


def tokenize(text: str, newlines: bool) -> list[Token] | None:
    """The tokens of ``text``, ending with EOF; None at a character no token starts with.

    With ``newlines`` (property files) a newline outside brackets is an NL token, as lark's
    post-lexer keeps it; elsewhere, and in models, newlines are dropped."""
    out: list[Token] = []
    line, line_start, depth = 1, 0, 0
    for m in _TOKEN.finditer(text):
        kind = m.lastgroup
        if kind == "skip":
            continue
        start = m.start()
        if kind == "NL":
            if newlines and not depth:
                out.append(("NL", "\n", line, start - line_start + 1))
            line, line_start = line + 1, start + 1
            continue
        value = m.group()
        if kind == "symbol":
            kind = value
            if value in _OPEN:
                depth += 1
            elif value in _CLOSE and depth:
                depth -= 1
        elif kind == "IDENT" and value in KEYWORDS:
            kind = value
        elif kind == "other":
            return None
        out.append((kind, value, line, start - line_start + 1))  # type: ignore[arg-type]
    out.append(("EOF", "", line, len(text) - line_start + 1))
    return out
