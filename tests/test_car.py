"""A car-like (1,1) robot in ``simulate`` (issue 33): the bicycle derived by ``python -m
derive --robot bicycle --out DIR`` runs the rear-wheel feedback law of De Luca, Oriolo and
Samson from its generated functions only (wmr_sym/loop/car.py, wmr_sym/run/car.py).

The independent route: scipy's LSODA on the bicycle's kinematics written here by hand
(R rolls along the heading, theta' = v tan(delta) / l; the geometry read from the robot file
with tomllib) with the law written here in numpy, the nearest path point by closed form or by
Newton's method to convergence, the figure-eight's speed by scipy's quad."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

import wmr_sym
from wmr_sym.app import cli
from wmr_sym.loop.car import CarLoopError, loop_kind
from wmr_sym.run.car import CarResult
from wmr_sym.run.car_plot import car_axes, car_outline
from wmr_sym.run.sim import prepare

ROOT = Path(__file__).resolve().parents[1]
BICYCLE = ROOT / "derive" / "robots" / "bicycle.toml"


def _derive(out: Path, robot: str) -> Path:
    subprocess.run(
        [sys.executable, "-m", "derive", "--robot", robot, "--out", str(out)],
        check=True,
        cwd=ROOT,
        capture_output=True,
    )
    return out


# --------------------------------------------------------------------------------------
# The independent route
# --------------------------------------------------------------------------------------
def _geometry() -> tuple[float, float]:
    """(R's distance ahead of P, wheelbase l) from the robot file, by hand."""
    doc = tomllib.loads(BICYCLE.read_text())
    rear, front = doc["wheel"]
    assert rear["kind"] == "fixed" and front["kind"] == "steered"
    return float(rear["ahead"]), float(front["ahead"]) - float(rear["ahead"])


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def _path(sc):
    """(v, nearest(point, sigma) -> (x_r, y_r, theta_r, kappa, dsigma/ds, sigma*), sigma0(pt))
    of the scenario's reference, written here from the scenario's numbers."""
    ref = sc.reference
    if ref["kind"] == "figure8":
        A, B, T = ref["a_x"], ref["a_y"], ref["period"]
        cx, cy = ref["x_c"], ref["y_c"]

        def pos(s):
            return np.array([cx + A * math.sin(s), cy + B * math.sin(s) * math.cos(s)])

        def d1(s):
            return np.array([A * math.cos(s), B * math.cos(2 * s)])

        def d2(s):
            return np.array([-A * math.sin(s), -2 * B * math.sin(2 * s)])

        length = quad(lambda s: np.linalg.norm(d1(s)), 0, 2 * math.pi, limit=200)[0]

        def nearest(pt, s):
            for _ in range(50):
                g = (pos(s) - pt) @ d1(s)
                step = g / (d1(s) @ d1(s) + (pos(s) - pt) @ d2(s))
                s -= step
                if abs(step) < 1e-15:
                    break
            a, b = d1(s), d2(s)
            n = np.linalg.norm(a)
            p = pos(s)
            return p[0], p[1], math.atan2(a[1], a[0]), (a[0] * b[1] - a[1] * b[0]) / n**3, 1 / n, s

        def start(pt):
            grid = np.linspace(0, 2 * math.pi, 20001)
            return float(grid[np.argmin([np.linalg.norm(pos(s) - pt) for s in grid])])

        return length / T, nearest, start
    v = float(ref["v_r"])
    x0, y0, phi0 = ref["x0"], ref["y0"], math.radians(ref["phi0_deg"])
    w = float(ref.get("omega_r", 0.0)) if ref["kind"] == "unicycle" else 0.0
    if w == 0:

        def nearest(pt, s):
            h = np.array([math.cos(phi0), math.sin(phi0)])
            s = (pt - [x0, y0]) @ h
            return x0 + s * h[0], y0 + s * h[1], phi0, 0.0, 1.0, s

        return v, nearest, lambda pt: 0.0
    rho = v / w
    c = np.array([x0 - rho * math.sin(phi0), y0 + rho * math.cos(phi0)])

    def nearest(pt, s):
        a = math.atan2(pt[1] - c[1], pt[0] - c[0])
        p = c + abs(rho) * np.array([math.cos(a), math.sin(a)])
        return p[0], p[1], a + math.copysign(math.pi / 2, rho), 1 / rho, 1.0, s

    return v, nearest, lambda pt: 0.0


def _reference_run(sc, gains=(4.0, 2.0, 20.0)) -> tuple[np.ndarray, np.ndarray]:
    """LSODA on [x, y, theta, delta, sigma] of P with the law in numpy; (t, states)."""
    k_e, k_th, k_s = gains
    ahead, l_ = _geometry()
    v, nearest, start = _path(sc)

    def rear(x):
        return np.array([x[0] + ahead * math.cos(x[2]), x[1] + ahead * math.sin(x[2])])

    def f(_t, x):
        th, delta = x[2], x[3]
        xr, yr, thr, kap, dsds, _ = nearest(rear(x), x[4])
        pr = rear(x)
        e = -(pr[0] - xr) * math.sin(thr) + (pr[1] - yr) * math.cos(thr)
        te = _wrap(th - thr)
        sinc = math.sin(te) / te if te != 0 else 1.0
        omega = v * kap * math.cos(te) / (1 - kap * e) - k_e * v * e * sinc - k_th * abs(v) * te
        delta_d = math.atan(l_ * omega / v)
        th_dot = v * math.tan(delta) / l_
        # P = R - ahead (cos th, sin th): P' = v h - ahead th' (-sin th, cos th)
        xd = v * math.cos(th) + ahead * th_dot * math.sin(th)
        yd = v * math.sin(th) - ahead * th_dot * math.cos(th)
        s_dot = v * math.cos(te) / (1 - kap * e)
        return [xd, yd, th_dot, k_s * (delta_d - delta), s_dot * dsds]

    ini = sc.initial
    x0 = np.array([ini["x0"], ini["y0"], math.radians(ini["phi0_deg"]), 0.0, 0.0])
    x0[4] = start(rear(x0))
    t_final, dt = float(sc.sim["t_final"]), float(sc.sim["dt"])
    t = np.linspace(0.0, t_final, int(round(t_final / dt)) + 1)
    sol = solve_ivp(f, (0, t_final), x0, method="LSODA", t_eval=t, rtol=1e-11, atol=1e-12)
    assert sol.success, sol.message
    return sol.t, sol.y.T


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["line", "paper", "figure8"])
def test_car_run_matches_lsoda_on_hand_written_bicycle(bicycle, scenario):
    """The runtime's car run (generated car_control on the generated kinematics, CVODES)
    agrees with LSODA on the hand-written bicycle to 1e-6 over the whole run."""
    sc = prepare(scenario).with_overrides({"sim.t_final": 12.0, "sim.dt": 0.05})
    res = wmr_sym.simulate(sc, robot=bicycle)
    assert isinstance(res, CarResult)
    t, ref = _reference_run(sc)
    np.testing.assert_allclose(res.t, t)
    gap = np.max(np.abs(res.z - ref[:, :4]))
    assert gap < 1e-6, f"{scenario}: max |z - z_LSODA| = {gap:.3g}"
    # the bicycle's steered wheel is straight at beta = 0: delta is the state beta_s
    np.testing.assert_allclose(res.err[:, 2], res.z[:, 3], atol=1e-12)
    assert np.ptp(res.z[:, 3]) > 0.2  # the run steers: the comparison is not of a straight line


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["line", "paper", "figure8"])
def test_three_path_shapes_converge(bicycle, scenario):
    """From the scenario's offset start, V = e^2 + theta_e^2 / k_e falls by 1e-8 on the line
    and the circle; on the figure-eight the steering servo lags delta_d while the curvature
    changes (V' <= 0 is exact at delta = delta_d only): V falls by 1e-3, and a faster servo
    (k_s 20 -> 80) leaves a smaller residual."""
    res = wmr_sym.simulate(scenario, robot=bicycle)
    s = res.summary()
    V0, V1 = s["lyapunov"]
    assert V0 > 0.5
    if scenario == "figure8":
        assert V1 < 1e-3 * V0 and abs(s["final_error"][0]) < 0.01
        fast = wmr_sym.simulate(scenario, robot=bicycle, **{"car.k_s": 80})
        assert fast.summary()["lyapunov"][1] < 0.2 * V1
    else:
        assert V1 < 1e-8 * V0 and s["converged"]
    # the summary's figures are the run's own
    assert s["peak_steering_rate"] == pytest.approx(np.max(np.abs(res.u[:, 1])))
    assert s["rms_error"][0] == pytest.approx(math.sqrt(np.mean(res.err[:, 0] ** 2)))
    assert s["peak_steering"] < math.pi / 2 and s["settings"]["path"] in (
        "line",
        "circle",
        scenario,
    )


def test_no_sympy_at_run_time(bicycle):
    """The car run loads no SymPy and no derive (tests/test_layers.py's rule, at run time)."""
    code = (
        "import sys, wmr_sym\n"
        f"r = wmr_sym.simulate('line', robot={bicycle!r}, **{{'sim.t_final': 2.0}})\n"
        "assert type(r).__name__ == 'CarResult', r\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('sympy', 'derive')]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd="/")


def test_loop_chosen_by_the_manifest(bicycle, tmp_path):
    """The manifest's class picks the loop: the bicycle runs the car loop, the paper's robot
    the two-wheel one, and a (3,0) wheel list is refused in one line."""
    assert loop_kind(bicycle) == "car"
    assert loop_kind("fareh") == "differential"
    omni = _derive(tmp_path / "omni3", "omni3")
    with pytest.raises(CarLoopError, match=r"class \(3, 0\)") as exc:
        loop_kind(str(omni))
    assert "\n" not in str(exc.value)
    # a manifest without car_control is not a car, whatever its name says
    doc = json.loads((Path(bicycle) / "manifest.json").read_text())
    doc["functions"].pop("car_control")
    fake = tmp_path / "nocar"
    fake.mkdir()
    (fake / "manifest.json").write_text(json.dumps(doc))
    with pytest.raises(CarLoopError, match=r"class \(1, 1\)"):
        loop_kind(str(fake))


# --------------------------------------------------------------------------------------
# The figure
# --------------------------------------------------------------------------------------
def test_outline_front_wheel_at_the_steering_angle():
    rng = np.random.default_rng(33)
    for _ in range(5):
        rear = rng.normal(size=2)
        th, delta, l_ = rng.uniform(-3, 3), rng.uniform(-1, 1), rng.uniform(0.1, 2)
        seg = car_outline(rear, th, delta, l_)
        body, fw, rw = seg["body"], seg["front_wheel"], seg["rear_wheel"]
        assert np.linalg.norm(body[1] - body[0]) == pytest.approx(l_)
        d = fw[1] - fw[0]
        assert math.atan2(d[1], d[0]) == pytest.approx(_wrap(th + delta))
        r = rw[1] - rw[0]
        assert math.atan2(r[1], r[0]) == pytest.approx(_wrap(th))
        np.testing.assert_allclose(fw.mean(axis=0), body[1])


def test_figure_has_units_and_draws_the_run(bicycle, tmp_path):
    res = wmr_sym.simulate("paper", robot=bicycle, **{"sim.t_final": 4.0})
    fig = car_axes(res, instants=4)
    labels = {ax.get_xlabel() for ax in fig.get_axes()} | {ax.get_ylabel() for ax in fig.get_axes()}
    assert {"x (m)", "y (m)", "t (s)", "lateral error e (m)", "steering (deg)"} <= labels
    path_ax = next(ax for ax in fig.get_axes() if ax.get_xlabel() == "x (m)")
    trail = next(ln for ln in path_ax.get_lines() if ln.get_label() == "rear point R")
    np.testing.assert_allclose(np.column_stack(trail.get_data()), res.rear)
    out = res.plot(tmp_path / "car.png")
    assert out.stat().st_size > 10_000


# --------------------------------------------------------------------------------------
# The CLI: a run, and the options that do not apply, refused in one line
# --------------------------------------------------------------------------------------
def test_cli_car_run_writes_json_and_plot(bicycle, tmp_path, capsys):
    js, png = tmp_path / "s.json", tmp_path / "c.png"
    argv = ["simulate", "paper", "--robot", bicycle, "--set", "sim.t_final=3",
            "--json", str(js), "--plot", str(png)]  # fmt: skip
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert "car-like robot bicycle" in out and "peak steering rate" in out
    doc = json.loads(js.read_text())
    assert doc["loop"] == "car" and doc["settings"]["t_final"] == 3.0
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize(
    ("args", "names"),
    [
        (["--variant", "kanayama"], "--variant = 'kanayama'"),
        (["--point", "axle"], "--point = 'axle'"),
        (["--backend", "compiled"], "--backend = 'compiled'"),
        (["--plant", "mujoco"], "--plant = 'mujoco'"),
        (["--traction"], "--traction = True"),
        (["--plant-robot", "fareh_loaded"], "--plant-robot = 'fareh_loaded'"),
        (["--set", "k_x=3"], "k_x = '3'"),
        (["--set", "car.k_s=abc"], "car.k_s = 'abc'"),
        (["--set", "car.k_e=-1"], "car.k_e = -1"),
        (["--set", "sim.tau_max=2"], "sim.tau_max = '2'"),
    ],
)
def test_cli_refuses_what_does_not_apply(bicycle, capsys, args, names):
    assert cli.main(["simulate", "line", "--robot", bicycle, *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("wmr-sym: error: ") and names in err, err


def test_cli_refuses_a_path_the_car_cannot_follow_and_plot_without_a_car(bicycle, capsys):
    assert cli.main(["simulate", "csv_path", "--robot", bicycle]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "reference.kind = 'csv'" in err
    assert cli.main(["simulate", "line", "--plot", "/tmp/never.png"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--plot /tmp/never.png" in err
    assert not Path("/tmp/never.png").exists()


# --------------------------------------------------------------------------------------
# A sweep over starts
# --------------------------------------------------------------------------------------
SPEC = """
description = "car starts"
base = "paper"
runs = 3
seed = 3
tol = 1e-3
[overrides]
"car.k_s" = 40
t_final = 15
[initial]
x0 = { dist = "uniform", low = -1.0, high = 1.0 }
y0 = { values = [0.0, 1.0] }
phi0_deg = { dist = "uniform", low = -90.0, high = 90.0 }
"""


def test_car_sweep_over_starts(bicycle, tmp_path):
    """wmr-sym sweep --robot DIR on the car: the starts are the sweep's seeded draws (the
    plan a two-wheel sweep of the same spec makes), each row is that start's car run (its
    LSODA twin agrees to 1e-6), and every start converges on the circle."""
    from dataclasses import replace

    from wmr_sym.run.sweep import load_spec, plan

    spec_path = tmp_path / "starts.toml"
    spec_path.write_text(SPEC)
    table = wmr_sym.sweep(spec_path, robot=bicycle, progress=False)
    cols = table.to_pydict()
    assert len(cols["run"]) == 6 and all(cols["converged"])
    drawn = plan(replace(load_spec(spec_path), overrides={})).columns
    for k in ("x0", "y0", "phi0_deg"):
        np.testing.assert_array_equal(cols[k], drawn[k])
    assert len(set(cols["x0"])) == 6  # the draws differ
    i = 4
    sc = prepare("paper").with_overrides(
        {"sim.t_final": 15.0, **{f"initial.{k}": cols[k][i] for k in ("x0", "y0", "phi0_deg")}}
    )
    t, ref = _reference_run(sc, gains=(4.0, 2.0, 40.0))
    ahead, _ = _geometry()
    xr, yr = (ref[:, 0] + ahead * np.cos(ref[:, 2]), ref[:, 1] + ahead * np.sin(ref[:, 2]))
    res = wmr_sym.simulate(sc, robot=bicycle, **{"car.k_s": 40})
    assert np.max(np.abs(res.z - ref[:, :4])) < 1e-6
    np.testing.assert_allclose(res.rear, np.column_stack([xr, yr]), atol=1e-6)
    assert cols["peak_steering_rate"][i] == pytest.approx(np.max(np.abs(res.u[:, 1])))
    out = tmp_path / "starts.csv"
    assert cli.main(["sweep", str(spec_path), "--robot", bicycle, "--out", str(out),
                     "--no-progress"]) == 0  # fmt: skip
    assert out.read_text().splitlines()[0].startswith('"run","x0","y0","phi0_deg","final_e"')


def test_car_sweep_refuses_two_wheel_fields(bicycle, tmp_path, capsys):
    spec_path = tmp_path / "gains.toml"
    spec_path.write_text(SPEC + "[gains]\nk_x = { values = [4.0, 8.0] }\n")
    out = tmp_path / "g.csv"
    assert cli.main(["sweep", str(spec_path), "--robot", bicycle, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "gains.k_x: a car sweep draws only" in err, err
    assert not out.exists()


# --------------------------------------------------------------------------------------
# The dynamic model, and the generated C controller against simulate
# --------------------------------------------------------------------------------------
@pytest.mark.slow
def test_dynamic_run_converges_and_the_c_controller_matches_it(bicycle, tmp_path):
    """car.model=dynamic: the law's u_d reached through the derived Mbar, Cbar by
    car_dynamic_control on state_rate; the car converges onto the circle, and the compiled
    c/car_controller.c, given the states and path points simulate recorded, gives the
    torques simulate applied to 1e-9 (relative)."""
    import ctypes
    import shutil

    from test_wheels import _c_function

    res = wmr_sym.simulate("paper", robot=bicycle, **{"car.model": "dynamic", "car.K": 30})
    s = res.summary()
    assert s["converged"] and s["lyapunov"][1] < 1e-8 * s["lyapunov"][0]
    assert res.tau is not None and res.s.shape[1] == 6 and len(s["peak_torque"]) == 2
    # the velocities leave rest and follow the law: R's speed reaches v_r
    assert res.s[0, 4] == 0 and abs(res.s[-1, 4]) > 0.5
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler")
    lib_path = tmp_path / "car.so"
    cmd = [cc, "-std=c99", "-O1", "-shared", "-fPIC", "-o", str(lib_path)]
    subprocess.run([*cmd, str(Path(bicycle) / "c" / "car_controller.c"), "-lm"], check=True)
    lib = ctypes.CDLL(str(lib_path))
    c = {n: _c_function(lib, n, wmr_sym.load(n, robot=bicycle)) for n in
         ("car_control", "car_dynamic_control")}  # fmt: skip
    p = list(res.settings["p"].values())
    k = [res.settings["gains"][n] for n in ("k_e", "k_theta", "k_s")]
    v_r, K = res.settings["v_r"], res.settings["K"]
    tau_c = np.array(
        [
            c["car_dynamic_control"](
                si[3:4], si[4:6], c["car_control"](si[:4], ref, v_r, k, p), [K, K], p
            )
            for si, ref in zip(res.s, res.ref, strict=True)
        ]
    )
    scale = np.max(np.abs(res.tau))
    assert scale > 1.0
    assert np.max(np.abs(tau_c - res.tau)) <= 1e-9 * scale


def test_cli_runs_a_wheel_list_file_and_names_it_when_refused(bicycle, capsys):
    """--robot FILE.toml with a [[wheel]] list is derived into the cache and runs by its
    class: the bicycle's file runs the car loop (the same run as its derived folder's), a
    (3,0) file is refused in one line naming the file."""
    argv = ["simulate", "line", "--robot", str(BICYCLE), "--set", "sim.t_final=3", "--json", "-"]
    assert cli.main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["loop"] == "car" and doc["settings"]["robot_name"] == "bicycle"
    same = wmr_sym.simulate("line", robot=bicycle, **{"sim.t_final": 3.0}).summary()
    np.testing.assert_allclose(doc["final_state"], same["final_state"], rtol=0, atol=1e-12)
    omni = ROOT / "derive" / "robots" / "omni3.toml"
    assert cli.main(["simulate", "line", "--robot", str(omni)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[-1].startswith(f"wmr-sym: error: --robot {omni}: class (3, 0)"), err


def test_the_two_wheel_loop_refuses_a_wheel_list_robot(bicycle, tmp_path, capsys):
    """The two-wheel loop (a scenario's [params] robot) refuses a wheel-list robot in one
    line instead of failing inside its functions; animate on a car refuses the two-wheel
    options as simulate does (the car's animation: tests/test_car_study.py)."""
    from wmr_sym.loop.errors import ScenarioError

    with pytest.raises(ScenarioError, match=r"class \(1, 1\) wheel-list robot") as exc:
        prepare("line").with_robots(bicycle)
    assert "\n" not in str(exc.value)
    gif = tmp_path / "car.gif"
    args = ["animate", "line", "--robot", bicycle, "--out", str(gif), "--point", "axle"]
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--point = 'axle': does not apply to a car-like" in err, err
    assert not gif.exists()
