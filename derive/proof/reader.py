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
from collections.abc import Callable, Mapping, Sequence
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
    return _parsed(text, where, what)[0]


@lru_cache(maxsize=4096)
def _python_tree(text: str) -> tuple[ast.Expression, tuple[str, ...]]:
    """``ast.parse(text, mode="eval")`` once per text and process (a tree depends on its text
    alone; the reader only reads it), with the names the reader looks up in it: every
    ``ast.Name`` but a called function's, in the order of first appearance."""
    tree = ast.parse(text, mode="eval")
    called = {id(node.func) for node in ast.walk(tree) if isinstance(node, ast.Call)}
    names = (
        node.id for node in ast.walk(tree) if isinstance(node, ast.Name) and id(node) not in called
    )
    return tree, tuple(dict.fromkeys(names))


def _parsed(text: Any, where: str, what: str) -> tuple[ast.Expression, tuple[str, ...]]:
    """:func:`_syntax_tree` and the names it reads (:func:`_python_tree`)."""
    if not isinstance(text, str):
        raise ExpressionError(f"{where}: expected {what} string, got {text!r}")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"{where}: expression longer than {MAX_LENGTH} characters")
    try:
        return _python_tree(text.strip())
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
    tree, used = _parsed(text, where, "an expression")
    try:
        key = _reading_key(("parse", text.strip()), used, names, functions)
        if key is not None and key in _READ:
            return _fresh(_READ[key])
        out = _Reader(names, functions or {}, where).read(tree)
    except RecursionError:
        raise ExpressionError(f"{where}: expression nested too deeply") from None
    _remember(key, out)
    return out


#: (what was read, the values of the names it reads, the caller's functions) -> what the
#: reader made of it, for this process (:func:`_reading_key`)
_READ: dict[tuple, Any] = {}
#: Readings remembered at most: a long run (the mutants) forgets them all and starts afresh.
_MEMORY = 20_000
#: What a name's lazily computed value may raise before the reader would have met another
#: error first: the reader then reads the text as it always did (and raises what it raises).
_LOOKUP_ERRORS = (ValueError, TypeError, KeyError, AttributeError, ArithmeticError)


def _reading_key(
    what: tuple, used: Sequence[str], names: Mapping[str, Any], functions: Mapping | None
) -> tuple | None:
    """The whole input of one reading: the text (or the form of a matrix), the value of each
    name it reads (a matrix by its class, shape and entries: SymPy's equality is structural,
    so equal values read alike) and the caller's functions. What the reader makes of a text
    depends on these alone, so a remembered reading is the reading itself. None (read it
    afresh): a name the reader would refuse or not find, a value that cannot be compared."""
    values = []
    for name in used:
        if name.startswith("__") or name not in names:
            return None
        try:
            value = names[name]
        except _LOOKUP_ERRORS:
            return None
        frozen = _frozen(value)
        if frozen is None:
            return None
        values.append(frozen)
    extra = () if not functions else tuple(sorted(functions.items(), key=lambda kv: kv[0]))
    return (what, tuple(values), extra)


def _frozen(value: Any) -> Any:
    """A hashable stand-in for a name's value that compares equal exactly when the value
    does (None: none)."""
    if isinstance(value, sp.MatrixBase) and not isinstance(value, sp.ImmutableMatrix):
        return ("matrix", type(value), value.shape, tuple(value))
    if isinstance(value, sp.Basic):
        return value
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (type(value), value)
    return None


def _fresh(value: Any) -> Any:
    """A remembered reading as the caller's own (a mutable matrix copied)."""
    return value.copy() if isinstance(value, sp.MutableDenseMatrix) else value


def _remember(key: tuple | None, value: Any) -> None:
    if key is None:
        return
    if len(_READ) >= _MEMORY:
        _READ.clear()
    _READ[key] = _fresh(value)


def parse_matrix(
    value: Any,
    names: Mapping[str, Any],
    where: str,
    functions: Mapping[str, Callable] | None = None,
) -> sp.Matrix:
    """A printed form: one string, a list of strings (a column) or a list of lists (rows).

    Remembered per process, keyed by the form and the values of the names its strings read
    (:func:`_reading_key`): the claims read the same [define] entries and printed forms in
    the same environments again and again (a claim's printed side, its symbols, each
    correction tried)."""
    key = None
    if isinstance(value, list) and value and len(value) <= MAX_LENGTH:
        texts = [t for row in value for t in (row if isinstance(row, list) else [row])]
        if all(isinstance(t, str) for t in texts):
            form = tuple(tuple(row) if isinstance(row, list) else row for row in value)
            try:
                used = dict.fromkeys(n for t in texts for n in _parsed(t, where, "a")[1])
            except ExpressionError:
                used = None  # (read below, which says why)
            if used is not None:
                try:
                    key = _reading_key(("matrix", form), tuple(used), names, functions)
                except RecursionError:  # (read below, which says so)
                    key = None
                if key is not None and key in _READ:
                    return _fresh(_READ[key])
    out = _matrix(value, names, where, functions)
    _remember(key, out)
    return out


def _matrix(
    value: Any,
    names: Mapping[str, Any],
    where: str,
    functions: Mapping[str, Callable] | None = None,
) -> sp.Matrix:
    """:func:`parse_matrix`'s reading."""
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
