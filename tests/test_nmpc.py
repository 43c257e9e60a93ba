"""The NMPC variant (wmr_sym.loop.controllers.nmpc): the issue's done criterion (it tracks the paper's circle
under |tau| <= 20 N m at the axle better than the Lyapunov laws), its statistics, warm
start, torque bound, failure fallback and the [nmpc] validation. Everything here is
deterministic (no random draws); timings are reported, never asserted."""

from __future__ import annotations

import copy
import math
import threading
import tomllib

import numpy as np
import pytest

from wmr_sym.app import cli
from wmr_sym.loop.closed_loop import closed_loop
from wmr_sym.loop.controllers import nmpc
from wmr_sym.loop.reference import make_reference
from wmr_sym.loop.scenario import DEFAULTS, SCHEMA, ScenarioError, from_dict
from wmr_sym.run.sim import output_grid, prepare, simulate

CIRCLE = {"t_final": 10.0, "tau_max": 20.0}  # the test case: 10 s, |tau| <= 20 N m
SHORT = {"t_final": 0.6, "tau_max": 20.0}


@pytest.fixture(scope="module")
def short_run():
    return simulate("paper", variant="nmpc", point="axle", **SHORT)


def _exy(res) -> float:
    e = res.final_error()
    return float(math.hypot(e[0], e[1]))


def test_nmpc_beats_the_lyapunov_laws_at_the_axle_under_20_nm():
    """Done criterion of issue 12: the paper's circle, |tau| <= 20 N m, tracking the axle."""
    res = simulate("paper", variant="nmpc", point="axle", **CIRCLE)
    laws = {
        v: simulate("paper", variant=v, point="axle", **CIRCLE) for v in ("kanayama", "composite")
    }
    n = res.settings["nmpc"]
    assert n["solves"] == 500 and n["failures"] == 0, n
    assert np.max(np.abs(res.tau)) <= 20.0 + 1e-9
    got = _exy(res)
    for v, law in laws.items():
        assert np.max(np.abs(law.tau)) <= 20.0 + 1e-9
        assert got < _exy(law), (v, got, _exy(law))
    print(
        f"|e_xy|(10 s) at the axle: nmpc {got:.3g}, "
        + ", ".join(f"{v} {_exy(r):.3g}" for v, r in laws.items())
        + f"; solve ms median {n['solve_ms']['median']:.2f} p95 {n['solve_ms']['p95']:.2f}"
        f" max {n['solve_ms']['max']:.2f}"
    )


def test_result_is_a_normal_simresult_with_finite_statistics(short_run):
    res = short_run
    h = DEFAULTS["nmpc"]["sampling"]
    assert res.t.size == round(SHORT["t_final"] / 0.01) + 1
    for name in ("state", "e", "tau", "tau_cmd", "q_p", "q_r", "V_c", "W", "constraint"):
        arr = getattr(res, name)
        assert arr.shape[0] == res.t.size and np.all(np.isfinite(arr)), name
    n = res.settings["nmpc"]
    assert res.settings["variant"] == "nmpc" and res.settings["law"] == "nmpc"
    assert n["solves"] == math.ceil(SHORT["t_final"] / h - 1e-9) and n["failures"] == 0
    ms = n["solve_ms"]
    assert all(math.isfinite(ms[k]) and ms[k] > 0 for k in ("median", "p95", "max"))
    assert ms["median"] <= ms["p95"] <= ms["max"]
    assert n["intervals"] == round(n["horizon"] / n["sampling"]) == 50
    assert n["statuses"] == {"Solve_Succeeded": n["solves"]}
    assert res.settings["integrator"]["error_estimate"] < 1e-9
    # zero-order hold: the torque is constant over each sampling period
    k = np.floor(res.t[:-1] / h + 1e-9).astype(int)
    for j in np.unique(k):
        block = res.tau[:-1][k == j]
        assert np.all(block == block[0])
    assert np.array_equal(res.tau, res.tau_cmd)
    res.to_json()  # the settings (statistics included) are JSON


def test_reference_is_the_circle_integrated_exactly(short_run):
    """The plant's state carries the reference pose: it must be the closed-form circle."""
    t, (x0, y0, ph0) = short_run.t, (2.0, 2.0, math.pi / 4)
    w = 0.3
    x = x0 + (np.sin(ph0 + w * t) - math.sin(ph0)) / w
    y = y0 - (np.cos(ph0 + w * t) - math.cos(ph0)) / w
    assert np.max(np.abs(short_run.q_r[:, 0] - x)) < 1e-10
    assert np.max(np.abs(short_run.q_r[:, 1] - y)) < 1e-10


def _nmpc_settings(sc, warm: bool) -> dict:
    """settings["nmpc"] of the controller's own loop, warm- or cold-started."""
    ref = make_reference(sc)
    loop = closed_loop("kanayama", sc.sim["point"], ref, sc.robot, sc.plant_robot)
    grid = output_grid(float(sc.sim["t_final"]), float(sc.sim["dt"]))
    X0, _ = loop.pack(sc, ref)
    return nmpc.run_nmpc(sc, loop, ref, grid, X0, warm=warm).settings["nmpc"]


def test_warm_start_needs_fewer_iterations_than_cold():
    sc = prepare("paper", "nmpc", "axle", SHORT)
    warm, cold = _nmpc_settings(sc, warm=True), _nmpc_settings(sc, warm=False)
    assert warm["warm_start"] and not cold["warm_start"]
    assert warm["failures"] == cold["failures"] == 0
    assert warm["iterations"]["total"] < 0.8 * cold["iterations"]["total"], (warm, cold)
    assert warm["iterations"]["median"] < cold["iterations"]["median"]
    print(
        f"IPOPT iterations warm {warm['iterations']['total']} vs cold "
        f"{cold['iterations']['total']}; solve ms total warm {warm['solve_ms']['total']:.0f}"
        f" vs cold {cold['solve_ms']['total']:.0f}"
    )


@pytest.mark.parametrize("tau_max", [5.0, 0.0])
def test_torque_bound(tau_max):
    res = simulate("paper", variant="nmpc", point="com", t_final=0.3, tau_max=tau_max)
    peak = float(np.max(np.abs(res.tau)))
    if tau_max:
        assert peak <= tau_max + 1e-9
        assert peak > tau_max - 1e-3  # the bound is active at the start
    else:  # no bound: the start uses more than any of the bounds above
        assert peak > 20.0


class _Flaky:
    """An NLP solver whose every third call returns a non-finite solution."""

    def __init__(self, fn):
        self.fn, self.calls, self.good, self.expected = fn, 0, None, {}

    def __call__(self, **kw):
        self.calls += 1
        sol = self.fn(**kw)
        if self.calls % 3 == 0:  # the previous plan's second torque is what must be applied
            self.expected[self.calls] = self.good[1][:, 1]
            return {**sol, "x": sol["x"] * np.nan}
        self.good = self.solver.unpack(np.array(sol["x"]))
        return sol

    def stats(self):
        return self.fn.stats()


def test_a_failed_solve_applies_the_previous_plan_shifted(monkeypatch):
    real, made = nmpc.nmpc_solver, {}

    def flaky_solver(*args):
        s = copy.copy(real(*args))
        s.lock, s.solver = threading.Lock(), _Flaky(s.solver)
        s.solver.solver = s
        made["flaky"] = s.solver
        return s

    monkeypatch.setattr(nmpc, "nmpc_solver", flaky_solver)
    res = simulate("paper", variant="nmpc", point="axle", t_final=0.4, tau_max=20.0)
    flaky, n = made["flaky"], res.settings["nmpc"]
    # call c of the warm solver is sample c (sample 0 is the cold start), at t = 0.02 c
    assert n["failures"] == len(flaky.expected) == 6 and n["solves"] == 20
    for c, tau in flaky.expected.items():
        assert np.array_equal(res.tau[2 * c], np.clip(tau, -20.0, 20.0)), (
            c
        )  # IPOPT relaxes bounds by ~1e-8
    assert np.all(np.isfinite(res.tau)) and np.all(np.isfinite(res.state))
    assert np.max(np.abs(res.tau)) <= 20.0 + 1e-9


def test_failed_solves_fall_back_to_the_shifted_plan():
    """IPOPT stopped after 3 iterations fails (every solve here, the first one too: zero
    torque then): counted per status, and never NaN."""
    res = simulate(
        "paper", variant="nmpc", point="axle", t_final=0.4, tau_max=20.0, **{"nmpc.max_iter": 3}
    )
    n = res.settings["nmpc"]
    assert n["failures"] > 0
    assert n["failures"] == sum(c for s, c in n["statuses"].items() if s not in nmpc.SUCCESS)
    assert np.all(np.isfinite(res.tau)) and np.all(np.isfinite(res.state))
    assert np.max(np.abs(res.tau)) <= 20.0 + 1e-9


def test_the_batch_refuses_nmpc():
    sc = prepare("paper", "nmpc")
    with pytest.raises(ScenarioError, match="sim.variant = 'nmpc'"):
        closed_loop("nmpc", "axle", make_reference(sc))


BAD = [
    ("horizon", 0.0, "nmpc.horizon = 0.0: the horizon must be > 0"),
    ("horizon", 0.03, "nmpc.horizon = 0.03: must be a whole number"),
    ("horizon", 100.0, "nmpc.horizon = 100.0: gives 5000 intervals"),
    ("sampling", -0.02, "nmpc.sampling = -0.02: the sampling period must be > 0"),
    ("q_x", -1.0, "nmpc.q_x = -1.0: a weight must be >= 0"),
    ("r_tau", "big", "nmpc.r_tau = 'big': must be a number"),
    ("max_iter", 2.5, "nmpc.max_iter = 2.5: the iteration limit must be a whole number >= 1"),
    ("max_iter", 0.0, "nmpc.max_iter = 0.0: the iteration limit must be a whole number"),
    ("rk4_steps", math.inf, "nmpc.rk4_steps = inf: must be a finite number"),
    ("tol", 0.0, "nmpc.tol = 0.0: a tolerance must be > 0"),
    ("warm", 1.0, "nmpc.warm = 1.0: unknown field in [nmpc]"),
]


@pytest.mark.parametrize("name,value,message", BAD)
def test_bad_nmpc_fields_are_one_line_naming_field_and_value(name, value, message):
    doc = {"reference": {"kind": "line", "v_r": 1.0}, "nmpc": {name: value}}
    with pytest.raises(ScenarioError) as info:
        from_dict(doc, "x")
    text = str(info.value)
    assert "\n" not in text and text.startswith(message), text


def test_bad_nmpc_field_in_a_file_and_on_the_command_line(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text('[reference]\nkind = "line"\nv_r = 1.0\n[nmpc]\nsampling = 0.0\n')
    tomllib.loads(path.read_text())
    assert cli.main(["simulate", str(path), "--variant", "nmpc"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "nmpc.sampling = 0.0" in err
    assert cli.main(["simulate", "paper", "--variant", "nmpc", "--set", "nmpc.q_y=-3"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "nmpc.q_y = -3.0" in err


def test_every_nmpc_field_has_a_unit_or_a_meaning_and_a_default():
    assert set(SCHEMA["nmpc"]) == set(DEFAULTS["nmpc"])
    assert all(rule.doc for rule in SCHEMA["nmpc"].values())


def test_cli_summary_prints_the_solve_statistics(capsys):
    args = ["simulate", "paper", "--variant", "nmpc", "--point", "axle"]
    args += ["--set", "t_final=0.2", "--set", "tau_max=20", "--set", "nmpc.horizon=0.4"]
    assert cli.main(args) == 0
    out = capsys.readouterr().out
    assert "variant nmpc" in out
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("nmpc:"))
    assert "10 solves, 0 failed" in line and "median" in line and "p95" in line and "max" in line


@pytest.mark.parametrize("scenario", ["csv_path", "figure8", "paper_loaded"])
def test_other_references_and_a_plant_robot(scenario):
    """A sampled path (held past its end in the horizon), a closed-form path, and a plant
    robot other than the controller's."""
    res = simulate(scenario, variant="nmpc", t_final=0.4, tau_max=20.0)
    n = res.settings["nmpc"]
    assert n["failures"] == 0 and n["solves"] == 20
    assert np.all(np.isfinite(res.e)) and np.max(np.abs(res.tau)) <= 20.0 + 1e-9
