"""A safe reader of the expression strings in claims files.

A claims file may come from anyone, so its strings are data: they are parsed with Python's
``ast`` into a syntax tree and translated node by node into SymPy. Only these are admitted:

* numbers (integers and decimals, read exactly as rationals);
* names bound in the namespace the caller passes (symbols, vectors, matrices);
* ``+ - * / **`` and parentheses;
* calls of :data:`FUNCTIONS` (scalar) and :data:`MATRIX_FUNCTIONS`, positional arguments only.

Anything else (attribute access, subscripts, other names, unknown functions, lambdas,
comparisons, strings, keyword arguments, ``^``) is refused with :class:`ExpressionError`, one
line naming the claim and the offending token. Nothing is ever passed to ``eval``.
"""

from __future__ import annotations

import ast
from collections.abc import Callable, Mapping
from functools import lru_cache
from typing import Any

import sympy as sp
from sympy.printing.str import StrPrinter

from derive.algebra.numeric import ordered_terms

#: Scalar functions a claim may call.
FUNCTIONS: dict[str, Callable[..., sp.Expr]] = {
    "sin": sp.sin,
    "cos": sp.cos,
    "tan": sp.tan,
    "sqrt": sp.sqrt,
    "exp": sp.exp,
    "asin": sp.asin,
    "acos": sp.acos,
    "atan": sp.atan,
    "atan2": sp.atan2,
    "Abs": sp.Abs,
}

#: The longest string accepted (a guard against pathological input, not a style rule).
MAX_LENGTH = 4000


class ExpressionError(ValueError):
    """A claims-file string that is not an admitted expression."""


def _transpose(m: Any) -> sp.Matrix:
    return sp.Matrix(m).T


def _diag(*entries: Any) -> sp.Matrix:
    return sp.diag(*entries)


#: Matrix operators a claim may call: ``transpose(X)`` and ``diag(a, b, ...)``; ``ddt`` (the
#: time derivative along the model) is bound by the checker, which knows the rates.
MATRIX_FUNCTIONS: dict[str, Callable[..., Any]] = {"transpose": _transpose, "diag": _diag}

_BINOPS: dict[type, Callable[[Any, Any], Any]] = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
    ast.Pow: lambda a, b: a**b,
}
_OPERATOR_TEXT = {
    ast.BitXor: "'^' (write powers as **)",
    ast.FloorDiv: "'//'",
    ast.Mod: "'%'",
    ast.MatMult: "'@'",
    ast.BitAnd: "'&'",
    ast.BitOr: "'|'",
    ast.LShift: "'<<'",
    ast.RShift: "'>>'",
}


class _Reader:
    def __init__(self, names: Mapping[str, Any], functions: Mapping[str, Callable], where: str):
        self.names = names
        self.functions = {**FUNCTIONS, **MATRIX_FUNCTIONS, **functions}
        self.where = where

    def refuse(self, what: str) -> ExpressionError:
        return ExpressionError(f"{self.where}: {what} is not allowed")

    def read(self, node: ast.AST) -> Any:
        if isinstance(node, ast.Expression):
            return self.read(node.body)
        if isinstance(node, ast.Constant):
            return self.constant(node.value)
        if isinstance(node, ast.Name):
            if node.id.startswith("__"):
                raise self.refuse(f"name '{node.id}'")
            if node.id not in self.names:
                raise ExpressionError(f"{self.where}: unknown name '{node.id}'")
            return self.names[node.id]
        if isinstance(node, ast.BinOp):
            op = _BINOPS.get(type(node.op))
            if op is None:
                raise self.refuse(f"operator {_OPERATOR_TEXT.get(type(node.op), 'this operator')}")
            left, right = self.read(node.left), self.read(node.right)
            if isinstance(node.op, (ast.Div, ast.Pow)) and isinstance(right, sp.MatrixBase):
                raise ExpressionError(f"{self.where}: cannot divide by or raise to a matrix")
            try:
                return op(left, right)
            except (sp.ShapeError, TypeError, ValueError) as exc:
                raise ExpressionError(f"{self.where}: {_first_line(exc)}") from None
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.USub):
                return -self.read(node.operand)
            if isinstance(node.op, ast.UAdd):
                return self.read(node.operand)
            raise self.refuse(f"operator '{type(node.op).__name__}'")
        if isinstance(node, ast.Call):
            return self.call(node)
        raise self.refuse(_describe(node))

    def constant(self, value: Any) -> sp.Expr:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.refuse(f"constant {value!r}")
        return sp.Integer(value) if isinstance(value, int) else sp.Rational(repr(value))

    def call(self, node: ast.Call) -> Any:
        if not isinstance(node.func, ast.Name):
            raise self.refuse(f"call of {_describe(node.func)}")
        name = node.func.id
        if name not in self.functions:
            raise ExpressionError(f"{self.where}: unknown function '{name}'")
        if node.keywords or any(isinstance(a, ast.Starred) for a in node.args):
            raise self.refuse(f"keyword or starred argument in '{name}(...)'")
        args = [self.read(a) for a in node.args]
        try:
            return self.functions[name](*args)
        except (TypeError, ValueError, sp.ShapeError) as exc:
            raise ExpressionError(f"{self.where}: {name}(...): {_first_line(exc)}") from None


def _first_line(exc: Exception) -> str:
    return (str(exc).splitlines() or [type(exc).__name__])[0]


def _describe(node: ast.AST) -> str:
    text = {
        ast.Attribute: "attribute access",
        ast.Subscript: "subscript",
        ast.Lambda: "lambda",
        ast.Compare: "comparison",
        ast.BoolOp: "boolean operator",
        ast.IfExp: "conditional expression",
        ast.List: "list literal",
        ast.Tuple: "tuple literal",
        ast.Dict: "dict literal",
        ast.Set: "set literal",
        ast.ListComp: "comprehension",
        ast.GeneratorExp: "generator",
        ast.NamedExpr: "assignment expression",
        ast.JoinedStr: "f-string",
        ast.Await: "await",
        ast.Starred: "starred expression",
    }.get(type(node), type(node).__name__)
    if isinstance(node, ast.Attribute):
        text += f" '.{node.attr}'"
    return text


def _syntax_tree(text: Any, where: str, what: str) -> ast.Expression:
    """The syntax tree of one string of a claims file (checked to be a string of at most
    :data:`MAX_LENGTH` characters before Python parses it); nothing is evaluated."""
    if not isinstance(text, str):
        raise ExpressionError(f"{where}: expected {what} string, got {text!r}")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"{where}: expression longer than {MAX_LENGTH} characters")
    try:
        return ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(f"{where}: cannot parse {text!r} ({exc.msg})") from None
    except (RecursionError, MemoryError, ValueError):
        raise ExpressionError(f"{where}: expression nested too deeply") from None


def parse(
    text: str,
    names: Mapping[str, Any],
    where: str,
    functions: Mapping[str, Callable] | None = None,
) -> Any:
    """Translate one expression string into SymPy (a scalar or a matrix).

    ``names`` binds every admitted name; ``where`` (e.g. ``"claim 'mine.13'"``) starts every
    error message; ``functions`` adds operators the caller defines (such as ``ddt``).
    """
    tree = _syntax_tree(text, where, "an expression")
    try:
        return _Reader(names, functions or {}, where).read(tree)
    except RecursionError:
        raise ExpressionError(f"{where}: expression nested too deeply") from None


def parse_matrix(
    value: Any,
    names: Mapping[str, Any],
    where: str,
    functions: Mapping[str, Callable] | None = None,
) -> sp.Matrix:
    """A printed form: one string, a list of strings (a column) or a list of lists (rows)."""
    if isinstance(value, str):
        out = parse(value, names, where, functions)
        return out if isinstance(out, sp.MatrixBase) else sp.Matrix([out])
    if not isinstance(value, list) or not value:
        raise ExpressionError(f"{where}: expected a string or a non-empty list, got {value!r}")
    if all(isinstance(row, list) for row in value):
        widths = {len(row) for row in value}
        if len(widths) != 1:
            raise ExpressionError(f"{where}: rows of unequal length {sorted(widths)}")
        rows = [[_scalar(parse(t, names, where, functions), where) for t in row] for row in value]
        return sp.Matrix(rows)
    if any(isinstance(row, list) for row in value):
        raise ExpressionError(f"{where}: mix of strings and lists in a matrix")
    return sp.Matrix([_scalar(parse(t, names, where, functions), where) for t in value])


#: The comparisons an assumption may state, and their SymPy relationals.
RELATIONS = {
    ast.Lt: sp.StrictLessThan,
    ast.LtE: sp.LessThan,
    ast.Gt: sp.StrictGreaterThan,
    ast.GtE: sp.GreaterThan,
    ast.Eq: sp.Eq,
}


def parse_relation(text: str, names: Mapping[str, Any], where: str) -> sp.Basic:
    """An assumption: one comparison ``<``, ``<=``, ``>``, ``>=`` or ``==`` between two scalar
    expressions, each read by :func:`parse` (so the same tokens are admitted)."""
    node = _syntax_tree(text, where, "a comparison").body
    if (
        not isinstance(node, ast.Compare)
        or len(node.ops) != 1
        or type(node.ops[0]) not in RELATIONS
    ):
        raise ExpressionError(
            f"{where}: {text!r} must be one comparison a < b, a <= b, a > b, a >= b or a == b"
        )
    sides = [
        _scalar(parse(ast.unparse(side), names, where), where)
        for side in (node.left, node.comparators[0])
    ]
    return RELATIONS[type(node.ops[0])](*sides, evaluate=False)


def _scalar(value: Any, where: str) -> sp.Expr:
    if isinstance(value, sp.MatrixBase):
        if value.shape == (1, 1):
            return value[0, 0]
        raise ExpressionError(f"{where}: a matrix entry must be a scalar, got shape {value.shape}")
    return value


def fmt(obj: Any) -> str:
    """Compact one-line text of a SymPy object for the report: the reader's other direction
    (SymPy -> text), so the assumptions, the comparisons and the checker print alike."""
    if isinstance(obj, sp.MatrixBase):
        if obj.cols == 1:
            return "[" + ", ".join(fmt(ei) for ei in obj) + "]^T"
        return (
            "[" + "; ".join(", ".join(fmt(ei) for ei in obj.row(i)) for i in range(obj.rows)) + "]"
        )
    if isinstance(obj, sp.Basic):
        return _text(obj)
    return sp.sstr(obj)


class _TextPrinter(StrPrinter):
    """``sstr``'s printer, with the order of a sum's terms remembered per process
    (:func:`derive.algebra.numeric.ordered_terms`, shared with the numeric code printer)."""

    def _as_ordered_terms(self, expr, order=None):  # noqa: D102 - the Printer's, remembered
        return ordered_terms(self, expr, order)


@lru_cache(maxsize=4096)
def _text(obj: sp.Basic) -> str:
    """``sp.sstr(obj)``, remembered per process: a claim's derived object, its residuals and
    its notes print the same expressions again and again. The key is the expression itself
    (SymPy's equality is structural: it tells 1.0 from 1 and floats of different precision
    apart), so a remembered text is the text ``sstr`` writes (by its own printer, which
    :class:`_TextPrinter` is, with one cache more)."""
    return _TextPrinter().doprint(obj)
