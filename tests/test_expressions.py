"""Whitelist parser: values against Python's math (independent), precedence, rejections."""

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nmpnn_design.core.errors import SpecError
from nmpnn_design.model.expressions import FUNCTIONS, parse_expression

NAMES = ("z1", "z2", "eta", "u")


@pytest.fixture(scope="module")
def symbols():
    return {n: ca.SX.sym(n) for n in NAMES}


def evaluate(expr, symbols, values):
    fn = ca.Function("f", [symbols[n] for n in NAMES], [expr])
    return float(fn(*[values[n] for n in NAMES]))


@pytest.mark.parametrize("text, reference", [
    ("z2 + eta + u - exp(-z1^2*u)", lambda z1, z2, eta, u: z2 + eta + u - math.exp(-z1 ** 2 * u)),
    ("z2 + eta + u - exp(-z1^2)*u", lambda z1, z2, eta, u: z2 + eta + u - math.exp(-z1 ** 2) * u),
    ("z1 + 0.8*eta + 0.1*z1^2 + eta^2", lambda z1, z2, eta, u: z1 + 0.8 * eta + 0.1 * z1 ** 2 + eta ** 2),
    ("-z1^2", lambda z1, z2, eta, u: -(z1 ** 2)),
    ("2^-1 + 2**3**2", lambda z1, z2, eta, u: 0.5 + 512.0),
    ("z1/z2/u", lambda z1, z2, eta, u: (z1 / z2) / u),
    ("z1 - z2 - u", lambda z1, z2, eta, u: (z1 - z2) - u),
    ("--z1 + +z2", lambda z1, z2, eta, u: z1 + z2),
    ("sqrt(abs(z1)) * tanh(u) + atan(eta) - sin(z2)*cos(u) + tan(0.3)",
     lambda z1, z2, eta, u: math.sqrt(abs(z1)) * math.tanh(u) + math.atan(eta)
     - math.sin(z2) * math.cos(u) + math.tan(0.3)),
    ("log(1 + z1^2) + sinh(eta) - cosh(u) + pi", lambda z1, z2, eta, u: math.log(1 + z1 ** 2)
     + math.sinh(eta) - math.cosh(u) + math.pi),
    ("1.5e-2 * .5 * 3.", lambda z1, z2, eta, u: 1.5e-2 * 0.5 * 3.0),
])
def test_values_match_python_math(symbols, text, reference):
    rng = np.random.default_rng(1)
    expr = parse_expression(text, symbols)
    for _ in range(20):
        vals = dict(zip(NAMES, rng.uniform(0.2, 1.5, size=4)))
        assert evaluate(expr, symbols, vals) == pytest.approx(reference(**vals), rel=1e-13, abs=1e-13)


@pytest.mark.parametrize("text, message, position", [
    ("__import__('os')", "unexpected character '_'", 0),
    ("z1.__class__", "unexpected character '.'", 2),
    ("foo + 1", "unknown symbol 'foo'", 0),
    ("1 +", "found end of expression", 3),
    ("bar(z1)", "unknown function 'bar'", 0),
    ("exp z1", "must be called with parentheses", 0),
    ("(z1 + 2", "expected ')'", 7),
    ("z1 z2", "unexpected 'z2'", 3),
    ("", "empty expression", 0),
    ("exp(z1, z2)", "takes 1 argument", 0),
    ("z1 ; u", "unexpected character ';'", 3),
    ("eval(z1)", "unknown function 'eval'", 0),
])
def test_rejections_name_parameter_and_position(symbols, text, message, position):
    with pytest.raises(SpecError) as info:
        parse_expression(text, symbols, "plant.b")
    err = info.value
    assert message in str(err)
    assert err.parameter == "plant.b"
    assert err.position == position
    assert "plant.b" in str(err)


def test_non_string_is_rejected(symbols):
    with pytest.raises(SpecError, match="must be a string"):
        parse_expression(3.0, symbols, "model.bhat")


def test_deep_nesting_is_an_error_not_a_crash(symbols):
    with pytest.raises(SpecError, match="nested too deeply"):
        parse_expression("(" * 500 + "z1" + ")" * 500, symbols)
    with pytest.raises(SpecError, match="nested too deeply"):
        parse_expression("-" * 500 + "z1", symbols)


def test_function_names_cannot_be_symbols():
    with pytest.raises(SpecError, match="clashes"):
        parse_expression("exp", {"exp": ca.SX.sym("exp")})


ALPHABET = st.sampled_from(list("z12etau+-*/^(),. _'\"[]{}#!@$%&=<>?:;~`\\") +
                           ["exp", "log", "**", "__", "os", "import", " ", "1e", "nan", "inf"])


@settings(max_examples=400, deadline=None)
@given(st.lists(ALPHABET, max_size=25).map("".join))
def test_random_strings_raise_only_spec_errors(text):
    syms = {n: ca.SX.sym(n) for n in NAMES}
    try:
        expr = parse_expression(text, syms, "plant.b")
    except SpecError:
        return
    assert isinstance(expr, ca.SX) and expr.numel() == 1


def test_whitelist_is_the_documented_one():
    assert set(FUNCTIONS) == {"exp", "log", "sqrt", "sin", "cos", "tan", "tanh", "sinh", "cosh",
                              "atan", "abs"}
