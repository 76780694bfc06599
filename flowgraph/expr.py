"""A small, safe math language for ``core.expression`` nodes.

Graph files are untrusted, so formula text is never handed to Python's ``eval``,
``exec`` or ``compile``.  Instead a formula goes through three stages:

1. a tokenizer (one regular expression, ASCII only);
2. a Pratt (precedence-climbing) parser that builds a small syntax tree and
   rejects everything outside the grammar below with an
   :class:`~flowgraph.errors.ExpressionError` carrying the 0-based offset;
3. a compiler that folds constant sub-trees and writes the tree as the source of one
   small Python function.  That source is made only of the compiler's own words:
   variables are the parameters ``v0 v1 ...``, constants ``k0 ...`` and functions
   ``f0 ...`` are bound from tuples, operators are fixed spellings; it is checked
   for anything else before Python compiles it, once per *shape* (``x * 2`` and
   ``y * 7`` share one).  A formula then runs as one Python frame, not a closure
   per operator.  :attr:`Expression.fn` is that function.

The only things a formula can reach are the operators below, the functions in
:data:`FUNCTIONS` and the constants in :data:`CONSTANTS`; there is no attribute
access, no strings, no assignment and no way to call anything else.

Grammar (lowest precedence first; operators as in Python)::

    expression := disjunction ['if' disjunction 'else' expression]
    disjunction:= conjunction ('or' conjunction)*
    conjunction:= inversion ('and' inversion)*
    inversion  := 'not' inversion | comparison
    comparison := sum (('<' | '<=' | '>' | '>=' | '==' | '!=') sum)*
    sum        := term (('+' | '-') term)*
    term       := factor (('*' | '/' | '//' | '%') factor)*
    factor     := ('+' | '-') factor | power
    power      := primary [('**' | '^') factor]
    primary    := atom ('[' expression ']')*
    atom       := NUMBER | NAME | NAME '(' [items] ')' | '(' expression ')'
                | '[' [items] ']'
    items      := expression (',' expression)* [',']
    NUMBER     := 12 | 1.5 | .5 | 2. | 1e-3 | 2.5E+4      (ints stay ints)
    NAME       := [A-Za-z_][A-Za-z0-9_]*

Semantics:

* ``**`` is right-associative and binds tighter than a unary minus on its
  left: ``-x**2 == -(x**2)``, ``2**3**2 == 2**9``, ``2**-1 == 0.5``.
* ``^`` is a synonym of ``**`` (as in Grasshopper), *not* Python's bitwise
  xor, and has the precedence of ``**``: ``2^3 == 8``.
* Comparisons chain like Python's: ``0 < x < 1`` means ``0 < x and x < 1``
  with ``x`` evaluated once.
* Any value may be a number, a boolean or a numpy array; operators and
  functions broadcast elementwise over arrays.  Python lists/tuples given as
  variable values are converted to arrays, so ``x + x`` never concatenates;
  strings, ``None`` and other objects are rejected with :class:`TypeError`.
* ``and`` / ``or`` / ``not`` and ``a if c else b`` behave like Python on
  scalars (short-circuit; ``and``/``or`` return the deciding operand).  When
  an operand or the condition is an array they work elementwise
  (``np.logical_and``/``np.logical_or``/``np.logical_not``/``np.where``) and
  then both sides are evaluated.  ``where(c, a, b)`` is the eager function form.
* ``[1, 2, 3]`` is a float numpy array; ``a[i]`` indexes an array (negative
  indices count from the end; an integral float index is accepted).
  Constant arrays are read-only, as they are shared by every evaluation.
* Scalars are computed with plain Python operators and the :mod:`math`
  module, so scalar results are Python ``int``/``float``/``bool``, never
  numpy scalars.  Runtime errors (``ZeroDivisionError``, ``math domain error``
  for ``sqrt(-1)`` or a negative number to a fractional power,
  ``IndexError``...) propagate as ordinary Python exceptions.  On arrays numpy
  rules apply (``nan``/``inf`` plus a warning).
* Integer powers whose result would exceed about 4096 bits are computed in
  floating point (and overflow), so ``9**9**9`` cannot hang the engine.
* Constants (:data:`CONSTANTS`): ``pi e tau inf nan true false``.  Constant
  and function names, Python keywords and names starting with ``__`` cannot
  be used as variables.
* Functions (:data:`FUNCTIONS`, each with a one-line docstring)::

    sin cos tan asin acos atan atan2(y, x) sinh cosh tanh asinh acosh atanh
    exp log(x[, base]) log10 log2 sqrt abs floor ceil trunc round(x[, ndigits])
    degrees radians deg rad sign hypot(x, y, ...) min(...) max(...)
    clip(x, lo, hi) where(c, a, b) sum mean norm len dot cross isnan isfinite

  ``min``/``max`` of one array reduce it, of several values work
  elementwise.  ``dot``, ``norm`` and ``cross`` work on the last axis, so an
  ``(n, 3)`` array is a list of vectors (for plain vectors this is the usual
  dot product / Euclidean norm / cross product of 3-vectors).
* Syntax trees are limited to :data:`MAX_DEPTH` nested levels.

Usage::

    >>> e = compile_expression("x * y + 1")
    >>> e.variables
    ('x', 'y')
    >>> e(2, 3), e.evaluate(x=2, y=3), e.fn(2, 3)
    (7, 7, 7)
"""
from __future__ import annotations

import difflib
import functools
import keyword
import math
import numbers
import operator
import re
from typing import Any, Callable

import numpy as np

from flowgraph.errors import ExpressionError

__all__ = ["CONSTANTS", "FUNCTIONS", "MAX_DEPTH", "Expression", "compile_expression"]

#: Maximum nesting depth of a formula (syntax-tree levels and bracket nesting).
MAX_DEPTH = 100

#: Named constants of the language.
CONSTANTS: dict[str, Any] = {
    "pi": math.pi,
    "e": math.e,
    "tau": math.tau,
    "inf": math.inf,
    "nan": math.nan,
    "true": True,
    "false": False,
}

# Plain Python scalars: the fast path everywhere.  Anything else is either a
# numpy array (numpy path) or gets normalised by _coerce first.
_SCALAR = frozenset((float, int, bool))
_MAX_INT_BITS = 4096


# --------------------------------------------------------------------------
# Values
# --------------------------------------------------------------------------


def _type_name(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return f"array of {value.dtype}"
    return type(value).__name__


def _coerce(value: Any) -> Any:
    """Normalise a variable's value to a Python scalar or a numeric ndarray."""
    if type(value) in _SCALAR:
        return value
    if isinstance(value, np.ndarray):
        arr = value
    elif isinstance(value, (list, tuple)):
        arr = np.asarray(value)
    elif isinstance(value, np.generic):
        if value.dtype.kind in "biuf":
            return value.item()
        arr = np.asarray(value)  # rejected below
    elif isinstance(value, (str, bytes)):
        arr = None
    elif isinstance(value, int):  # int subclasses such as IntEnum
        return int(value)
    elif isinstance(value, numbers.Real):  # float subclasses, Fraction, ...
        return float(value)
    else:
        arr = None
    if arr is None or arr.dtype.kind not in "biuf":
        raise TypeError(
            "expression values must be numbers, booleans or numeric arrays, "
            f"not {_type_name(value if arr is None else arr)}"
        )
    if arr.ndim == 0:
        return arr.item()
    return np.asarray(arr)  # drops ndarray subclasses (matrix, masked...)


def _py(value: Any) -> Any:
    """Turn a numpy scalar (e.g. from a reduction) into a Python scalar."""
    return value.item() if isinstance(value, np.generic) else value


def _freeze(value: Any) -> Any:
    """Folded constants are shared by all evaluations: make arrays read-only."""
    if isinstance(value, np.ndarray):
        value.setflags(write=False)
    return _py(value)


def _as_int(value: Any, what: str) -> int:
    if type(value) is int:
        return value
    if type(value) is float and value.is_integer():
        return int(value)
    raise TypeError(f"{what} must be an integer, not {_type_name(value)}")


# --------------------------------------------------------------------------
# Operators that need more than the ``operator`` module
# --------------------------------------------------------------------------


def _pow(a: Any, b: Any) -> Any:
    """``a ** b``, refusing huge exact integers and complex results.

    The size of an exact integer power is bounded *before* it is computed (its bits are about
    bits(a) * b): a larger one is computed in floating point, which overflows with a clear
    error instead of taking minutes and gigabytes, e.g. ``((2**4096)**64)**64``.
    """
    if type(b) is int and type(a) is int and b > 1 and (a.bit_length() - 1) * b > _MAX_INT_BITS:
        try:
            return float(a) ** b
        except OverflowError:
            raise OverflowError(f"integer power too large: about {(a.bit_length() - 1) * b} bits (exact integers "
                                f"are limited to {_MAX_INT_BITS} bits; beyond that floats, up to about 1.8e308)") from None
    result = a ** b
    if type(result) is complex:
        raise ValueError("math domain error (negative number to a fractional power)")
    return result


def _not(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return np.logical_not(x)
    return not x


def _index(target: Any, index: Any) -> Any:
    if type(index) is not int:
        if type(index) is float and index.is_integer():
            index = int(index)
        elif isinstance(index, np.ndarray) and index.dtype.kind in "iu":
            pass
        elif (isinstance(index, np.ndarray) and index.dtype.kind == "f"
              and bool(np.all(np.mod(index, 1) == 0))):
            index = index.astype(np.intp)
        else:
            raise TypeError(f"index must be an integer, not {_type_name(index)}")
    return _py(target[index])


def _array(*items: Any) -> np.ndarray:
    return np.array(items, dtype=float)


_BINARY_OPS: dict[str, Callable[[Any, Any], Any]] = {
    "+": operator.add,
    "-": operator.sub,
    "*": operator.mul,
    "/": operator.truediv,
    "//": operator.floordiv,
    "%": operator.mod,
    "**": _pow,
    "^": _pow,
}
_COMPARE_OPS: dict[str, Callable[[Any, Any], Any]] = {
    "<": operator.lt,
    "<=": operator.le,
    ">": operator.gt,
    ">=": operator.ge,
    "==": operator.eq,
    "!=": operator.ne,
}
_UNARY_OPS: dict[str, Callable[[Any], Any]] = {
    "-": operator.neg,
    "+": operator.pos,
    "not": _not,
}


# --------------------------------------------------------------------------
# Function whitelist
# --------------------------------------------------------------------------

#: Whitelisted functions: name -> callable (each has a one-line docstring).
FUNCTIONS: dict[str, Callable[..., Any]] = {}
_ARITY: dict[str, tuple[int, int | None]] = {}


def _register(name: str, fn: Callable[..., Any], lo: int, hi: int | None, doc: str) -> None:
    fn.__doc__ = doc
    FUNCTIONS[name] = fn
    _ARITY[name] = (lo, hi)


def _elementwise(math_fn: Callable[[Any], Any], np_fn: Callable[[Any], Any]) -> Callable[[Any], Any]:
    def fn(x: Any) -> Any:
        if type(x) in _SCALAR:
            return math_fn(x)
        return np_fn(x)

    return fn


for _name, _math_fn, _np_fn, _doc in (
    ("sin", math.sin, np.sin, "sine of x (radians)"),
    ("cos", math.cos, np.cos, "cosine of x (radians)"),
    ("tan", math.tan, np.tan, "tangent of x (radians)"),
    ("asin", math.asin, np.arcsin, "arc sine, in radians"),
    ("acos", math.acos, np.arccos, "arc cosine, in radians"),
    ("atan", math.atan, np.arctan, "arc tangent, in radians"),
    ("sinh", math.sinh, np.sinh, "hyperbolic sine"),
    ("cosh", math.cosh, np.cosh, "hyperbolic cosine"),
    ("tanh", math.tanh, np.tanh, "hyperbolic tangent"),
    ("asinh", math.asinh, np.arcsinh, "inverse hyperbolic sine"),
    ("acosh", math.acosh, np.arccosh, "inverse hyperbolic cosine"),
    ("atanh", math.atanh, np.arctanh, "inverse hyperbolic tangent"),
    ("exp", math.exp, np.exp, "e to the power x"),
    ("log10", math.log10, np.log10, "base-10 logarithm"),
    ("log2", math.log2, np.log2, "base-2 logarithm"),
    ("sqrt", math.sqrt, np.sqrt, "square root"),
    ("abs", abs, np.abs, "absolute value"),
    ("floor", math.floor, np.floor, "largest integer <= x (an int for scalars)"),
    ("ceil", math.ceil, np.ceil, "smallest integer >= x (an int for scalars)"),
    ("trunc", math.trunc, np.trunc, "x rounded towards zero (an int for scalars)"),
    ("degrees", math.degrees, np.degrees, "radians to degrees"),
    ("radians", math.radians, np.radians, "degrees to radians"),
    ("isnan", math.isnan, np.isnan, "true where x is nan"),
    ("isfinite", math.isfinite, np.isfinite, "true where x is neither inf nor nan"),
):
    _register(_name, _elementwise(_math_fn, _np_fn), 1, 1, f"{_name}(x): {_doc}")
del _name, _math_fn, _np_fn, _doc


def _log(x: Any, base: Any = None) -> Any:
    if base is None:
        return math.log(x) if type(x) in _SCALAR else np.log(x)
    if type(x) in _SCALAR and type(base) in _SCALAR:
        return math.log(x, base)
    return np.log(x) / np.log(base)


def _atan2(y: Any, x: Any) -> Any:
    if type(y) in _SCALAR and type(x) in _SCALAR:
        return math.atan2(y, x)
    return np.arctan2(y, x)


def _hypot(*xs: Any) -> Any:
    if all(type(x) in _SCALAR for x in xs):
        return math.hypot(*xs)
    return functools.reduce(np.hypot, xs)


def _round(x: Any, ndigits: Any = None) -> Any:
    if type(x) in _SCALAR:
        if ndigits is None:
            return round(x)
        nd = _as_int(ndigits, "round() ndigits")
        if type(x) is not float and nd < 0 and -nd > x.bit_length():
            return 0  # round(int, -huge) would build 10**huge first
        return round(x, nd)
    return np.round(x, 0 if ndigits is None else _as_int(ndigits, "round() ndigits"))


def _sign(x: Any) -> Any:
    if type(x) in _SCALAR:
        s = (x > 0) - (x < 0)
        if type(x) is float:
            return x if x != x else float(s)  # sign(nan) is nan, as in numpy
        return s
    return np.sign(x)


def _min(*xs: Any) -> Any:
    if len(xs) == 1:
        (x,) = xs
        return x if type(x) in _SCALAR else _py(np.min(x))
    if all(type(x) in _SCALAR for x in xs):
        return min(xs)
    return functools.reduce(np.minimum, xs)


def _max(*xs: Any) -> Any:
    if len(xs) == 1:
        (x,) = xs
        return x if type(x) in _SCALAR else _py(np.max(x))
    if all(type(x) in _SCALAR for x in xs):
        return max(xs)
    return functools.reduce(np.maximum, xs)


def _clip(x: Any, lo: Any, hi: Any) -> Any:
    if type(x) in _SCALAR and type(lo) in _SCALAR and type(hi) in _SCALAR:
        return lo if x < lo else hi if x > hi else x
    return np.clip(x, lo, hi)


def _where(cond: Any, a: Any, b: Any) -> Any:
    if isinstance(cond, np.ndarray):
        return np.where(cond, a, b)
    return a if cond else b


def _sum(x: Any) -> Any:
    return x if type(x) in _SCALAR else _py(np.sum(x))


def _mean(x: Any) -> Any:
    return float(x) if type(x) in _SCALAR else _py(np.mean(x))


def _norm(x: Any) -> Any:
    if type(x) in _SCALAR:
        return float(abs(x))
    return _py(np.linalg.norm(x, axis=-1))


def _vectors(name: str, a: Any, b: Any, size: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    a, b = np.asarray(a), np.asarray(b)
    if a.ndim == 0 or b.ndim == 0 or a.shape[-1] != b.shape[-1] or (size and a.shape[-1] != size):
        need = f"{size}-vectors" if size else "vectors of the same length"
        raise ValueError(f"{name}() needs {need}, got shapes {a.shape} and {b.shape}")
    return a, b


def _len(x: Any) -> int:
    return len(x)


def _dot(a: Any, b: Any) -> Any:
    if type(a) in _SCALAR and type(b) in _SCALAR:
        return a * b
    a, b = _vectors("dot", a, b)
    return _py(np.sum(a * b, axis=-1))


def _cross(a: Any, b: Any) -> Any:
    a, b = _vectors("cross", a, b, 3)
    return np.cross(a, b)


for _name, _fn, _lo, _hi, _doc in (
    ("log", _log, 1, 2, "log(x[, base]): natural logarithm, or logarithm to base"),
    ("atan2", _atan2, 2, 2, "atan2(y, x): angle of the point (x, y), in radians"),
    ("hypot", _hypot, 2, None, "hypot(x, y, ...): Euclidean length sqrt(x*x + y*y + ...)"),
    ("round", _round, 1, 2, "round(x[, ndigits]): round half to even (an int without ndigits)"),
    ("sign", _sign, 1, 1, "sign(x): -1, 0 or 1"),
    ("min", _min, 1, None, "min(a, b, ...): smallest value (elementwise); min(array) reduces"),
    ("max", _max, 1, None, "max(a, b, ...): largest value (elementwise); max(array) reduces"),
    ("clip", _clip, 3, 3, "clip(x, lo, hi): x limited to the range [lo, hi]"),
    ("where", _where, 3, 3, "where(c, a, b): a where c is true, else b (both evaluated)"),
    ("sum", _sum, 1, 1, "sum(x): sum of all elements"),
    ("mean", _mean, 1, 1, "mean(x): arithmetic mean of all elements"),
    ("norm", _norm, 1, 1, "norm(v): Euclidean length of v (along its last axis)"),
    ("len", _len, 1, 1, "len(x): number of elements along the first axis"),
    ("dot", _dot, 2, 2, "dot(a, b): dot product (along the last axis)"),
    ("cross", _cross, 2, 2, "cross(a, b): cross product of 3-vectors (along the last axis)"),
):
    _register(_name, _fn, _lo, _hi, _doc)
del _name, _fn, _lo, _hi, _doc

FUNCTIONS["deg"], _ARITY["deg"] = FUNCTIONS["degrees"], _ARITY["degrees"]
FUNCTIONS["rad"], _ARITY["rad"] = FUNCTIONS["radians"], _ARITY["radians"]

_PY_KEYWORDS = frozenset(keyword.kwlist) - {"and", "or", "not", "if", "else"}


# --------------------------------------------------------------------------
# Tokenizer
# --------------------------------------------------------------------------


class _Token:
    __slots__ = ("kind", "text", "offset", "value")

    def __init__(self, kind: str, text: str, offset: int, value: Any = None):
        self.kind = kind  # 'num', 'name', 'eof', 'error' or the operator/keyword itself
        self.text = text
        self.offset = offset
        self.value = value


_TOKEN_RE = re.compile(
    r"""
    (?P<ws>[ \t\r\n\f\v]+)
  | (?P<num>(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?)
  | (?P<name>[A-Za-z_][A-Za-z0-9_]*)
  | (?P<op>\*\*|//|<=|>=|==|!=|[-+*/%^<>()\[\],.=])
    """,
    re.VERBOSE,
)
_NUMBER_TAIL_RE = re.compile(r"[A-Za-z0-9_.]+")
_KEYWORDS = frozenset(("and", "or", "not", "if", "else"))
_CHAR_HINTS = {
    '"': "strings are not supported",
    "'": "strings are not supported",
    "&": "use 'and'",
    "|": "use 'or'",
    "~": "use 'not'",
    "!": "use 'not' or '!='",
}


def _fail(tokens: list[_Token], message: str, source: str, offset: int) -> list[_Token]:
    # A lexical error becomes a final 'error' token that the parser raises when
    # it gets there, so that errors are always reported in text order.
    tokens.append(_Token("error", "", offset, ExpressionError(message, source, offset)))
    return tokens


def _tokenize(source: str) -> list[_Token]:
    tokens: list[_Token] = []
    pos, end = 0, len(source)
    while pos < end:
        m = _TOKEN_RE.match(source, pos)
        if m is None:
            ch = source[pos]
            hint = _CHAR_HINTS.get(ch)
            return _fail(tokens, f"unexpected character {ch!r}" + (f" ({hint})" if hint else ""),
                         source, pos)
        kind, text = m.lastgroup, m.group()
        if kind == "num":
            tail = _NUMBER_TAIL_RE.match(source, m.end())
            if tail:  # e.g. '1e', '1.2.3', '2x'
                return _fail(tokens, f"invalid number {text + tail.group()!r}", source, pos)
            if "." in text or "e" in text or "E" in text:
                value: Any = float(text)
            else:
                try:
                    value = int(text)
                except ValueError:  # beyond Python's int string-conversion limit
                    return _fail(tokens, "number is too long", source, pos)
            tokens.append(_Token("num", text, pos, value))
        elif kind == "name":
            tokens.append(_Token(text if text in _KEYWORDS else "name", text, pos))
        elif kind == "op":
            tokens.append(_Token(text, text, pos))
        pos = m.end()
    tokens.append(_Token("eof", "", len(source.rstrip(" \t\r\n\f\v"))))
    return tokens


# --------------------------------------------------------------------------
# Parser
# --------------------------------------------------------------------------


class _Node:
    """Syntax tree node.

    kind: 'const' (value), 'var' (value = variable index), 'apply' (eager
    ``fn(*args)``: operators, calls, indexing, list literals), 'if' (args =
    cond, then, else), 'and' / 'or' (args = left, right), 'compare' (chained,
    value = tuple of operator functions).
    """

    __slots__ = ("kind", "offset", "args", "value", "depth")

    def __init__(self, kind: str, offset: int, args: list[_Node], value: Any = None):
        self.kind = kind
        self.offset = offset
        self.args = args
        self.value = value
        self.depth = 1 + max((a.depth for a in args), default=0)


# Left binding powers for the Pratt loop (0 = ends an expression).
_LBP = {"if": 1, "or": 2, "and": 3, "+": 6, "-": 6, "*": 7, "/": 7, "//": 7, "%": 7,
        "**": 9, "^": 9, "[": 10}
_LBP.update(dict.fromkeys(_COMPARE_OPS, 5))
_NOT_RBP = 3    # 'not' is only allowed where an and/or operand may start
_UNARY_RBP = 8  # operand of unary +/-: stops before * but includes **


def _describe(tok: _Token) -> str:
    if tok.kind == "eof":
        return "end of expression"
    if tok.kind == "num":
        return f"number {tok.text!r}"
    if tok.kind == "name":
        return f"name {tok.text!r}"
    return repr(tok.text)


class _Parser:
    def __init__(self, source: str):
        self.source = source
        self.tokens = _tokenize(source)
        self.pos = 0
        self.depth = 0
        self.variables: dict[str, int] = {}  # name -> offset of first use, in order
        self.index: dict[str, int] = {}  # name -> position among the variables

    # -- helpers -----------------------------------------------------------
    def error(self, message: str, offset: int) -> ExpressionError:
        return ExpressionError(message, self.source, offset)

    def unexpected(self, tok: _Token) -> ExpressionError:
        kind = tok.kind
        if kind == "error":
            return tok.value
        if kind == ".":
            msg = "unexpected '.': attribute access is not supported"
        elif kind == "=":
            msg = "unexpected '=': assignment is not supported (use '==' to compare)"
        elif kind == "(":
            msg = "unexpected '(': only functions can be called"
        elif kind == "name" and tok.text in _PY_KEYWORDS:
            msg = f"{tok.text!r} is not supported"
            if tok.text in ("True", "False"):
                msg += f"; use {tok.text.lower()!r}"
        else:
            msg = f"unexpected {_describe(tok)}"
        return self.error(msg, tok.offset)

    def expect(self, kind: str, context: str = "") -> _Token:
        tok = self.tokens[self.pos]
        if tok.kind != kind:
            if tok.kind in ("error", ".", "=") or tok.text in _PY_KEYWORDS:
                raise self.unexpected(tok)
            raise self.error(f"expected {kind!r}{context} but found {_describe(tok)}", tok.offset)
        self.pos += 1
        return tok

    def chain(self, left: _Node, right: _Node, op: str, offset: int) -> _Node:
        """``a op b op c ...`` of one precedence (left-associative) as one node of many operands.

        So a flat sum of a thousand terms is one level deep, not a thousand: the depth limit
        counts nesting, and evaluation loops over the terms instead of recursing.
        """
        prec, f = _LBP[op], _BINARY_OPS[op]
        if left.kind == "chain" and left.value[0] == prec:
            left.args.append(right)
            left.value[1].append(f)
            left.depth = max(left.depth, right.depth + 1)
            if left.depth > MAX_DEPTH:
                raise self.error(f"expression is nested too deeply (limit {MAX_DEPTH})", offset)
            return left
        return self.node("chain", offset, [left, right], (prec, [f]))

    def node(self, kind: str, offset: int, args: list[_Node], value: Any = None) -> _Node:
        node = _Node(kind, offset, args, value)
        if node.depth > MAX_DEPTH:
            raise self.error(f"expression is nested too deeply (limit {MAX_DEPTH})", offset)
        return node

    # -- grammar -----------------------------------------------------------
    def parse(self) -> _Node:
        if self.tokens[0].kind == "eof":
            raise self.error("empty expression", 0)
        node = self.expr(0)
        tok = self.tokens[self.pos]
        if tok.kind != "eof":
            raise self.unexpected(tok)
        return node

    def expr(self, rbp: int) -> _Node:
        tok = self.tokens[self.pos]
        self.depth += 1
        if self.depth > MAX_DEPTH:  # before Python's own recursion limit is near
            raise self.error(f"expression is nested too deeply (limit {MAX_DEPTH})", tok.offset)
        self.pos += 1
        left = self.nud(tok, rbp)
        while True:
            tok = self.tokens[self.pos]
            if _LBP.get(tok.kind, 0) <= rbp:
                break
            self.pos += 1
            left = self.led(tok, left)
        self.depth -= 1
        return left

    def nud(self, tok: _Token, rbp: int) -> _Node:
        kind = tok.kind
        if kind == "num":
            return self.node("const", tok.offset, [], tok.value)
        if kind == "name":
            return self.name(tok)
        if kind == "(":
            inner = self.expr(0)
            self.expect(")", f" to close '(' at column {tok.offset + 1}")
            return inner
        if kind == "[":
            items = self.items("]", tok)
            return self.node("apply", tok.offset, items, _array)
        if kind in ("-", "+"):
            operand = self.expr(_UNARY_RBP)
            return self.node("apply", tok.offset, [operand], _UNARY_OPS[kind])
        if kind == "not":
            if rbp > _NOT_RBP:
                raise self.error("unexpected 'not' (put the 'not' expression in parentheses)",
                                 tok.offset)
            operand = self.expr(_NOT_RBP)
            return self.node("apply", tok.offset, [operand], _not)
        raise self.unexpected(tok)

    def name(self, tok: _Token) -> _Node:
        name, offset = tok.text, tok.offset
        if name in _PY_KEYWORDS:
            raise self.unexpected(tok)
        if name.startswith("__"):
            raise self.error(f"names starting with '__' are not allowed: {name!r}", offset)
        if self.tokens[self.pos].kind == "(":
            return self.call(tok)
        if name in CONSTANTS:
            return self.node("const", offset, [], CONSTANTS[name])
        if name in FUNCTIONS:
            raise self.error(f"{name!r} is a function; call it as {name}(...)", offset)
        index = self.index.setdefault(name, len(self.index))
        self.variables.setdefault(name, offset)
        return self.node("var", offset, [], index)

    def call(self, tok: _Token) -> _Node:
        name, offset = tok.text, tok.offset
        if name not in FUNCTIONS:
            if name in CONSTANTS:
                raise self.error(f"{name!r} is a constant, not a function", offset)
            msg = f"unknown function {name!r}"
            close = difflib.get_close_matches(name, FUNCTIONS, n=3)
            if close:
                msg += "; did you mean " + " or ".join(repr(c) for c in close) + "?"
            raise self.error(msg, offset)
        open_tok = self.tokens[self.pos]
        self.pos += 1
        args = self.items(")", open_tok)
        lo, hi = _ARITY[name]
        if not (lo <= len(args) and (hi is None or len(args) <= hi)):
            if hi is None:
                want = f"at least {lo}"
            elif lo == hi:
                want = f"exactly {lo}"
            else:
                want = f"{lo} to {hi}"
            plural = "" if (hi or lo) == 1 else "s"
            raise self.error(f"{name}() takes {want} argument{plural} ({len(args)} given)", offset)
        return self.node("apply", offset, args, FUNCTIONS[name])

    def items(self, close: str, open_tok: _Token) -> list[_Node]:
        """Comma-separated expressions up to and including ``close``."""
        items: list[_Node] = []
        context = f" to close {open_tok.text!r} at column {open_tok.offset + 1}"
        while self.tokens[self.pos].kind != close:
            items.append(self.expr(0))
            tok = self.tokens[self.pos]
            if tok.kind == ",":
                self.pos += 1
            elif tok.kind == "=" and close == ")":
                raise self.error("keyword arguments are not supported", tok.offset)
            elif tok.kind != close:
                self.expect(close, context)
        self.expect(close, context)
        return items

    def led(self, tok: _Token, left: _Node) -> _Node:
        kind, offset = tok.kind, tok.offset
        if kind in _BINARY_OPS:
            # '**' is right-associative and its right operand may be unary: 2**-1
            rbp = _UNARY_RBP if kind in ("**", "^") else _LBP[kind]
            right = self.expr(rbp)
            if kind in ("**", "^"):
                return self.node("apply", offset, [left, right], _BINARY_OPS[kind])
            return self.chain(left, right, kind, offset)
        if kind in _COMPARE_OPS:
            ops, operands = [_COMPARE_OPS[kind]], [left, self.expr(5)]
            while self.tokens[self.pos].kind in _COMPARE_OPS:
                ops.append(_COMPARE_OPS[self.tokens[self.pos].kind])
                self.pos += 1
                operands.append(self.expr(5))
            if len(ops) == 1:
                return self.node("apply", offset, operands, ops[0])
            return self.node("compare", offset, operands, tuple(ops))
        if kind in ("and", "or"):
            return self.node(kind, offset, [left, self.expr(_LBP[kind])])
        if kind == "if":
            cond = self.expr(1)
            self.expect("else")
            orelse = self.expr(0)
            return self.node("if", offset, [cond, left, orelse])
        # kind == "[": indexing
        index = self.expr(0)
        self.expect("]", f" to close '[' at column {offset + 1}")
        return self.node("apply", offset, [left, index], _index)


# --------------------------------------------------------------------------
# Lazy constructs
# --------------------------------------------------------------------------
# Conditionals, and/or and chained comparisons evaluate their operands on demand (only the
# taken branch on scalars), so they are closures over their operands' functions; every such
# function takes the expression's variables positionally (``*s``).


def _const_fn(k: Any) -> Callable[..., Any]:
    return lambda *s: k


def _var_fn(i: int) -> Callable[..., Any]:
    return lambda *s: s[i]


def _if_fn(C, A, B):
    def fn(*s):
        c = C(*s)
        if isinstance(c, np.ndarray):
            return np.where(c, A(*s), B(*s))
        return A(*s) if c else B(*s)
    return fn


def _and_fn(L, R):
    def fn(*s):
        left = L(*s)
        if isinstance(left, np.ndarray):
            return np.logical_and(left, R(*s))
        if not left:
            return left
        right = R(*s)
        return np.logical_and(left, right) if isinstance(right, np.ndarray) else right
    return fn


def _or_fn(L, R):
    def fn(*s):
        left = L(*s)
        if isinstance(left, np.ndarray):
            return np.logical_or(left, R(*s))
        if left:
            return left
        right = R(*s)
        return np.logical_or(left, right) if isinstance(right, np.ndarray) else right
    return fn


def _compare_fn(ops, operands):
    first, rest = operands[0], tuple(zip(ops, operands[1:]))

    def fn(*s):
        left = first(*s)
        acc = None  # elementwise result so far, once an array comparison happened
        result: Any = True
        for op, X in rest:
            right = X(*s)
            result = op(left, right)
            if isinstance(result, np.ndarray):
                acc = result if acc is None else np.logical_and(acc, result)
            elif not result:
                return result if acc is None else np.logical_and(acc, result)
            left = right
        return result if acc is None else acc
    return fn


def _fold_chain(ops: tuple[Callable[[Any, Any], Any], ...]) -> Callable[[tuple], Any]:
    """A long ``x0 op1 x1 op2 ...`` (past :data:`_MAX_INFIX` terms) from its operands' values."""
    def fn(values: tuple) -> Any:
        acc = values[0]
        for op, x in zip(ops, values[1:]):
            acc = op(acc, x)
        return acc
    return fn


# --------------------------------------------------------------------------
# Compiler
# --------------------------------------------------------------------------
# The tree is compiled to the text of one small Python function, which Python compiles once
# per *shape*.  No text of the formula ever reaches that source: variables are the generated
# parameters ``v0 v1 ...``, constants ``k0 k1 ...`` and functions ``f0 f1 ...`` are cells bound
# from tuples, and operators are the fixed spellings of _INFIX.  So ``x * 2`` and ``y * 7``
# share one compiled shape, a generated graph of 100,000 formulas compiles a handful, and a
# node's formula runs as one Python frame instead of a closure per operator.

#: Operators written infix in the generated source: exactly ``operator``'s functions.
_INFIX: dict[Callable[..., Any], str] = {
    operator.add: "+", operator.sub: "-", operator.mul: "*", operator.truediv: "/",
    operator.floordiv: "//", operator.mod: "%", operator.lt: "<", operator.le: "<=",
    operator.gt: ">", operator.ge: ">=", operator.eq: "==", operator.ne: "!=",
}
_PREFIX: dict[Callable[..., Any], str] = {operator.neg: "-", operator.pos: "+"}
#: Longer chains are folded by a loop (Python's own compiler recurses on nested operators).
_MAX_INFIX = 32
#: The only words generated source contains, beside the names v0 k0 f0 ... (checked before compiling).
_GENERATED_WORDS = frozenset(("def", "make", "S", "C", "k", "f", "fn", "if", "or", "not", "in", "type",
                              "return"))


class _Compiled:
    """A compiled sub-tree: kind 'k' (constant ``value``), 'v' (variable number ``value``),
    'e' (Python source ``value`` over the generated names)."""

    __slots__ = ("kind", "value")

    def __init__(self, kind: str, value: Any):
        self.kind, self.value = kind, value


def _try_fold(thunk: Callable[[], Any]) -> _Compiled | None:
    # Evaluation errors are not compile errors: leave the sub-tree unfolded so
    # the exception is raised, as usual, when the expression is evaluated.
    try:
        with np.errstate(all="raise"):
            return _Compiled("k", _freeze(thunk()))
    except Exception:
        return None


#: Generated source -> its compiled ``make``; emptied when full (shapes are few in practice).
_SHAPES: dict[str, Callable[..., Callable[..., Any]]] = {}
_MAX_SHAPES = 4096


def _maker(source: str) -> Callable[..., Callable[..., Any]]:
    """Compile the generated ``source`` (defining ``make``) once per shape."""
    make = _SHAPES.get(source)
    if make is None:
        # defence in depth: the compiler writes only its own words and the generated names
        for word in re.findall(r"[A-Za-z_][A-Za-z_0-9]*", source):
            if word not in _GENERATED_WORDS and not re.fullmatch(r"[vkf][0-9]+", word):
                raise AssertionError(f"generated expression source holds {word!r}")
        namespace: dict[str, Any] = {"__builtins__": {"type": type}}
        exec(compile(source, "<flowgraph expression>", "exec"), namespace)
        if len(_SHAPES) >= _MAX_SHAPES:
            _SHAPES.clear()
        make = _SHAPES[source] = namespace["make"]
    return make


class _Compiler:
    """Compiles one function of ``nvars`` positional variables; collects its constants and functions."""

    def __init__(self, nvars: int):
        self.nvars = nvars
        self.consts: list[Any] = []
        self.funcs: list[Callable[..., Any]] = []

    # -- leaves and operands ------------------------------------------------
    def text(self, c: _Compiled) -> str:
        if c.kind == "k":
            self.consts.append(c.value)
            return f"k{len(self.consts) - 1}"
        if c.kind == "v":
            return f"v{c.value}"
        return c.value

    def func(self, f: Callable[..., Any]) -> str:
        for i, g in enumerate(self.funcs):
            if g is f:
                return f"f{i}"
        self.funcs.append(f)
        return f"f{len(self.funcs) - 1}"

    def call(self, f: Callable[..., Any], args: list[str]) -> _Compiled:
        return _Compiled("e", f"{self.func(f)}({', '.join(args)})")

    def closure(self, node: _Node) -> tuple[_Compiled, Callable[..., Any]]:
        """A lazy operand: compiled on its own into a function of all the variables."""
        sub = _Compiler(self.nvars)
        c = sub.compile(node)
        if c.kind == "k":
            return c, _const_fn(c.value)
        if c.kind == "v":
            return c, _var_fn(c.value)
        return c, sub.function(c, guard=False)

    # -- the tree -----------------------------------------------------------
    def compile(self, node: _Node) -> _Compiled:
        kind = node.kind
        if kind == "const":
            return _Compiled("k", node.value)
        if kind == "var":
            return _Compiled("v", node.value)
        if kind == "apply":
            return self.apply(node.value, [self.compile(a) for a in node.args])
        if kind == "chain":
            return self.chain(node.value[1], [self.compile(a) for a in node.args])
        compiled = [self.closure(a) for a in node.args]
        parts = [c for c, _ in compiled]
        fns = [fn for _, fn in compiled]
        if kind == "if":
            cond, then, orelse = parts
            if cond.kind == "k" and not isinstance(cond.value, np.ndarray):
                return self.compile(node.args[1] if cond.value else node.args[2])
            fn = _if_fn(*fns)
        elif kind in ("and", "or"):
            left = parts[0]
            # A constant scalar left operand that decides the result: fold.
            if left.kind == "k" and not isinstance(left.value, np.ndarray) \
                    and bool(left.value) == (kind == "or"):
                return left
            fn = (_and_fn if kind == "and" else _or_fn)(*fns)
        else:  # compare chain
            fn = _compare_fn(node.value, fns)
        if all(p.kind == "k" for p in parts):
            folded = _try_fold(fn)
            if folded is not None:
                return folded
        return self.call(fn, [f"v{i}" for i in range(self.nvars)])

    def chain(self, ops: list[Callable[..., Any]], parts: list[_Compiled]) -> _Compiled:
        """x0 op1 x1 op2 x2 ... (one precedence, left to right)."""
        if len(parts) == 2:
            return self.apply(ops[0], parts)
        if all(p.kind == "k" for p in parts):
            folded = _try_fold(lambda: _fold_chain(tuple(ops))(tuple(p.value for p in parts)))
            if folded is not None:
                return folded
        if len(parts) > _MAX_INFIX or any(op not in _INFIX for op in ops):
            return self.call(_fold_chain(tuple(ops)), [f"({', '.join(self.text(p) for p in parts)},)"])
        terms = [self.text(parts[0])]
        for op, p in zip(ops, parts[1:]):
            terms += [_INFIX[op], self.text(p)]
        return _Compiled("e", f"({' '.join(terms)})")

    def apply(self, f: Callable[..., Any], parts: list[_Compiled]) -> _Compiled:
        if all(p.kind == "k" for p in parts):
            folded = _try_fold(lambda: f(*[p.value for p in parts]))
            if folded is not None:
                return folded
        if len(parts) == 2 and f in _INFIX:
            return _Compiled("e", f"({self.text(parts[0])} {_INFIX[f]} {self.text(parts[1])})")
        if len(parts) == 1 and f in _PREFIX:
            return _Compiled("e", f"({_PREFIX[f]}{self.text(parts[0])})")
        return self.call(f, [self.text(p) for p in parts])

    # -- the function -------------------------------------------------------
    def function(self, c: _Compiled, guard: bool) -> Callable[..., Any]:
        """The Python function computing ``c``; ``guard``: coerce non-scalar arguments first."""
        body = self.text(c)
        params = [f"v{i}" for i in range(self.nvars)]
        lines = [f"def make(S, C, k, f):"]
        for prefix, items in (("k", self.consts), ("f", self.funcs)):
            if items:
                lines.append(f"    {', '.join(f'{prefix}{i}' for i in range(len(items)))}, = {prefix}")
        lines.append(f"    def fn({', '.join(params)}):")
        if guard and params:
            lines.append(f"        if {' or '.join(f'type({p}) not in S' for p in params)}:")
            lines += [f"            {p} = C({p})" for p in params]
        lines += [f"        return {body}", "    return fn", ""]
        source = "\n".join(lines)
        return _maker(source)(_SCALAR, _coerce, tuple(self.consts), tuple(self.funcs))

    def root(self, node: _Node) -> Callable[..., Any]:
        c = self.compile(node)
        if c.kind == "k":
            k = c.value
            return (lambda: k) if self.nvars == 0 else _const_fn(k)
        fn = self.function(c, guard=True)
        if not self.funcs and all(type(k) in _SCALAR for k in self.consts):
            # pure infix arithmetic over Python scalars: the scheduler may fuse it with its
            # neighbours into one generated function (flowgraph.fusion); the same text, renamed
            fn.fusable = (self.text(c), tuple(self.consts))  # type: ignore[attr-defined]
        return fn


# --------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------


class Expression:
    """A compiled formula.

    ``variables`` are the free names in order of first appearance; call the
    expression with their values positionally (``expr(1, 2)``), by name
    (``expr.evaluate(x=1, y=2)``), or, fastest, through :attr:`fn`.
    """

    __slots__ = ("source", "variables", "fn", "_offsets")

    source: str
    variables: tuple[str, ...]
    #: The compiled callable taking the variables positionally (hot path).
    fn: Callable[..., Any]

    def __init__(self, source: str, variables: dict[str, int], fn: Callable[..., Any]):
        self.source = source
        self.variables = tuple(variables)
        self.fn = fn
        self._offsets = dict(variables)

    def __call__(self, *args: Any) -> Any:
        if len(args) != len(self.variables):
            raise TypeError(
                f"expression {self.source!r} takes {len(self.variables)} argument(s) "
                f"{self.variables}, got {len(args)}"
            )
        return self.fn(*args)

    def evaluate(self, /, **values: Any) -> Any:
        """Evaluate with variables given by name; extra names are ignored."""
        missing = [name for name in self.variables if name not in values]
        if missing:
            names = ", ".join(repr(n) for n in missing)
            raise ExpressionError(
                f"no value given for variable{'s' if len(missing) > 1 else ''} {names}",
                self.source,
                self._offsets[missing[0]],
            )
        return self.fn(*[values[name] for name in self.variables])

    def __repr__(self) -> str:
        return f"Expression({self.source!r})"

    def __reduce__(self) -> tuple[Any, ...]:
        # closures cannot be pickled; recompile from the source instead
        return (compile_expression, (self.source,))


def compile_expression(source: str) -> Expression:
    """Parse and compile ``source``; raises :class:`ExpressionError` on bad input."""
    if not isinstance(source, str):
        raise ExpressionError(
            f"an expression must be a string, not {type(source).__name__}", repr(source), 0
        )
    parser = _Parser(source)
    tree = parser.parse()
    nvars = len(parser.variables)
    fn = _Compiler(nvars).root(tree)
    return Expression(source, parser.variables, fn)
