"""The sweep's whole-process cost cuts (issue 34): the same table and file, cheaper.

The Arrow table is built from numpy buffers (no pandas import), the output file is written
chunk by chunk as the runs are computed, and ``bench --sweep`` reports the whole process.
Each check compares with the straightforward route it replaces: the table with
``pyarrow.table``'s, the streamed sweep with its chunks computed one at a time alone.
"""

from __future__ import annotations

import hashlib
import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from wmr_sym.integrate.compiled import compiler
from wmr_sym.run.sweep import compute_chunk, load_spec, plan, run_sweep
from wmr_sym.run.sweep_files import arrow_table

needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler")

SPEC = """
base = "paper"
runs = 23
seed = 11
tol = 1e-2
chunk = 5           # ten chunks, the last one short

[overrides]
t_final = 3.0

[initial]
x0 = { dist = "normal", mean = 0.0, std = 0.5 }
phi0_deg = { dist = "uniform", low = -40.0, high = 40.0 }

[mismatch]
m_c = { dist = "uniform", low = 0.8, high = 1.2 }

[gains]
K_1 = { values = [20.0, 40.0] }
"""


def _ipc(table) -> bytes:
    import pyarrow as pa

    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, table.schema) as w:
        w.write_table(table)
    return sink.getvalue().to_pybytes()


def test_arrow_table_is_pyarrow_table_byte_for_byte():
    import pyarrow as pa

    rng = np.random.default_rng(3)
    wide = rng.normal(size=(17, 3))
    cols = {
        "run": np.arange(5, 22, dtype=np.int64),
        "x": wide[:, 1],  # a strided view, as the metrics' columns are
        "special": np.array([np.nan, np.inf, -np.inf, 0.0, -0.0] + [1.5] * 12),
        "flag": rng.random(17) < 0.4,  # 17 bits: a part-filled last byte
        "outcome": np.array(["converged", "offset", "slow", "dévié"] * 4 + [""], dtype=object),
        "narrow": rng.normal(size=17).astype(np.float32),
        "stamp": np.arange(17).astype("datetime64[s]"),  # another dtype: pyarrow.array's
    }
    new, old = arrow_table(cols), pa.table(cols)
    assert new.schema.equals(old.schema)
    assert _ipc(new) == _ipc(old)
    empty = {k: v[:0] for k, v in cols.items()}
    assert _ipc(arrow_table(empty)) == _ipc(pa.table(empty))


@needs_cc
def test_streamed_sweep_is_its_chunks_computed_alone(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    spec_path = tmp_path / "s.toml"
    spec_path.write_text(textwrap.dedent(SPEC))
    spec = load_spec(spec_path)
    pl = plan(spec)
    alone = pa.concat_tables(
        [compute_chunk(pl, lo, min(lo + 5, pl.n)) for lo in range(0, pl.n, 5)]
    ).combine_chunks()
    table = run_sweep(spec_path, progress=False)
    assert table.num_rows == pl.n == 46
    assert _ipc(table.replace_schema_metadata(None).combine_chunks()) == _ipc(alone)
    out = run_sweep(spec_path, tmp_path / "s.parquet", progress=False)  # streamed while run
    f = pq.ParquetFile(out)
    assert f.metadata.num_row_groups == math.ceil(46 / 5)
    assert _ipc(f.read().replace_schema_metadata(None).combine_chunks()) == _ipc(alone)
    assert not (tmp_path / "s.parquet.parts").exists()
    assert not (tmp_path / "s.parquet.tmp").exists()


@needs_cc
def test_interrupted_sweep_leaves_its_chunks_not_a_partial_file(tmp_path, monkeypatch):
    from wmr_sym.run import sweep

    spec_path = tmp_path / "s.toml"
    spec_path.write_text(textwrap.dedent(SPEC))
    whole = run_sweep(spec_path, tmp_path / "whole.parquet", progress=False)
    real, calls = sweep.compute_chunk, []

    def stop_at_the_fourth(pl, lo, hi, n_threads=None):
        calls.append(lo)
        if len(calls) == 4:
            raise KeyboardInterrupt
        return real(pl, lo, hi, n_threads)

    monkeypatch.setattr(sweep, "compute_chunk", stop_at_the_fourth)
    out = tmp_path / "part.parquet"
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec_path, out, progress=False)
    assert not out.exists() and not out.with_name("part.parquet.tmp").exists()
    kept = sorted(p.name for p in out.with_name("part.parquet.parts").glob("chunk-*.arrow"))
    assert kept[:3] == [f"chunk-{lo:015d}.arrow" for lo in (0, 5, 10)]
    monkeypatch.setattr(sweep, "compute_chunk", real)
    run_sweep(spec_path, out, progress=False, resume=True)
    sha = [hashlib.sha256(Path(p).read_bytes()).hexdigest() for p in (whole, out)]
    assert sha[0] == sha[1]


@needs_cc
def test_sweep_process_imports_neither_pandas_nor_tqdm(python, tmp_path):
    spec_path = tmp_path / "s.toml"
    spec_path.write_text(textwrap.dedent(SPEC))
    code = (
        "import sys; from wmr_sym.app.cli import main; "
        f"rc = main(['sweep', {str(spec_path)!r}, '--out', {str(tmp_path / 'o.parquet')!r}, "
        "'--no-progress']); "
        "assert rc == 0; "
        "assert 'pandas' not in sys.modules, 'pandas imported'; "
        "assert 'tqdm' not in sys.modules, 'tqdm imported'"
    )
    out = python("-c", code)
    assert out.returncode == 0, out.stderr
    assert "46 runs (" in out.stdout


@needs_cc
def test_bench_sweep_reports_the_whole_process(monkeypatch):
    from wmr_sym.app import bench_sweep

    monkeypatch.setattr(bench_sweep, "WARMUP_RUNS", 8)
    res = bench_sweep.run_sweep_bench(runs=40)
    assert res["runs"] == 40 and res["summary"].startswith("40 runs (")
    assert res["wall_s"] > 0 and res["cpu_s"] > 0
    assert res["sweep_runs_per_s"] == pytest.approx(40 / res["wall_s"])
    cores = res["machine"]["cores"]
    assert res["estimate_free_cores_runs_per_s"] == pytest.approx(cores * 40 / res["cpu_s"])
    # the target: the whole process's CPU per run against its batch's, timed in process
    b = res["batch_in_process"]
    assert b["runs"] == 40 and 0 < b["cpu_s_per_run"] and 0 < b["runs_per_s"]
    assert res["sweep_cpu_ratio"] == pytest.approx(res["cpu_s"] / 40 / b["cpu_s_per_run"])
    t = res["targets"]["sweep_cpu_ratio"]
    assert t["met"] == (res["sweep_cpu_ratio"] <= 250.0 / 180.0) and t["target"] == "<= 1.389"
    a = res["absolute_targets"]["sweep_runs_per_s"]  # the figure, beside it
    assert a["met"] == (res["sweep_runs_per_s"] >= 8000.0) and a["target"] == ">= 8000"
    text = bench_sweep.format_sweep(res).splitlines()
    assert any("estimate, not a measurement" in line for line in text)
    verdict = next(line for line in text if line.startswith("targets: "))
    assert "sweep_cpu_ratio" in verdict and ("met" if t["met"] else "MISSED") in verdict


def test_bench_takes_one_benchmark_at_a_time(capsys):
    from wmr_sym.app.cli import main

    assert main(["bench", "--sweep", "--symbolic"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--symbolic" in err[0] and "--sweep" in err[0]
