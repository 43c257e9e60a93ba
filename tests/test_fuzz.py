"""Fuzz (hypothesis): random values for scenario fields, sweep spec fields and the public
functions' arguments. Every case must end in a result or in a ``wmr_sym.Error`` (one line),
never another exception (issue 21). Seeded and bounded (``derandomize``, a fixed number of
examples per property, short runs) so it stays within a few seconds of CI per property.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import wmr_sym
from wmr_sym.loop.scenario import (
    REFERENCE_KINDS,
    REFERENCE_SCHEMA,
    SCHEMA,
    from_dict,
    load_scenario,
)
from wmr_sym.run.sweep import SECTION_FIELDS, TOP_LEVEL, parse_spec, plan

BUDGET = {"deadline": None, "derandomize": True, "database": None}
FAST = settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow], **BUDGET)
RUNS = settings(max_examples=60, suppress_health_check=[HealthCheck.too_slow], **BUDGET)

#: what a user may type or compute: numbers of every kind and size, numpy scalars,
#: booleans, strings, None, lists, tables
plausible = st.one_of(st.floats(0.01, 50), st.integers(1, 30))  # mostly accepted
numbers = st.one_of(
    plausible,
    plausible,
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1e3, 1e3),
    st.integers(-(10**20), 10**20),
    st.integers(-3, 30),
)
numpy_scalars = st.one_of(
    numbers.filter(lambda v: abs(v) < 1e30 if v == v else True).map(np.float32),
    st.integers(-(2**62), 2**62).map(np.int64),
    st.floats().map(np.float64),
    st.booleans().map(np.bool_),
)
scalars = st.one_of(numbers, numpy_scalars, st.booleans(), st.text(max_size=6), st.none())
values = st.one_of(
    plausible,
    numbers,
    scalars,
    st.lists(scalars, max_size=4),
    st.dictionaries(st.text(max_size=6), scalars, max_size=3),
)

PAPER = load_scenario("paper")
FIELDS = [(s, f) for s, rules in SCHEMA.items() for f in rules] + sorted(
    {("reference", f) for spec in REFERENCE_SCHEMA.values() for f in spec}
)


def _ends_well(call):
    """Run ``call``: a result, or a wmr_sym.Error with a one-line message."""
    try:
        return call()
    except wmr_sym.Error as err:
        assert "\n" not in str(err) and str(err), repr(err)
        return err


@FAST
@given(
    fields=st.lists(st.tuples(st.sampled_from(FIELDS), values), min_size=1, max_size=3),
    kind=st.sampled_from([None, None, None, *REFERENCE_KINDS, "spiral", 3]),
)
def test_scenario_fields(fields, kind):
    """The paper's reference (or another kind) with up to three fields set at random."""
    doc: dict = {"reference": dict(PAPER.reference, **({} if kind is None else {"kind": kind}))}
    for (section, name), value in fields:
        doc.setdefault(section, {})[name] = value
    _ends_well(lambda: from_dict(doc, "fuzz"))


OVERRIDES = ["x0", "y0", "phi0_deg", "v0", "omega0", "k_x", "k_y", "k_phi", "K_1", "K_2",
             "m_c", "d", "plant.m_c", "tau_max", "bound", "reltol", "abstol", "v_r",
             "omega_r", "variant", "point", "integrator", "nosuch", "sim.x"]  # fmt: skip


@RUNS
@given(
    name=st.sampled_from(OVERRIDES),
    value=values,
    backend=st.sampled_from(["vm", "vm", "compiled", "gpu", 1]),
)
def test_simulate_overrides(name, value, backend):
    """Short runs (0.2 s): a result, a refusal or a divergence, all of the family."""
    _ends_well(lambda: wmr_sym.simulate("paper", t_final=0.2, backend=backend, **{name: value}))


@RUNS
@given(tol=scalars, accuracy=scalars)
def test_simulate_and_result_arguments(tol, accuracy):
    res = _ends_well(lambda: wmr_sym.simulate("line", t_final=0.2, accuracy=accuracy))
    if isinstance(res, wmr_sym.SimResult):
        _ends_well(lambda: res.converged(tol))
        _ends_well(lambda: res.summary(tol))


SPEC_KEYS = [("top", k) for k in TOP_LEVEL] + [
    (s, f) for s, names in SECTION_FIELDS.items() for f in names
]
distributions = st.one_of(
    values,
    st.fixed_dictionaries({"dist": st.sampled_from(["normal", "uniform", "beta"])}).flatmap(
        lambda d: (
            st.fixed_dictionaries(
                {**{k: st.just(v) for k, v in d.items()}, "mean": scalars, "std": scalars}
            )
            if d["dist"] == "normal"
            else st.fixed_dictionaries(
                {**{k: st.just(v) for k, v in d.items()}, "low": scalars, "high": scalars}
            )
        )
    ),
    st.fixed_dictionaries({"values": st.lists(scalars, max_size=4)}),
    st.fixed_dictionaries({"linspace": st.lists(scalars, min_size=3, max_size=3)}),
)


@FAST
@given(
    entries=st.lists(st.tuples(st.sampled_from(SPEC_KEYS), distributions), max_size=4),
    overrides=st.dictionaries(
        st.sampled_from(["t_final", "k_x", "bound", "x0"]), scalars, max_size=2
    ),
)
def test_sweep_spec_fields(entries, overrides):
    """Parsed and planned (drawn, checked, estimated): no run is integrated."""
    from wmr_sym.run.sweep import estimate

    doc: dict = {"base": "paper", "runs": 2, "overrides": overrides}
    for (section, name), value in entries:
        if section == "top":
            doc[name] = value
        else:
            doc.setdefault(section, {})[name] = value

    def planned():
        pl = plan(parse_spec(doc))
        return estimate(pl)

    _ends_well(planned)


FUNCTIONS = ["forward_dynamics", "kinematics", "lyapunov", "dynamic_control", "tracking_error"]
arrays = st.one_of(
    values,
    st.integers(0, 9).flatmap(lambda n: st.lists(st.floats(-1e3, 1e3), min_size=n, max_size=n)),
    st.tuples(st.integers(1, 4), st.integers(1, 4)).map(lambda s: np.ones(s)),
    st.just(np.zeros((2, 3, 1))),
)


@pytest.fixture(scope="module")
def loaded():
    return {n: wmr_sym.load_numpy(n) for n in FUNCTIONS}


@FAST
@given(name=st.sampled_from(FUNCTIONS), which=st.integers(0, 9), value=arrays)
def test_loaded_function_inputs(loaded, name, which, value):
    """One input replaced by a random value (the others right): a result or an Error."""
    f = loaded[name]
    sig = wmr_sym.signature(name)
    good = [np.full(i["shape"][0] * i["shape"][1], 0.5) for i in sig["inputs"]]
    args = list(good)
    if which < len(args):
        args[which] = value
    else:
        args.append(value)  # one input too many
    _ends_well(lambda: f(*args))
