"""The simulator: cross-validated against an independent closed loop, and its guarantees.

The independent loop below is written in plain numpy from the paper's equations (it
imports nothing from derive/ or the generated code) and integrated by scipy's LSODA at
rtol = atol = 1e-11:

* reduced dynamics (10): Mbar = diag(m, I_c + 2 I_m + 2 L^2 m_w + m_c d^2), m = m_c + 2 m_w,
  Cbar = [[0, m_c d w], [-m_c d w, 0]], Bbar = (1/r) [[1, 1], [L, -L]];
* kinematics (7) of C_c: x' = v cos phi + d w sin phi, y' = v sin phi - d w cos phi;
* error dynamics of the tracked point a ahead of C_c, delta = d - a:
  x~' = w y~ - v + v_r cos phi~, y~' = -w x~ + v_r sin phi~ + delta w, phi~' = w_r - w;
* Kanayama law V_c, its rate by the chain rule, taubar = Mbar V_c' + Cbar V_c - K z (18),
  plus [x~, sin(phi~)/k_y - delta y~] for the composite (backstepping) law.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import wmr_sym
from wmr_sym.loop.scenario import ScenarioError, load_scenario
from wmr_sym.run import sim

TABLE_I = np.array([2.3, 0.28, 0.1, 0.04, 0.02, 0.01, 0.0021])
CASES = [(v, p) for v in ("printed", "kanayama", "composite") for p in ("com", "axle")]


# --------------------------------------------------------------------------------------
# The independent closed loop
# --------------------------------------------------------------------------------------
def _errors(X, a, k, v_r, w_r, variant):
    x, y, ph, v, w, xr, yr, phr = X
    c, s = math.cos(ph), math.sin(ph)
    dx, dy = xr - (x + a * c), yr - (y + a * s)
    ex, ey, eph = c * dx + s * dy, -s * dx + c * dy, phr - ph
    kx, ky, kph = k[0], k[1], (0.0 if variant == "printed" else k[2])
    vc = kx * ex + v_r * math.cos(eph)
    wc = w_r + v_r * (ky * ey + kph * math.sin(eph))
    return (ex, ey, eph), (vc, wc), (kx, ky, kph)


def _reduced(p, w):
    m_c, m_w, L, r, d, I_c, I_m = p
    m = m_c + 2 * m_w
    inertia = I_c + 2 * I_m + 2 * L**2 * m_w + m_c * d**2
    return m, inertia, m_c * d * w  # Mbar = diag(m, inertia), Cbar = [[0, c], [-c, 0]]


def numpy_torque(X, p, k, K, a, variant, v_r, w_r):
    """tau = [tau_r, tau_l] of law (18) (or the composite law) with the model p."""
    v, w = X[3], X[4]
    L, r, d = p[2], p[3], p[4]
    (ex, ey, eph), (vc, wc), (kx, ky, kph) = _errors(X, a, k, v_r, w_r, variant)
    delta = d - a
    exd = w * ey - v + v_r * math.cos(eph)
    eyd = -w * ex + v_r * math.sin(eph) + delta * w
    ephd = w_r - w
    vcd = kx * exd - v_r * math.sin(eph) * ephd  # v_r, w_r constant
    wcd = v_r * (ky * eyd + kph * math.cos(eph) * ephd)
    m, inertia, c = _reduced(p, w)
    tb1 = m * vcd + c * wc - K[0] * (v - vc)  # Mbar Vdot_c + Cbar V_c - K z
    tb2 = inertia * wcd - c * vc - K[1] * (w - wc)
    if variant == "composite":
        tb1 += ex
        tb2 += math.sin(eph) / ky - delta * ey
    return r * (tb1 + tb2 / L) / 2, r * (tb1 - tb2 / L) / 2  # Bbar^-1 taubar


def numpy_plant(X, tau, p, v_r, w_r):
    """[q', V', q_r'] of the robot p under the torques tau, and of the unicycle reference."""
    x, y, ph, v, w, xr, yr, phr = X
    L, r, d = p[2], p[3], p[4]
    m, inertia, c = _reduced(p, w)
    f1, f2 = (tau[0] + tau[1]) / r, L * (tau[0] - tau[1]) / r  # Bbar tau
    vd = (f1 - c * w) / m  # Mbar^-1 (Bbar tau - Cbar V)
    wd = (f2 + c * v) / inertia
    cs, sn = math.cos(ph), math.sin(ph)
    return [
        v * cs + d * w * sn,
        v * sn - d * w * cs,
        w,
        vd,
        wd,
        v_r * math.cos(phr),
        v_r * math.sin(phr),
        w_r,
    ]


def numpy_rhs(t, X, p, k, K, a, variant, v_r, w_r, plant=None):
    tau = numpy_torque(X, p, k, K, a, variant, v_r, w_r)
    return numpy_plant(X, tau, p if plant is None else plant, v_r, w_r)


def numpy_run(variant, point, t_eval, p=TABLE_I, X0=None):
    """The paper scenario (Section V) integrated by the independent loop."""
    a = 0.0 if point == "com" else p[4]
    X0 = [0, 0, 0, 0, 0, 2, 2, math.pi / 4] if X0 is None else X0
    sol = solve_ivp(
        numpy_rhs,
        (0.0, t_eval[-1]),
        X0,
        method="LSODA",
        rtol=1e-11,
        atol=1e-11,
        t_eval=t_eval,
        args=(p, (8.0, 10.0, 12.0), (25.0, 25.0), a, variant, 1.0, 0.3),
    )
    assert sol.success, sol.message
    return sol.y.T


@pytest.fixture(scope="module")
def paper_runs():
    return {case: sim.simulate("paper", variant=case[0], point=case[1]) for case in CASES}


@pytest.mark.parametrize("variant,point", CASES)
def test_cross_validation_against_independent_loop(paper_runs, variant, point):
    res = paper_runs[(variant, point)]
    every = 100  # compare once a second, including t = 20 s
    t = res.t[::every]
    assert t[-1] == pytest.approx(20.0)
    want = numpy_run(variant, point, t)
    got = np.hstack([res.state, res.q_r])[::every]
    err = np.abs(got - want).max(axis=1)
    assert err[-1] < 1e-6, f"at t = 20 s: {got[-1]} vs {want[-1]}"
    assert err.max() < 1e-6


def test_settings_record_integrator(paper_runs):
    s = paper_runs[("kanayama", "com")].settings
    assert s["integrator"]["plugin"] == "cvodes"  # "auto" on the VM
    assert s["integrator"]["abstol"] == 1e-10 and s["integrator"]["reltol"] == 1e-10
    assert s["variant"] == "kanayama" and s["point"] == "com"
    assert s["gains_used"]["k"] == [8.0, 10.0, 12.0]
    assert paper_runs[("printed", "com")].settings["gains_used"]["k"] == [8.0, 10.0, 0.0]
    assert paper_runs[("kanayama", "axle")].settings["tracked_point_offset_a"] == 0.02
    json.dumps(s)  # plain data


def test_kanayama_axle_drives_error_to_zero(paper_runs):
    res = paper_runs[("kanayama", "axle")]
    assert np.abs(res.final_error()).max() < 1e-6
    assert res.converged(1e-6)


def test_com_point_keeps_the_offset_of_the_axle(paper_runs):
    """Tracking C_c, e = 0 is no equilibrium (y~' = d w there): a steady error remains.

    Steady state of the kanayama law: y~ = d w_r / (w_r^2 / k_x + v_r k_y / k_phi).
    """
    res = paper_runs[("kanayama", "com")]
    y_ss = 0.02 * 0.3 / (0.3**2 / 8 + 10 / 12)
    assert res.final_error()[1] == pytest.approx(y_ss, rel=1e-3)
    assert not res.converged(1e-3)


def _z0_scenario(variant):
    """The paper scenario tracking the axle, started with V(0) = V_c(0) (so z(0) = 0)."""
    sc = load_scenario("paper")
    X0 = [0, 0, 0, 0, 0, 2, 2, math.pi / 4]
    _, (vc, wc), _ = _errors(X0, 0.02, (8, 10, 12), 1.0, 0.3, variant)
    return sc.with_overrides({"v0": vc, "omega0": wc, "point": "axle", "variant": variant})


def test_W_non_increasing_kanayama_axle():
    """With z(0) = 0, (19) keeps z = 0 and W' = -k_x x~^2 - k_phi v_r sin^2(phi~)/k_y <= 0."""
    res = sim.simulate(_z0_scenario("kanayama"))
    assert np.abs(res.z).max() < 1e-7
    assert np.diff(res.W).max() <= 1e-9
    assert res.W[-1] < 1e-12 * res.W[0]


def test_W_non_increasing_kanayama_axle_paper_start(paper_runs):
    """From V(0) = 0, on the output grid (W' > 0 for a moment at t = 0 is not resolved by it)."""
    assert np.diff(paper_runs[("kanayama", "axle")].W).max() <= 1e-9


@pytest.mark.parametrize("start", ["paper", "z0"])
def test_Wc_non_increasing_composite_axle(paper_runs, start):
    res = (
        paper_runs[("composite", "axle")]
        if start == "paper"
        else sim.simulate(_z0_scenario("composite"))
    )
    assert np.diff(res.Wc).max() <= 1e-9
    np.testing.assert_allclose(res.Wc, res.W + res.Vz, rtol=1e-12, atol=1e-15)


def test_Vz_decays_at_K_over_Mbar(paper_runs):
    """(23): Vz' = -z^T K z, so Vz is non-increasing for the (18) law whatever the point."""
    for case in CASES:
        if case[0] != "composite":
            assert np.diff(paper_runs[case].Vz).max() <= 1e-9, case


def test_constraint_residual_stays_at_rounding(paper_runs):
    for res in paper_runs.values():
        assert np.abs(res.constraint).max() < 1e-12


def test_saturation_caps_the_torque(paper_runs):
    res = sim.simulate("paper", tau_max=2.0, point="axle")
    assert np.abs(res.tau).max() <= 2.0 + 1e-12
    assert np.abs(res.tau_cmd).max() > 2.0
    assert res.peak_torque().max() == pytest.approx(2.0)
    free = paper_runs[("kanayama", "axle")]
    assert np.abs(res.state - free.state).max() > 1e-2  # slower transient, same limit


def test_model_mismatch_changes_the_result(paper_runs):
    res = sim.simulate("paper", **{"plant.m_c": 3.0, "plant.I_c": 0.015})
    assert res.settings["plant"]["m_c"] == 3.0 and res.settings["params"]["m_c"] == 2.3
    base = paper_runs[("kanayama", "com")]
    assert np.abs(res.state - base.state).max() > 1e-4
    # the controller still believes Table I: the mismatch is in the plant only
    np.testing.assert_allclose(res.q_r, base.q_r, atol=1e-7)


def test_mismatch_matches_independent_loop():
    """Plant with other masses than the controller's model (which keeps Table I)."""
    res = sim.simulate("paper", point="axle", **{"plant.m_c": 3.0, "plant.m_w": 0.3})
    plant = TABLE_I.copy()
    plant[0], plant[1] = 3.0, 0.3
    sol = solve_ivp(
        numpy_rhs,
        (0, 20),
        [0, 0, 0, 0, 0, 2, 2, math.pi / 4],
        method="LSODA",
        rtol=1e-11,
        atol=1e-11,
        t_eval=[20.0],
        args=(TABLE_I, (8, 10, 12), (25, 25), 0.02, "kanayama", 1.0, 0.3, plant),
    )
    np.testing.assert_allclose(np.hstack([res.state, res.q_r])[-1], sol.y[:, -1], atol=1e-6)


# --------------------------------------------------------------------------------------
# Divergence
# --------------------------------------------------------------------------------------
def test_destabilising_gain_raises_divergence_with_time():
    sc = load_scenario("paper")
    bad = replace(sc, gains={**sc.gains, "K_1": -25.0})
    with pytest.raises(ScenarioError, match=r"gains\.K_1 = -25\.0"):
        sim.simulate(bad)
    with pytest.raises(
        sim.DivergenceError, match=r"^diverged at t = \d+(\.\d+)? s: state = \["
    ) as exc:
        sim.simulate(bad, validate=False)
    assert 0 < exc.value.t < 20
    assert "bound" in str(exc.value) and "\n" not in str(exc.value)


def test_blow_up_past_the_bound_raises_from_the_integrator():
    """With an astronomically large bound the state reaches inf and CVODES gives up."""
    sc = load_scenario("paper")
    gains = {**sc.gains, "K_1": -1e3, "K_2": -1e3}
    bad = replace(sc, gains=gains, sim={**sc.sim, "bound": 1e308})
    with pytest.raises(
        sim.DivergenceError, match=r"^diverged at t = \d+(\.\d+)? s: state = "
    ) as exc:
        sim.simulate(bad, validate=False)
    assert 0 < exc.value.t < 20
    assert "integrator cvodes failed" in str(exc.value) and "\n" not in str(exc.value)


def test_small_bound_is_a_divergence():
    with pytest.raises(sim.DivergenceError, match=r"diverged at t = [\d.]+ s"):
        sim.simulate("paper", bound=2.5)


def test_never_returns_nan(paper_runs):
    for res in paper_runs.values():
        for name, arr in res.columns().items():
            assert np.all(np.isfinite(arr)), name


# --------------------------------------------------------------------------------------
# Caching, result API, other references
# --------------------------------------------------------------------------------------
def test_closed_loop_is_built_once(paper_runs):
    from wmr_sym.loop import closed_loop as loop_mod

    loops = dict(loop_mod._LOOPS)
    res = sim.simulate("paper", k_x=4.0, t_final=20.0)
    assert loop_mod._LOOPS == loops  # another scenario of the same structure: no rebuild
    key = ("kanayama", "com", ("unicycle",))

    def integrators():
        return [
            k for k in loop_mod._LOOPS[key].cache if isinstance(k, tuple) and k[0] == "sundials"
        ]

    assert key in loop_mod._LOOPS and len(integrators()) >= 1
    n_int = len(integrators())
    sim.simulate("paper", K_1=30.0)
    assert len(integrators()) == n_int
    assert res.settings["gains"]["k_x"] == 4.0


def test_builtin_scenario_is_parsed_once(monkeypatch):
    calls = []
    real = sim.load_scenario
    monkeypatch.setattr(sim, "_BASES", {})
    monkeypatch.setattr(sim, "load_scenario", lambda s: (calls.append(s), real(s))[1])
    a = sim.prepare("paper")
    b = sim.prepare("paper", overrides={"k_x": 3.0})
    assert calls == ["paper"] and a.gains["k_x"] == 8.0 and b.gains["k_x"] == 3.0


def test_com_variants_equal_the_plain_generated_laws(sampler):
    """simulate uses the *_at laws with a = 0 for com: they equal the plain ones."""
    for plain in ("dynamic_control", "composite_control"):
        f, f_at = wmr_sym.load(plain), wmr_sym.load(plain + "_at")
        for _ in range(10):
            args = dict(
                q=sampler.q(),
                V=sampler.V(),
                q_r=sampler.q(),
                V_r=sampler.V(),
                Vdot_r=sampler.V(),
                k=np.abs(sampler.V().tolist() + [1.0]) + 0.5,
                K=np.abs(sampler.V()) + 1,
                p=sampler.p(),
            )
            np.testing.assert_allclose(
                np.array(f_at(**args, a=0.0)["tau"]),
                np.array(f(**args)["tau"]),
                rtol=1e-12,
                atol=1e-12,
            )


def test_result_api(paper_runs, tmp_path):
    res = paper_runs[("kanayama", "com")]
    n = res.t.size
    assert n == 2001 and res.state.shape == (n, 5) and res.e.shape == (n, 3) and res.W.shape == (n,)
    np.testing.assert_array_equal(res.final_state(), res.state[-1])
    assert res.final_error().shape == (3,) and res.rms_error().shape == (3,)
    np.testing.assert_allclose(res.peak_torque(), np.abs(res.tau).max(axis=0))
    np.testing.assert_allclose(res.z, res.V - res.V_c)
    d = res.to_dict()
    assert set(d) >= {
        "final_state",
        "final_error",
        "rms_error",
        "peak_torque",
        "settings",
        "series",
    }
    json.dumps(d)
    path = tmp_path / "run.csv"
    res.to_csv(path)
    back = np.genfromtxt(path, delimiter=",", names=True)
    assert back.shape == (n,)
    np.testing.assert_array_equal(back["phi"], res.state[:, 2])
    np.testing.assert_array_equal(back["tau_l"], res.tau[:, 1])
    # wheel speeds: right wheel first, (v + L w) / r
    np.testing.assert_allclose(res.wheel_speeds[:, 0], (res.V[:, 0] + 0.1 * res.V[:, 1]) / 0.04)


def test_axle_tracked_point_is_ahead_by_d(paper_runs):
    res = paper_runs[("kanayama", "axle")]
    ahead = res.q[:, :2] + 0.02 * np.c_[np.cos(res.q[:, 2]), np.sin(res.q[:, 2])]
    np.testing.assert_allclose(res.q_p[:, :2], ahead, atol=1e-14)


def _gerono(t, a_x=2.0, a_y=2.0, period=30.0):
    w = 2 * math.pi / period
    x, y = a_x * np.sin(w * t), a_y * np.sin(w * t) * np.cos(w * t)
    dx, dy = a_x * w * np.cos(w * t), a_y * w * np.cos(2 * w * t)
    ddx, ddy = -a_x * w**2 * np.sin(w * t), -2 * a_y * w**2 * np.sin(2 * w * t)
    return x, y, np.hypot(dx, dy), (dx * ddy - dy * ddx) / (dx**2 + dy**2)


def test_figure8_reference_matches_closed_form():
    res = sim.simulate("figure8", t_final=10.0, tau_max=0.0)
    x, y, v_r, w_r = _gerono(res.t)
    np.testing.assert_allclose(res.V_r[:, 0], v_r, rtol=1e-12)
    np.testing.assert_allclose(res.V_r[:, 1], w_r, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(res.q_r[:, 0], x, atol=1e-7)  # integrated unicycle = path
    np.testing.assert_allclose(res.q_r[:, 1], y, atol=1e-7)
    # Vdot_r by AD against a central difference of the closed form
    h = 1e-5
    fd = (np.array(_gerono(res.t + h)[2:]) - np.array(_gerono(res.t - h)[2:])).T / (2 * h)
    np.testing.assert_allclose(res.Vdot_r, fd, atol=1e-6)


def test_builtin_scenarios_run_and_track():
    for name in ("line", "figure8", "csv_path"):
        res = sim.simulate(name)
        assert np.abs(res.final_error()).max() < 1e-3, (name, res.final_error())
        assert np.abs(res.constraint).max() < 1e-12
    sat = sim.simulate("figure8")
    assert sat.peak_torque().max() <= 2.0 + 1e-12


def test_csv_reference_follows_the_samples():
    sc = load_scenario("csv_path")
    data = np.genfromtxt(sc.reference_file(), delimiter=",", names=True)
    res = sim.simulate(sc)
    idx = np.searchsorted(res.t, data["t"][data["t"] <= res.t[-1]])
    np.testing.assert_allclose(res.q_r[idx, 0], data["x"][: idx.size], atol=1e-6)
    np.testing.assert_allclose(res.q_r[idx, 1], data["y"][: idx.size], atol=1e-6)


def test_validation_happens_before_integrating():
    with pytest.raises(ScenarioError, match=r"params\.m_c = -1(\.0)?: a mass must be > 0"):
        sim.simulate("paper", m_c=-1.0)
    with pytest.raises(ScenarioError, match="backend"):
        sim.simulate("paper", backend="gpu")


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["printed", "kanayama", "composite"])
def test_compiled_backend_agrees_with_vm(paper_runs, variant):
    """Compiled CVODES is the VM's CVODES; the default compiled rodas4 meets its accuracy."""
    vm = paper_runs[(variant, "com")]
    res = sim.simulate("paper", variant=variant, backend="compiled", integrator="cvodes")
    np.testing.assert_allclose(res.state, vm.state, atol=1e-9)
    assert res.settings["integrator"]["backend"] == "compiled"
    fast = sim.simulate("paper", variant=variant, backend="compiled")
    info = fast.settings["integrator"]
    assert info["plugin"] == "rodas4" and info["error_estimate"] <= 1e-6
    assert np.abs(fast.final_state() - vm.final_state()).max() <= 1e-6
    # the trajectory: dense output of order 3 through the fast start-up transient
    assert np.abs(fast.state - vm.state).max() < 2e-3
    np.testing.assert_allclose(fast.Wc, fast.W + fast.Vz, rtol=1e-12, atol=1e-15)


@pytest.mark.slow
def test_rodas4_refines_until_the_estimate_meets_the_accuracy():
    coarse = sim.simulate("paper", backend="compiled", t_final=5.0)
    fine = sim.simulate("paper", backend="compiled", t_final=5.0, accuracy=1e-9)
    a, b = coarse.settings["integrator"], fine.settings["integrator"]
    assert a["refinements"] == 0 and b["refinements"] >= 1 and b["step"] < a["step"]
    assert b["error_estimate"] <= 1e-9 or b["refinements"] == sim.MAX_REFINE
    tight = sim.simulate("paper", t_final=5.0, abstol=1e-12, reltol=1e-12)
    for r in (coarse, fine):
        est = r.settings["integrator"]["error_estimate"]
        err = np.abs(r.final_state() - tight.final_state()).max()
        assert err <= est, (err, est)  # the estimate bounds the error (the landing, see schedule)
    with pytest.raises(ScenarioError, match="accuracy"):
        sim.simulate("paper", accuracy=-1.0)


def test_simulate_does_not_import_sympy():
    code = (
        "import sys, wmr_sym\n"
        "r = wmr_sym.simulate('paper')\n"
        "assert r.converged(1e-2) or True\n"
        "print('sympy' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_final_state_without_the_series_equals_the_series():
    lazy = sim.simulate("paper", t_final=2.0)
    early = lazy.final_state()
    assert lazy.__dict__.get("_fill") is not None  # the series are not computed yet
    np.testing.assert_array_equal(early, lazy.state[-1])
    assert lazy.__dict__.get("_fill") is None
    import pickle

    back = pickle.loads(pickle.dumps(sim.simulate("paper", t_final=2.0)))
    np.testing.assert_array_equal(back.e, lazy.e)
