"""Mutation testing of the checker: wrong printed forms, made mechanically, must be caught.

For every claim, the strings it owns (its own fields, the ``[define]`` entries it is the
first to read, and a ``[system]``'s rates for the claim that ties them to a derivation,
kind ``system_rates``: :func:`owners`) are mutated one change at a time: each term's sign
flipped, each term doubled, each term dropped, each symbol swapped for the next of its kind
(:func:`derive.proof.vocabulary.same_kind`; a ``[system]`` name for the next of its group,
:func:`peers`) or for one of another kind (:data:`OTHER_KIND`), sin <-> cos, a trig argument
scaled, an exponent raised, a small cross term added (:func:`form_mutants`); printed matrices are
transposed and have two entries swapped (:func:`matrix_mutants`).
Each mutant is judged twice:

* by an *oracle* independent of the checker's search (plain numeric evaluation at seeded
  points: is the mutated claim still true?), which separates wrong mutants from equivalent ones;
* by the checker, whose verdict must not be ``holds`` for a wrong mutant (caught), and must
  be the category the operator calls for (flip, double, trig, scale, exponent, transpose,
  entries: ``fails``; drop and cross: ``fails`` or ``conditional``; swap and other kind:
  ``fails``, or a correction naming one of the swapped glyphs).

A mutated ``[system]`` rate changes the system every loop claim of the file is about: its
owner (the tie) must not read ``holds`` when the oracle finds the mutated rates differ from
the derived ones, and the loop claims are its dependents, checked again.

Claims that only *read* forms others own (through ``law``, ``lyapunov`` or a definition) are
shown to read them: flipping the first term of each such form must change their result.
"""

from __future__ import annotations

import ast
import copy
import fnmatch
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

import sympy as sp

from derive.checker.checker import CITING, TIMED_OUT, Checker, written_names
from derive.checker.oracle import oracle_judgement
from derive.process.timelimit import TimeLimit, time_limit
from derive.proof.claimfile import (
    DERIVED_DYNAMIC_LAWS,
    DERIVED_LAWS,
    ClaimEntry,
    ClaimFile,
    System,
)
from derive.proof.compare import Claim
from derive.proof.vocabulary import VOCABULARY, is_state, same_kind

#: Fields whose strings are printed forms a claim owns.
OWN_FIELDS = ("printed", "lhs", "rhs", "expression", "matrices", "law", "lyapunov", "dynamic_law")


@dataclass(frozen=True)
class Site:
    """One string of a claims file: a claim field, a [define] entry or a rate of the file's
    [system], and its index path."""

    kind: str  # "claim", "define" or "system"
    name: str  # the field or define name ("rates" of a [system])
    path: tuple[int, ...]  # index into nested lists ((): the value is a string)
    text: str


@dataclass(frozen=True)
class Mutant:
    claim_id: str
    site: Site
    operator: str  # flip | double | drop | swap
    text: str  # the mutated string
    change: str  # what was changed, for the report
    swapped: tuple[str, str] | None = None
    dropped_names: frozenset[str] = frozenset()


@dataclass
class Outcome:
    mutant: Mutant
    wrong: bool | None  # oracle: the mutated claim is false (None: no oracle for this kind)
    status: str
    condition: str
    note: str
    caught: bool
    category_right: bool | None
    #: the claims that read or cite the mutated form, checked again: id -> (status, condition)
    dependents: dict[str, tuple[str, str]] = field(default_factory=dict)
    #: checks that stopped on an exception or timed out (the mutant's own, a dependent's,
    #: or "oracle"): id -> note
    stopped: dict[str, str] = field(default_factory=dict)

    @property
    def judged(self) -> bool:
        """The checker's own verdict on the mutant was reached (no exception, no time-out)."""
        return self.mutant.claim_id not in self.stopped


class Read(NamedTuple):
    """Does claim ``claim_id`` read [define] entry ``name``? (see :func:`reads`)"""

    claim_id: str
    name: str
    changed: bool  # flipping the entry's first term changed the claim's result
    invariant: bool  # unchanged, and the oracle shows the claim true whatever that term
    stopped: str = ""  # the check stopped or timed out: its note (neither of the above)


# --------------------------------------------------------------------------------------
# Sites
# --------------------------------------------------------------------------------------
def _strings(value: Any, path: tuple[int, ...] = ()) -> Iterator[tuple[tuple[int, ...], str]]:
    if isinstance(value, str):
        yield path, value
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _strings(v, (*path, i))


#: The key of :func:`owners` under which a file's ``[system]`` rates are owned (no [define]
#: name can be it).
SYSTEM = "[system]"


def owners(cf: ClaimFile) -> dict[str, str]:
    """Each [define] entry's owner: the first claim (in file order) that reads it; and the
    owner of a ``[system]``'s rates (key :data:`SYSTEM`): the first ``system_rates`` claim
    (the claim that ties them to a derivation), else the first claim that is not citing and
    reads the loop (has a ``law`` or a ``lyapunov``)."""
    out: dict[str, str] = {}
    for entry in cf.claims:
        for name in sorted(
            written_names([entry.get(k) for k in OWN_FIELDS if entry.get(k)], cf.define)
        ):
            if name in cf.define and name not in out:
                out[name] = entry.id
    if cf.system is not None:
        tie = [c for c in cf.claims if c.kind == "system_rates"]
        loop = [c for c in cf.claims if c.kind not in CITING and reads_system(c)]
        if tie or loop:
            out[SYSTEM] = (tie or loop)[0].id
    return out


def reads_system(entry: ClaimEntry) -> bool:
    """Does a claim's verdict read a file's ``[system]`` (its loop, or its rates' tie)?"""
    return entry.kind == "system_rates" or any(
        entry.get(k) is not None for k in ("law", "lyapunov")
    )


def own_sites(entry: ClaimEntry, cf: ClaimFile, owner: Mapping[str, str]) -> list[Site]:
    """The strings a claim owns: its inline fields that are not bare [define] names or derived
    law names, the [define] entries it owns, and the [system]'s rates if it owns them."""
    sites = []
    for key in OWN_FIELDS:
        value = entry.get(key)
        if value is None or value in DERIVED_LAWS or value in DERIVED_DYNAMIC_LAWS:
            continue
        if isinstance(value, str) and value.strip() in cf.define:
            continue
        sites += [Site("claim", key, p, t) for p, t in _strings(value)]
    for name in cf.define:
        if owner.get(name) == entry.id:
            sites += [Site("define", name, p, t) for p, t in _strings(cf.define[name])]
    if cf.system is not None and owner.get(SYSTEM) == entry.id:
        sites += [Site("system", "rates", (i,), t) for i, t in enumerate(cf.system.rates)]
    return sites


def read_defines(entry: ClaimEntry, cf: ClaimFile) -> list[str]:
    """[define] entries a claim reads, in file order."""
    names = written_names([entry.get(k) for k in OWN_FIELDS if entry.get(k)], cf.define)
    return [n for n in cf.define if n in names]


# --------------------------------------------------------------------------------------
# Operators on one string
# --------------------------------------------------------------------------------------
def _is_addsub(node: ast.AST) -> bool:
    return isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Sub))


def _is_zero(node: ast.AST) -> bool:
    return isinstance(node, ast.Constant) and node.value == 0


def _names(node: ast.AST) -> frozenset[str]:
    return frozenset(n.id for n in ast.walk(node) if isinstance(n, ast.Name))


def _mutate(tree: ast.Expression, index: int, action) -> str:
    """Apply ``action(node, parent_info)`` to the index-th node of a fresh copy of ``tree``."""
    t = copy.deepcopy(tree)
    nodes = list(ast.walk(t))
    action(t, nodes[index])
    return ast.unparse(ast.fix_missing_locations(t))


def term_mutants(text: str) -> list[tuple[str, str, str, frozenset[str]]]:
    """(operator, mutated text, change, names of the changed term) for every term of ``text``."""
    tree = ast.parse(text, mode="eval")
    nodes = list(ast.walk(tree))
    parent: dict[int, tuple[ast.AST, str]] = {}
    for node in nodes:
        for fld, child in ast.iter_fields(node):
            if isinstance(child, ast.AST):
                parent[id(child)] = (node, fld)
    out: list[tuple[str, str, str, frozenset[str]]] = []

    def replace_node(t: ast.Expression, old: ast.AST, new: ast.AST) -> None:
        for node in ast.walk(t):
            for fld, child in ast.iter_fields(node):
                if child is old:
                    setattr(node, fld, new)
                    return

    terms: list[tuple[int, str]] = []  # (index of the term node, "left" | "right" | "root")
    for node in nodes:
        if _is_addsub(node):
            terms.append((nodes.index(node.right), "right"))
            if not _is_addsub(node.left):
                terms.append((nodes.index(node.left), "left"))
    if not _is_addsub(tree.body):
        terms.append((nodes.index(tree.body), "root"))
    for idx, side in terms:
        term = nodes[idx]
        if _is_zero(term):
            continue
        shown = ast.unparse(term)
        names = _names(term)

        def flip(t, n, side=side):
            if side == "right":
                par = next(p for p in ast.walk(t) if _is_addsub(p) and p.right is n)
                par.op = ast.Sub() if isinstance(par.op, ast.Add) else ast.Add()
            else:
                replace_node(t, n, ast.UnaryOp(ast.USub(), n))

        def double(t, n):
            replace_node(t, n, ast.BinOp(ast.Constant(2), ast.Mult(), n))

        def drop(t, n, side=side):
            if side == "root":
                replace_node(t, n, ast.Constant(0))
                return
            par = next(p for p in ast.walk(t) if _is_addsub(p) and (p.right is n or p.left is n))
            if side == "right":
                keep: ast.AST = par.left
            else:
                keep = (
                    par.right if isinstance(par.op, ast.Add) else ast.UnaryOp(ast.USub(), par.right)
                )
            if t.body is par:
                t.body = keep
            else:
                replace_node(t, par, keep)

        for op, act in (("flip", flip), ("double", double), ("drop", drop)):
            out.append((op, _mutate(tree, idx, act), f"{op} term '{shown}'", names))
    return [m for m in out if m[1] != ast.unparse(tree)]


def swap_mutants(
    text: str, vocabulary: Mapping[str, Any], system: System | None = None
) -> list[tuple[str, str, tuple[str, str]]]:
    """(mutated text, change, (old, new)) for every occurrence of a vocabulary name, or of a
    name of the file's ``[system]`` (swapped for the next of its group: :func:`peers`)."""
    tree = ast.parse(text, mode="eval")
    nodes = list(ast.walk(tree))
    out = []
    for idx, node in enumerate(nodes):
        if isinstance(node, ast.Name) and (
            node.id in vocabulary or (system is not None and node.id in system.names)
        ):
            others = peers(node.id, system)
            if not others:
                continue
            new = others[0]

            def act(t, n, new=new):
                n.id = new

            out.append((_mutate(tree, idx, act), f"swap '{node.id}' -> '{new}'", (node.id, new)))
    return out


def peers(name: str, system: System | None = None) -> list[str]:
    """The names a symbol swap may put for ``name``: a ``[system]`` name's others of its group
    (states, parameters or gains, in the table's order: e_lat -> theta_e), else the
    vocabulary's of its kind (:func:`derive.proof.vocabulary.same_kind`)."""
    if system is not None and name in system.names:
        group = next(g for g in (system.states, system.parameters, system.gains) if name in g)
        return [n for n in group if n != name]
    return same_kind(name) if name in VOCABULARY else []


#: A symbol for one of another kind (a velocity for its reference, ...): d*omega -> d*omega_r.
OTHER_KIND = {"omega": "omega_r", "omega_r": "omega", "v": "v_r", "v_r": "v"}
#: The operators beyond flip/double/drop/swap (issue 17), each with its expected category.
FORM_OPERATORS = ("trig", "scale", "exponent", "kind", "cross", "spelled", "reverse")
#: The operator on a claim's stated conditions (its ``assume`` entries, issue 30).
CONDITION_OPERATORS = ("factor",)
MATRIX_OPERATORS = ("transpose", "entries")


def form_mutants(
    text: str, system: System | None = None
) -> list[tuple[str, str, str, frozenset[str]]]:
    """(operator, mutated text, change, names) of the form operators: sin <-> cos, a trig
    argument scaled (x -> x/2, 2 x), a constant exponent n -> n + 1, a symbol for one of
    another kind (:data:`OTHER_KIND`), a small cross term of the first two names added (of
    the first two states where there are two: the vocabulary's and the ``[system]``'s)."""
    tree = ast.parse(text, mode="eval")
    nodes = list(ast.walk(tree))
    out = []
    for idx, node in enumerate(nodes):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            fn = node.func.id
            if fn in ("sin", "cos"):
                other = "cos" if fn == "sin" else "sin"

                def trig(t, n, other=other):
                    n.func.id = other

                shown = ast.unparse(node)
                out.append(
                    (
                        "trig",
                        _mutate(tree, idx, trig),
                        f"{fn} -> {other} in '{shown}'",
                        _names(node),
                    )
                )
                if fn == "sin":  # the same function spelled as a product (issue 30's trap)

                    def spelled(t, n):
                        arg = n.args[0]
                        half = ast.BinOp(arg, ast.Div(), ast.Constant(2))
                        prod = ast.BinOp(
                            ast.BinOp(
                                ast.Constant(2),
                                ast.Mult(),
                                ast.Call(ast.Name("sin", ast.Load()), [half], []),
                            ),
                            ast.Mult(),
                            ast.Call(ast.Name("cos", ast.Load()), [copy.deepcopy(half)], []),
                        )
                        for node in ast.walk(t):
                            for fld, child in ast.iter_fields(node):
                                if child is n:
                                    setattr(node, fld, prod)
                                    return
                        t.body = prod

                    out.append(
                        (
                            "spelled",
                            _mutate(tree, idx, spelled),
                            f"'{shown}' spelled 2*sin(x/2)*cos(x/2)",
                            _names(node),
                        )
                    )
                for how, scale in (("x/2", (ast.Div(), 2)), ("2x", (ast.Mult(), 2))):

                    def act(t, n, scale=scale):
                        op, k = scale
                        arg = n.args[0]
                        n.args[0] = (
                            ast.BinOp(arg, op, ast.Constant(k))
                            if isinstance(op, ast.Div)
                            else ast.BinOp(ast.Constant(k), op, arg)
                        )

                    out.append(
                        (
                            "scale",
                            _mutate(tree, idx, act),
                            f"argument {how} in '{shown}'",
                            _names(node),
                        )
                    )
        if (
            isinstance(node, ast.BinOp)
            and isinstance(node.op, ast.Pow)
            and isinstance(node.right, ast.Constant)
            and isinstance(node.right.value, int)
        ):

            def power(t, n):
                n.right = ast.Constant(n.right.value + 1)

            out.append(
                (
                    "exponent",
                    _mutate(tree, idx, power),
                    f"exponent of '{ast.unparse(node)}' + 1",
                    _names(node),
                )
            )
        if isinstance(node, ast.Name) and node.id == "v_r":  # a reversed reference

            def reverse(t, n):
                n.id = "(-v_r)"

            out.append(
                (
                    "reverse",
                    _mutate(tree, idx, reverse),
                    "v_r -> -v_r (reference reversed)",
                    frozenset({"v_r"}),
                )
            )
        if isinstance(node, ast.Name) and node.id in OTHER_KIND:
            new = OTHER_KIND[node.id]

            def kind(t, n, new=new):
                n.id = new

            out.append(
                (
                    "kind",
                    _mutate(tree, idx, kind),
                    f"'{node.id}' -> '{new}' (other kind)",
                    frozenset({node.id, new}),
                )
            )
    own = system.names if system is not None else ()
    found = sorted(
        (n.col_offset, n.id)
        for n in nodes
        if isinstance(n, ast.Name)
        and (n.id in own or (n.id in VOCABULARY and isinstance(VOCABULARY[n.id].value, sp.Symbol)))
    )
    names = list(dict.fromkeys(name for _, name in found))
    states = [
        n
        for n in names
        if (system is not None and n in system.states)
        or (n not in own and is_state(VOCABULARY[n].value))
    ]
    pair = (states if len(states) >= 2 else names)[:2]
    if len(pair) == 2:
        cross = f"({text}) + {pair[0]}*{pair[1]}/10"
        out.append(
            (
                "cross",
                ast.unparse(ast.parse(cross, mode="eval")),
                f"cross term {pair[0]}*{pair[1]}/10 added",
                frozenset(pair),
            )
        )
    return [m for m in out if m[1] != ast.unparse(tree)]


def _number(value: float) -> ast.AST:
    """A numeric literal, an integer where the value is one (2.0 -> 2)."""
    return ast.Constant(int(value) if float(value).is_integer() else value)


def factor_mutants(text: str) -> list[tuple[str, str, str, frozenset[str]]]:
    """("factor", mutated text, change, names) of a stated condition (an ``assume`` entry):
    each nonzero number in it doubled and halved (k_y < 1 -> k_y < 2 and k_y < 0.5;
    4*k_x*K_1 >= 1 -> 8*k_x*K_1 >= 1 ...), a factor of 1 left out (2*k_y -> k_y); a
    comparison without a number has its right side doubled and halved (k_x >= k_y ->
    k_x >= 2*k_y). One of each pair loosens the condition: the mutated claim states an
    off-by-a-factor condition, which the oracle (:func:`derive.checker.oracle.condition_wrong`) judges."""
    tree = ast.parse(text, mode="eval")
    if not isinstance(tree.body, ast.Compare):
        return []
    nodes = list(ast.walk(tree))
    exponents = {
        id(n.right) for n in nodes if isinstance(n, ast.BinOp) and isinstance(n.op, ast.Pow)
    }
    numbers = [
        i
        for i, n in enumerate(nodes)
        if isinstance(n, ast.Constant)
        and isinstance(n.value, (int, float))
        and not isinstance(n.value, bool)
        and n.value != 0
        and id(n) not in exponents
    ]
    out = []
    for idx in numbers:
        c = nodes[idx].value
        for scale in (2.0, 0.5):

            def act(t, n, scale=scale, c=c):
                n.value = _number(c * scale).value
                for par in ast.walk(t):  # 1*k -> k
                    if isinstance(par, ast.BinOp) and isinstance(par.op, ast.Mult):
                        for side, other in (("left", "right"), ("right", "left")):
                            if getattr(par, side) is n and n.value == 1:
                                _replace(t, par, getattr(par, other))
                                return

            new = _mutate(tree, idx, act)
            out.append(("factor", new, f"condition '{text}' -> '{new}'", _names(tree)))
    if not numbers and not _is_zero(tree.body.comparators[-1]):
        for scale in (ast.Mult(), ast.Div()):

            def side(t, n, scale=scale):
                rhs = n.comparators[-1]
                n.comparators[-1] = (
                    ast.BinOp(ast.Constant(2), scale, rhs)
                    if isinstance(scale, ast.Mult)
                    else ast.BinOp(rhs, scale, ast.Constant(2))
                )

            new = _mutate(tree, 1, side)
            out.append(("factor", new, f"condition '{text}' -> '{new}'", _names(tree)))
    return [m for m in out if m[1] != ast.unparse(tree)]


def _replace(t: ast.AST, old: ast.AST, new: ast.AST) -> None:
    """Put ``new`` where ``old`` is in ``t`` (the body of an Expression included)."""
    if isinstance(t, ast.Expression) and t.body is old:
        t.body = new
        return
    for node in ast.walk(t):
        for fld, child in ast.iter_fields(node):
            if child is old:
                setattr(node, fld, new)
                return
            if isinstance(child, list) and any(c is old for c in child):
                child[[c is old for c in child].index(True)] = new
                return


def matrix_mutants(site_value: Any) -> list[tuple[str, Any, str]]:
    """(operator, mutated value, change) of a printed matrix (a list of lists of strings):
    transposed (if not symmetric as written), and two different entries of a row or column
    swapped (the first such pair of each row)."""
    if not (isinstance(site_value, list) and site_value and isinstance(site_value[0], list)):
        return []
    rows = [list(r) for r in site_value]
    out = []
    if len(rows) == len(rows[0]):
        tr = [list(c) for c in zip(*rows, strict=True)]
        if tr != rows:
            out.append(("transpose", tr, "matrix transposed"))
    for i, row in enumerate(rows):
        for j in range(len(row) - 1):
            if row[j] != row[j + 1]:
                sw = [list(r) for r in rows]
                sw[i][j], sw[i][j + 1] = sw[i][j + 1], sw[i][j]
                out.append(
                    ("entries", sw, f"entries ({i + 1}, {j + 1}) and ({i + 1}, {j + 2}) swapped")
                )
                break
    return out


def mutants_of(
    entry: ClaimEntry, cf: ClaimFile, owner: Mapping[str, str], every: int = 1
) -> list[Mutant]:
    """The mutants of the strings ``entry`` owns; ``every`` = k keeps, per operator over the
    claim's strings, the 1st, (k+1)th, (2k+1)th ... (a deterministic sample in which every
    claim keeps at least one mutant of each operator it has); printed matrices are also
    transposed and have two entries swapped (all kept)."""
    out = []
    seen: dict[str, int] = {}  # per operator, across the claim's strings
    for site in own_sites(entry, cf, owner):
        per_site = (
            [
                Mutant(entry.id, site, op, text, change, dropped_names=names)
                for op, text, change, names in term_mutants(site.text)
            ]
            + [
                Mutant(entry.id, site, "swap", text, change, swapped=pair)
                for text, change, pair in swap_mutants(site.text, VOCABULARY, cf.system)
            ]
            + [
                Mutant(entry.id, site, op, text, change, dropped_names=names)
                for op, text, change, names in form_mutants(site.text, cf.system)
            ]
        )
        for m in per_site:
            k = seen[m.operator] = seen.get(m.operator, -1) + 1
            if k % every == 0:
                out.append(m)
    for site in condition_sites(entry):
        for op, text, change, names in factor_mutants(site.text):
            m = Mutant(entry.id, site, op, text, change, dropped_names=names)
            k = seen[m.operator] = seen.get(m.operator, -1) + 1
            if k % every == 0:
                out.append(m)
    for site in matrix_sites(entry, cf, owner):
        for op, value, change in matrix_mutants(site_value(cf, entry, site)):
            out.append(Mutant(entry.id, site, op, value, change))
    return out


def judged_mutants(
    entry: ClaimEntry, cf: ClaimFile, owner: Mapping[str, str], every: int = 1
) -> list[Mutant]:
    """The mutants of one claim that the mutation run judges: those of :func:`mutants_of`;
    of a citing claim (all_of, gains, stability: its verdict reads others') only the
    mutants of its stated conditions (:func:`condition_sites`)."""
    if entry.kind not in CITING:
        return mutants_of(entry, cf, owner, every)
    if not condition_sites(entry):
        return []
    return [m for m in mutants_of(entry, cf, owner, every) if m.operator in CONDITION_OPERATORS]


def condition_sites(entry: ClaimEntry) -> list[Site]:
    """The conditions a claim states: its ``assume`` entries (the paper's claims have none;
    second sources and third-source-like files do)."""
    return [Site("claim", "assume", p, t) for p, t in _strings(entry.get("assume") or [])]


def matrix_sites(entry: ClaimEntry, cf: ClaimFile, owner: Mapping[str, str]) -> list[Site]:
    """The printed matrices (lists of lists) a claim owns, as whole values (path ())."""
    sites = []
    for key in OWN_FIELDS:
        value = entry.get(key)
        if isinstance(value, list) and value and isinstance(value[0], list):
            sites.append(Site("claim", key, (), ""))
    for name in cf.define:
        value = cf.define[name]
        if owner.get(name) == entry.id and isinstance(value, list) and isinstance(value[0], list):
            sites.append(Site("define", name, (), ""))
    return sites


def site_value(cf: ClaimFile, entry: ClaimEntry, site: Site) -> Any:
    return cf.define[site.name] if site.kind == "define" else entry.get(site.name)


# --------------------------------------------------------------------------------------
# Applying a mutant
# --------------------------------------------------------------------------------------
def _set(value: Any, path: tuple[int, ...], text: str) -> Any:
    if not path:
        return text
    out = list(value)
    out[path[0]] = _set(value[path[0]], path[1:], text)
    return out


def apply(cf: ClaimFile, mutant: Mutant) -> tuple[ClaimFile, ClaimEntry]:
    """The claims file with one string changed, and the mutated claim."""
    site = mutant.site
    define = dict(cf.define)
    claims = list(cf.claims)
    idx = next(i for i, c in enumerate(claims) if c.id == mutant.claim_id)
    system = cf.system
    if site.kind == "system":
        system = replace(system, rates=tuple(_set(list(system.rates), site.path, mutant.text)))
    elif site.kind == "define":
        define[site.name] = _set(define[site.name], site.path, mutant.text)
    else:
        entry = claims[idx]
        fields = {**entry.fields, site.name: _set(entry.fields[site.name], site.path, mutant.text)}
        claims[idx] = replace(entry, fields=fields)
    new = replace(cf, define=define, claims=tuple(claims), system=system)
    return new, claims[idx]


# --------------------------------------------------------------------------------------
# Scoring
# --------------------------------------------------------------------------------------
def _category_right(
    m: Mutant, claim: Claim, wrong: bool | None, base: Claim, partly: bool = False
) -> bool | None:
    """Is the verdict the category the operator calls for? (None: not scored) A mutant the
    oracle finds true at some parameter points of its set and false at others (``partly``)
    is in its category when it reads ``conditional`` (doubling a cross term moves
    Sylvester's k_x < 1 to 2 k_x < 1: neither holds nor fails)."""
    if wrong is None:
        return None
    if not wrong:  # still true: holds, or the original's own verdict (e.g. the same correction)
        return claim.status in ("holds", base.status)
    if partly and claim.status == "conditional":
        return True
    if m.operator in ("flip", "double"):
        return claim.status == "fails"
    if m.operator in ("drop", "cross", "reverse", "factor"):  # may read conditional (d = 0,
        # v_r >= 0; the condition the mutated one is off from)
        return claim.status in ("fails", "conditional")
    if m.operator in ("trig", "scale", "exponent", "transpose", "entries"):
        return claim.status == "fails"
    if m.operator == "kind":
        m = replace(m, swapped=tuple(sorted(m.dropped_names)))
    if m.operator in ("swap", "kind"):
        if claim.status == "fails":
            return True
        if claim.status in ("corrected", "conditional") and m.swapped:
            return any(_glyph(n) in claim.note for n in m.swapped)
        return False
    return None


def _glyph(name: str) -> str:
    """How a correction note names a symbol ('phi~' for e_phi, 'theta-dot' for thetadot ...)."""
    return {
        "e_phi": "phi~",
        "thetadot": "theta-dot",
        "phidot": "phi-dot",
        "xdot": "x-dot",
        "ydot": "y-dot",
        "omega_L": "left/right",
        "omega_R": "left/right",
    }.get(name, name)


def dependents(cf: ClaimFile, mutant: Mutant) -> list[ClaimEntry]:
    """The claims besides the mutated one whose result may change, in file order: those that
    read a mutated [define] entry, and, transitively, the claims citing any affected claim
    (all_of by pattern, gains by map; stability claims use every gain map)."""
    hit = {mutant.claim_id}
    if mutant.site.kind == "define":
        hit |= {c.id for c in cf.claims if mutant.site.name in read_defines(c, cf)}
    if mutant.site.kind == "system":  # every claim about the loop, and the other ties
        hit |= {c.id for c in cf.claims if reads_system(c)}
    for _ in range(len(cf.claims)):
        before = len(hit)
        maps = any(c.kind == "gain_map" and c.id in hit for c in cf.claims)
        for c in cf.claims:
            cites = [c.get("map")] if c.kind == "gains" else c.get("of") or []
            if any(fnmatch.fnmatchcase(h, p) for h in hit for p in cites) or (
                maps and c.kind == "stability" and c.get("values") is not None
            ):
                hit.add(c.id)
        if len(hit) == before:
            break
    return [c for c in cf.claims if c.id in hit and c.id != mutant.claim_id]


def _stopped(claim: Claim) -> bool:
    """The check raised or reached its time limit (no verdict of the checker's own)."""
    return claim.status == "undecided" and claim.note.startswith(("the check stopped", TIMED_OUT))


def _oracle(
    checker: Checker, mutant, original, seed: int, site: Site | None = None
) -> tuple[bool | None, str, bool]:
    """:func:`derive.checker.oracle.oracle_judgement` (for a mutated stated condition,
    ``site`` an ``assume`` entry: its condition oracle) within the checker's time limit:
    (wrong, "", partly), or (None, the reason, False) past it."""
    try:
        with time_limit(checker.claim_timeout, checker.timeout_cpu):
            condition = site is not None and site.name == "assume"
            wrong, partly = oracle_judgement(checker, mutant, original, seed, condition)
            return wrong, "", partly
    except TimeLimit as exc:
        return None, f"the oracle {exc}", False


def run_mutants(
    checker: Checker,
    cf: ClaimFile,
    baseline: Mapping[str, Claim],
    seed: int,
    only: Sequence[str] | None = None,
    every: int = 1,
    with_dependents: bool = False,
    operators: Sequence[str] | None = None,
) -> list[Outcome]:
    """Every mutant (``every`` > 1: the sample of :func:`mutants_of`) of every (non-citing)
    claim of ``cf``, judged by the oracle and the checker; ``with_dependents``: the claims
    that read or cite the mutated form (:func:`dependents`) are checked again too;
    ``operators``: only the mutants of these operators."""
    owner = owners(cf)
    out = []
    for entry in cf.claims:
        if only is not None and entry.id not in only:
            continue
        base = baseline[entry.id]
        for m in judged_mutants(entry, cf, owner, every):
            if operators is not None and m.operator not in operators:
                continue
            mcf, mentry = apply(cf, m)
            try:
                claim = checker.check(mentry, mcf, baseline)
            except ValueError as exc:  # a mutant the reader refuses (e.g. a shape error)
                claim = Claim(entry.id, entry.text, "", "fails", note=f"refused: {exc}")
            refused = claim.note.startswith("refused:")
            stopped = {entry.id: claim.note} if _stopped(claim) else {}
            deps: dict[str, tuple[str, str]] = {}
            if with_dependents:
                done = {**baseline, entry.id: claim}
                for dep in dependents(mcf, m):
                    try:
                        done[dep.id] = checker.check(dep, mcf, done)
                    except ValueError as exc:  # the reader refuses the mutated form
                        done[dep.id] = Claim(dep.id, dep.text, "", "fails", note=f"refused: {exc}")
                    deps[dep.id] = (done[dep.id].status, done[dep.id].condition)
                    if _stopped(done[dep.id]):
                        stopped[dep.id] = done[dep.id].note
            wrong, why, partly = (
                (True, "", False)
                if refused
                else _oracle(checker, (mentry, mcf), (entry, cf, base), seed, m.site)
            )
            if why:
                stopped["oracle"] = why
            if _stopped(claim):  # no verdict: neither caught nor in any category
                caught = False
            elif wrong is None:  # no oracle: caught when the checker's answer moved
                caught = (claim.status, claim.condition, claim.derived) != (
                    base.status,
                    base.condition,
                    base.derived,
                )
            else:
                moved = (claim.status, claim.condition, claim.note, claim.detail) != (
                    base.status,
                    base.condition,
                    base.note,
                    base.detail,
                )
                caught = claim.status == "fails" or (claim.status != "holds" and moved)
            out.append(
                Outcome(
                    m,
                    wrong,
                    claim.status,
                    claim.condition,
                    claim.note,
                    caught,
                    False
                    if _stopped(claim) and wrong
                    else _category_right(m, claim, wrong, base, partly),
                    deps,
                    stopped,
                )
            )
    return out


def reads(checker: Checker, cf: ClaimFile, baseline: Mapping[str, Claim]) -> list[Read]:
    """For each claim and each [define] entry it reads but does not own (and a file's
    ``[system]``, named :data:`SYSTEM`, for each claim about its loop but its owner): does
    flipping that entry's (the first rate's) first term change the claim's result, and if
    not, is the claim invariant under it (still true by the oracle, e.g. (19) holds for any
    kinematic law)? A check that stops or times out is neither (its note in ``stopped``)."""
    owner = owners(cf)
    out = []
    for entry in cf.claims:
        if entry.kind in CITING:
            continue
        sites = [
            (name, Site("define", name, *next(_strings(cf.define[name]))))
            for name in read_defines(entry, cf)
            if owner.get(name) != entry.id
        ]
        if cf.system is not None and reads_system(entry) and owner.get(SYSTEM) != entry.id:
            sites.append((SYSTEM, Site("system", "rates", (0,), cf.system.rates[0])))
        for name, site in sites:
            flips = [t for op, t, _, _ in term_mutants(site.text) if op == "flip"]
            if not flips:
                continue
            m = Mutant(entry.id, site, "flip", flips[0], f"flip first term of {name}")
            mcf, mentry = apply(cf, m)
            claim = checker.check(mentry, mcf, baseline)
            if _stopped(claim):
                out.append(Read(entry.id, name, False, False, claim.note))
                continue
            base = baseline[entry.id]
            changed = (claim.status, claim.condition, claim.derived) != (
                base.status,
                base.condition,
                base.derived,
            )
            invariant, why = False, ""
            if not changed:
                wrong, why, _ = _oracle(checker, (mentry, mcf), (entry, cf, base), checker.seed)
                invariant = wrong is False and claim.status == base.status
            out.append(Read(entry.id, name, changed, invariant, why))
    return out


def score(outcomes: Sequence[Outcome]) -> dict[str, Any]:
    """Caught and category-right fractions over the wrong mutants (oracle), and the exceptions.
    A mutant whose own check stopped or timed out is counted wrong, not caught and in no
    category (``judged`` leaves it out; ``not_judged`` names it)."""
    wrong = [o for o in outcomes if o.wrong is not False]
    equivalent = [o for o in outcomes if o.wrong is False]
    caught = [o for o in wrong if o.caught]
    scored = [o for o in outcomes if o.category_right is not None]
    right = [o for o in scored if o.category_right]
    return {
        "mutants": len(outcomes),
        "judged": sum(o.judged for o in outcomes),
        "not_judged": [o for o in outcomes if not o.judged],
        "wrong": len(wrong),
        "equivalent": len(equivalent),
        "caught": len(caught),
        "caught_fraction": len(caught) / len(wrong) if wrong else 1.0,
        "category_scored": len(scored),
        "category_right": len(right),
        "category_fraction": len(right) / len(scored) if scored else 1.0,
        "missed": [o for o in wrong if not o.caught],
        "stopped": [o for o in outcomes if o.stopped],
        "wrong_category": [o for o in scored if not o.category_right],
    }
