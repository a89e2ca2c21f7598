"""Whitelist parser: expression strings from spec files into CasADi SX.

Spec content is data, never code: this module tokenises and parses with a
small recursive-descent grammar and builds CasADi ``SX`` directly.  Nothing is
ever passed to ``eval``/``exec``.

Grammar (``^`` and ``**`` are the same right-associative power operator and
bind tighter than unary minus, so ``-x^2 = -(x^2)`` and ``2^-1 = 0.5``)::

    expr    := term (("+" | "-") term)*
    term    := unary (("*" | "/") unary)*
    unary   := ("-" | "+") unary | power
    power   := atom (("^" | "**") unary)?
    atom    := NUMBER | NAME | NAME "(" expr ("," expr)* ")" | "(" expr ")"

``NUMBER`` is a decimal literal with optional exponent (``1``, ``0.5``, ``.5``,
``2e-3``) whose value is a finite double (``1e400`` is an error, not inf).  ``NAME`` must be a declared symbol, the constant ``pi``, or (when
followed by ``(``) one of :data:`FUNCTIONS`.
"""

from __future__ import annotations

import math
import re
from typing import Mapping

import casadi as ca

from ..core.errors import SpecError

__all__ = ["FUNCTIONS", "CONSTANTS", "parse_expression", "free_symbol_names"]

#: The functions an expression may call, with their arity.
FUNCTIONS: dict = {
    "exp": (1, ca.exp),
    "log": (1, ca.log),
    "sqrt": (1, ca.sqrt),
    "sin": (1, ca.sin),
    "cos": (1, ca.cos),
    "tan": (1, ca.tan),
    "tanh": (1, ca.tanh),
    "sinh": (1, ca.sinh),
    "cosh": (1, ca.cosh),
    "atan": (1, ca.atan),
    "abs": (1, ca.fabs),
}

#: Named constants.
CONSTANTS: dict = {"pi": math.pi}

_TOKEN = re.compile(r"""
    (?P<ws>\s+)
  | (?P<number>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)
  | (?P<name>[A-Za-z][A-Za-z0-9_]*)
  | (?P<op>\*\*|[-+*/^(),])
""", re.VERBOSE)

_MAX_LENGTH = 10_000
_MAX_DEPTH = 100


class _Token:
    __slots__ = ("kind", "text", "pos")

    def __init__(self, kind: str, text: str, pos: int):
        self.kind, self.text, self.pos = kind, text, pos


def _tokenize(text: str, parameter: str | None) -> list:
    tokens, pos = [], 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None:
            raise SpecError(f"unexpected character {text[pos]!r}", parameter, text, pos)
        if m.lastgroup != "ws":
            tokens.append(_Token(m.lastgroup, m.group(), pos))
        pos = m.end()
    tokens.append(_Token("end", "", len(text)))
    return tokens


class _Parser:
    def __init__(self, text: str, symbols: Mapping, parameter: str | None):
        self.text, self.symbols, self.parameter = text, symbols, parameter
        self.tokens = _tokenize(text, parameter)
        self.i = 0
        self.depth = 0

    # -- helpers -------------------------------------------------------------
    def peek(self) -> _Token:
        return self.tokens[self.i]

    def advance(self) -> _Token:
        tok = self.tokens[self.i]
        self.i += 1
        return tok

    def error(self, message: str, tok: _Token):
        raise SpecError(message, self.parameter, self.text, tok.pos)

    def expect(self, op: str):
        tok = self.peek()
        if tok.kind == "op" and tok.text == op:
            return self.advance()
        what = "end of expression" if tok.kind == "end" else repr(tok.text)
        self.error(f"expected {op!r}, found {what}", tok)

    def enter(self):
        self.depth += 1
        if self.depth > _MAX_DEPTH:
            self.error("expression nested too deeply", self.peek())

    # -- grammar -------------------------------------------------------------
    def parse(self):
        if self.peek().kind == "end":
            self.error("empty expression", self.peek())
        value = self.expr()
        tok = self.peek()
        if tok.kind != "end":
            self.error(f"unexpected {tok.text!r} after a complete expression", tok)
        return value

    def expr(self):
        value = self.term()
        while self.peek().kind == "op" and self.peek().text in "+-":
            op = self.advance().text
            rhs = self.term()
            value = value + rhs if op == "+" else value - rhs
        return value

    def term(self):
        value = self.unary()
        while self.peek().kind == "op" and self.peek().text in ("*", "/"):
            op = self.advance().text
            rhs = self.unary()
            value = value * rhs if op == "*" else value / rhs
        return value

    def unary(self):
        tok = self.peek()
        if tok.kind == "op" and tok.text in "+-":
            self.advance()
            self.enter()
            operand = self.unary()
            self.depth -= 1
            return -operand if tok.text == "-" else operand
        return self.power()

    def power(self):
        base = self.atom()
        tok = self.peek()
        if tok.kind == "op" and tok.text in ("^", "**"):
            self.advance()
            self.enter()
            exponent = self.unary()
            self.depth -= 1
            return base ** exponent
        return base

    def atom(self):
        tok = self.advance()
        if tok.kind == "number":
            value = float(tok.text)
            if not math.isfinite(value):
                self.error(f"the number {tok.text} overflows double precision (it reads as "
                           f"{value}); every literal must be a finite number", tok)
            return ca.SX(value)
        if tok.kind == "name":
            nxt = self.peek()
            if nxt.kind == "op" and nxt.text == "(":
                return self.call(tok)
            if tok.text in self.symbols:
                return self.symbols[tok.text]
            if tok.text in CONSTANTS:
                return ca.SX(CONSTANTS[tok.text])
            if tok.text in FUNCTIONS:
                self.error(f"function {tok.text!r} must be called with parentheses", tok)
            known = ", ".join(sorted(self.symbols)) or "none"
            self.error(f"unknown symbol {tok.text!r} (declared symbols: {known})", tok)
        if tok.kind == "op" and tok.text == "(":
            self.enter()
            value = self.expr()
            self.depth -= 1
            self.expect(")")
            return value
        what = "end of expression" if tok.kind == "end" else repr(tok.text)
        self.error(f"expected a number, a symbol, a function call or '(', found {what}", tok)

    def call(self, name_tok: _Token):
        if name_tok.text not in FUNCTIONS:
            allowed = ", ".join(sorted(FUNCTIONS))
            self.error(f"unknown function {name_tok.text!r} (allowed: {allowed})", name_tok)
        arity, fn = FUNCTIONS[name_tok.text]
        self.expect("(")
        self.enter()
        args = [self.expr()]
        while self.peek().kind == "op" and self.peek().text == ",":
            self.advance()
            args.append(self.expr())
        self.depth -= 1
        self.expect(")")
        if len(args) != arity:
            self.error(f"{name_tok.text}() takes {arity} argument(s), got {len(args)}", name_tok)
        return fn(*args)


def parse_expression(text: str, symbols: Mapping[str, ca.SX], parameter: str | None = None) -> ca.SX:
    """Parse one expression string into a scalar CasADi SX.

    Parameters
    ----------
    text : str
        The expression, e.g. ``"z2 + eta + u - exp(-z1^2*u)"``.
    symbols : mapping of str to casadi.SX
        The declared symbols the expression may use (scalar SX each).
    parameter : str, optional
        Name of the spec entry, used in error messages (``"plant.b"``).

    Returns
    -------
    casadi.SX
        A 1×1 SX expression.

    Raises
    ------
    SpecError
        Unknown symbol or function, malformed expression, a literal that
        overflows to inf (``1e400``); the message names
        ``parameter`` and shows the position in ``text``.
    """
    if not isinstance(text, str):
        raise SpecError(f"an expression must be a string, got {type(text).__name__}", parameter)
    if len(text) > _MAX_LENGTH:
        raise SpecError(f"expression longer than {_MAX_LENGTH} characters", parameter)
    for name in symbols:
        if name in FUNCTIONS or name in CONSTANTS:
            raise SpecError(f"symbol name {name!r} clashes with a built-in name", parameter)
    return _Parser(text, symbols, parameter).parse()


def free_symbol_names(expr: ca.SX) -> set:
    """Names of the symbols an SX expression depends on."""
    return {s.name() for s in ca.symvar(ca.SX(expr))}
