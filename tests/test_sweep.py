"""wmr_sym.run.sweep: spec validation, local vs Dask cluster, byte-identical reruns."""

from __future__ import annotations

import argparse
import hashlib
import math
import re
import textwrap
from pathlib import Path

import numpy as np
import pytest

from wmr_sym.app.cli import add_bench_parser, add_sweep_parser
from wmr_sym.integrate.compiled import compiler
from wmr_sym.run.sweep import (
    SweepSpecError,
    load_spec,
    parse_spec,
    plan,
    run_sweep,
)

needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler")

SMALL = """
base = "paper"
runs = 40
seed = 7
tol = 1e-2
chunk = 9           # 5 Dask tasks, the last one short

[overrides]
t_final = 4.0

[initial]
x0 = { dist = "normal", mean = 0.0, std = 0.5 }
y0 = { dist = "normal", mean = 0.0, std = 0.5 }
phi0_deg = { dist = "uniform", low = -30.0, high = 30.0 }

[mismatch]
m_c = { dist = "uniform", low = 0.8, high = 1.2 }
I_m = { dist = "uniform", low = 0.7, high = 1.1 }

[gains]
k_x = { dist = "uniform", low = 4.0, high = 12.0 }
"""


def _spec(tmp_path: Path, text: str = SMALL, name: str = "small.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _read(path: Path):
    import pyarrow.parquet as pq

    return pq.read_table(path)


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sweep")
    spec = _spec(tmp)
    out = tmp / "local.parquet"
    assert run_sweep(spec, out, progress=False) == out
    return spec, out, _read(out)


@needs_cc
def test_local_and_dask_cluster_agree(local_run, tmp_path):
    spec, _, local = local_run
    out = tmp_path / "dask.parquet"
    run_sweep(spec, out, scheduler="local", progress=False)
    remote = _read(out)
    assert remote.num_rows == 40
    assert remote.column_names == local.column_names  # and, below, the same bytes (NaN too)
    assert remote.schema.metadata == local.schema.metadata
    assert _sha(out) == _sha(local_run[1])


@needs_cc
def test_same_seed_same_bytes(local_run, tmp_path):
    spec, first, _ = local_run
    again = tmp_path / "again.parquet"
    run_sweep(spec, again, progress=False)
    assert _sha(again) == _sha(first)
    csv1, csv2 = tmp_path / "a.csv", tmp_path / "b.csv"
    run_sweep(spec, csv1, progress=False)
    run_sweep(spec, csv2, progress=False)
    assert csv1.read_bytes() == csv2.read_bytes()
    assert csv1.read_text().splitlines()[0].startswith('"run","x0","y0","phi0_deg"')
    other = _spec(tmp_path, SMALL.replace("seed = 7", "seed = 8"), "other.toml")
    run_sweep(other, tmp_path / "o.parquet", progress=False)
    assert _sha(tmp_path / "o.parquet") != _sha(first)


@needs_cc
def test_rows_match_single_simulations(local_run):
    """A sweep row is the run simulate() does with that row's inputs."""
    from wmr_sym import simulate

    _, _, table = local_run
    rows = table.to_pylist()
    for row in (rows[0], rows[17]):
        over = {
            "x0": row["x0"], "y0": row["y0"], "phi0_deg": row["phi0_deg"], "k_x": row["k_x"],
            "plant.m_c": row["plant_m_c"], "plant.I_m": row["plant_I_m"], "t_final": 4.0,
        }  # fmt: skip
        assert math.isclose(row["plant_m_c"], 2.3 * row["mismatch_m_c"], rel_tol=1e-15)
        s = simulate("paper", abstol=1e-12, reltol=1e-12, **over)
        got = [row[k] for k in ("x_f", "y_f", "phi_f", "v_f", "omega_f")]
        err = np.max(np.abs(np.array(got) - s.final_state()))
        assert err < 1e-6 and err <= row["error_estimate"] + 1e-9  # the estimate bounds it
        rms = [row[k] for k in ("rms_e_x", "rms_e_y", "rms_e_phi")]  # dense output, order 3
        assert np.max(np.abs(np.array(rms) - s.rms_error())) < 1e-6
        assert row["converged"] == s.converged(1e-2)


def test_grid_spec_is_the_product(tmp_path):
    spec = load_spec(
        _spec(
            tmp_path,
            """
            runs = 2
            [gains]
            k_x = { values = [4.0, 8.0] }
            K_1 = { linspace = [10.0, 30.0, 3] }
            [initial]
            phi0_deg = { dist = "uniform", low = -10.0, high = 10.0 }
            y0 = 0.5
            """,
        )
    )
    assert spec.n_runs == 2 * 3 * 2
    pl = plan(spec)
    c = pl.columns
    assert list(c["k_x"]) == [4.0] * 6 + [8.0] * 6
    assert list(c["K_1"]) == [10.0, 10.0, 20.0, 20.0, 30.0, 30.0] * 2
    assert np.all(c["y0"] == 0.5) and np.all(np.abs(c["phi0_deg"]) <= 10)
    assert np.all(c["k_y"] == 10.0) and np.all(c["mismatch_m_c"] == 1.0)


def test_draws_do_not_depend_on_field_order_in_the_file(tmp_path):
    a = "runs = 5\nseed = 3\n[initial]\nx0 = { dist = 'normal', mean = 0.0, std = 1.0 }\ny0 = { dist = 'uniform', low = 0.0, high = 1.0 }\n"
    b = "seed = 3\nruns = 5\n[initial]\ny0 = { dist = 'uniform', low = 0.0, high = 1.0 }\nx0 = { dist = 'normal', mean = 0.0, std = 1.0 }\n"
    pa, pb = (
        plan(load_spec(_spec(tmp_path, a, "a.toml"))),
        plan(load_spec(_spec(tmp_path, b, "b.toml"))),
    )
    for k in ("x0", "y0"):
        np.testing.assert_array_equal(pa.columns[k], pb.columns[k])


@pytest.mark.parametrize(
    "text, field",
    [
        ("runs = 5\nsede = 1\n", "sede"),
        ("runs = 0\n", "runs"),
        ("seed = 1\n", "runs"),
        ("runs = 'many'\n", "runs"),
        ("runs = 5\n[mismatch]\nm_x = 1.1\n", "mismatch.m_x"),
        ("runs = 5\n[initial]\nphi0 = 3.0\n", "initial.phi0"),
        (
            "runs = 5\n[initial]\nx0 = { dist = 'gauss', mean = 0.0, std = 1.0 }\n",
            "initial.x0.dist",
        ),
        (
            "runs = 5\n[initial]\nx0 = { dist = 'normal', mean = 0.0, std = -1.0 }\n",
            "initial.x0.std",
        ),
        ("runs = 5\n[initial]\nx0 = { dist = 'normal', mean = 0.0 }\n", "initial.x0.std"),
        (
            "runs = 5\n[gains]\nk_x = { dist = 'uniform', low = 2.0, high = 1.0 }\n",
            "gains.k_x.high",
        ),
        ("runs = 5\n[gains]\nk_x = { linspace = [1.0, 2.0, 0] }\n", "gains.k_x.linspace"),
        ("runs = 5\n[gains]\nk_x = 'fast'\n", "gains.k_x"),
        (
            "runs = 50\n[mismatch]\nm_c = { dist = 'normal', mean = 1.0, std = 2.0 }\n",
            "mismatch.m_c",
        ),
        ("runs = 5\n[gains]\nK_1 = -1.0\n", "gains.K_1"),
        ("runs = 5\n[overrides]\nt_final = -1.0\n", "t_final"),
        ("runs = 5\nbase = 'nowhere'\n", "base"),
    ],
)
def test_bad_spec_names_the_field(tmp_path, text, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")) as err:
        plan(load_spec(_spec(tmp_path, text)))
    assert isinstance(err.value, SweepSpecError)
    assert "\n" not in str(err.value)


def test_builtin_specs_parse():
    for name in ("sweep_paper_mc", "sweep_gains_grid"):
        spec = load_spec(name)
        assert spec.n_runs > 50
        pl = plan(spec)
        assert pl.initial.shape == (spec.n_runs, 5)


@needs_cc
def test_streamed_file_is_the_whole_table_in_chunks(local_run):
    import pyarrow.parquet as pq

    spec, out, table = local_run
    assert pq.ParquetFile(out).num_row_groups == 5  # chunk = 9: one row group per chunk
    whole = run_sweep(spec, None, progress=False)  # in memory, the same runs
    assert whole.column_names == table.column_names
    for c in table.column_names:  # NaN (a quantity the outcome does not report) equals NaN
        np.testing.assert_array_equal(
            whole.column(c).to_numpy(zero_copy_only=False),
            table.column(c).to_numpy(zero_copy_only=False),
            err_msg=c,
        )
    assert not out.with_name(out.name + ".parts").exists()
    assert table.column("run").to_pylist() == list(range(40))
    assert all(table.column("accurate").to_pylist())
    assert max(table.column("final_error_estimate").to_pylist()) <= 1e-6
    assert max(table.column("error_estimate").to_pylist()) <= 1e-2  # the trajectory: tol


def _interrupt_after(n_chunks: int, calls: list, spec, out, monkeypatch) -> None:
    """Run the sweep of ``spec`` into ``out``, stopping it (KeyboardInterrupt) after
    ``n_chunks`` chunks; the start of each finished chunk is appended to ``calls``."""
    from wmr_sym.run import sweep

    real = sweep.compute_chunk

    def interrupted(pl, lo, hi, n_threads=None):
        if len(calls) == n_chunks:
            raise KeyboardInterrupt
        calls.append(lo)
        return real(pl, lo, hi, n_threads)

    monkeypatch.setattr(sweep, "compute_chunk", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, out, progress=False)


@needs_cc
@pytest.mark.parametrize("ext", [".parquet", ".csv"])
def test_resume_gives_the_same_file(local_run, tmp_path, monkeypatch, ext):
    from wmr_sym.run import sweep

    spec = local_run[0]
    whole, part = tmp_path / f"whole{ext}", tmp_path / f"part{ext}"
    run_sweep(spec, whole, progress=False)
    real, calls = sweep.compute_chunk, []
    _interrupt_after(3, calls, spec, part, monkeypatch)
    assert (
        not part.exists() and len(list(part.with_name(part.name + ".parts").glob("chunk-*"))) == 3
    )
    calls.clear()
    monkeypatch.setattr(
        sweep, "compute_chunk", lambda *a, **k: (calls.append(a[1]), real(*a, **k))[1]
    )
    run_sweep(spec, part, progress=False, resume=True)
    assert calls == [27, 36]  # only the two unfinished chunks ran
    assert part.read_bytes() == whole.read_bytes()


@needs_cc
def test_resume_on_dask_gives_the_same_file(local_run, tmp_path, monkeypatch):
    from wmr_sym.run import sweep

    spec, whole, _ = local_run
    part = tmp_path / "part.parquet"
    real = sweep.compute_chunk
    _interrupt_after(2, [], spec, part, monkeypatch)
    monkeypatch.setattr(sweep, "compute_chunk", real)
    run_sweep(spec, part, scheduler="local", progress=False, resume=True)
    assert part.read_bytes() == whole.read_bytes()


def test_resume_refuses_chunks_of_another_spec(local_run, tmp_path):
    spec = local_run[0]
    parts = tmp_path / "x.parquet.parts"
    parts.mkdir()
    (parts / "spec.json").write_text("{}")
    with pytest.raises(SweepSpecError, match="another spec"):
        run_sweep(spec, tmp_path / "x.parquet", progress=False, resume=True)


def test_draws_do_not_depend_on_the_chunking(tmp_path):
    a = plan(load_spec(_spec(tmp_path)))
    whole = a.chunk(0, 40).columns
    pieces = [a.chunk(lo, min(40, lo + 7)).columns for lo in range(0, 40, 7)]
    for k in whole:
        np.testing.assert_array_equal(whole[k], np.concatenate([p[k] for p in pieces]), err_msg=k)


def test_output_extension_is_checked(local_run, tmp_path):
    from wmr_sym.run.sweep import write_table

    with pytest.raises(ValueError, match=r"\.xlsx"):
        write_table(local_run[2], tmp_path / "out.xlsx")


@needs_cc
def test_cli_builders(tmp_path, capsys):
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="command")
    add_sweep_parser(sub)
    add_bench_parser(sub)
    spec = _spec(tmp_path, SMALL.replace("runs = 40", "runs = 6"))
    out = tmp_path / "cli.csv"
    args = ap.parse_args(["sweep", str(spec), "--out", str(out), "--no-progress"])
    assert args.func(args) == 0
    assert "6 runs" in capsys.readouterr().out
    assert len(out.read_text().splitlines()) == 7
    args = ap.parse_args(["bench", "--small", "--json"])
    assert args.small and args.json
    with pytest.raises(ValueError, match="extension"):
        args = ap.parse_args(["sweep", str(spec), "--out", str(tmp_path / "x.txt")])
        args.func(args)


def test_parse_spec_directly():
    spec = parse_spec({"runs": 3, "gains": {"k_phi": 0.0}}, "inline")
    assert spec.n_runs == 3 and spec.base == "paper"
    assert plan(spec).columns["k_phi"].tolist() == [0.0, 0.0, 0.0]


def test_a_billion_point_grid_is_never_materialised():
    spec = parse_spec({"runs": 2, "gains": {"k_x": {"linspace": [1.0, 9.0, 10**9]}}}, "inline")
    assert spec.n_runs == 2 * 10**9
    tail = plan(spec).chunk(spec.n_runs - 4, spec.n_runs).columns  # instant, a few rows
    assert tail["run"].tolist() == list(range(spec.n_runs - 4, spec.n_runs))
    assert tail["k_x"][-1] == 9.0 and tail["k_x"][-3] == tail["k_x"][-4] < 9.0
    small = parse_spec({"runs": 1, "gains": {"k_x": {"linspace": [1.0, 3.3, 7]}}}, "inline")
    np.testing.assert_array_equal(plan(small).columns["k_x"], np.linspace(1.0, 3.3, 7))


def test_settle_band_is_one_named_setting_from_spec_and_study_to_the_batch():
    """The settle band (m) of a sweep spec reaches the batch's settling time; its default is
    outcome.SETTLE_BAND everywhere; a study's settle_band reaches its sweeps' batch rows."""
    from wmr_sym.run.batch import Batch
    from wmr_sym.run.outcome import SETTLE_BAND
    from wmr_sym.run.sweep import _batch_kwargs, parse_spec
    from wmr_sym.studies.spec import load_study

    assert Batch.band == SETTLE_BAND == 0.01
    assert _batch_kwargs(parse_spec({"base": "paper", "runs": 1, "settle_band": 0.02})) == {
        "band": 0.02
    }
    assert "band" not in _batch_kwargs(parse_spec({"base": "paper", "runs": 1}))
    with pytest.raises(SweepSpecError, match="settle_band.*-0.5"):
        parse_spec({"base": "paper", "runs": 1, "settle_band": -0.5})
    study = load_study("torque")
    assert {s.spec.settle_band for s in study.structures} == {study.get("settle_band")}


def test_payload_positions_are_signed_masses_positive(tmp_path, monkeypatch):
    """The plant's sign rules are the robot file's: a payload behind C_c (x < 0) on the
    heading axis (y = 0), as every imported robot's lidar or caster, runs; a mass still must
    be > 0 (issue 31: every imported robot was refused for x_p1 < 0)."""
    import dataclasses

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    robot = tmp_path / "behind.toml"
    robot.write_text(
        'base = "fareh_loaded"\n[[payload]]\nmass = 0.6\ninertia = 0.0015\n'
        "ahead = -0.081\nleft = 0.0\n"
    )
    from wmr_sym.app.tools import robot_folder

    folder = robot_folder(str(robot))  # what --robot behind.toml runs on
    spec = load_spec(_spec(tmp_path, "runs = 3\nseed = 1\n[mismatch]\nm_c = 0.9\n"))
    pl = plan(dataclasses.replace(spec, robot=folder))
    assert np.all(pl.columns["plant_x_p1"] == -0.081) and np.all(pl.columns["plant_y_p1"] == 0)
    assert np.all(pl.columns["plant_m_c"] == pytest.approx(0.9 * 2.3))
    bad = load_spec(_spec(tmp_path, "runs = 3\nseed = 1\n[mismatch]\nm_c = -1.0\n", "b.toml"))
    with pytest.raises(
        SweepSpecError, match=re.escape("plant parameter m_c = -2.3, which must be > 0")
    ):
        plan(dataclasses.replace(bad, robot=folder))
