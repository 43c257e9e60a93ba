"""A claims file's ``[system]`` tied to a derivation: the ``system_rates`` claim kind.

A file that states its own error dynamics (a car's path-frame error, ``[system]``) makes
every loop claim about *those* rates; nothing in the claims alone says that they are the
robot's. A ``system_rates`` claim names a robot (``robot = "bicycle"``) and asserts that the
file's rates x' = f(x, p, V) are the error rates derive derives for it from its model
(:class:`DerivedSystem`, given by the layer that derives robots: the checker is below it and
is handed a :data:`SystemSource`). The file's states and parameters are matched to the
derivation's in order, the inputs V = [v, omega] to the derivation's inputs; the verdict is
:func:`derive.proof.compare.check_equal` of the two (symbolic residual, seeded numbers).

So a wrong rate in ``[system]`` (a typo, or a mutant of the mutation run) fails here, where
the loop claims that read the wrong rates may still hold about them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import sympy as sp

from derive.proof.claimfile import ClaimEntry, ClaimFileError
from derive.proof.compare import Claim, Printed, check_equal, fmt
from derive.proof.vocabulary import VOCABULARY


@dataclass(frozen=True)
class DerivedSystem:
    """Error dynamics derived for one robot, in the derivation's own symbols:
    ``states``' = ``rates``(states, parameters, inputs)."""

    states: tuple[sp.Symbol, ...]
    parameters: tuple[sp.Symbol, ...]
    inputs: tuple[sp.Symbol, sp.Symbol]  # the derivation's v and omega
    rates: sp.Matrix
    text: str = ""


#: The derivation of a robot's error system by name; raises ValueError (one line) for a
#: robot that has none (a class without a path-frame error, an unknown name).
SystemSource = Callable[[str], DerivedSystem]


def tied(
    entry: ClaimEntry,
    system: tuple[sp.Matrix, sp.Matrix] | None,
    names: Mapping[str, sp.Symbol],
    parameters: tuple[str, ...],
    source: SystemSource | None,
) -> tuple[sp.Matrix, sp.Matrix | None, DerivedSystem | str]:
    """(the file's rates, the derived rates in the file's symbols, the derivation) of a
    ``system_rates`` claim; where the two systems do not have the same number of states or
    parameters, (rates, None, why)."""
    if system is None:
        raise ClaimFileError(f"{entry.where}: kind 'system_rates' needs a [system] table")
    if source is None:
        raise ClaimFileError(
            f"{entry.where}: kind 'system_rates' needs the robots' derivation (wmr-sym verify "
            "gives it; from Python: Checker(..., systems=derive.wheels.control.error_system))"
        )
    robot = entry.get("robot")
    try:
        derived = source(robot)
    except ValueError as exc:
        raise ClaimFileError(f"{entry.where}: field 'robot' = {robot!r}: {exc}") from None
    state, rates = system
    mine = [names[p] for p in parameters]
    if len(derived.states) != len(state) or len(derived.parameters) != len(mine):
        why = (
            f"the [system] has {len(state)} states and {len(mine)} parameters, the derivation "
            f"of {robot} {len(derived.states)} and {len(derived.parameters)}"
        )
        return rates, None, why
    to_file = dict(zip(derived.states, state, strict=True))
    to_file.update(zip(derived.parameters, mine, strict=True))
    to_file.update(
        zip(derived.inputs, (VOCABULARY["v"].value, VOCABULARY["omega"].value), strict=True)
    )
    return rates, derived.rates.xreplace(to_file), derived


def system_rates_claim(
    entry: ClaimEntry,
    tie: tuple[sp.Matrix, sp.Matrix | None, DerivedSystem | str],
    seed: int,
) -> Claim:
    """The verdict of a ``system_rates`` claim from its two sides (:func:`tied`): ``holds``
    when the file's rates equal the derived ones (symbolically, and at seeded points),
    ``fails`` with the residual or the point otherwise."""
    rates, derived, how = tie
    robot = entry.get("robot")
    if derived is None:
        return Claim(entry.id, entry.text, "", "fails", note=str(how))
    text = f"the rates derived for {robot} = {fmt(derived)}"
    claim = check_equal(
        Printed(entry.id, entry.text, lambda _env: rates), derived, {}, seed=seed, derived_text=text
    )
    claim.printed_expr, claim.derived_expr = rates, derived
    return claim
