"""Claims files: what a paper (or a user) prints, as data, read and validated.

A claims file is TOML: an optional ``title``, a ``[define]`` table of printed objects that
several claims read (a name -> a string, a list of strings or a list of lists of strings),
optional ``[values.NAME]`` tables of numbers, an optional ``[system]`` table (error dynamics
the file states itself, in states and parameters it names: :data:`SYSTEM_KEYS`), and
``[[claim]]`` entries. Reading a file runs
no code: strings are parsed later by :mod:`derive.proof.reader`, which admits only arithmetic on
the fixed vocabulary. Every problem is one line naming the file, the claim and the field.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: Claim kinds and the fields each admits beyond the common ones (id, kind, text).
CONTEXT = ("point", "law", "lyapunov", "dynamic_law", "facts")
KINDS: dict[str, dict[str, tuple[str, ...]]] = {
    "equals": {
        "required": ("object",),
        "optional": ("printed", "lhs", "rhs", "entry", *CONTEXT),
    },
    "nonnegative": {"required": (), "optional": ("expression", "object", "assume", *CONTEXT)},
    "nonpositive": {"required": (), "optional": ("expression", "object", "assume", *CONTEXT)},
    "positive_definite": {
        "required": (),
        "optional": ("expression", "variables", "matrices", "object", "assume"),
    },
    "gain_map": {"required": ("printed", "object", "unknowns"), "optional": ()},
    "stability": {
        "required": ("law",),
        "optional": ("point", "lyapunov", "dynamic_law", "values", "assume"),
    },
    "all_of": {"required": ("of",), "optional": ()},
    "gains": {"required": ("law", "map", "values"), "optional": ()},
    "system_rates": {"required": ("robot",), "optional": ()},
}
COMMON = ("id", "kind", "text")
#: What a claim of each kind asserts, one line per kind (the docs' table of claim kinds is
#: generated from KINDS and this; a kind without a line here fails the docs build).
VERDICTS: dict[str, str] = {
    "equals": "printed = derived",
    "nonnegative": "the sign, for every admissible value",
    "nonpositive": "the sign, for every admissible value",
    "positive_definite": "definiteness: an expression with variables is a function with "
    "W(0) = 0 and W > 0 near 0; matrices are symmetric positive definite",
    "gain_map": "the printed law is the derived one for constant gains",
    "stability": "e -> 0: e = 0 an equilibrium and stable there (exponential, asymptotic, "
    "unstable, not asymptotic)",
    "all_of": "the weakest of the cited verdicts (claim ids, A.* patterns)",
    "gains": "listed gains against the law and its map",
    "system_rates": "the file's [system] rates are the error rates derived for the named "
    "robot (states and parameters matched in order, V = [v, omega])",
}
POINTS = ("com", "axle")
FACTS = ("kinematics", "wheel_rates", "error", "reference", "loop", "error_rates")
#: Reserved law names: the toolkit's own laws, derived in code rather than printed.
DERIVED_LAWS = ("kanayama",)
DERIVED_DYNAMIC_LAWS = ("composite",)
_ID = re.compile(r"^[A-Za-z0-9_.\-]{1,64}$")
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,31}$")


#: The fields of a ``[system]`` table: the file's own error dynamics x' = f(x, V) in place of
#: the toolkit's (12)-(13), for a robot whose error is not the unicycle's (a car's path-frame
#: error). ``states``, ``parameters`` (of either sign) and ``gains`` (> 0) are new names (they
#: may not shadow the vocabulary), ``rates`` one printed rate per state, over those names, the
#: vocabulary's symbols and the inputs V = [v, omega] that a claim's ``law`` sets; ``text``
#: says what it is.
SYSTEM_KEYS = {"states": True, "rates": True, "parameters": False, "gains": False, "text": False}


class ClaimFileError(ValueError):
    """A claims file that cannot be read or does not follow the format (one line)."""


@dataclass(frozen=True)
class ClaimEntry:
    """One ``[[claim]]`` of a file, validated but not yet parsed into SymPy."""

    id: str
    kind: str
    text: str
    fields: dict[str, Any]
    source: str  # the file it came from, for messages

    def get(self, key: str, default: Any = None) -> Any:
        return self.fields.get(key, default)

    @property
    def where(self) -> str:
        return f"{self.source}: claim '{self.id}'"


@dataclass(frozen=True)
class System:
    """A file's ``[system]``: its state and parameter names and the printed rates (strings,
    read later in the checker's namespace)."""

    states: tuple[str, ...]
    parameters: tuple[str, ...]
    rates: tuple[str, ...]
    text: str = ""
    gains: tuple[str, ...] = ()

    @property
    def names(self) -> tuple[str, ...]:
        return (*self.states, *self.parameters, *self.gains)


@dataclass(frozen=True)
class ClaimFile:
    """A whole claims file: its title, printed definitions, value tables and claims."""

    source: str
    title: str
    define: dict[str, Any]
    values: dict[str, dict[str, float]]
    claims: tuple[ClaimEntry, ...] = field(default_factory=tuple)
    system: System | None = None


def _fail(source: str, what: str) -> ClaimFileError:
    return ClaimFileError(f"{source}: {what}")


def _is_printed(value: Any) -> bool:
    """A string, a non-empty list of strings, or a non-empty list of non-empty lists of strings."""
    if isinstance(value, str):
        return True
    if not isinstance(value, list) or not value:
        return False
    if all(isinstance(v, str) for v in value):
        return True
    return all(
        isinstance(row, list) and row and all(isinstance(v, str) for v in row) for row in value
    )


def _check_field(entry_where: str, key: str, value: Any, define: dict[str, Any]) -> None:
    def bad(why: str) -> ClaimFileError:
        return ClaimFileError(f"{entry_where}: field '{key}' {why}, got {value!r}")

    if key in ("printed", "lhs", "rhs", "expression"):
        if not _is_printed(value):
            raise bad("must be a string, a list of strings or a list of lists of strings")
    elif key in ("object",):
        if not isinstance(value, str) or not value.strip():
            raise bad("must be a non-empty string")
    elif key == "point":
        if value not in POINTS:
            raise bad(f"must be one of {', '.join(POINTS)}")
    elif key in ("law", "lyapunov", "dynamic_law"):
        if not _is_printed(value):
            raise bad("must name a [define] entry or be a printed form")
    elif key == "facts":
        if not isinstance(value, list) or any(f not in FACTS for f in value):
            raise bad(f"must be a list drawn from {', '.join(FACTS)}")
    elif key == "entry":
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise bad("must be a row number >= 1")
    elif key in ("variables", "unknowns", "matrices", "of", "assume"):
        if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
            raise bad("must be a non-empty list of strings")
    elif key == "values":
        if not (isinstance(value, str) or isinstance(value, dict)):
            raise bad("must name a [values] table or be a table of numbers")
    elif key == "map":
        if not isinstance(value, str):
            raise bad("must be a claim id")
    elif key == "robot":
        if not isinstance(value, str) or not value.strip():
            raise bad("must name a robot")


def _numbers(source: str, where: str, table: Any) -> dict[str, float]:
    if not isinstance(table, dict):
        raise _fail(source, f"{where} must be a table of numbers, got {table!r}")
    out = {}
    for k, v in table.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise _fail(source, f"{where}: '{k}' must be a finite number, got {v!r}")
        out[k] = float(v)
    return out


def _entry(source: str, raw: Any, define: dict[str, Any], index: int) -> ClaimEntry:
    if not isinstance(raw, dict):
        raise _fail(source, f"claim #{index + 1} must be a table, got {raw!r}")
    cid = raw.get("id")
    if not isinstance(cid, str) or not _ID.match(cid):
        raise _fail(
            source,
            f"claim #{index + 1}: field 'id' must be 1-64 letters, digits, '.', '_' or '-', "
            f"got {cid!r}",
        )
    where = f"{source}: claim '{cid}'"
    kind = raw.get("kind")
    if kind not in KINDS:
        raise ClaimFileError(
            f"{where}: field 'kind' must be one of {', '.join(KINDS)}, got {kind!r}"
        )
    spec = KINDS[kind]
    allowed = set(COMMON) | set(spec["required"]) | set(spec["optional"])
    for key in raw:
        if key not in allowed:
            raise ClaimFileError(
                f"{where}: unknown field '{key}' for kind '{kind}' "
                f"(allowed: {', '.join(sorted(allowed))})"
            )
    for key in spec["required"]:
        if key not in raw:
            raise ClaimFileError(f"{where}: kind '{kind}' needs field '{key}'")
    text = raw.get("text", "")
    if not isinstance(text, str):
        raise ClaimFileError(f"{where}: field 'text' must be a string, got {text!r}")
    for key, value in raw.items():
        if key not in COMMON:
            _check_field(where, key, value, define)
    _check_shape_of_kind(where, kind, raw)
    fields = {k: v for k, v in raw.items() if k not in COMMON}
    return ClaimEntry(cid, kind, text, fields, source)


def _check_shape_of_kind(where: str, kind: str, raw: dict[str, Any]) -> None:
    if kind == "equals":
        has_printed = "printed" in raw
        has_sides = "lhs" in raw or "rhs" in raw
        if has_printed == has_sides or (has_sides and not ("lhs" in raw and "rhs" in raw)):
            raise ClaimFileError(
                f"{where}: kind 'equals' needs either 'printed' or both 'lhs' and 'rhs'"
            )
    if kind in ("nonnegative", "nonpositive") and ("expression" in raw) == ("object" in raw):
        raise ClaimFileError(f"{where}: kind '{kind}' needs exactly one of 'expression', 'object'")
    if kind == "positive_definite":
        forms = [k for k in ("expression", "matrices", "object") if k in raw]
        if len(forms) != 1:
            raise ClaimFileError(
                f"{where}: kind 'positive_definite' needs exactly one of 'expression', "
                "'matrices', 'object'"
            )
        if "expression" in raw and "variables" not in raw:
            raise ClaimFileError(f"{where}: a positive_definite expression needs 'variables'")


def _system(source: str, raw: Any) -> System:
    """Validate a ``[system]`` table (names and shapes; its strings are read by the checker)."""
    if not isinstance(raw, dict):
        raise _fail(source, f"[system] must be a table, got {raw!r}")
    for key in raw:
        if key not in SYSTEM_KEYS:
            raise _fail(
                source, f"[system]: unknown field '{key}' (allowed: {', '.join(SYSTEM_KEYS)})"
            )
    for key, required in SYSTEM_KEYS.items():
        if required and key not in raw:
            raise _fail(source, f"[system] needs field '{key}'")
    text = raw.get("text", "")
    if not isinstance(text, str):
        raise _fail(source, f"[system]: field 'text' must be a string, got {text!r}")
    lists = {}
    for key in ("states", "parameters", "gains", "rates"):
        value = raw.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise _fail(source, f"[system]: field '{key}' must be a list of strings, got {value!r}")
        lists[key] = tuple(value)
    if not lists["states"]:
        raise _fail(source, "[system]: field 'states' must name at least one state")
    names = [*lists["states"], *lists["parameters"], *lists["gains"]]
    for name in names:
        if not _NAME.match(name):
            raise _fail(source, f"[system]: name {name!r} must be a letter then letters, digits, _")
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise _fail(source, f"[system]: name '{twice[0]}' appears twice")
    if len(lists["rates"]) != len(lists["states"]):
        raise _fail(
            source,
            f"[system]: field 'rates' must give one rate per state ({len(lists['states'])}), "
            f"got {len(lists['rates'])}",
        )
    return System(lists["states"], lists["parameters"], lists["rates"], text, lists["gains"])


def parse_claims_text(text: str, source: str) -> ClaimFile:
    """Validate the text of a claims file (TOML) into a :class:`ClaimFile`."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _fail(source, f"not valid TOML ({exc})") from None
    known = {"title", "define", "values", "system", "claim"}
    for key in doc:
        if key not in known:
            raise _fail(
                source, f"unknown top-level key '{key}' (allowed: {', '.join(sorted(known))})"
            )
    title = doc.get("title", "")
    if not isinstance(title, str):
        raise _fail(source, f"'title' must be a string, got {title!r}")
    define = doc.get("define", {})
    if not isinstance(define, dict):
        raise _fail(source, f"[define] must be a table, got {define!r}")
    for name, value in define.items():
        if not _NAME.match(name):
            raise _fail(source, f"[define]: name {name!r} must be a letter then letters, digits, _")
        if not _is_printed(value):
            raise _fail(
                source, f"[define] '{name}' must be a string or a list of strings, got {value!r}"
            )
    values_raw = doc.get("values", {})
    if not isinstance(values_raw, dict):
        raise _fail(source, f"[values] must be a table, got {values_raw!r}")
    values = {k: _numbers(source, f"[values.{k}]", v) for k, v in values_raw.items()}
    system = _system(source, doc["system"]) if "system" in doc else None
    raw_claims = doc.get("claim", [])
    if not isinstance(raw_claims, list) or not raw_claims:
        raise _fail(source, "no [[claim]] entries")
    claims = tuple(_entry(source, raw, define, i) for i, raw in enumerate(raw_claims))
    seen: set[str] = set()
    for c in claims:
        if c.id in seen:
            raise ClaimFileError(f"{source}: claim id '{c.id}' appears twice")
        seen.add(c.id)
    for c in claims:
        vals = c.get("values")
        if isinstance(vals, str) and vals not in values:
            raise ClaimFileError(f"{c.where}: field 'values' names no [values] table: {vals!r}")
        if isinstance(vals, dict):
            _numbers(source, f"claim '{c.id}': values", vals)
        cited = next((e for e in claims if e.id == c.get("map")), None)
        if c.kind == "gains" and cited is not None and cited.kind != "gain_map":
            raise ClaimFileError(
                f"{c.where}: field 'map' must name a gain_map claim, got {c.get('map')!r} "
                f"(kind '{cited.kind}')"
            )
        if system is not None and c.get("point") is not None:
            raise ClaimFileError(
                f"{c.where}: field 'point' has no meaning in a file with a [system] (its own "
                "error dynamics)"
            )
        if system is None and c.kind == "system_rates":
            raise ClaimFileError(f"{c.where}: kind 'system_rates' needs a [system] table")
        if system is not None and c.get("dynamic_law") is not None:
            raise ClaimFileError(
                f"{c.where}: field 'dynamic_law' needs the toolkit's error dynamics, not a [system]"
            )
    return ClaimFile(source, title, define, values, claims, system)


def read_claims_file(path: str | Path) -> ClaimFile:
    """Read and validate a claims file from disk (data only: nothing in it is executed)."""
    p = Path(path)
    if not p.is_file():
        raise ClaimFileError(f"{p}: no such claims file")
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise ClaimFileError(f"{p}: cannot read ({exc.__class__.__name__})") from None
    return parse_claims_text(text, str(p))


#: The paper's claims file, shipped with derive.
PAPER_CLAIMS = Path(__file__).resolve().parents[1] / "claims" / "fareh.toml"


def paper_claims() -> ClaimFile:
    """The built-in claims file of Fareh et al."""
    cf = read_claims_file(PAPER_CLAIMS)
    return ClaimFile(
        "fareh.toml",
        cf.title,
        cf.define,
        cf.values,
        tuple(ClaimEntry(c.id, c.kind, c.text, c.fields, "fareh.toml") for c in cf.claims),
    )
