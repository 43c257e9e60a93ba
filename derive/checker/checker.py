"""Check a claims file against the derivation: one verdict per ``[[claim]]``.

Each claim's printed strings are read by :mod:`derive.proof.reader` into SymPy in a namespace of
the fixed vocabulary, the derived objects, the claim's closed loop and the file's
``[define]`` entries; the comparison is :mod:`derive.proof.compare`. The same rules hold for every
claim (:func:`admissible_zero`): a condition may set only ``d`` or ``k_phi`` to zero, and
never one that the printed form itself contains; a sign may be restricted only for ``v_r``.
Notes are computed from the results, and a note that cites a claim cites its verdict.
"""

from __future__ import annotations

import ast
import fnmatch
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import sympy as sp

from derive import STATUSES
from derive.algebra import symbols as s
from derive.algebra.solving import linear_solution
from derive.algebra.trigpoly import factor_once
from derive.checker.objects import LOOP_OBJECTS, Loop, Obj, model_objects
from derive.checker.stability_claims import stability_claim
from derive.checker.system_rates import SystemSource, system_rates_claim, tied
from derive.model.control import Control
from derive.model.model import Model
from derive.process.forking import fork_context
from derive.process.timelimit import TimeLimit, time_limit
from derive.proof.assumptions import (
    AssumptionError,
    back,
    in_user_symbols,
    read_assumptions,
    slack_inverse,
    substitution,
)
from derive.proof.claimfile import (
    DERIVED_DYNAMIC_LAWS,
    DERIVED_LAWS,
    ClaimEntry,
    ClaimFile,
    ClaimFileError,
    System,
)
from derive.proof.compare import (
    CONDITION_AGREEMENT,
    CONDITION_POINTS,
    Claim,
    Printed,
    at_text,
    capped,
    check_equal,
    check_positive_definite,
    check_positive_function,
    check_sign,
    fmt,
    relation_text,
    sample_points,
    zero_opinion,
)
from derive.proof.definite import checked_condition
from derive.proof.reader import ExpressionError, parse_matrix
from derive.proof.vocabulary import (
    MAY_BE_NONNEGATIVE,
    MAY_VANISH,
    VOCABULARY,
    declared,
    is_state,
)

ORDER = STATUSES  # verdicts from best to worst (derive.STATUSES)


class ClaimCheckError(ValueError):
    """A claim that names something the checker does not have (one line)."""


# --------------------------------------------------------------------------------------
# Namespaces
# --------------------------------------------------------------------------------------
class Namespace(Mapping):
    """Names for the reader: layers searched in order; callables are evaluated on first use."""

    def __init__(self, *layers: Mapping[str, Any]):
        self.layers = layers
        self.cache: dict[str, Any] = {}

    def __getitem__(self, key: str) -> Any:
        if key in self.cache:
            return self.cache[key]
        for layer in self.layers:
            if key in layer:
                value = layer[key]
                value = value() if callable(value) and not isinstance(value, sp.Basic) else value
                self.cache[key] = value
                return value
        raise KeyError(key)

    def __contains__(self, key: object) -> bool:
        return any(key in layer for layer in self.layers)

    def __iter__(self) -> Iterator[str]:
        seen: set[str] = set()
        for layer in self.layers:
            for k in layer:
                if k not in seen:
                    seen.add(k)
                    yield k

    def __len__(self) -> int:
        return len(set().union(*[set(layer) for layer in self.layers]))


def ddt(expr: Any) -> Any:
    """d/dt along the model's coordinates and velocities (x' = xdot, ..., v' = vdot)."""
    return s.time_derivative(sp.Matrix(expr) if isinstance(expr, list) else expr, s.Q_RATES)


FUNCTIONS = {"ddt": ddt}
VOCAB_VALUES = {k: v.value for k, v in VOCABULARY.items()}


class Definitions(Mapping):
    """A file's ``[define]`` entries, parsed on first use in a given namespace."""

    def __init__(
        self, define: Mapping[str, Any], source: str, system: System | None = None
    ) -> None:
        self.define = define
        self.source = source
        #: the file's [system] (its own error dynamics) and the symbols of its names
        self.system = system
        self.names: dict[str, sp.Symbol] = (
            {} if system is None else declared(system.states, system.parameters, system.gains)
        )
        self.outer: Mapping[str, Any] = {}
        self.active: set[str] = set()

    def bind(self, outer: Mapping[str, Any]) -> Definitions:
        d = Definitions(self.define, self.source, self.system)
        d.names = self.names
        d.outer = outer
        return d

    def __getitem__(self, key: str) -> Any:
        if key not in self.define:
            raise KeyError(key)
        if key in self.active:
            raise ExpressionError(f"{self.source}: [define] '{key}' refers to itself")
        self.active.add(key)
        try:
            value = parse_matrix(
                self.define[key], self.outer, f"{self.source}: [define] '{key}'", FUNCTIONS
            )
        finally:
            self.active.discard(key)
        return value[0, 0] if value.shape == (1, 1) else value

    def __contains__(self, key: object) -> bool:
        return key in self.define

    def __iter__(self) -> Iterator[str]:
        return iter(self.define)

    def __len__(self) -> int:
        return len(self.define)


def printed_namespace(env: Mapping[str, Any], defs: Definitions) -> Namespace:
    """Symbols (the vocabulary's, then the names of the file's [system]), then derived and
    loop objects (``env``), then the file's definitions."""
    ns = Namespace(VOCAB_VALUES, defs.names, env, {})
    # definitions read names through ns itself
    ns.layers = (VOCAB_VALUES, defs.names, env, defs.bind(ns))
    return ns


# --------------------------------------------------------------------------------------
# The checker
# --------------------------------------------------------------------------------------
@dataclass
class Checker:
    """Checks the claims of one or more files against one derivation."""

    model: Model
    ctrl: Control
    seed: int
    #: seconds one claim's check may take (None: no limit); past it the claim reads
    #: ``undecided``, "timed out after N s" in its note (derive.process.timelimit)
    claim_timeout: float | None = None
    #: called with each claim's id when its check is done (a progress bar), or None
    progress: Callable[[str], None] | None = None
    #: processes that check claims at once (1: in this process); the verdicts are the same
    jobs: int = 1
    #: ``claim_timeout`` counts this process's CPU time, not wall time (the mutation run:
    #: the same check times out or not however loaded the machine is)
    timeout_cpu: bool = False
    #: the robots' error systems by name, for ``system_rates`` claims (the layer that derives
    #: robots gives it: derive.wheels.control.error_system; None: such a claim is refused)
    systems: SystemSource | None = None
    objects: dict[str, Obj] = field(init=False)
    _loops: dict = field(init=False, default_factory=dict)

    def __post_init__(self) -> None:
        self.objects = model_objects(self.model, self.ctrl)

    # ---------------------------------------------------------------- context
    def _defs(self, cf: ClaimFile) -> Definitions:
        fixed = set(VOCABULARY) | set(self.objects) | set(LOOP_OBJECTS)
        clash = sorted(set(cf.define) & fixed)
        if clash:
            raise ClaimFileError(
                f"{cf.source}: [define] '{clash[0]}' shadows a symbol or derived object; "
                "pick another name"
            )
        names = set(cf.system.names) if cf.system is not None else set()
        clash = sorted(names & (fixed | set(cf.define) | set(FUNCTIONS)))
        if clash:
            raise ClaimFileError(
                f"{cf.source}: [system] name '{clash[0]}' shadows a symbol, derived object or "
                "[define] entry; pick another name"
            )
        return Definitions(cf.define, cf.source, cf.system)

    def system(self, defs: Definitions) -> tuple[sp.Matrix, sp.Matrix] | None:
        """The file's [system] read: (state, rates), the rates over its names, the
        vocabulary and the inputs V = [v, omega] ([define] entries are not read there: the
        system is the file's fixed part), once per system and process."""
        sysd = defs.system
        if sysd is None:
            return None
        key = ("system", sysd)
        if key not in self._loops:
            ns = Namespace(VOCAB_VALUES, defs.names)
            where = f"{defs.source}: [system] field 'rates'"
            rates = parse_matrix(list(sysd.rates), ns, where, FUNCTIONS)
            state = sp.Matrix([defs.names[n] for n in sysd.states])
            self._loops[key] = (state, rates)
        return self._loops[key]

    def symbol(self, entry: ClaimEntry, key: str, name: str, defs: Definitions) -> sp.Symbol:
        """A symbol a claim names in a list field (``variables``, ``unknowns``): the
        vocabulary's or the file's [system]'s; one line naming the field otherwise."""
        if name in defs.names:
            return defs.names[name]
        return _symbol(entry, key, name)

    def _form(self, entry: ClaimEntry, key: str, defs: Definitions, env: Mapping) -> Any:
        """A field that is a printed form: a [define] name or an inline form."""
        ns = printed_namespace(env, defs)
        return parse_matrix(entry.get(key), ns, f"{entry.where}: field '{key}'", FUNCTIONS)

    def loop(self, entry: ClaimEntry, defs: Definitions) -> Loop:
        """The closed loop named by a claim's point, law, lyapunov and dynamic_law (cached on
        the printed forms they read, so claims about one loop share its derivation)."""
        fields = tuple(repr(entry.get(k)) for k in ("point", "law", "lyapunov", "dynamic_law"))
        used = written_names(
            [entry.get(k) for k in ("law", "lyapunov", "dynamic_law") if entry.get(k)], defs.define
        )
        key = (fields, tuple(sorted((n, repr(defs.define[n])) for n in used if n in defs.define)))
        key = (key, defs.system)
        if key not in self._loops:
            self._loops[key] = self._new_loop(entry, defs)
        return self._loops[key]

    def _new_loop(self, entry: ClaimEntry, defs: Definitions) -> Loop:
        base_env = {**{k: o.value for k, o in self.objects.items()}, **defs.names}
        loop = Loop(
            self.model,
            self.ctrl,
            point=entry.get("point", "com"),
            with_z=entry.get("dynamic_law") is not None,
            system=self.system(defs),
            names=defs.names,
        )
        law = entry.get("law")
        if law is not None:
            loop.law = (
                self.objects[law].value
                if law in DERIVED_LAWS
                else self._form(entry, "law", defs, base_env)
            )
            if loop.law.shape != (2, 1):
                raise ClaimCheckError(
                    f"{entry.where}: field 'law' must give [v, omega], got shape {loop.law.shape}"
                )
        W = entry.get("lyapunov")
        if W is not None:
            Wm = self._form(entry, "lyapunov", defs, base_env)
            if Wm.shape != (1, 1):
                raise ClaimCheckError(f"{entry.where}: field 'lyapunov' must be a scalar")
            loop.W = Wm[0, 0]
        dyn = entry.get("dynamic_law")
        if dyn is not None:
            if law is None:
                raise ClaimCheckError(f"{entry.where}: a dynamic_law needs a law (V_d)")
            if dyn in DERIVED_DYNAMIC_LAWS:
                if loop.W is None:
                    raise ClaimCheckError(f"{entry.where}: the composite law needs a lyapunov W")
                loop.dynamic = dyn
            else:
                env = {**base_env, "V_d": loop.law, "Vdot_d": lambda: loop.Vdot_d}
                tau = self._form(entry, "dynamic_law", defs, env)
                if tau.shape != (2, 1):
                    raise ClaimCheckError(
                        f"{entry.where}: field 'dynamic_law' must give 2x1 taubar"
                    )
                loop.dynamic = tau
        return loop

    def env(self, loop: Loop) -> dict[str, Any]:
        return {**{k: o.value for k, o in self.objects.items()}, **loop.objects(), **loop.names}

    def derived(self, entry: ClaimEntry, loop: Loop, shape: tuple[int, int] | None) -> Any:
        """The claim's ``object``: an expression over derived objects and symbols (and the
        names of the file's [system])."""
        text = entry.get("object")
        if text.strip() == "0":
            if shape is None:
                raise ClaimCheckError(
                    f"{entry.where}: object '0' needs a printed form for its shape"
                )
            return sp.zeros(*shape)
        ns = Namespace(VOCAB_VALUES, self.env(loop))
        for name in _names_in(text):
            if name in LOOP_OBJECTS and name not in ns:
                need = LOOP_OBJECTS[name][1]
                raise ClaimCheckError(f"{entry.where}: object '{name}' needs the field '{need}'")
        out = parse_matrix(text, ns, f"{entry.where}: field 'object'", FUNCTIONS)
        row = entry.get("entry")
        if row is not None:
            if row > out.rows:
                raise ClaimCheckError(f"{entry.where}: field 'entry' {row} exceeds {out.rows} rows")
            out = out[row - 1 : row, :]
        return out

    def read_forms(self, entry: ClaimEntry, defs: Definitions, loop: Loop) -> set[sp.Symbol]:
        """Symbols the printed forms a claim reads contain: its own strings, its law, W and
        dynamic law, with the named objects they use (Cbar written in a form brings its d)."""
        syms: set[sp.Symbol] = set()
        env = self.env(loop)
        for key in ("printed", "lhs", "rhs", "expression", "matrices"):
            if entry.get(key) is not None:
                for expr in self._printed_parts(entry, key, defs, env):
                    syms |= expr.free_symbols
        if loop.law is not None and entry.get("law") not in DERIVED_LAWS:
            syms |= loop.law.free_symbols
        if loop.W is not None:
            syms |= loop.W.free_symbols
        if isinstance(loop.dynamic, sp.MatrixBase):
            syms |= loop.dynamic.free_symbols
        return syms

    def _printed_parts(self, entry, key, defs, env) -> list[sp.Matrix]:
        """The printed forms of a field: one, or each of ``matrices``."""
        if key != "matrices":
            return [self._form(entry, key, defs, env)]
        ns = printed_namespace(env, defs)
        where = f"{entry.where}: field 'matrices'"
        return [parse_matrix(v, ns, where, FUNCTIONS) for v in entry.get(key)]

    # ---------------------------------------------------------------- kinds
    def check(self, entry: ClaimEntry, cf: ClaimFile, done: Mapping[str, Claim]) -> Claim:
        defs = self._defs(cf)
        handler = {
            "equals": self.check_equals,
            "nonnegative": self.check_sign_kind,
            "nonpositive": self.check_sign_kind,
            "positive_definite": self.check_pd,
            "gain_map": self.check_gain_map,
            "stability": self.check_stability,
            "all_of": self.check_all_of,
            "gains": self.check_gains,
            "system_rates": self.check_system_rates,
        }[entry.kind]
        try:
            with time_limit(self.claim_timeout, self.timeout_cpu):
                return capped(handler(entry, cf, defs, done))
        except USER_ERRORS:
            raise  # a malformed claim: refused, one line naming the field
        except TimeLimit as exc:
            return timed_out_claim(entry, exc)
        except Exception as exc:  # noqa: BLE001 - one claim's failure never loses the report
            return stopped_claim(entry, exc)

    @staticmethod
    def equals_builder(entry: ClaimEntry, defs: Definitions):
        """The printed side of an ``equals`` claim as a function of the objects' environment
        (so corrections can rebind objects): ``printed``, or ``lhs - rhs``.

        The form built in one environment is remembered for it (the claim's own and every
        correction that renames only glyphs, not objects, read the same environment: the
        printed form is parsed once for all of them, not once per correction tried); each
        call gets its own copy."""
        built: list[tuple[Mapping[str, Any], sp.Matrix]] = []

        def build(e: Mapping[str, Any]) -> sp.Matrix:
            for env, form in built:
                if env is e:
                    return sp.Matrix(form)
            form = read(e)
            built.append((e, form))
            return sp.Matrix(form)

        def read(e: Mapping[str, Any]) -> sp.Matrix:
            ns = printed_namespace(e, defs)
            where = entry.where
            if entry.get("printed") is not None:
                return parse_matrix(
                    entry.get("printed"), ns, f"{where}: field 'printed'", FUNCTIONS
                )
            lhs = parse_matrix(entry.get("lhs"), ns, f"{where}: field 'lhs'", FUNCTIONS)
            rhs = parse_matrix(entry.get("rhs"), ns, f"{where}: field 'rhs'", FUNCTIONS)
            if lhs.shape != rhs.shape:
                raise ClaimCheckError(f"{where}: lhs has shape {lhs.shape}, rhs {rhs.shape}")
            return lhs - rhs

        return build

    def check_equals(self, entry, cf, defs, done) -> Claim:
        loop = self.loop(entry, defs)
        env = self.env(loop)
        build = self.equals_builder(entry, defs)
        raw = build(env)
        derived = self.derived(entry, loop, raw.shape)
        facts = [loop.fact(f) for f in entry.get("facts", [])]
        conditions = admissible_zero(self.read_forms(entry, defs, loop))
        claim = check_equal(
            Printed(entry.id, entry.text, build),
            derived,
            env,
            facts=facts,
            conditions=conditions,
            seed=self.seed,
            derived_text=_derived_text(entry, derived),
        )
        claim.printed_expr, claim.derived_expr = raw, derived
        return claim

    def check_sign_kind(self, entry, cf, defs, done) -> Claim:
        loop = self.loop(entry, defs)
        if entry.get("expression") is not None:
            q = self._printed_parts(entry, "expression", defs, self.env(loop))[0]
        else:
            q = self.derived(entry, loop, None)
        if q.shape != (1, 1):
            raise ClaimCheckError(
                f"{entry.where}: a sign claim needs a scalar, got shape {q.shape}"
            )
        read = self.read_forms(entry, defs, loop)
        conds: list = [(sym, "zero") for sym in admissible_zero(read)]
        conds += [(sym, "nonneg") for sym in MAY_BE_NONNEGATIVE]
        conds.sort(key=lambda c: _CONDITION_ORDER.index(c[0]))

        sign = -1 if entry.kind == "nonpositive" else +1

        def run(subs: Mapping) -> Claim:
            quantity = q[0, 0].subs(subs)
            claim = check_sign(
                entry.id, entry.text, quantity, sign=sign, conditions=conds, seed=self.seed
            )
            return sign_condition_checked(claim, sign * quantity, self.seed)

        claim = self.assumed(entry, defs, loop, q.free_symbols, run)
        claim.derived_expr = factor_once(q[0, 0])
        return claim

    def assumed(self, entry, defs, loop, prefer, run) -> Claim:
        """The claim decided under its ``assume`` entries (see :mod:`derive.proof.assumptions`):
        ``run(subs)`` checks it with the assumed set's parametrization substituted."""
        texts = entry.get("assume")
        if not texts:
            return run({})
        ns = printed_namespace(self.env(loop), defs)
        prefer = sorted(prefer, key=str)
        try:
            asm = read_assumptions(texts, ns, entry.where, prefer)
        except AssumptionError as exc:
            raise ClaimCheckError(str(exc)) from None
        subs = substitution(asm, prefer)
        claim = run(subs)
        claim.note = _in_user_symbols(claim, slack_inverse(subs))
        names = ", ".join(a.text for a in asm)
        if claim.status == "holds":
            unneeded = [
                a.text
                for i, a in enumerate(asm)
                if run(substitution([*asm[:i], *asm[i + 1 :]], prefer)).status == "holds"
            ]
            head = f"holds under {names}" + (
                f"; not needed: {', '.join(unneeded)}" if unneeded else "; each is needed"
            )
        elif claim.status == "conditional":
            head = f"under {names} it still needs {claim.condition}"
        elif claim.status == "fails":
            head = f"fails even under {names}"
        else:
            head = f"under {names}"
        cex = back(claim.counterexample, subs)
        note = claim.note
        if claim.counterexample and cex != claim.counterexample:  # the point in the symbols
            note = note.replace(at_text(claim.counterexample), at_text(cex))
        claim.note = f"{head}; {note}" if note else head
        claim.counterexample = cex
        return claim

    def check_pd(self, entry, cf, defs, done) -> Claim:
        loop = self.loop(entry, defs)
        env = self.env(loop)
        if entry.get("expression") is not None:
            W = self._printed_parts(entry, "expression", defs, env)[0]
            if W.shape != (1, 1):
                raise ClaimCheckError(f"{entry.where}: field 'expression' must be a scalar")
            variables = [self.symbol(entry, "variables", v, defs) for v in entry.get("variables")]

            def run(subs: Mapping) -> Claim:
                return check_positive_function(
                    entry.id, entry.text, W[0, 0].subs(subs), variables, seed=self.seed
                )

            claim = self.assumed(entry, defs, loop, W.free_symbols, run)
            claim.printed_expr = W
            return claim
        if entry.get("matrices") is not None:
            mats = self._printed_parts(entry, "matrices", defs, env)
            named = {f"{entry.get('matrices')[i]}": m for i, m in enumerate(mats)}
        else:
            named = {entry.get("object"): self.derived(entry, loop, None)}
        for name, m in named.items():
            if m.rows != m.cols:
                raise ClaimCheckError(f"{entry.where}: '{name}' is not square ({m.shape})")
        return check_positive_definite(entry.id, entry.text, named, seed=self.seed)

    def check_gain_map(self, entry, cf, defs, done) -> Claim:
        env = {k: o.value for k, o in self.objects.items()}
        printed = self._printed_parts(entry, "printed", defs, env)[0]
        target = self.derived(entry, Loop(self.model, self.ctrl), printed.shape)
        unknowns = [self.symbol(entry, "unknowns", u, defs) for u in entry.get("unknowns")]
        return gain_map_claim(entry, printed, target, unknowns, self.seed)

    def check_stability(self, entry, cf, defs, done) -> Claim:
        loop = self.loop(entry, defs)
        values = entry.get("values")
        if isinstance(values, str):
            values = cf.values[values]
        # the printed law and W as written; of the dynamic law only the symbols written in it
        # (its Mbar, Cbar are derived objects: their d is the tracked point's, not a term)
        read = set().union(*[e.free_symbols for e in (loop.law, loop.W) if e is not None])
        if entry.get("law") in DERIVED_LAWS:
            read -= set(loop.law.free_symbols)
        if isinstance(entry.get("dynamic_law"), (str, list)):
            names = written_names(entry.get("dynamic_law"), defs.define)
            read |= {VOCAB_VALUES[n] for n in names if isinstance(VOCAB_VALUES.get(n), sp.Symbol)}
        zeroable = tuple(admissible_zero(read))
        prefer = set(loop.law.free_symbols) | (loop.W.free_symbols if loop.W is not None else set())

        def run(subs: Mapping) -> Claim:
            return stability_claim(entry, loop, values or {}, done, self.seed, zeroable, subs)

        return self.assumed(entry, defs, loop, prefer, run)

    def check_system_rates(self, entry, cf, defs, done) -> Claim:
        return system_rates_claim(entry, self.system_tie(entry, cf), self.seed)

    def system_tie(self, entry: ClaimEntry, cf: ClaimFile):
        """A ``system_rates`` claim's two sides: :func:`derive.checker.system_rates.tied` of
        the file's [system] and the derivation of the robot it names."""
        defs = self._defs(cf)
        params = defs.system.parameters if defs.system is not None else ()
        return tied(entry, self.system(defs), defs.names, params, self.systems)

    def check_all_of(self, entry, cf, defs, done) -> Claim:
        cited = _cited(entry, done)
        worst = max(cited, key=lambda c: ORDER.index(c.status))
        conds = sorted({c.condition for c in cited if c.condition})
        counts: dict[str, list[str]] = {}
        for c in cited:
            counts.setdefault(c.status, []).append(c.id)
        parts = [f"{st}: {', '.join(ids)}" for st in ORDER if (ids := counts.get(st))]
        head = cited[0]
        note = f"cites {len(cited)} claims, the weakest {worst.id}: {worst.status}"
        if worst.note:
            note += f" ({worst.note})"
        note += "; " + "; ".join(parts)
        return Claim(
            entry.id,
            entry.text,
            head.derived,
            worst.status,
            condition=" and ".join(conds) if worst.status == "conditional" else "",
            note=note,
            derived_expr=head.derived_expr,
        )

    def check_gains(self, entry, cf, defs, done) -> Claim:
        env = {k: o.value for k, o in self.objects.items()}
        law = self._form(entry, "law", defs, env)
        mapping = done.get(entry.get("map"))
        if mapping is None or _kind_of(cf, mapping.id) not in ("gain_map", None):
            raise ClaimCheckError(
                f"{entry.where}: field 'map' must name an earlier gain_map claim, got {entry.get('map')!r}"
            )
        if mapping.results is None or "map" not in mapping.results:
            # the cited map itself fails or is undecided: the listed gains have no place
            return Claim(
                entry.id,
                entry.text,
                mapping.derived,
                mapping.status,
                condition=mapping.condition,
                note=f"by {mapping.id} ({mapping.status}) the printed law has no gain map, "
                "so the listed gains cannot be placed in the derived law",
            )
        values = entry.get("values")
        gains_in_law = sorted(
            t.name
            for t in law.free_symbols
            if VOCABULARY.get(t.name) and VOCABULARY[t.name].kind == "gain"
        )
        detail = mapping.results
        fixed = detail["conditions"]  # gains the map sets to zero
        sol = detail["map"]  # unknown -> expression in the derived law's gains
        lines, contradicts = [], []
        for name, val in values.items():
            if name in fixed and val != fixed[name]:
                contradicts.append(f"{name} = {val:g}")
        at = {VOCAB_VALUES[n]: x for n, x in values.items() if n in VOCAB_VALUES}
        mapped = ", ".join(f"{k} = {fmt(v)} = {_number(v.subs(at))}" for k, v in sol.items())
        lines.append(f"the printed law has gains {', '.join(gains_in_law)}")
        lines.append("listed: " + ", ".join(f"{k} = {v:g}" for k, v in values.items()))
        lines.append(f"by {mapping.id} ({mapping.status}: {mapping.condition}) {mapped}")
        if contradicts:
            lines.append(
                f"{', '.join(contradicts)} contradicts {mapping.id}'s condition "
                + ", ".join(f"{k} = {v:g}" for k, v in fixed.items())
                + ", so it has no place in the law"
            )
        return Claim(
            entry.id,
            entry.text,
            mapping.derived,
            mapping.status,
            condition=mapping.condition,
            note="; ".join(lines),
        )

    # ---------------------------------------------------------------- files
    def check_file(self, cf: ClaimFile, prior: Mapping[str, Claim] | None = None) -> list[Claim]:
        """Every claim of a file, in order; ``prior`` are claims already checked (citable)."""
        done: dict[str, Claim] = dict(prior or {})
        # claims that cite others are checked after them, and reported in the file's order
        firsts = [entry for entry in cf.claims if entry.kind not in CITING]
        if self.jobs <= 1:
            done.update(self._check_many(firsts, cf, done))
            checked: dict[str, Claim] = {}
        else:
            # A stability claim reads of the earlier claims only the gain maps (results
            # "map", made by gain_map claims alone): those first, here, then the other
            # claims citing none and the stability claims together in the processes, so a
            # loop is derived once for all the claims about it.
            maps = dict(self._check_many([e for e in firsts if e.kind == "gain_map"], cf, done))
            rest = [e for e in cf.claims if e.kind not in CITING + ("gain_map",)]
            rest += [e for e in cf.claims if e.kind == "stability"]
            checked = {**maps, **dict(self._check_many(rest, cf, {**done, **maps}))}
            done.update((e.id, checked[e.id]) for e in firsts)
        for entry in cf.claims:
            if entry.kind in CITING:
                if entry.id in checked:
                    done[entry.id] = checked[entry.id]
                    continue
                done[entry.id] = self.check(entry, cf, done)
                if self.progress is not None:
                    self.progress(entry.id)
        return [done[entry.id] for entry in cf.claims]

    def _check_many(
        self, entries: Sequence[ClaimEntry], cf: ClaimFile, done: Mapping[str, Claim]
    ) -> Iterator[tuple[str, Claim]]:
        """(id, claim) of each of ``entries`` (none of which reads another's verdict), in
        their order; in :attr:`jobs` processes when there are several, claims about one
        closed loop in the same process (it derives the loop once)."""
        ctx = fork_context() if self.jobs > 1 and len(entries) > 1 else None
        if ctx is None:
            for entry in entries:
                claim = self.check(entry, cf, done)
                if self.progress is not None:
                    self.progress(entry.id)
                yield entry.id, claim
            return
        import concurrent.futures as cfut

        groups: dict[tuple, list[int]] = {}
        for i, entry in enumerate(entries):
            fields = tuple(repr(entry.get(k)) for k in ("point", "law", "lyapunov", "dynamic_law"))
            groups.setdefault(fields if fields != ("None",) * 4 else (i,), []).append(i)
        tasks = sorted(groups.values(), key=len, reverse=True)
        global _SHARED
        _SHARED = (self, cf, done, list(entries))
        out: dict[int, Claim] = {}
        try:
            with cfut.ProcessPoolExecutor(min(self.jobs, len(tasks)), mp_context=ctx) as pool:
                for part in cfut.as_completed([pool.submit(_check_group, g) for g in tasks]):
                    for i, claim in part.result():
                        out[i] = claim
                        if self.progress is not None:
                            self.progress(entries[i].id)
        finally:
            _SHARED = None
        for i, entry in enumerate(entries):
            yield entry.id, out[i]


#: What a forked worker of :meth:`Checker._check_many` checks: (checker, file, done, entries).
_SHARED: tuple | None = None


def _check_group(indices: list[int]) -> list[tuple[int, Claim]]:
    checker, cf, done, entries = _SHARED
    checker.progress = None  # the parent counts the claims
    return [(i, checker.check(entries[i], cf, done)) for i in indices]


_CONDITION_ORDER = [s.d, s.v_r, s.k_phi]
#: Errors that mean the claims file is malformed (exit 2, one line), not that a check failed.
USER_ERRORS = (ClaimFileError, ClaimCheckError, ExpressionError)
#: Longest reason a stopped check quotes (the note stays one line).
REASON_CHARS = 160


def stopped_claim(entry: ClaimEntry, exc: BaseException) -> Claim:
    """A claim whose check raised: ``undecided``, the reason in one line (never a traceback)."""
    lines = str(exc).strip().splitlines()
    reason = f"{type(exc).__name__}: {lines[0] if lines else ''}".rstrip(": ")
    if len(reason) > REASON_CHARS:
        reason = reason[: REASON_CHARS - 3] + "..."
    full = str(exc).strip()
    return Claim(
        entry.id,
        entry.text,
        "",
        "undecided",
        note=f"the check stopped ({reason})",
        detail=full if full != reason else "",
    )


#: How the note of a check that reached its time limit begins (derive.checker.mutation reads it).
TIMED_OUT = "the check timed out"


def timed_out_claim(entry: ClaimEntry, exc: TimeLimit) -> Claim:
    """A claim whose check reached its time limit: ``undecided``, "timed out after N s"."""
    return Claim(entry.id, entry.text, "", "undecided", note=f"the check {exc} (its time limit)")


def _kind_of(cf: ClaimFile, cid: str) -> str | None:
    """The kind of claim ``cid`` in ``cf`` (None: in an earlier file)."""
    return next((c.kind for c in cf.claims if c.id == cid), None)


#: Kinds whose verdict is computed from other claims' verdicts.
CITING = ("all_of", "gains", "stability")


def special_relations(condition: str, expr: sp.Expr) -> list[sp.Basic] | None:
    """The relations of a special sign condition ("d = 0 and v_r >= 0", the symbols of expr),
    or None if it is not one (a derived condition is checked where it is derived)."""
    names = {t.name: t for t in expr.free_symbols}
    out: list[sp.Basic] = []
    for part in condition.split(" and "):
        name, op, zero = (part.split(" ") + ["", "", ""])[:3]
        if name not in names or zero != "0" or op not in ("=", ">="):
            return None
        out.append(sp.Eq(names[name], 0, evaluate=False) if op == "=" else sp.Ge(names[name], 0))
    return out


def sign_condition_checked(claim: Claim, expr: sp.Expr, seed: int) -> Claim:
    """A sign claim's special condition (d = 0, k_phi = 0, v_r >= 0) checked like a derived
    one: at seeded admissible points on both sides (:func:`derive.proof.definite.checked_condition`:
    expr >= 0 over the states where it holds, < 0 somewhere where it fails). A condition that
    agrees at fewer than 99 % is not claimed: the claim reads undecided, with the agreement."""
    if claim.status != "conditional":
        return claim
    rels = special_relations(claim.condition, expr)
    if rels is None:
        return claim
    agreement = checked_condition(expr, rels, sample_points, seed, claim.id, CONDITION_POINTS)
    parts = claim.note.split("; ")
    if agreement.ok(CONDITION_AGREEMENT):
        claim.note = "; ".join([parts[0], agreement.text(), *parts[1:]])
        return claim
    claim.note = "; ".join(
        [f"{claim.condition} does not match the sign: {agreement.text()}", *parts]
    )
    claim.status, claim.condition = "undecided", ""
    return claim


def _in_user_symbols(claim: Claim, inverse: Mapping) -> str:
    """The claim's derived condition (``results['conditions']``, in slack coordinates)
    restated in the claim's own symbols, in its condition and note; returns the note."""
    conds = (claim.results or {}).get("conditions")
    if not inverse or not conds or not claim.condition:
        return claim.note
    user = []
    for c in conds:
        lhs = in_user_symbols(c.lhs - c.rhs, inverse)
        user.append(c.func(*_sides(lhs), evaluate=False))
    text = relation_text(user)
    note = claim.note.replace(claim.condition, text)
    claim.condition = text
    return note


def _sides(expr: sp.Expr) -> tuple[sp.Expr, sp.Expr]:
    """expr >= 0 as lhs >= rhs, terms of either sign on their own side."""
    terms = sp.Add.make_args(sp.expand(expr))
    pos = [a for a in terms if not a.could_extract_minus_sign()]
    neg = [-a for a in terms if a.could_extract_minus_sign()]
    return sp.Add(*pos), sp.Add(*neg)


def admissible_zero(read: set[sp.Symbol]) -> list[sp.Symbol]:
    """Symbols a verdict may set to zero: of :data:`MAY_VANISH`, those the printed forms the
    claim reads do not contain (a wrong d term is a wrong form, not an assumption d = 0)."""
    return [t for t in MAY_VANISH if t not in read]


def _number(value: sp.Expr) -> str:
    return f"{float(value):g}" if value.is_number else fmt(value)


def written_names(value, cf_define: Mapping[str, Any], _seen: frozenset = frozenset()) -> set[str]:
    """Names written in a printed form, following [define] entries (transitively)."""
    if isinstance(value, list):
        out: set[str] = set()
        for v in value:
            out |= written_names(v, cf_define, _seen)
        return out
    names = _names_in(value) if isinstance(value, str) else set()
    out = set(names)
    for n in names:
        if n in cf_define and n not in _seen:
            out |= written_names(cf_define[n], cf_define, _seen | {n})
    return out


def _names_in(text: str) -> set[str]:
    try:
        return {n.id for n in ast.walk(ast.parse(text, mode="eval")) if isinstance(n, ast.Name)}
    except SyntaxError:
        return set()


def _symbol(entry: ClaimEntry, key: str, name: str) -> sp.Symbol:
    value = VOCABULARY.get(name)
    if value is None or not isinstance(value.value, sp.Symbol):
        raise ClaimCheckError(f"{entry.where}: field '{key}': unknown symbol {name!r}")
    return value.value


def _derived_text(entry: ClaimEntry, derived: sp.Matrix) -> str:
    obj = entry.get("object")
    return f"{obj} = {fmt(derived)}" if obj.strip() != "0" else "0"


def _cited(entry: ClaimEntry, done: Mapping[str, Claim]) -> list[Claim]:
    out = []
    for pattern in entry.get("of"):
        hits = [c for k, c in done.items() if fnmatch.fnmatchcase(k, pattern)]
        if not hits:
            raise ClaimCheckError(
                f"{entry.where}: field 'of': no earlier claim matches {pattern!r}"
            )
        out += [c for c in hits if c not in out]
    return out


def _solved(eqs: list[sp.Expr], unknowns: list[sp.Symbol]) -> list[dict]:
    """The solutions of ``eqs`` = 0 for ``unknowns`` (``sp.solve``'s, as dicts): one equation
    linear in one unknown by :func:`derive.algebra.solving.linear_solution` (its common
    factors cancelled, no import of ``sympy.physics.units``), any other by ``sp.solve``."""
    one = linear_solution(eqs, unknowns)
    return sp.solve(eqs, unknowns, dict=True) if one is None else one


def gain_map_claim(
    entry: ClaimEntry,
    printed: sp.Matrix,
    target: sp.Matrix,
    unknowns: Sequence[sp.Symbol],
    seed: int,
) -> Claim:
    """Is the printed law the derived law for constant values of ``unknowns``, possibly with
    gains of :data:`MAY_VANISH` set to zero? A map that depends on the state is no map."""
    text = f"{entry.get('object')} = {fmt(target)}"
    rejected: list[str] = []
    read = printed.free_symbols
    zeros = [t for t in admissible_zero(read) if t in target.free_symbols and not is_state(t)]
    for cond in ([], *([z] for z in zeros)):
        sub = {t: 0 for t in cond}
        residual = (printed - target.subs(sub)).applyfunc(sp.expand)
        for sol in _solved(list(residual), list(unknowns)):
            if any(is_state(t) for v in sol.values() for t in v.free_symbols):
                rejected.append(", ".join(f"{k} = {fmt(v)}" for k, v in sol.items()))
                continue
            check = zero_opinion(residual.subs(sol), [sp.Matrix([1])], seed, entry.id)
            if check.zero is not True:
                continue
            mapping = ", ".join(f"{k} = {fmt(v)}" for k, v in sol.items())
            condition = " and ".join([f"{t} = 0" for t in cond] + [mapping])
            note = f"the printed law is {entry.get('object')} with {condition}"
            if rejected:
                note += f" (without that, only {'; '.join(rejected)}, which depends on the state)"
            status = "conditional" if cond else "holds"
            return Claim(
                entry.id,
                entry.text,
                text,
                status,
                condition=condition if cond else "",
                note=note,
                printed_expr=printed,
                derived_expr=target,
                results={"map": sol, "conditions": {t.name: 0.0 for t in cond}},
            )
    residual = (printed - target).applyfunc(sp.expand)
    op = zero_opinion(residual.subs({u: 1 for u in unknowns}), [sp.Matrix([1])], seed, entry.id)
    why = (
        f"solving for {', '.join(u.name for u in unknowns)} gives only {'; '.join(rejected)}, "
        "which depends on the state"
        if rejected
        else f"no value of {', '.join(u.name for u in unknowns)} makes it {entry.get('object')}"
    )
    return Claim(
        entry.id,
        entry.text,
        text,
        "fails",
        note=f"no constant gain map: {why}",
        counterexample=op.counterexample,
        printed_expr=printed,
        derived_expr=target,
    )


def check_files(
    model: Model,
    ctrl: Control,
    files: Sequence[ClaimFile],
    seed: int,
    claim_timeout: float | None = None,
    progress: Callable[[str], None] | None = None,
    jobs: int = 1,
    systems: SystemSource | None = None,
) -> list[Claim]:
    """Check several files in order; later files may cite earlier files' claims
    (``claim_timeout``: seconds per claim; ``progress``: called per claim; ``jobs``:
    processes; ``systems``: the robots' error systems; see :class:`Checker`)."""
    checker = Checker(model, ctrl, seed, claim_timeout, progress, jobs, systems=systems)
    out: list[Claim] = []
    for cf in files:
        ids = {c.id for c in out}
        dup = [c.id for c in cf.claims if c.id in ids]
        if dup:
            raise ClaimFileError(f"{cf.source}: claim id '{dup[0]}' is also in an earlier file")
        out += checker.check_file(cf, {c.id: c for c in out})
    return out


__all__ = ["Checker", "ClaimCheckError", "admissible_zero", "check_files"]
