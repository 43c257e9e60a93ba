"""``wmr-sym study`` and ``wmr-sym animate`` on a car-like (1,1) robot (issue 33):
wmr_sym/studies/car_study.py, wmr_sym/app/animate.py.

The independent route: scipy's LSODA on the bicycle written here by hand (the law's R and
wheelbase from the robot file read with tomllib, the plant's from the mismatched values;
the rear wheel rolls along the heading at v_r l_plant / l_law, theta' = v tan(delta) /
l_plant, the nearest point of a line or a circle in closed form, the law in numpy)."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from wmr_sym.app import cli
from wmr_sym.loop.car import CAR_GAINS, car_error_field, car_path
from wmr_sym.model.loader import parameters
from wmr_sym.run.car import simulate_car
from wmr_sym.run.sim import prepare
from wmr_sym.studies import car_study
from wmr_sym.studies.spec import read_table

ROOT = Path(__file__).resolve().parents[1]
BICYCLE = ROOT / "derive" / "robots" / "bicycle.toml"


@pytest.fixture(scope="module")
def roa(bicycle, tmp_path_factory) -> Path:
    """``study roa --small --robot CAR`` (24 runs), through the CLI (``bicycle``: the
    session's, tests/conftest.py)."""
    out = tmp_path_factory.mktemp("roa-car")
    assert cli.main(["study", "roa", "--small", "--robot", bicycle, "--out", str(out)]) == 0
    return out


def _lsoda(sc, t_end: float, a1_plant: float | None = None, a2_plant: float | None = None):
    """[e, delta, theta_e] of the law's R at t_end, by LSODA on the hand-written bicycle."""
    rear, front = tomllib.loads(BICYCLE.read_text())["wheel"]
    a1, l_law = float(rear["ahead"]), float(front["ahead"]) - float(rear["ahead"])
    a1p = a1 if a1_plant is None else a1_plant
    l_p = (float(front["ahead"]) if a2_plant is None else a2_plant) - a1p
    k_e, k_th, k_s = CAR_GAINS.values()
    ref = sc.reference
    v = float(ref["v_r"])
    x0, y0, phi0 = ref["x0"], ref["y0"], math.radians(ref["phi0_deg"])
    w = float(ref.get("omega_r", 0.0)) if ref["kind"] == "unicycle" else 0.0

    def errors(x):
        h = np.array([math.cos(x[2]), math.sin(x[2])])
        R = x[:2] + a1 * h  # where the law puts R
        if w == 0:
            thr, kap = phi0, 0.0
            e = -(R[0] - x0) * math.sin(thr) + (R[1] - y0) * math.cos(thr)
        else:
            rho = v / w
            c = np.array([x0 - rho * math.sin(phi0), y0 + rho * math.cos(phi0)])
            a = math.atan2(R[1] - c[1], R[0] - c[0])
            thr, kap = a + math.copysign(math.pi / 2, rho), 1 / rho
            e = (abs(rho) - float(np.hypot(*(R - c)))) * math.copysign(1.0, rho)  # left > 0
        te = math.atan2(math.sin(x[2] - thr), math.cos(x[2] - thr))
        return e, te, kap

    def f(_t, x):
        e, te, kap = errors(x)
        sinc = math.sin(te) / te if te else 1.0
        omega = v * kap * math.cos(te) / (1 - kap * e) - k_e * v * e * sinc - k_th * v * te
        v_rear = v * l_p / l_law  # the law's eta on the plant's wheelbase
        th_dot = v_rear * math.tan(x[3]) / l_p
        h, n = (
            np.array([math.cos(x[2]), math.sin(x[2])]),
            np.array([-math.sin(x[2]), math.cos(x[2])]),
        )
        p_dot = v_rear * h - a1p * th_dot * n
        return [*p_dot, th_dot, k_s * (math.atan(l_law * omega / v) - x[3])]

    ini = sc.initial
    s0 = [ini["x0"], ini["y0"], math.radians(ini["phi0_deg"]), 0.0]
    sol = solve_ivp(f, (0, t_end), s0, method="LSODA", rtol=1e-10, atol=1e-12)
    assert sol.success, sol.message
    e, te, _ = errors(sol.y[:, -1])
    return np.array([e, sol.y[3, -1], te])


def _in_E(x: np.ndarray, h: dict) -> bool:
    d = x - np.array(h["x_star"])
    d[2] = math.atan2(math.sin(d[2]), math.cos(d[2]))
    return float(d @ np.array(h["P"]) @ d) <= h["c"]


def test_car_roa_classes_agree_with_lsoda_at_twice_the_horizon(roa, bicycle):
    """Seeded rows of ``study roa --small --robot CAR``, re-run by LSODA on the hand-written
    bicycle over 2 x the row's horizon: a converged row ends inside E there too (and at
    e = 0 to 1e-6), as its class says; the summary says "no certificate" when run.json says
    the proof did not close, and never calls E a region of attraction."""
    data = read_table(roa / "roa.parquet")
    info = json.loads((roa / "run.json").read_text())
    h = info["neighbourhoods"]["nominal car"]
    assert len(data["outcome"]) == 24 and set(data["outcome"]) <= set(car_study.CAR_OUTCOMES)
    rng = np.random.default_rng(33)
    for i in rng.choice(len(data["outcome"]), 3, replace=False):
        kw = json.loads(data["rerun"][i])
        sc = prepare(kw["scenario"]).with_overrides(kw["overrides"])
        x = _lsoda(sc, 2 * float(data["t_final_used"][i]))
        inside = _in_E(x, h)
        assert (data["outcome"][i] == "converged") == inside, (i, data["outcome"][i], x)
        if inside:
            np.testing.assert_allclose(x[[0, 2]], 0.0, atol=1e-6)
        # the row's own run reaches E at t_enter and is inside at its end
        res = car_study.rerun(data["rerun"][i], bicycle)
        assert _in_E(car_study.error_state(res)[-1], h) == inside
    summary = (roa / "summary.md").read_text()
    if not h["certified"]:
        assert "**no certificate**" in summary and "region of attraction" not in summary.replace(
            "E is no region of attraction", ""
        )
    assert (roa / "roa_car_map.png").stat().st_size > 0


def test_doubling_the_horizon_changes_no_determined_row(bicycle):
    """A row's class by attractor does not move when t_final doubles (three starts, one of
    them slow: |e| = 1.6 m at 30 s from 10 m and 90 deg, so it is extended to the cap)."""
    base = prepare("line").with_overrides(
        {"reference.x0": 0.0, "reference.y0": 0.0, "reference.phi0_deg": 0.0}
    )
    p = list(parameters(bicycle).values())
    nb = car_study.neighbourhood(
        car_error_field(bicycle, car_path(base.reference), CAR_GAINS, p), 2000, 1, proof_boxes=2000
    )
    for y0, phi in ((4.0, 135.0), (-4.0, -180.0), (10.0, 90.0)):
        start = {"initial.x0": 0.0, "initial.y0": y0, "initial.phi0_deg": phi}

        def run(t, start=start):
            return simulate_car(base.with_overrides({**start, "sim.t_final": t}), bicycle)

        a = car_study.classify(run, nb, 30.0, 60.0, 1e-3)
        b = car_study.classify(run, nb, 60.0, 120.0, 1e-3)
        assert a["outcome"] != "undetermined"
        assert a["outcome"] == b["outcome"] == "converged", (y0, phi, a, b)
    assert a["t_final_used"] == 60.0 and a["horizon_outcome"] == "not settled"


def test_a_mismatched_plant_has_its_own_offset_equilibrium(bicycle):
    """The law on a plant with a 20 % longer wheelbase (a_2 x 1.2) on the paper's circle: the
    study's x* (Newton on the generated error field) is the end state of LSODA on the
    hand-written mismatched bicycle to 1e-6, with e* != 0, and the row is 'offset'."""
    base = prepare("paper")
    names = parameters(bicycle)
    p = list(names.values())
    a2 = 1.2 * names["a_2"]
    q = [a2 if n == "a_2" else v for n, v in names.items()]
    nb = car_study.neighbourhood(
        car_error_field(bicycle, car_path(base.reference), CAR_GAINS, p, q),
        2000,
        2,
        proof_boxes=2000,
    )
    x = _lsoda(base, 60.0, a2_plant=a2)
    np.testing.assert_allclose(x, nb.x_star, atol=1e-6)
    assert abs(nb.x_star[0]) > 1e-3  # an offset, not e = 0

    def run(t):
        return simulate_car(base.with_overrides({"sim.t_final": t}), bicycle, None, None,
                            {"a_2": a2})  # fmt: skip

    assert car_study.classify(run, nb, 30.0, 60.0, 1e-3)["outcome"] == "offset"
    # the plant's kinematics: the wheels' places only (no mass, inertia or radius)
    assert car_study.plant_depends_on(bicycle) == {"a_1", "a_2", "b_2"}


def test_car_study_refusals_are_one_line(bicycle, tmp_path, capsys):
    """torque (no torque limit in a car file), --scheduler, --plant-robot and a wheel-list
    robot with no loop (a bicycle folder without car_control): one line each, exit 2,
    nothing written."""
    doc = json.loads((Path(bicycle) / "manifest.json").read_text())
    doc["functions"].pop("car_control")  # a (1,1) wheel list whose folder has no car loop
    nocar = tmp_path / "nocar"
    nocar.mkdir()
    (nocar / "manifest.json").write_text(json.dumps(doc))
    cases = [
        (["torque", "--robot", bicycle], "study torque --robot"),
        (["roa", "--robot", bicycle, "--scheduler", "local"], "--scheduler local:"),
        (["roa", "--robot", bicycle, "--plant-robot", "fareh"], "--plant-robot fareh:"),
        (["roa", "--robot", str(nocar)], f"--robot {nocar}: class (1, 1)"),
    ]
    for args, head in cases:
        out = tmp_path / args[0]
        assert cli.main(["study", *args, "--small", "--out", str(out)]) == 2
        err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("wmr-sym: error")]
        assert len(err) == 1 and err[0].startswith(f"wmr-sym: error: {head}"), err
        assert not list(out.glob("*.parquet"))


def test_animate_draws_the_car_with_its_steered_wheel(bicycle, tmp_path, capsys):
    """animate --robot CAR writes a GIF; at a frame, the front wheel's rectangle lies along
    theta + delta of that sample and is centred one (drawn) wheelbase ahead of R, the rear
    wheel's along theta, centred on R."""
    from wmr_sym.app.animate import animation_frames

    gif = tmp_path / "car.gif"
    args = ["animate", "paper", "--robot", bicycle, "--set", "sim.t_final=3", "--frames", "3"]
    assert cli.main([*args, "--out", str(gif)]) == 0
    assert gif.stat().st_size > 0 and "3 frames" in capsys.readouterr().out
    res = simulate_car(prepare("paper").with_overrides({"sim.t_final": 3.0}), bicycle)
    fig, draw, n = animation_frames(res, frames=4, scale=2.0)
    assert n == 4
    l_ = 2.0 * res.settings["wheelbase"]
    for j in (1, 2):
        draw(j)
        k = int(draw.samples[j])
        th, delta = res.z[k, 2], res.err[k, 2]
        assert abs(delta) > 1e-3  # the wheel is turned at these samples
        for name, angle, centre in (
            ("front_wheel", th + delta, res.rear[k] + l_ * np.array([np.cos(th), np.sin(th)])),
            ("rear_wheel", th, res.rear[k]),
        ):
            xy = np.asarray(draw.artists[name].get_xy())[:4]
            long_side = xy[1] - xy[0]
            got = math.atan2(long_side[1], long_side[0])
            assert abs(math.atan2(math.sin(got - angle), math.cos(got - angle))) < 1e-9, name
            np.testing.assert_allclose(xy.mean(axis=0), centre, atol=1e-12)
            np.testing.assert_allclose(np.hypot(*long_side), 0.35 * l_, rtol=1e-12)


def test_interval_extensions_of_the_car_law_enclose_it():
    """atan, atan2 and logical not (the car law's ops) enclose seeded point values in numpy
    and in mpmath.iv (the independent arithmetic)."""
    import casadi as ca

    from wmr_sym.studies.interval import IntervalFunction

    x = ca.SX.sym("x", 2)
    f = ca.Function("f", [x], [ca.vertcat(ca.atan(x[0] * x[1]), ca.atan2(x[0], 2 + x[1]),
                                          ca.if_else(x[0] < 0.1, x[1], -x[1]))])  # fmt: skip
    I = IntervalFunction(f)
    rng = np.random.default_rng(5)
    lo = rng.uniform(-1, 1, (50, 2))
    hi = lo + rng.uniform(0, 0.3, (50, 2))
    ((olo, ohi),) = I(lo, hi)
    pts = lo + rng.uniform(0, 1, (50, 2)) * (hi - lo)
    vals = np.asarray(f.map(50)(pts.T)).T
    assert np.all(olo <= vals) and np.all(vals <= ohi)
    for b in range(5):
        mp = np.array(I.mpmath(lo[b], hi[b])[0])
        assert np.all(mp[:, 0] <= vals[b]) and np.all(vals[b] <= mp[:, 1])


def test_the_sampled_level_excludes_another_equilibrium(bicycle, monkeypatch):
    """A second equilibrium planted 0.05 m off e = 0 (its rate is 0, so sampling cannot see
    it): E's level is capped below V_P there, and without the plant it is not."""
    base = prepare("line").with_overrides({"reference.phi0_deg": 0.0})
    field = car_error_field(bicycle, car_path(base.reference), CAR_GAINS,
                            list(parameters(bicycle).values()))  # fmt: skip
    free = car_study.neighbourhood(field, 500, 3, proof_boxes=10)
    planted = np.array([0.05, 0.0, 0.0])
    found = car_study.certify.equilibria

    def with_plant(P, half):
        return [*found(P, half), car_study.certify.Equilibrium(tuple(planted), -1.0, 0.0)]

    monkeypatch.setattr(car_study.certify, "equilibria", with_plant)
    capped = car_study.neighbourhood(field, 500, 3, proof_boxes=10)
    v = float(capped.values(planted[None])[0])
    assert capped.c < v <= free.c, (capped.c, v, free.c)
