"""Constraints, mobility, steerability, class and posture kinematic model of a wheel list.

Campion, Bastin, d'Andrea-Novel (1996), Sections II-IV. With xi = [x, y, theta] the posture
of P and R(theta) the rotation world -> platform, each wheel gives (sigma = alpha + beta the
angle of its axle direction from the heading, (px, py) = l (cos alpha, sin alpha)):

* rolling (fixed, steered, caster; eq. (2)-(6))::

      [-sin sigma, cos sigma, px cos sigma + py sin sigma] R xi' + r phi' = 0

* no side slip, fixed and centred steerable::

      [cos sigma, sin sigma, px sin sigma - py cos sigma] R xi' = 0

* no side slip, caster (the wheel trails the steering axis by d)::

      [cos sigma, sin sigma, d + px sin sigma - py cos sigma] R xi' + d beta_c' = 0

* Swedish, roller angle gamma (eq. (7)): the rolling row at sigma + gamma, r cos gamma phi'.

Stacked: J1(beta_s, beta_c) R xi' + J2 phi' = 0 and C1(beta_s, beta_c) R xi' + C2 beta_c' = 0
(eq. (8)-(9)). C1* = [C1f; C1s(beta_s)] (the fixed and steered rows): R xi' lies in its
null space, spanned by the columns of Sigma(beta_s); the degree of mobility is
delta_m = 3 - rank C1* and the degree of steerability delta_s = rank C1s (Section III; with
Ackermann ties, the steering coordinates the rows are independent in: rank C1* - rank C1f).
The posture kinematic model (eq. (18)-(19)): xi' = R^T Sigma(beta_s) eta, beta_s' = zeta.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import sympy as sp

from derive.wheels.matrices import diff, matmul
from derive.wheels.spec import Wheel, WheeledRobot, WheelListError

#: the posture of P in the world
x, y, theta = sp.symbols("x y theta", real=True)
xi = sp.Matrix([x, y, theta])
SEED = 20260101


def column(items) -> sp.Matrix:
    """A column of these entries (0 x 1 when there are none, so that it stacks)."""
    items = list(items)
    return sp.Matrix(items) if items else sp.zeros(0, 1)


def rot(angle: sp.Expr) -> sp.Matrix:
    """R(theta) of Campion et al.: world velocities -> platform-frame velocities."""
    c, s = sp.cos(angle), sp.sin(angle)
    return sp.Matrix([[c, s, 0], [-s, c, 0], [0, 0, 1]])


def rolling_row(w: Wheel, sigma: sp.Expr) -> sp.Matrix:
    """[-sin sigma, cos sigma, px cos sigma + py sin sigma]: the rolling direction's row."""
    return sp.Matrix([[-sp.sin(sigma), sp.cos(sigma), w.px * sp.cos(sigma) + w.py * sp.sin(sigma)]])


def slip_row(w: Wheel, sigma: sp.Expr) -> sp.Matrix:
    """[cos sigma, sin sigma, d + px sin sigma - py cos sigma]: the axle direction's row."""
    return sp.Matrix(
        [[sp.cos(sigma), sp.sin(sigma), w.d + w.px * sp.sin(sigma) - w.py * sp.cos(sigma)]]
    )


@dataclass(frozen=True)
class Class:
    """The class (delta_m, delta_s) of a robot and the ranks it comes from."""

    rank_fixed: int
    rank_star: int
    delta_m: int
    delta_s: int

    @property
    def name(self) -> str:
        return f"({self.delta_m},{self.delta_s})"


class Kinematics:
    """The kinematic derivation of one wheel list (everything symbolic, ranks at seeded
    random steering angles and the file's parameter values: the generic rank)."""

    def __init__(self, rb: WheeledRobot, seed: int = SEED):
        self.robot = rb
        self.seed = seed
        self.leaders = tuple(w for w in rb.of("steered") if not w.tie)
        self.casters = rb.of("caster")
        followers = tuple(w for w in rb.of("steered") if w.tie)
        self.ties: dict[sp.Symbol, sp.Expr] = {}
        #: the opaque tied angles, each with its Ackermann expression (empty unless opaque)
        self.opaque: dict[sp.Expr, sp.Expr] = {}
        self._derivatives: dict[tuple[sp.Expr, int], sp.Expr] = {}
        self._check_structure()
        for w in followers:
            self.ties[w.state] = self._ackermann(w)

    def with_opaque_ties(self) -> Kinematics:
        """This wheel list with each tied angle an undefined function of the lead angle
        (``beta_4(beta_3)``) instead of its Ackermann expression, so that derivatives and
        expansions carry it as one symbol; :meth:`untie` puts the expression back, with its
        derivatives (:class:`derive.wheels.dynamics.Dynamics` derives so). The class and
        every rank are this one's (:meth:`generic_rank` unties first); ``self`` when nothing
        is tied."""
        if not self.ties:
            return self
        other = object.__new__(Kinematics)
        other.robot, other.seed = self.robot, self.seed
        other.leaders, other.casters = self.leaders, self.casters
        other.ties, other.opaque, other._derivatives = {}, {}, {}
        lead = self.leaders[0].state
        for state, tie in self.ties.items():
            angle = sp.Function(state.name, real=True)(lead)
            other.ties[state] = angle
            other.opaque[angle] = tie
        other.__dict__["cls"] = self.cls
        return other

    def untie(self, m: sp.Matrix | sp.Expr) -> sp.Matrix | sp.Expr:
        """``m`` with each opaque tied angle (:attr:`opaque`) and its derivatives replaced by
        the Ackermann expression and its derivatives (exact: the chain rule written out)."""
        if not self.opaque:
            return m
        lead = self.leaders[0].state
        back: dict[sp.Expr, sp.Expr] = dict(self.opaque)
        for d in m.atoms(sp.Derivative):
            if d.expr in self.opaque and d.variables == (lead,) * len(d.variables):
                back[d] = self._derivative(d.expr, len(d.variables))
        return m.xreplace(back)

    def untie_all(self, *ms: sp.Matrix) -> tuple[sp.Matrix, ...]:
        """:meth:`untie` of each matrix, the subexpressions they share replaced once (the
        same matrices: ``xreplace`` is a function of each subexpression; one rule for all,
        a derivative a matrix does not hold changing nothing of it)."""
        if not self.opaque:
            return ms
        lead = self.leaders[0].state
        back: dict[sp.Expr, sp.Expr] = dict(self.opaque)
        for m in ms:
            for d in m.atoms(sp.Derivative):
                if d.expr in self.opaque and d.variables == (lead,) * len(d.variables):
                    back[d] = self._derivative(d.expr, len(d.variables))
        memo: dict[sp.Basic, sp.Basic] = {}

        def rep(e: sp.Basic) -> sp.Basic:  # Basic._xreplace, remembered
            if e in memo:
                return memo[e]
            if e in back:
                out = back[e]
            else:
                args = tuple(rep(a) if isinstance(a, sp.Basic) else a for a in e.args)
                out = e.func(*args) if args != e.args else e
            memo[e] = out
            return out

        return tuple(m.applyfunc(rep) for m in ms)

    def _derivative(self, angle: sp.Expr, order: int) -> sp.Expr:
        """The ``order``-th derivative of the tied ``angle``'s expression in the lead angle,
        each order the previous one's first derivative (remembered)."""
        key = (angle, order)
        if key not in self._derivatives:
            prev = self.opaque[angle] if order == 1 else self._derivative(angle, order - 1)
            self._derivatives[key] = diff(prev, self.leaders[0].state)
        return self._derivatives[key]

    # -- the angles ------------------------------------------------------------------
    @property
    def steering(self) -> sp.Matrix:
        """beta_s: the independent steering angles (the steered wheels not tied)."""
        return column([w.state for w in self.leaders])

    @property
    def caster_angles(self) -> sp.Matrix:
        return column([w.state for w in self.casters])

    def sigma(self, w: Wheel) -> sp.Expr:
        """The wheel's axle angle, a tied wheel's through its Ackermann relation."""
        return w.sigma.xreplace(self.ties) if w.state in self.ties else w.sigma

    # -- the rows ----------------------------------------------------------------------
    def rows(self, kinds: tuple[str, ...]) -> sp.Matrix:
        """The no-slip rows (C1) of the wheels of these kinds, in file order."""
        out = [slip_row(w, self.sigma(w)) for w in self.robot.wheels if w.kind in kinds]
        return sp.Matrix.vstack(*out) if out else sp.zeros(0, 3)

    @cached_property
    def C1f(self) -> sp.Matrix:
        return self.rows(("fixed",))

    @cached_property
    def C1s(self) -> sp.Matrix:
        return self.rows(("steered",))

    @cached_property
    def C1c(self) -> sp.Matrix:
        return self.rows(("caster",))

    @cached_property
    def C1_star(self) -> sp.Matrix:
        return self.rows(("fixed", "steered"))

    @cached_property
    def C2(self) -> sp.Matrix:
        """C2 = [0; 0; diag(d)]: the casters' rows multiply beta_c'."""
        n, c = self.C1f.rows + self.C1s.rows, len(self.casters)
        return (
            sp.Matrix.vstack(sp.zeros(n, c), sp.diag(*[w.d for w in self.casters], unpack=True))
            if c
            else sp.zeros(n, 0)
        )

    @cached_property
    def J1(self) -> sp.Matrix:
        """The rolling rows of every wheel (Swedish at sigma + gamma), in file order."""
        out = []
        for w in self.robot.wheels:
            out.append(rolling_row(w, self.sigma(w) + w.gamma))
        return sp.Matrix.vstack(*out)

    @cached_property
    def J2(self) -> sp.Matrix:
        """J2 = diag(r, ..., r cos gamma for the Swedish wheels)."""
        return sp.diag(*[w.r * sp.cos(w.gamma) for w in self.robot.wheels])

    # -- ranks -------------------------------------------------------------------------
    def _values(self, rng: np.random.Generator) -> dict:
        vals = dict(self.robot.defaults)
        for w in (*self.leaders, *self.casters):
            vals[w.state] = float(rng.uniform(-1.2, 1.2))
        return vals

    def generic_rank(self, m: sp.Matrix, tries: int = 3) -> int:
        """rank of ``m`` at seeded random steering angles (the largest of ``tries``)."""
        if m.rows == 0:
            return 0
        best = 0
        m = self.untie(m)
        full = min(m.rows, m.cols)  # no sample can give more: the later ones change nothing
        for t in range(tries):
            a = np.array(
                [[self._at_sample(m[i, j], t) for j in range(m.cols)] for i in range(m.rows)]
            )
            best = max(best, int(np.linalg.matrix_rank(a, tol=1e-9)))
            if best == full:
                break
        return best

    def _at_sample(self, entry: sp.Expr, t: int) -> float:
        """``entry`` at the ``t``-th sample of a generator seeded with :attr:`seed`
        (:meth:`_values`; the same samples at every call), as ``m.xreplace(sample).evalf()``
        gives it entry by entry; remembered by entry and sample (the ranks ask for the same
        no-slip rows several times)."""
        memo = self.__dict__.setdefault("_sampled", {})
        key = (entry, t)
        if key not in memo:
            if "_samples" not in self.__dict__:
                self._samples: list[dict] = []
                self._rng = np.random.default_rng(self.seed)
            while len(self._samples) <= t:
                self._samples.append(self._values(self._rng))
            memo[key] = float(sp.sympify(entry.xreplace(self._samples[t])).evalf())
        return memo[key]

    def _check_structure(self) -> None:
        rb = self.robot
        fixed = rb.of("fixed")
        first = [w for w in rb.of("steered") if not w.tie]
        for w in rb.of("steered"):
            if w.tie and not first:
                raise WheelListError(
                    f'{rb.source or rb.name}: {w.label} has tie = "ackermann" but no steered '
                    "wheel without a tie leads it"
                )
        rows = [slip_row(w, w.sigma) for w in fixed]
        for i in range(len(fixed)):
            for j in range(i + 1, len(fixed)):
                if self.generic_rank(sp.Matrix.vstack(rows[i], rows[j])) > 1:
                    cls = self._class_of(ignore_ties=True)
                    raise WheelListError(
                        f"{rb.source or rb.name}: {fixed[i].label} and {fixed[j].label} are "
                        f"not on one axle: rank C1f = 2 > 1, so delta_m = 3 - rank C1* = "
                        f"{cls.delta_m} (Campion et al. 1996 need rank C1f <= 1: fixed wheels "
                        "on one common axle)"
                    )

    def _class_of(self, ignore_ties: bool = False) -> Class:
        rows = [slip_row(w, w.sigma) for w in self.robot.wheels if w.kind in ("fixed",)]
        rf = self.generic_rank(sp.Matrix.vstack(*rows)) if rows else 0
        star = [slip_row(w, w.sigma) for w in self.robot.wheels if w.kind == "fixed"]
        star += [slip_row(w, w.sigma) for w in self.robot.wheels if w.kind == "steered"]
        rs = self.generic_rank(sp.Matrix.vstack(*star)) if star else 0
        return Class(rf, rs, 3 - rs, rs - rf)

    def _ackermann(self, w: Wheel) -> sp.Expr:
        """A tied wheel's steering angle as a function of the lead one's: its no-slip row
        lies in the span of [C1f; lead row], det[c_f; c_lead; c(sigma)] = 0, linear in
        cos sigma and sin sigma: A cos sigma + B sin sigma = 0."""
        rb = self.robot
        fixed = rb.of("fixed")
        lead = self.leaders[0]
        base = [slip_row(f, f.sigma) for f in fixed[:1]] + [slip_row(lead, lead.sigma)]
        if self.generic_rank(sp.Matrix.vstack(*base)) < 2:
            raise WheelListError(
                f'{rb.source or rb.name}: {w.label} has tie = "ackermann", which needs a '
                f"fixed axle that {lead.label}'s axle crosses (none here)"
            )
        unit = (sp.Matrix([[1, 0, -w.py]]), sp.Matrix([[0, 1, w.px]]))
        a, b = (sp.Matrix.vstack(*base, u).det() for u in unit)
        base_angle = w.sigma - w.state
        zero = {**rb.defaults, lead.state: 0.0}
        best, err = None, None
        for cand in (sp.atan2(-a, b), sp.atan2(a, -b)):
            beta = cand - base_angle
            value = float(beta.xreplace(zero).evalf())
            off = abs((value + np.pi) % (2 * np.pi) - np.pi)
            if err is None or off < err:
                best, err = beta, off
        return best

    # -- the class ---------------------------------------------------------------------
    @cached_property
    def cls(self) -> Class:
        rf = self.generic_rank(self.C1f)
        rs = self.generic_rank(self.C1_star)
        return Class(rf, rs, 3 - rs, rs - rf)

    def check(self) -> Class:
        """The class, refused in one line when no motion is left (delta_m = 0) or when it
        differs from the file's declared ``class``."""
        c = self.cls
        rb = self.robot
        where = rb.source or rb.name
        if c.delta_m == 0:
            names = ", ".join(w.label for w in rb.wheels if w.kind in ("fixed", "steered"))
            raise WheelListError(
                f"{where}: the no-slip constraints of {names} leave no motion: rank C1* = 3, "
                "delta_m = 0 (their axles never meet in one point)"
            )
        if c.delta_s > 2:
            raise WheelListError(f"{where}: delta_s = {c.delta_s} > 2: a steered wheel too many")
        if rb.declared is not None and rb.declared != (c.delta_m, c.delta_s):
            raise WheelListError(
                f"{where}: class = {list(rb.declared)}, but the wheels give "
                f"(delta_m, delta_s) = {c.name}: {explain(c)}"
            )
        return c

    # -- the posture kinematic model ----------------------------------------------------
    @cached_property
    def Sigma(self) -> sp.Matrix:
        """Sigma(beta_s): a basis of the null space of C1*(beta_s), polynomial in the sines
        and cosines (no division, so no singular steering angle but the structural ones):
        rank 0: I; rank 1 (row c, its first two entries a unit vector): [c2, -c1, 0] (a
        translation along the wheel plane) and [-c3 c1, -c3 c2, 1] (a turn about P with
        the slip it needs cancelled); rank 2: the cross product of two independent rows
        (the turn about the instantaneous centre of rotation), its sign making it point
        ahead (or turn left) at steering 0."""
        c = self.cls
        star = self.C1_star
        if c.rank_star == 0:
            return sp.eye(3)
        rows = [star[i, :] for i in range(star.rows)]
        if c.rank_star == 1:
            row = next(r for r in rows if self.generic_rank(r) == 1)
            c1, c2, c3 = row
            return sp.Matrix([[c2, -c3 * c1], [-c1, -c3 * c2], [0, 1]])
        first = next(r for r in rows if self.generic_rank(r) == 1)
        second = next(r for r in rows if self.generic_rank(sp.Matrix.vstack(first, r)) == 2)
        col = first.cross(second).T
        at0 = self.untie(col).xreplace({**self.robot.defaults, **{s: 0 for s in self.steering}})
        lead = [float(v) for v in at0.evalf() if abs(float(v)) > 1e-12]
        return -col if lead and lead[0] < 0 else col

    @cached_property
    def eta(self) -> sp.Matrix:
        return sp.Matrix(sp.symbols(f"eta_1:{self.cls.delta_m + 1}", real=True))

    @cached_property
    def zeta(self) -> sp.Matrix:
        return column(sp.symbols(f"zeta_1:{len(self.leaders) + 1}", real=True))

    @property
    def z(self) -> sp.Matrix:
        """The posture kinematic model's state z = [xi; beta_s]."""
        return sp.Matrix.vstack(xi, self.steering)

    @cached_property
    def u(self) -> sp.Matrix:
        return sp.Matrix.vstack(self.eta, self.zeta)

    @cached_property
    def posture_model(self) -> sp.Matrix:
        """z' = B(z) u: xi' = R^T(theta) Sigma(beta_s) eta, beta_s' = zeta (eq. (18)-(19))."""
        top = matmul(rot(theta).T, self.Sigma)
        n = len(self.leaders)
        B = sp.diag(top, sp.eye(n)) if n else top
        return B

    def body_velocity(self) -> sp.Matrix:
        """R xi' = Sigma eta: the platform-frame velocity [v_x, v_y, omega]."""
        return self._velocity.copy()

    def caster_rates(self) -> sp.Matrix:
        """beta_c' = -C2c^-1 C1c Sigma eta (the casters' no-slip rows)."""
        return self._caster_rates.copy()

    def wheel_rates(self) -> sp.Matrix:
        """phi' = -J2^-1 J1 Sigma eta (the rolling rows)."""
        return self._wheel_rates.copy()

    # formed once (the dynamics and the export both ask), by the products of
    # derive.wheels.matrices (SymPy's expressions)
    @cached_property
    def _velocity(self) -> sp.Matrix:
        return matmul(self.Sigma, self.eta)

    @cached_property
    def _caster_rates(self) -> sp.Matrix:
        v = self._velocity
        return column([-matmul(slip_row(w, self.sigma(w)), v)[0] / w.d for w in self.casters])

    @cached_property
    def _wheel_rates(self) -> sp.Matrix:
        v = self._velocity
        return sp.Matrix(
            [-matmul(self.J1[i, :], v)[0] / self.J2[i, i] for i in range(len(self.robot.wheels))]
        )


def explain(c: Class) -> str:
    """The class in words (Campion et al. 1996, Section III)."""
    fixed = {
        0: "no fixed axle, so the instantaneous centre of rotation (ICR) is not tied to a line",
        1: "the fixed wheels share one axle, so the ICR lies on that axle's line",
    }.get(c.rank_fixed, f"rank C1f = {c.rank_fixed}")
    steer = (
        "no steering wheel moves it"
        if c.delta_s == 0
        else f"{c.delta_s} independent steering angle{'s' if c.delta_s > 1 else ''} "
        f"place{'s' if c.delta_s == 1 else ''} it"
        + (" on that line" if c.rank_fixed == 1 else " in the plane" if c.delta_s == 2 else "")
    )
    mob = {
        3: "no wheel forbids any motion: the platform moves in all three directions at once",
        2: "one no-slip direction is forbidden: two velocities are free at any instant",
        1: "the no-slip rows leave one velocity: the platform can only turn about the ICR "
        "the wheels set",
    }[c.delta_m]
    return (
        f"rank C1f = {c.rank_fixed}, rank C1* = {c.rank_star}: delta_m = 3 - {c.rank_star} = "
        f"{c.delta_m}, delta_s = {c.rank_star} - {c.rank_fixed} = {c.delta_s}; {fixed}; "
        f"{steer}; {mob}; {c.delta_m + c.delta_s} degrees of manoeuvrability"
    )
