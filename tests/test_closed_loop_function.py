"""wmr_sym.closed_loop_function (issue 35): the closed loop for CasADi's own integrators in
one call, the same run as simulate()."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import wmr_sym


@pytest.mark.parametrize(
    "kwargs",
    [{"tau_max": 20.0}, {"robot": "fareh_loaded", "tau_max": 5.0}, {"traction": True, "mu": 0.7}],
    ids=["paper", "fareh_loaded", "traction"],
)
def test_cvodes_on_the_function_matches_simulate(kwargs):
    f, x0, p = wmr_sym.closed_loop_function("paper", **kwargs)
    assert isinstance(f, ca.Function) and x0.shape == (8,) and f.size1_in(2) == p.size
    t, x, P = ca.SX.sym("t"), ca.SX.sym("x", 8), ca.SX.sym("p", p.size)
    opts = {"abstol": 1e-10, "reltol": 1e-10}
    F = ca.integrator("F", "cvodes", {"t": t, "x": x, "p": P, "ode": f(t, x, P)}, 0, 3.0, opts)
    xf = np.array(F(x0=x0, p=p)["xf"]).ravel()
    res = wmr_sym.simulate("paper", t_final=3.0, **kwargs)
    np.testing.assert_allclose(xf[:5], res.final_state(), rtol=0, atol=1e-6)
    moved = np.abs(xf[:5] - x0[:5]).max()
    assert moved > 0.1  # the loop ran (a constant state would match nothing above)
