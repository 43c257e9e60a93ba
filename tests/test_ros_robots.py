"""Real ROS robots end to end (issue 31): a TurtleBot3-Burger-like file as xacro writes it
(comments included), a Pioneer 3-DX-like file with its swivel caster, hubcaps and motor
limits, and a Kobuki-like file (the axle behind C_c) import, derive, simulate, sweep, and
say when a run asks more than the robot can give."""

from __future__ import annotations

import dataclasses
import json
import textwrap

import numpy as np
import pytest
from test_urdf import DATA, KOBUKI, P3DX  # noqa: E402

from derive.model.urdf import import_urdf
from wmr_sym.app.cli import main
from wmr_sym.app.tools import robot_folder
from wmr_sym.run.sim import prepare, simulate
from wmr_sym.run.sweep import load_spec, plan, run_sweep

pytestmark = pytest.mark.slow  # three robots derived, ~4 s each

ROBOTS = {"burger": DATA / "burger_expanded.urdf", "p3dx": P3DX, "kobuki": KOBUKI}


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """Each robot imported and derived as `--robot FILE.toml` does (an empty cache)."""
    tmp = tmp_path_factory.mktemp("ros")
    mp = pytest.MonkeyPatch()
    mp.setenv("XDG_CACHE_HOME", str(tmp / "cache"))
    out = {}
    for name, urdf in ROBOTS.items():
        text, _ = import_urdf(urdf)
        path = tmp / f"{name}.toml"
        path.write_text(text)
        out[name] = robot_folder(str(path))
    yield out
    mp.undo()


def _claims(folder: str) -> dict:
    from pathlib import Path

    doc = json.loads((Path(folder) / "claims.json").read_text())
    return {c["id"]: c["status"] for c in doc["claims"]}


def test_each_robot_derives_with_its_claims_holding(folders):
    for name, folder in folders.items():
        assert _claims(folder) == {"P1": "holds", "P2": "holds", "energy": "holds"}, name


def test_simulate_and_the_limit_lines(folders):
    """The paper's scenario on each: it runs; the Pioneer's 1.2 N m and 12 rad/s motors
    (its [limits]) are the run's tau_max and wheel_speed_max, so it stays within them;
    unsaturated (tau_max = wheel_speed_max = 0 set explicitly) they are exceeded and the
    run says so; the burger and Kobuki (no limits in their files) are told that their
    wheels would slip; the paper's robot gets no line."""
    for name, folder in folders.items():
        sc = prepare("paper").with_robots(folder, None)
        res = simulate(sc)
        assert np.all(np.isfinite(res.final_state())), name
        warnings = res.summary().get("warnings", [])
        if name == "p3dx":
            assert (sc.sim["tau_max"], sc.sim["wheel_speed_max"]) == (1.2, 12.0)
            assert warnings == [] and float(np.max(res.peak_torque())) <= 1.2 + 1e-9
            free = simulate(sc.with_overrides({"tau_max": 0, "wheel_speed_max": 0}))
            warnings = free.summary().get("warnings", [])
            assert len(warnings) == 2
            assert "exceeds this robot's motor limit 1.2 N m" in warnings[0]
            assert "exceeds this robot's limit 12 rad/s" in warnings[1]
        else:
            assert len(warnings) == 1 and "its wheels would slip" in warnings[0], name
    assert "warnings" not in simulate(prepare("paper")).summary()


def test_an_explicit_limit_overrides_the_robots(folders):
    """--set tau_max replaces the [limits] torque (above it: the run says so in one line);
    tau_max = 0 (none) removes the robot's wheel speed limit with it (the envelope needs a
    torque limit), but not one the user sets: that is refused in one line naming the field."""
    from wmr_sym.loop.errors import ScenarioError

    sc = prepare("paper").with_robots(folders["p3dx"], None)
    over = sc.with_overrides({"tau_max": 3.0}, "test")
    assert over.sim["tau_max"] == 3.0 and "tau_max" not in over.tuning["limits"]
    res = simulate(over)
    assert float(np.max(res.peak_torque())) > 1.2
    assert any("motor limit 1.2 N m" in w for w in res.summary()["warnings"])
    free = sc.with_overrides({"tau_max": 0}, "test")
    assert free.sim["wheel_speed_max"] == 0.0 and "limits" not in free.tuning
    with pytest.raises(ScenarioError, match=r"^sim.wheel_speed_max = 12.0: needs sim.tau_max"):
        sc.with_overrides({"tau_max": 0, "wheel_speed_max": 12.0}, "test")


def test_cli_simulate_prints_the_tuning_and_the_lines(folders, capsys):
    code = main(["simulate", "paper", "--robot", folders["p3dx"]])
    out = capsys.readouterr().out
    assert code == 0 and "warning:" not in out
    assert "limits: tau_max = 1.2 from the robot file's [limits]" in out
    from wmr_sym.loop.tuning import mbar_diagonal

    factor = mbar_diagonal(folders["p3dx"])[0] / mbar_diagonal("fareh")[0]  # Pioneer heavier
    assert factor > 2
    line = f"gains for robot pioneer3dx_caster: K_1 = {25 * factor:.4g} (scaled x {factor:.4g})"
    assert line in out
    code = main(["simulate", "paper", "--robot", folders["p3dx"], "--set", "tau_max=0"])
    out = capsys.readouterr().out
    assert code == 0
    assert out.count("warning:") == 2 and "set sim.tau_max = 1.2" in out


def test_monte_carlo_runs_settle_where_the_law_puts_them(folders, tmp_path):
    """The Monte-Carlo spec's draws (initial pose, +-10 % plant mismatch) at its 20 s on
    each robot, with the robot's tuning: every run settles, at the loop's equilibrium e*(d)
    worked out by hand (tests/test_robot_gains.py; the masses do not enter it), so the
    spec's 1 cm tolerance counts as converged the Kobuki (d = -1 cm: e* = 3.6 mm) and as
    offset the burger (d = 3.2 cm: 11.5 mm) and the Pioneer at its motors' limits
    (d = 10 cm: 35 mm). Tracking the axle point instead (point = axle), every run converges."""
    import pyarrow.parquet as pq
    from test_robot_gains import equilibrium

    spec = load_spec("sweep_paper_mc")
    expected = {"burger": "offset", "p3dx": "offset", "kobuki": "converged"}
    for name, folder in folders.items():
        s = dataclasses.replace(spec, runs=12, robot=folder)
        table = pq.read_table(run_sweep(s, tmp_path / f"{name}.parquet", progress=False))
        df = table.to_pandas()
        sc = prepare("paper").with_robots(folder, None)
        ref = sc.reference
        e_star = equilibrium(sc.params["d"], sc.gains, ref["v_r"], ref["omega_r"])
        final = df[["e_x", "e_y", "e_phi"]].to_numpy()
        tol = 2e-3 if name == "p3dx" else 1e-4  # the Pioneer: still rippling at its limits
        np.testing.assert_allclose(final, np.tile(e_star, (12, 1)), atol=tol, err_msg=name)
        assert not df["diverged"].any(), name
        if expected[name] == "converged":
            assert df["converged"].all(), name
        else:
            assert not df["converged"].any() and np.max(np.abs(e_star)) > spec.tol, name
        axle = dataclasses.replace(s, point="axle")
        table = pq.read_table(run_sweep(axle, tmp_path / f"{name}_axle.parquet", progress=False))
        assert all(table.column("converged").to_pylist()), name


def test_sweep_runs_on_each_robot(folders, tmp_path):
    """The Monte-Carlo spec's kind of draws (initial pose, mass mismatch) on each robot: the
    payload positions behind C_c and on the heading axis are no longer refused."""
    spec = tmp_path / "mc.toml"
    spec.write_text(
        textwrap.dedent(
            """
            base = "paper"
            runs = 4
            seed = 3
            [overrides]
            t_final = 2.0
            [initial]
            x0 = { dist = "normal", mean = 0.0, std = 0.1 }
            [mismatch]
            m_c = { dist = "uniform", low = 0.9, high = 1.1 }
            """
        )
    )
    for name, folder in folders.items():
        s = dataclasses.replace(load_spec(spec), robot=folder)
        assert plan(s).n == 4
        out = run_sweep(s, tmp_path / f"{name}.parquet", progress=False)
        import pyarrow.parquet as pq

        table = pq.read_table(out)
        assert table.num_rows == 4, name
        assert np.all(np.isfinite(table.column("x_f").to_numpy())), name


def test_study_times_the_law_of_the_robot_it_runs_on(folders):
    """`study torque --robot` timed the paper robot's control law with the other robot's
    longer p (a CasADi shape error after the sweeps): the law is the controller robot's."""
    from wmr_sym.studies.study import _law_call_s

    for folder in folders.values():
        sc = prepare("paper").with_robots(folder, None)
        assert 0 < _law_call_s("kanayama", sc) < 1.0
