"""The model claims every robot must satisfy: P1, P2 (eq. 11) and the energy balance.

The paper's robot gets the whole claims report (:mod:`derive.checker.checker` reading the printed
forms in ``derive/claims/fareh.toml``); for any other robot the printed forms do not apply, and these three properties
of the derived reduced model (10) are checked with the same machinery
(:func:`derive.proof.compare.check_equal`, :func:`derive.proof.compare.check_positive_definite`).

P1 for a robot with payloads or wheel spin: Sylvester's minors grow past what SymPy can sign,
so P1 is also proved from the structure of the model (:func:`sum_of_bodies`): M is the sum
over the rigid bodies of J_i^T M_i J_i, M_i = diag(m_i, m_i, I_i) (positive semidefinite for
positive masses and nonnegative inertias), and it is positive definite as soon as the rows of
the J_i whose weights are positive span every direction of qdot; Mbar = S^T M S likewise, with
the projected Jacobians J_i S.
"""

from __future__ import annotations

import dataclasses

import sympy as sp

from derive.algebra import symbols as s
from derive.algebra.trigpoly import provably_zero, zero_by_trig_polynomials
from derive.model.model import Model, bodies, simplified
from derive.proof.compare import Claim, Printed, check_equal, check_positive_definite

#: A term of a sum of squares: (name, Jacobian K, diagonal weights D) for K^T diag(D) K.
Term = tuple[str, sp.Matrix, list]
P1_STATEMENT = "M(q) and Mbar(q) are symmetric positive definite"

#: An arbitrary vector X of P2.
X = sp.Matrix(sp.symbols("X_1 X_2", real=True))


def energy_rate(model: Model) -> sp.Matrix:
    """d/dt (V^T Mbar V / 2) along the reduced dynamics (10), Vdot = Mbar^-1 (Bbar tau - Cbar V)."""
    V = s.V
    mm = s.matmul
    rate = mm(mm(V.T, model.Mbar), model.Vdot)[0] + mm(mm(V.T, model.Mbardot), V)[0] / 2
    return sp.Matrix([rate])


def body_terms(model: Model) -> dict[str, list[Term]]:
    """The sum-of-squares terms of each mass matrix P1 names: M, Mbar, and M_f (wheel spin).

    M's terms are the bodies' twist Jacobians on qdot with weights (m, m, I); with wheel spin
    the full model's M_f adds each wheel's spin (I_w thetadot^2 / 2) on q_f, and Mbar's terms
    are M_f's (or M's) projected on the admissible motions, K S_f (or K S).
    """
    rb = model.robot
    terms = [(b.name, b.twist_jacobian(), [b.mass, b.mass, b.inertia]) for b in bodies(rb.payloads)]
    out = {"M": terms}
    if model.full is None:
        out["Mbar"] = [(n, K * model.S, D) for n, K, D in terms]
        return out
    pad = sp.zeros(3, 2)
    full = [(n, sp.Matrix.hstack(K, pad), D) for n, K, D in terms]
    full += [
        ("right wheel spin", sp.Matrix([[0, 0, 0, 1, 0]]), [rb.spin]),
        ("left wheel spin", sp.Matrix([[0, 0, 0, 0, 1]]), [rb.spin]),
    ]
    out["M_f"] = full
    out["Mbar"] = [(n, K * model.full.S, D) for n, K, D in full]
    return out


def sum_of_bodies(name: str, X: sp.Matrix, terms: list[Term]) -> tuple[bool, str]:
    """Is X = sum K^T diag(D) K with every weight >= 0 and the positive-weight rows of the K
    spanning (det of their Gram matrix provably > 0)? Then X is positive definite: x^T X x =
    sum D_j (K_j x)^2 > 0 for x != 0. Returns (proved, one line of why or why not)."""
    total = sp.zeros(X.rows, X.cols)
    for _, K, D in terms:
        total += s.matmul(s.matmul(K.T, sp.diag(*D)), K)
    if not all(zero_by_trig_polynomials(e) or provably_zero(sp.expand(e)) for e in X - total):
        return False, f"{name} is not the sum of its bodies' J^T M_i J"
    for term, _, D in terms:
        for w in D:
            if w.is_nonnegative is not True:
                return False, f"{name}: the weight {w} of {term} is not provably >= 0"
    rows, used, rank = [], [], 0  # rank: _rank(rows), known from the step that grew rows
    support: set[int] = set()  # _support(rows)
    for term, K, D in terms:  # keep a term only where it adds a direction (a generic point)
        if rank == X.cols:  # the rows span already: no term can add a direction
            break
        picked = [K[j, :] for j, w in enumerate(D) if w.is_positive]
        if picked:
            if rank == len(support) and _support(picked) <= support:
                continue  # adds no direction (see _support): _rank(rows + picked) is rank
            grown = _rank(rows + picked)
            if grown > rank:
                rows += picked
                used.append(term)
                rank = grown
                support |= _support(picked)
    if rows:
        P = sp.Matrix.vstack(*rows)
        gram = simplified((P.T * P).det())
        if gram.is_positive:
            return True, f"{name} = sum J_i^T M_i J_i (M_i >= 0), definite by {', '.join(used)}"
    return False, f"{name}: the bodies with positive weights do not provably span"


def _support(rows: list[sp.Matrix]) -> set[int]:
    """The columns where some row has an entry other than SymPy's zero (a superset of the
    columns nonzero at :func:`_rank`'s point).

    Rows of rank r with r columns in their support span that coordinate subspace (the
    span lies in it and has its dimension), so rows whose support lies in it add no
    direction: the rank with them is r, without the elimination (fareh_loaded's wheels and
    payload on the platform's rows in M_f, 30 ms of symbolic pivots)."""
    return {j for row in rows for j, e in enumerate(row) if e is not sp.S.Zero}


def _rank(rows: list[sp.Matrix]) -> int:
    """Rank of the stacked rows at a fixed generic point (it only chooses which terms to use;
    the proof is the Gram determinant's sign)."""
    if not rows:
        return 0
    P = sp.Matrix.vstack(*rows)
    point = {
        t: sp.Rational(7 + 3 * i, 11 + 2 * i) for i, t in enumerate(sorted(P.free_symbols, key=str))
    }
    return P.subs(point).rank()


def p1_claim(model: Model, seed: int = 0) -> Claim:
    """P1: Sylvester's criterion (with the numeric second opinion), else the structural proof."""
    mats = {"M": model.M, "Mbar": model.Mbar}
    if model.full is not None:
        mats["M_f"] = model.full.M
    claim = check_positive_definite("P1", P1_STATEMENT, mats, seed=seed)
    if claim.status != "undecided":
        return claim
    terms = body_terms(model)
    proofs = [sum_of_bodies(name, mats[name], terms[name]) for name in mats]
    why = "; ".join(line for _, line in proofs)
    if not all(ok for ok, _ in proofs):
        return dataclasses.replace(claim, note=f"{claim.note}; structure: {why}")
    return Claim(
        "P1",
        P1_STATEMENT,
        why,
        "holds",
        note="sum of the rigid bodies' J_i^T diag(m_i, m_i, I_i) J_i with positive masses and "
        "nonnegative inertias, the positive rows spanning; smallest eigenvalue > 0 at seeded points",
    )


def robot_claims(model: Model, seed: int = 0) -> list[Claim]:
    """P1 (Mbar, M symmetric positive definite), P2 and the energy balance for ``model``."""
    p2 = Printed(
        "P2",
        "X^T (dMbar/dt - 2 Cbar) X = 0 for all X (skew-symmetry, eq. 11 as meant)",
        lambda env: X.T * (env["Mbardot"] - 2 * env["Cbar"]) * X,
    )
    energy = Printed(
        "energy",
        "d/dt (V^T Mbar V / 2) = V^T Bbar tau along (10): the kinetic energy changes by the "
        "torques' power only",
        lambda env: env["energy_rate"],
    )
    env = {"Mbardot": model.Mbardot, "Cbar": model.Cbar, "energy_rate": energy_rate(model)}
    return [
        p1_claim(model, seed),
        check_equal(p2, sp.zeros(1, 1), env, seed=seed, derived_text="0"),
        check_equal(
            energy,
            sp.Matrix([s.matmul(s.matmul(s.V.T, model.Bbar), s.tau)[0]]),
            env,
            seed=seed,
            derived_text="V^T Bbar tau",
        ),
    ]
