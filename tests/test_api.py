"""The Python API a new user meets: SimResult's repr, to_dataframe and plot, the real
signature of wmr_sym.simulate, numpy-in/numpy-out generated functions, the figures and
the animation."""

from __future__ import annotations

import inspect

import numpy as np
import pytest
from matplotlib.figure import Figure

import wmr_sym
from wmr_sym.app import cli
from wmr_sym.run import plots

P = [2.3, 0.28, 0.1, 0.04, 0.02, 0.01, 0.0021]


@pytest.fixture(scope="module")
def line():
    return wmr_sym.simulate("line", t_final=2.0)


@pytest.fixture(scope="module")
def fig8():
    return wmr_sym.simulate("figure8", t_final=3.0)


def test_repr_is_a_short_summary(line):
    text = repr(line)
    assert len(text) < 300 and "\n" not in text and "array(" not in text
    assert text.startswith("SimResult(line: kanayama law at axle, t = 0..2 s in 201 points")
    assert "converged(1e-3) = " in text


def test_to_dataframe_matches_the_columns(line):
    pd = pytest.importorskip("pandas")
    df = line.to_dataframe()
    cols = line.columns()
    assert isinstance(df, pd.DataFrame) and df.index.name == "t"
    assert list(df.columns) == [c for c in cols if c != "t"]
    np.testing.assert_array_equal(df.index.to_numpy(), line.t)
    np.testing.assert_array_equal(df["e_y"].to_numpy(), line.e[:, 1])
    assert df.attrs["settings"]["scenario"] == "line"


def test_plot_draws_the_standard_panels(line, tmp_path):
    fig = line.plot(tmp_path / "run.png")
    assert isinstance(fig, Figure) and len(fig.axes) == 6
    titles = [ax.get_title() for ax in fig.axes]
    assert "|e|, log scale" in titles and "Lyapunov functions" in titles
    assert (tmp_path / "run.png").stat().st_size > 20_000


def test_help_shows_the_real_signature_and_docstring():
    sig = inspect.signature(wmr_sym.simulate)
    assert list(sig.parameters)[:4] == ["scenario", "variant", "point", "backend"]
    assert "validate" in sig.parameters
    assert "Integrate the closed loop" in (wmr_sym.simulate.__doc__ or "")
    from wmr_sym.app.api import simulate

    assert wmr_sym.simulate is simulate


def test_load_numpy_is_numpy_in_numpy_out():
    fd = wmr_sym.load_numpy("forward_dynamics")
    Vdot = fd([0, 0, 0.3], [1.0, 0.2], [0.1, 0.2], P)
    assert isinstance(Vdot, np.ndarray) and Vdot.shape == (2,)
    dm = wmr_sym.load("forward_dynamics")([0, 0, 0.3], [1.0, 0.2], [0.1, 0.2], P)
    assert type(dm).__name__ == "DM"  # what load() returns, as the README says
    np.testing.assert_array_equal(Vdot, np.asarray(dm).ravel())
    by_name = fd(q=[0, 0, 0.3], V=[1.0, 0.2], tau=[0.1, 0.2], p=P)
    np.testing.assert_array_equal(by_name, Vdot)
    Mbar, Cbar, Bbar = wmr_sym.load_numpy("reduced_dynamics")([0, 0, 0.3], [1.0, 0.2], P)
    assert Mbar.shape == Cbar.shape == Bbar.shape == (2, 2)
    with pytest.raises(TypeError, match="missing input"):
        fd([0, 0, 0.3])
    with pytest.raises(TypeError, match="no input 'x'"):
        fd(x=1)


# --------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------
def _capture(monkeypatch) -> dict[str, Figure]:
    saved: dict[str, Figure] = {}

    def save(fig, path):
        saved[path.name] = fig
        return path

    monkeypatch.setattr(plots, "_save", save)
    return saved


def test_paper_figures_say_which_law(monkeypatch, tmp_path):
    saved = _capture(monkeypatch)
    res = wmr_sym.simulate("paper")
    plots.paper_figures(res, tmp_path)
    title = saved["fig9_xy.png"].axes[0].get_title()
    assert title.startswith("Fig. 9 (paper): ") and "Kanayama's law, k_φ = 12" in title
    assert "not (14) as printed" in title
    fig6 = saved["fig6_x_error.png"]
    assert len(fig6.axes) == 2 and fig6.axes[1].get_yscale() == "log"
    assert "robot frame" in fig6.axes[0].get_legend().get_texts()[0].get_text()
    printed = wmr_sym.simulate("paper", variant="printed")
    plots.paper_figures(printed, tmp_path)
    assert "(14) as printed (k_φ = 0" in saved["fig9_xy.png"].axes[0].get_title()


def test_user_scenarios_are_not_titled_as_the_paper(monkeypatch, tmp_path, line):
    saved = _capture(monkeypatch)
    plots.paper_figures(line, tmp_path)
    assert all("(paper)" not in f.axes[0].get_title() for f in saved.values())
    assert saved["fig9_xy.png"].axes[0].get_title().startswith("Tracking in the (X, Y) plane")
    assert plots.is_paper_run(wmr_sym.simulate("paper", point="axle"))
    changed = wmr_sym.simulate("paper", k_x=4.0, t_final=2.0)  # the paper, with --set
    assert not plots.is_paper_run(changed)


def test_every_curve_stays_inside_its_axis(fig8):
    ax = Figure().add_subplot()
    plots._lyapunov(ax, fig8)
    bottom, top = ax.get_ylim()
    for line in ax.get_lines():
        y = np.asarray(line.get_ydata(), dtype=float)
        if y.size:
            assert bottom <= y.min() and y.max() <= top, line.get_label()
    ax = Figure().add_subplot()
    plots._torques(ax, fig8)  # saturated: the command exceeds tau_max = 2 N m
    bottom, top = ax.get_ylim()
    assert np.abs(fig8.tau_cmd).max() > 2.0
    assert bottom < -np.abs(fig8.tau_cmd).max() and np.abs(fig8.tau_cmd).max() < top


def test_variant_figures_have_titles_and_distinct_styles(monkeypatch, tmp_path):
    saved = _capture(monkeypatch)
    runs = {
        (v, "axle"): wmr_sym.simulate("paper", variant=v, point="axle", t_final=1.0)
        for v in ("kanayama", "composite")
    }
    plots.variant_figures(runs, tmp_path)
    for name, fig in saved.items():
        assert fig.get_suptitle().startswith("paper: the variants side by side"), name
    lines = {ln.get_label(): ln for ln in saved["variants_xy.png"].axes[0].get_lines()}
    k, c = lines["kanayama"], lines["composite"]
    assert (k.get_linestyle(), k.get_linewidth()) != (c.get_linestyle(), c.get_linewidth())


# --------------------------------------------------------------------------------------
# animation
# --------------------------------------------------------------------------------------
def test_animate_writes_a_gif(tmp_path, capsys):
    from PIL import Image

    out = tmp_path / "robot.gif"
    code = cli.main(["animate", "line", "--set", "t_final=2", "--out", str(out), "--frames", "6"])
    assert code == 0, capsys.readouterr().err
    with Image.open(out) as im:
        assert im.n_frames == 6 and im.size[0] > 300


def test_robot_outline_geometry():
    from wmr_sym.app.animate import robot_outline

    p = dict(zip(wmr_sym.PARAM_NAMES, P, strict=True))
    shape = robot_outline(np.array([1.0, 2.0, np.pi / 2]), p)
    np.testing.assert_allclose(shape["C_0"], [1.0, 2.0 + p["d"]], atol=1e-12)  # d ahead
    left, right = shape["left"].mean(axis=0), shape["right"].mean(axis=0)
    np.testing.assert_allclose(np.linalg.norm(left - right), 2 * p["L"], atol=1e-12)
    np.testing.assert_allclose((left + right) / 2, shape["C_0"], atol=1e-12)
    assert left[0] < right[0]  # heading +y: the left wheel is at smaller x


def test_animate_bad_outputs(capsys, tmp_path):
    from matplotlib.animation import FFMpegWriter

    assert cli.main(["animate", "line", "--out", str(tmp_path / "robot.avi")]) == 2
    err = capsys.readouterr().err.strip()
    assert (
        err
        == f"wmr-sym: error: --out {tmp_path / 'robot.avi'}: unknown extension; use .gif or .mp4"
    )
    if not FFMpegWriter.isAvailable():
        args = ["animate", "line", "--set", "t_final=1", "--out", str(tmp_path / "r.mp4")]
        assert cli.main(args) == 2
        assert "writing .mp4 needs ffmpeg on PATH" in capsys.readouterr().err
