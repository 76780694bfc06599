"""Tests of the safe expression language (flowgraph.expr).

Ground truth comes from Python itself (``eval`` of text generated *by this
test*, never by the module), from :mod:`math` and from numpy.
"""
from __future__ import annotations

import ast
import re
import math
import pickle
import random

import numpy as np
import pytest

from flowgraph.errors import ExpressionError
from flowgraph.expr import CONSTANTS, FUNCTIONS, MAX_DEPTH, Expression, compile_expression


def ev(source: str, **values):
    return compile_expression(source).evaluate(**values)


def same(a, b) -> bool:
    """Equal value *and* type, treating nan as equal to nan."""
    if type(a) is not type(b):
        return False
    if isinstance(a, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


# --------------------------------------------------------------------------
# Differential tests against Python's own parser and evaluator
# --------------------------------------------------------------------------

_ARITH_OPS = ["+", "-", "*", "/", "//", "%"]
_COMPARE_OPS = ["<", "<=", ">", ">=", "==", "!="]
_LITERALS = ["0", "1", "2", "3", "7", "10", "0.5", "2.5", ".25", "3.", "1e-1", "2E1", "x", "y", "z"]


class _Gen:
    """Random formula text over a grammar *without* forced parentheses, so
    precedence and associativity are exercised.  Exponents are small integers
    and at most two ``**`` appear, so Python's result stays small and real."""

    def __init__(self, rng: random.Random, logic: bool):
        self.rng = rng
        self.logic = logic
        self.pows = 0

    def expr(self, depth: int) -> str:
        r = self.rng
        if depth <= 0:
            return r.choice(_LITERALS)
        kinds = ["arith"] * 6 + ["paren"] * 2 + ["neg", "cmp", "pow"]
        if self.logic:
            kinds += ["boolop", "not", "ifelse", "chain"]
        kind = r.choice(kinds)
        d = depth - 1
        if kind == "arith":
            return f"{self.expr(d)} {r.choice(_ARITH_OPS)} {self.expr(d)}"
        if kind == "paren":
            return f"({self.expr(d)})"
        if kind == "neg":
            return r.choice(["-", "+", "- "]) + self.expr(d)
        if kind == "cmp":
            return f"{self.expr(d)} {r.choice(_COMPARE_OPS)} {self.expr(d)}"
        if kind == "chain":
            return " ".join([self.expr(d), r.choice(_COMPARE_OPS), self.expr(d),
                             r.choice(_COMPARE_OPS), self.expr(d)])
        if kind == "pow":
            if self.pows >= 2:
                return self.expr(d)
            self.pows += 1
            return f"{self.expr(d)} ** {r.choice(['0', '1', '2', '3', '-1', '-2', '(-1)'])}"
        if kind == "boolop":
            return f"{self.expr(d)} {r.choice(['and', 'or'])} {self.expr(d)}"
        if kind == "not":
            # may land in positions Python rejects ('1 + not x'): both must refuse
            return f"not {self.expr(d)}"
        return f"{self.expr(d)} if {self.expr(d)} else {self.expr(d)}"


def _python(text: str, env: dict):
    try:
        return "ok", eval(text, {"__builtins__": {}}, dict(env))  # test-generated text only
    except Exception as exc:  # noqa: BLE001 -- the exception type is the oracle
        return "raise", type(exc)


def _ours(text: str, env: dict):
    expr = compile_expression(text)
    try:
        return "ok", expr.evaluate(**env)
    except Exception as exc:  # noqa: BLE001
        return "raise", type(exc)


def _random_env(rng: random.Random) -> dict:
    pick = lambda: rng.choice([0, 1, -1, 2, 3, -4, 0.0, 0.5, -2.5, 1e-3, 7.25])  # noqa: E731
    return {"x": pick(), "y": pick(), "z": pick()}


@pytest.mark.parametrize("logic", [False, True], ids=["arith", "logic"])
def test_random_formulas_match_python(logic):
    rng = random.Random(20240601 + logic)
    checked = 0
    for _ in range(400):
        text = _Gen(rng, logic).expr(rng.randint(1, 4))
        try:
            ast.parse(text, mode="eval")
        except SyntaxError:
            with pytest.raises(ExpressionError):
                compile_expression(text)
            continue
        for _ in range(3):
            env = _random_env(rng)
            expected, got = _python(text, env), _ours(text, env)
            if expected[0] == "ok":
                assert got[0] == "ok" and same(got[1], expected[1]), (text, env, expected, got)
            else:
                assert got == expected, (text, env, expected, got)
            checked += 1
    assert checked > 600  # most generated texts are valid Python


def test_random_formulas_with_caret_match_python():
    rng = random.Random(7)
    for _ in range(200):
        text = _Gen(rng, False).expr(3)
        env = _random_env(rng)
        expected = _python(text, env)
        got = _ours(text.replace("**", "^"), env)
        if expected[0] == "ok":
            assert got[0] == "ok" and same(got[1], expected[1]), (text, env)
        else:
            assert got == expected, (text, env)


def test_random_array_formulas_match_numpy():
    rng = random.Random(99)
    arrays = {"x": np.array([-2.0, -0.5, 0.0, 1.5, 3.0]),
              "y": np.array([[1.0], [-3.0]]),  # broadcasts against x to (2, 5)
              "z": 2.5}
    for _ in range(200):
        text = _Gen(rng, False).expr(rng.randint(1, 4))
        with np.errstate(all="ignore"):
            expected = _python(text, arrays)
            got = _ours(text, arrays)
        if expected == ("raise", ValueError):
            continue  # chained comparison of arrays: elementwise here, an error in Python
        if expected[0] == "raise":
            assert got == expected, text
            continue
        assert got[0] == "ok", (text, got)
        want, have = expected[1], got[1]
        if isinstance(want, np.ndarray):
            assert isinstance(have, np.ndarray), text
            np.testing.assert_array_equal(have, want, err_msg=text)
        else:
            assert same(have, want), (text, have, want)


# --------------------------------------------------------------------------
# Precedence, associativity, literals
# --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "source, expected",
    [
        ("-2**2", -4),
        ("(-2)**2", 4),
        ("2**3**2", 512),
        ("(2**3)**2", 64),
        ("2^3", 8),
        ("2^3^2", 512),
        ("-2^2", -4),
        ("2*3^2", 18),
        ("2**-1", 0.5),
        ("2**-1**2", 0.5),
        ("2**-1*4", 2.0),
        ("- -2", 2),
        ("+-2", -2),
        ("10 - 3 - 2", 5),
        ("2 / 2 / 4", 0.25),
        ("7 // 2 * 2", 6),
        ("-7 // 2", -4),
        ("-7 % 3", 2),
        ("2 ** 3 % 5", 3),
        ("1 + 2 * 3 - 4 / 2", 5.0),
        ("1 < 2 < 3", True),
        ("1 < 3 < 2", False),
        ("3 > 2 > 1 == 1", True),
        ("1 == 1.0 != 2", True),
        ("1 < 2 == 2 < 1", False),
        ("not 1 == 2", True),
        ("not 0 and 0", 0),
        ("not true or true", True),
        ("true and false or true", True),
        ("0 or 0.0", 0.0),
        ("2 and 3", 3),
        ("1 if 0 else 2 if 1 else 3", 2),
        ("1 + 2 if 0 else 3", 3),
        ("1 if 2 > 1 and 3 > 2 else 0", 1),
        ("[4, 5, 6][1] * 2", 10.0),
        ("[1, 2, 3][-1] ** 2", 9.0),
        ("-[1, 2, 3][0]", -1.0),
        ("2 ** [1, 2, 3][1]", 4.0),
    ],
)
def test_precedence_and_associativity(source, expected):
    assert same(ev(source), expected)


def test_unary_minus_against_power_with_variable():
    assert ev("-x**2", x=3) == -9
    assert ev("-x^2", x=3) == -9
    assert ev("(-x)**2", x=3) == 9


@pytest.mark.parametrize(
    "source, expected",
    [
        ("12", 12),
        ("1.5", 1.5),
        (".5", 0.5),
        ("2.", 2.0),
        ("1e-3", 1e-3),
        ("1E+3", 1000.0),
        ("1.e2", 100.0),
        ("2.5e-1", 0.25),
        ("007", 7),
        ("  1 +\n\t2 ", 3),
    ],
)
def test_numbers(source, expected):
    assert same(ev(source), expected)


def test_constants():
    assert ev("pi") == math.pi and ev("e") == math.e and ev("tau") == math.tau
    assert ev("inf") == math.inf and math.isnan(ev("nan"))
    assert ev("true") is True and ev("false") is False
    assert set(CONSTANTS) >= {"pi", "e", "tau", "inf", "nan", "true", "false"}
    expr = compile_expression("pi * r ** 2")
    assert expr.variables == ("r",)
    assert expr(2.0) == math.pi * 4.0


# --------------------------------------------------------------------------
# Functions
# --------------------------------------------------------------------------

_UNARY = [
    ("sin", math.sin, np.sin, 0.7),
    ("cos", math.cos, np.cos, 0.7),
    ("tan", math.tan, np.tan, 0.7),
    ("asin", math.asin, np.arcsin, 0.3),
    ("acos", math.acos, np.arccos, 0.3),
    ("atan", math.atan, np.arctan, 0.3),
    ("sinh", math.sinh, np.sinh, 0.7),
    ("cosh", math.cosh, np.cosh, 0.7),
    ("tanh", math.tanh, np.tanh, 0.7),
    ("asinh", math.asinh, np.arcsinh, 0.7),
    ("acosh", math.acosh, np.arccosh, 1.7),
    ("atanh", math.atanh, np.arctanh, 0.3),
    ("exp", math.exp, np.exp, 0.7),
    ("log", math.log, np.log, 0.7),
    ("log10", math.log10, np.log10, 0.7),
    ("log2", math.log2, np.log2, 0.7),
    ("sqrt", math.sqrt, np.sqrt, 0.7),
    ("abs", abs, np.abs, -0.7),
    ("floor", math.floor, np.floor, -0.7),
    ("ceil", math.ceil, np.ceil, -0.7),
    ("trunc", math.trunc, np.trunc, -0.7),
    ("round", round, np.round, 2.5),
    ("degrees", math.degrees, np.degrees, 0.7),
    ("radians", math.radians, np.radians, 45.0),
    ("deg", math.degrees, np.degrees, 0.7),
    ("rad", math.radians, np.radians, 45.0),
    ("isnan", math.isnan, np.isnan, 0.7),
    ("isfinite", math.isfinite, np.isfinite, 0.7),
]


@pytest.mark.parametrize("name, math_fn, np_fn, value", _UNARY, ids=[u[0] for u in _UNARY])
def test_unary_function_scalar_and_array(name, math_fn, np_fn, value):
    expr = compile_expression(f"{name}(x)")
    assert same(expr(value), math_fn(value))
    if float(value).is_integer():
        assert same(expr(int(value)), math_fn(int(value)))
    assert same(ev(f"{name}({value!r})"), math_fn(value))  # constant-folded path
    arr = np.array([value, value * 1.1, value * 0.9])
    np.testing.assert_array_equal(expr(arr), np_fn(arr))


def test_two_argument_and_variadic_functions():
    assert ev("log(8, 2)") == math.log(8, 2)
    assert ev("log(x, b)", x=100.0, b=10) == math.log(100.0, 10)
    np.testing.assert_allclose(ev("log(x, 2)", x=np.array([2.0, 8.0])), [1.0, 3.0])
    assert same(ev("round(x, 2)", x=1.23456), 1.23)
    assert same(ev("round(x)", x=2.5), 2) and same(ev("round(x)", x=3.5), 4)
    np.testing.assert_array_equal(ev("round(x, 1)", x=np.array([1.25, 2.36])), np.round([1.25, 2.36], 1))
    assert same(ev("round(x, -1000000000)", x=12345), 0)  # no 10**(10**9) is built
    assert same(ev("atan2(y, x)", y=1.0, x=-1.0), math.atan2(1.0, -1.0))
    np.testing.assert_array_equal(ev("atan2(y, 1)", y=np.array([1.0, -1.0])), np.arctan2([1.0, -1.0], 1))
    assert same(ev("hypot(3, 4)"), 5.0) and same(ev("hypot(x, 2, 6)", x=3), 7.0)
    np.testing.assert_allclose(ev("hypot(x, 4)", x=np.array([3.0, 0.0])), [5.0, 4.0])
    assert same(ev("min(3, x, 2)", x=1), 1) and same(ev("max(3, x, 2)", x=1), 3)
    assert same(ev("min(x)", x=np.array([3.0, -1.0, 2.0])), -1.0)
    assert same(ev("max(x)", x=[3, 7, 2]), 7)
    assert same(ev("min(5)"), 5)
    np.testing.assert_array_equal(ev("max(x, 0)", x=np.array([-1.0, 2.0])), [0.0, 2.0])
    np.testing.assert_array_equal(ev("min(x, y, 1)", x=np.array([3.0, -1.0]), y=0.5), [0.5, -1.0])
    assert same(ev("clip(x, 0, 1)", x=2.0), 1) and same(ev("clip(x, 0, 1)", x=0.5), 0.5)
    np.testing.assert_array_equal(ev("clip(x, lo, 1)", x=np.array([-2.0, 0.5, 3.0]), lo=0), [0.0, 0.5, 1.0])
    assert same(ev("sign(x)", x=-2.5), -1.0) and same(ev("sign(x)", x=0), 0) and same(ev("sign(7)"), 1)
    assert math.isnan(ev("sign(nan)"))
    np.testing.assert_array_equal(ev("sign(x)", x=np.array([-3.0, 0.0, 2.0])), [-1.0, 0.0, 1.0])
    assert same(ev("where(x > 0, 1, 2)", x=-1), 2)
    np.testing.assert_array_equal(ev("where(x > 0, x, 0)", x=np.array([-1.0, 2.0])), [0.0, 2.0])


def test_array_functions():
    v = np.array([3.0, 4.0, 12.0])
    assert same(ev("sum(v)", v=v), 19.0)
    assert same(ev("mean(v)", v=v), float(np.mean(v)))
    assert same(ev("sum([1, 2, 3])"), 6.0)
    assert same(ev("norm(v)", v=v), 13.0)
    assert same(ev("norm([3, 4])"), 5.0)
    assert same(ev("norm(-2)"), 2.0)
    np.testing.assert_allclose(ev("norm(m)", m=np.array([[3.0, 4.0], [6.0, 8.0]])), [5.0, 10.0])
    assert same(ev("len(v)", v=v), 3)
    assert same(ev("dot(a, b)", a=[1.0, 2.0, 3.0], b=[4.0, 5.0, 6.0]), float(np.dot([1, 2, 3], [4, 5, 6])))
    assert same(ev("dot(2, 3)"), 6)
    np.testing.assert_array_equal(ev("cross(a, b)", a=[1.0, 0, 0], b=[0, 1.0, 0]), [0.0, 0.0, 1.0])
    a, b = np.array([[1.0, 2, 3], [0, 1, 0]]), np.array([4.0, 5, 6])
    np.testing.assert_array_equal(ev("cross(a, b)", a=a, b=b), np.cross(a, b))
    np.testing.assert_allclose(ev("dot(a, b)", a=a, b=b), a @ b)
    with pytest.raises(ValueError, match="3-vectors"):
        ev("cross([1, 2], [3, 4])")
    with pytest.raises(ValueError, match="same length"):
        ev("dot(a, b)", a=[1.0, 2.0], b=[1.0, 2.0, 3.0])


def test_function_table():
    required = ("sin cos tan asin acos atan atan2 sinh cosh tanh exp log log10 log2 sqrt abs "
                "floor ceil round min max clip hypot degrees radians sign where sum mean norm "
                "len dot cross").split()
    assert set(required) <= set(FUNCTIONS)
    for name, fn in FUNCTIONS.items():
        assert callable(fn)
        assert fn.__doc__ and fn.__doc__.startswith(name if name not in ("deg", "rad") else "")


def test_math_domain_errors_propagate():
    with pytest.raises(ValueError):
        ev("sqrt(x)", x=-1.0)
    with pytest.raises(ValueError):
        ev("log(0)")
    with pytest.raises(ValueError, match="fractional power"):
        ev("x ** 0.5", x=-4.0)
    with pytest.raises(ValueError, match="fractional power"):
        ev("(-8) ** (1/3)")
    with np.errstate(invalid="ignore"):
        assert np.isnan(ev("sqrt(x)", x=np.array([-1.0]))[0])


# --------------------------------------------------------------------------
# Arrays, lists, indexing, logic
# --------------------------------------------------------------------------


def test_broadcasting():
    x = np.arange(3.0)
    y = np.array([[10.0], [20.0]])
    np.testing.assert_array_equal(ev("x + y", x=x, y=y), x + y)
    np.testing.assert_array_equal(ev("x * 2 - 1", x=x), x * 2 - 1)
    np.testing.assert_array_equal(ev("1 - x", x=x), 1 - x)
    np.testing.assert_array_equal(ev("2 ** x", x=x), 2 ** x)
    np.testing.assert_array_equal(ev("x ^ 2", x=x), x ** 2)
    np.testing.assert_array_equal(ev("sin(x) * y", x=x, y=y), np.sin(x) * y)
    np.testing.assert_array_equal(ev("x // 2 + x % 2", x=x), x // 2 + x % 2)
    np.testing.assert_array_equal(ev("-x", x=x), -x)
    np.testing.assert_array_equal(ev("x < 1", x=x), x < 1)
    np.testing.assert_array_equal(ev("x + [1, 2, 3]", x=x), x + [1, 2, 3])
    np.testing.assert_array_equal(ev("a + b + c + d", a=x, b=1, c=y, d=2.0), x + 1 + y + 2.0)


def test_list_literals():
    arr = ev("[1, 2, 3]")
    assert isinstance(arr, np.ndarray) and arr.dtype == float
    np.testing.assert_array_equal(arr, [1.0, 2.0, 3.0])
    assert ev("[]").shape == (0,)
    assert ev("[1, 2,]").shape == (2,)
    np.testing.assert_array_equal(ev("[[1, 2], [3, 4]]"), [[1.0, 2.0], [3.0, 4.0]])
    np.testing.assert_array_equal(ev("[x, 2 * x, true]", x=3), [3.0, 6.0, 1.0])
    np.testing.assert_array_equal(ev("[1, 2] * 3"), [3.0, 6.0])  # elementwise, not repetition


def test_constant_arrays_are_read_only():
    arr = ev("[1, 2, 3]")
    with pytest.raises(ValueError):
        arr[0] = 5.0
    np.testing.assert_array_equal(ev("[1, 2, 3]"), [1.0, 2.0, 3.0])


def test_indexing():
    a = np.array([10.0, 20.0, 30.0])
    assert same(ev("a[0]", a=a), 10.0)
    assert same(ev("a[-1]", a=a), 30.0)
    assert same(ev("a[i]", a=a, i=1), 20.0)
    assert same(ev("a[i + 1]", a=a, i=0.0), 20.0)  # integral float index
    assert same(ev("a[1]", a=[4, 5, 6]), 5)  # list input
    assert same(ev("m[1][0]", m=[[1, 2], [3, 4]]), 3)
    assert same(ev("[1, 2, 3][1]"), 2.0)
    np.testing.assert_array_equal(ev("m[0]", m=np.eye(2)), [1.0, 0.0])
    np.testing.assert_array_equal(ev("a[[0, 2]]", a=a), [10.0, 30.0])
    with pytest.raises(IndexError):
        ev("a[3]", a=a)
    with pytest.raises(IndexError):
        ev("a[-4]", a=a)
    with pytest.raises(TypeError, match="integer"):
        ev("a[1.5]", a=a)
    with pytest.raises(TypeError, match="integer"):
        ev("a[true]", a=a)
    with pytest.raises(TypeError):
        ev("x[0]", x=1.0)


def test_if_else_elementwise_and_lazy():
    x = np.array([-2.0, 0.0, 3.0])
    np.testing.assert_array_equal(ev("x if x > 0 else -x", x=x), np.abs(x))
    np.testing.assert_array_equal(ev("1 if x > 0 else 0", x=x), [0, 0, 1])
    assert ev("x if x > 0 else -x", x=-2.0) == 2.0
    # scalar conditions evaluate only the chosen branch
    assert ev("1 if c else 1 / 0", c=1) == 1
    assert ev("1 / 0 if c else 2", c=0) == 2
    assert ev("1 if true else 1 / 0") == 1


def test_boolean_operators():
    a, b = np.array([True, True, False]), np.array([1.0, 0.0, 0.0])
    np.testing.assert_array_equal(ev("a and b", a=a, b=b), np.logical_and(a, b))
    np.testing.assert_array_equal(ev("a or b", a=a, b=b), np.logical_or(a, b))
    np.testing.assert_array_equal(ev("not a", a=a), np.logical_not(a))
    np.testing.assert_array_equal(ev("true and b", b=b), np.logical_and(True, b))
    np.testing.assert_array_equal(ev("x > 0 and x < 2", x=np.array([-1.0, 1.0, 3.0])), [False, True, False])
    # scalars: Python semantics, short-circuit
    assert same(ev("x and y", x=0, y=5), 0) and same(ev("x or y", x=0, y=5), 5)
    assert same(ev("not x", x=0.0), True)
    assert same(ev("x != 0 and 1 / x > 0", x=0), False)
    assert same(ev("x == 0 or 1 / x > 0", x=0), True)


def test_chained_comparison_on_arrays():
    x = np.array([-1.0, 0.5, 2.0])
    np.testing.assert_array_equal(ev("0 < x < 1", x=x), [False, True, False])
    np.testing.assert_array_equal(ev("0 < x <= 2 < 3", x=x), [False, True, True])
    np.testing.assert_array_equal(ev("0 < x < 1 < 0", x=x), [False, False, False])
    assert same(ev("0 < x < 1", x=0.5), True)
    assert same(ev("0 < x < 1 / 0", x=-1), False)  # short-circuits like Python


# --------------------------------------------------------------------------
# Variables, evaluate, calling conventions
# --------------------------------------------------------------------------


def test_variables_order_and_dedup():
    assert compile_expression("y + x * y - z").variables == ("y", "x", "z")
    assert compile_expression("b if a else b").variables == ("b", "a")
    assert compile_expression("sin(t) + pi + e").variables == ("t",)
    assert compile_expression("3 * 4").variables == ()
    assert compile_expression("_a1 + B_2").variables == ("_a1", "B_2")


def test_evaluate_by_name():
    expr = compile_expression("x - y")
    assert expr.evaluate(x=5, y=2) == 3
    assert expr.evaluate(y=2, x=5, unused=1) == 3  # extra names are ignored
    with pytest.raises(ExpressionError) as info:
        expr.evaluate(x=1)
    assert "'y'" in info.value.message and info.value.offset == 4
    with pytest.raises(ExpressionError) as info:
        compile_expression("a + self * b").evaluate(self=1)  # 'self' is an ordinary name
    assert "'a'" in info.value.message and "'b'" in info.value.message
    assert compile_expression("self + 1").evaluate(self=1) == 2


@pytest.mark.parametrize(
    "source, args",
    [("7", ()), ("x + 1", (2.0,)), ("x * y + 1", (2.0, 3.0)), ("a * b - c", (1, 2, 3)),
     ("a + b * c - d / f", (1.0, 2.0, 3.0, 4.0, 8.0))],
)
def test_fn_takes_positional_arguments(source, args):
    expr = compile_expression(source)
    assert isinstance(expr, Expression) and expr.source == source
    assert len(expr.variables) == len(args)
    expected = eval(source, {"__builtins__": {}}, dict(zip(expr.variables, args)))
    assert same(expr.fn(*args), expected)
    assert same(expr(*args), expected)
    with pytest.raises(TypeError):
        expr(*args, 1)


def test_fn_arity_is_fixed_for_few_variables():
    with pytest.raises(TypeError):
        compile_expression("x + y").fn(1, 2, 3)
    with pytest.raises(TypeError):
        compile_expression("x + 1").fn()


@pytest.mark.parametrize(
    "source",
    ["x", "-x", "x + 1", "2 * x", "x * x", "sin(x)", "sin(x) * 2", "2 - cos(x)",
     "clip(x, 0, 1)", "x[0] if x[0] else 1", "y - x", "x * y", "z - y + x", "(a + b) * c",
     "y", "b", "d * 2"],
)
def test_every_shape_coerces_lists(source):
    # Each compiled shape checks its arguments: lists become arrays.
    expr = compile_expression(source)
    values = {name: [1.0, 2.0] for name in expr.variables}
    expected = eval(source.replace("clip(x, 0, 1)", "np.clip(x, 0, 1)")
                    .replace("sin", "np.sin").replace("cos", "np.cos"),
                    {"np": np}, {n: np.array(v) for n, v in values.items()})
    result = expr(*values.values())
    assert isinstance(result, (np.ndarray, float))
    np.testing.assert_array_equal(result, expected)


def test_variable_values_are_normalised():
    assert same(ev("x + x", x=[1, 2]).tolist(), [2, 4])  # no list concatenation
    assert same(ev("x", x=(1.0, 2.0)).tolist(), [1.0, 2.0])
    assert same(ev("x + 1", x=np.float64(1.5)), 2.5)
    assert same(ev("x * 2", x=np.int32(3)), 6)
    assert same(ev("not x", x=np.bool_(False)), True)
    assert same(ev("x + 1", x=np.array(2.0)), 3.0)  # 0-d array
    for bad in ("ab", b"ab", None, 1 + 2j, {"a": 1}, np.array(["a"]), [None]):
        with pytest.raises(TypeError):
            ev("x * 3", x=bad)
        with pytest.raises(TypeError):
            compile_expression("x * y * z + w").fn(1, 2, 3, bad)


def test_scalar_results_are_python_types():
    for source, values, kind in [
        ("x + 1", {"x": np.float64(1.0)}, float),
        ("x * y", {"x": 2, "y": 3}, int),
        ("x < 1", {"x": 0.5}, bool),
        ("sin(x)", {"x": 1}, float),
        ("floor(x)", {"x": 2.5}, int),
        ("sum(x)", {"x": np.arange(3)}, int),
        ("mean([1, 2])", {}, float),
        ("norm(x)", {"x": np.array([3.0, 4.0])}, float),
        ("dot(x, x)", {"x": np.array([1.0, 2.0])}, float),
        ("max(x)", {"x": np.array([1, 5])}, int),
        ("x[0]", {"x": np.array([1.5])}, float),
        ("x[0] > 1", {"x": np.array([1.5])}, bool),
        ("len(x)", {"x": np.zeros(4)}, int),
        ("true", {}, bool),
        ("abs(x)", {"x": -3}, int),
    ]:
        result = ev(source, **values)
        assert type(result) is kind, (source, type(result))


def test_pickle_round_trip():
    expr = pickle.loads(pickle.dumps(compile_expression("x * y + 1")))
    assert expr.variables == ("x", "y") and expr(2, 3) == 7
    assert repr(expr) == "Expression('x * y + 1')"


# --------------------------------------------------------------------------
# Constant folding and run-time errors
# --------------------------------------------------------------------------


def test_constant_folding():
    expr = compile_expression("2 * pi * 3 + sin(0)")
    assert expr.variables == () and expr.fn() == 2 * math.pi * 3
    assert compile_expression("x * (2 + 3)")(2) == 10


def test_runtime_errors_propagate_and_are_not_compile_errors():
    expr = compile_expression("1 / 0")  # compiles fine
    with pytest.raises(ZeroDivisionError):
        expr()
    with pytest.raises(ZeroDivisionError):
        ev("x / y", x=1.0, y=0.0)
    with pytest.raises(ZeroDivisionError):
        ev("x % 0", x=1)
    with pytest.raises(ZeroDivisionError):
        ev("x // 0.0", x=1.0)


def test_huge_powers_do_not_hang():
    with pytest.raises(OverflowError):
        ev("9 ** 9 ** 9")
    with pytest.raises(OverflowError):
        ev("x ** y", x=10, y=10 ** 9)
    assert ev("2 ** 100") == 2 ** 100  # exact while small
    assert ev("(-1) ** (10 ** 9)") == 1


# --------------------------------------------------------------------------
# Errors: offsets and messages
# --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "source, offset, message",
    [
        ("", 0, "empty expression"),
        ("   ", 0, "empty expression"),
        ("x.y", 1, "unexpected '.'"),
        ("sin(x).real", 6, "unexpected '.'"),
        ("(x.y)", 2, "unexpected '.'"),
        ("'a'", 0, "strings are not supported"),
        ('x + "a"', 4, "strings are not supported"),
        ("x; y", 1, "unexpected character ';'"),
        ("x = 1", 2, "unexpected '='"),
        ("x @ y", 2, "unexpected character '@'"),
        ("x & y", 2, "unexpected character '&'"),
        ("(1 + 2", 6, "expected ')'"),
        ("(1 + 2 ", 6, "expected ')'"),
        ("(1 2)", 3, "expected ')'"),
        ("[1, 2", 5, "expected ']'"),
        ("a[1", 3, "expected ']'"),
        ("a[1, 2]", 3, "expected ']'"),
        ("sin(1 2)", 6, "expected ')'"),
        ("sin(x=1)", 5, "keyword arguments are not supported"),
        ("1 +", 3, "unexpected end of expression"),
        ("* 2", 0, "unexpected '*'"),
        ("2 ** * 3", 5, "unexpected '*'"),
        ("1 2", 2, "unexpected number '2'"),
        ("x y", 2, "unexpected name 'y'"),
        ("a, b", 1, "unexpected ','"),
        (")", 0, "unexpected ')'"),
        ("x if y", 6, "expected 'else'"),
        ("else", 0, "unexpected 'else'"),
        ("a == not b", 5, "unexpected 'not'"),
        ("-not a", 1, "unexpected 'not'"),
        ("1e", 0, "invalid number"),
        ("1.2.3", 0, "invalid number"),
        ("2x", 0, "invalid number"),
        ("1_000", 0, "invalid number"),
        ("0x1f", 0, "invalid number"),
        ("x + α", 4, "unexpected character 'α'"),
        ("sin(1, 2)", 0, "sin() takes exactly 1 argument (2 given)"),
        ("1 + atan2(1)", 4, "atan2() takes exactly 2 arguments (1 given)"),
        ("clip(1, 2)", 0, "clip() takes exactly 3 arguments"),
        ("log(1, 2, 3)", 0, "log() takes 1 to 2 arguments"),
        ("max()", 0, "max() takes at least 1 argument"),
        ("x + sni(x)", 4, "unknown function 'sni'; did you mean 'sin'"),
        ("sqr(2)", 0, "did you mean 'sqrt'"),
        ("foo(1)", 0, "unknown function 'foo'"),
        ("x(1)", 0, "unknown function 'x'"),
        ("pi(2)", 0, "'pi' is a constant, not a function"),
        ("sin + 1", 0, "'sin' is a function"),
        ("(x)(1)", 3, "unexpected '('"),
        ("a[0](1)", 4, "unexpected '('"),
        ("2(3)", 1, "unexpected '('"),
        ("True", 0, "'True' is not supported; use 'true'"),
        ("x is None", 2, "'is' is not supported"),
        ("x in y", 2, "'in' is not supported"),
        ("lambda: 1", 0, "'lambda' is not supported"),
        ("[x for x in y]", 3, "'for' is not supported"),
        ("import os", 0, "'import' is not supported"),
        ("__import__('os')", 0, "names starting with '__'"),
        ("x + __class__", 4, "names starting with '__'"),
        ("pi = 3", 3, "unexpected '='"),
        ("{1}", 0, "unexpected character '{'"),
        ("x[:1]", 2, "unexpected character ':'"),
    ],
)
def test_errors(source, offset, message):
    with pytest.raises(ExpressionError) as info:
        compile_expression(source)
    err = info.value
    assert message in err.message
    assert err.offset == offset
    assert err.source == source
    assert f"column {offset + 1}" in str(err)


def test_non_string_source():
    with pytest.raises(ExpressionError, match="must be a string"):
        compile_expression(5)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "source",
    ["(" * 150 + "1" + ")" * 150,
     "-" * 150 + "x",
     "not " * 150 + "x",
     "x + (" * 150 + "x" + ")" * 150,
     "2" + "**2" * 150,
     "sin(" * 150 + "x" + ")" * 150,
     "[" * 150 + "]" * 150,
     "x" + "[0]" * 150],
    ids=["parens", "minus", "not", "nested sum", "pow", "calls", "lists", "index"],
)
def test_deep_nesting_is_refused(source):
    with pytest.raises(ExpressionError, match="nested too deeply"):
        compile_expression(source)


def test_a_flat_chain_is_one_level_deep_whatever_its_length():
    """The depth limit counts nesting, not terms: a sum of 5,000 terms is fine (and evaluated left to right)."""
    assert ev(" + ".join(["x"] * 5000), x=1) == 5000
    assert ev(" - ".join(["x"] * 101), x=1) == -99
    assert ev(" * ".join(["2"] * 101) + " / x", x=2) == 2 ** 100
    terms = " + ".join(f"{0.1 * i!r}" for i in range(1, 300))
    assert ev(terms) == sum(0.1 * i for i in range(1, 300))          # the same order, so the same rounding


def test_nesting_below_the_limit_is_fine():
    depth = MAX_DEPTH - 5
    assert ev("(" * depth + "x" + ")" * depth, x=2) == 2
    assert ev("+".join(["x"] * (MAX_DEPTH - 5)), x=1) == MAX_DEPTH - 5
    assert ev("-" * (MAX_DEPTH - 5) + "x", x=1) == -1


# --------------------------------------------------------------------------
# Safety
# --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "source",
    ["x.__class__", "x.real", "().__class__", "__import__('os').system('true')",
     "eval('1')", "exec('1')", "open('f')", "getattr(x, 'y')", "globals()", "__builtins__",
     "x(1)", "f(x)(y)", "lambda x: x", "'a' * 10", "x if True else y",
     "print(1)", "type(x)", "x.__dict__", "[].append(1)", "x[0].imag"],
)
def test_unsafe_constructs_are_refused(source):
    with pytest.raises(ExpressionError):
        compile_expression(source)


def test_formula_text_never_reaches_generated_python():
    """A formula compiles to Python source made only of generated names (v0 k0 f0 ...) and fixed
    operators: none of the formula's own text (names, numbers, functions) is in it."""
    from flowgraph import expr as X

    X._SHAPES.clear()
    expr = compile_expression("secret_name * 12345.5 + sqrt(other_var) if secret_name > 0 "
                              "else [1, 2][0] - (a < b < c) + abs(-secret_name) ** 2")
    assert expr(2, 4, 1, 2, 3) == 2 * 12345.5 + 2.0
    sources = "\n".join(X._SHAPES)
    assert sources
    for word in ("secret_name", "other_var", "12345", "sqrt", "abs", "**"):
        assert word not in sources
    for word in re.findall(r"[A-Za-z_][A-Za-z_0-9]*", sources):
        assert word in X._GENERATED_WORDS or re.fullmatch(r"[vkf][0-9]+", word), word


def test_generated_source_is_checked_before_it_is_compiled(monkeypatch):
    from flowgraph import expr as X

    with pytest.raises(AssertionError):
        X._maker("def make(S, C, k, f):\n    import os\n")
