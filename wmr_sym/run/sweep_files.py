"""A sweep's output files: the format chosen by extension, atomic writes, and the finished
chunks kept in ``<out>.parts/`` for ``--resume`` (:func:`wmr_sym.run.sweep.run_sweep`)."""

from __future__ import annotations

import json
import os
import shutil
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from wmr_sym.model.checks import OutputError, atomic_output, writable_file, write_text


class DamagedChunkWarning(RuntimeWarning):
    """``--resume`` found a finished chunk's file unreadable or short (a disk that filled
    up, a file cut by a copy); it is deleted and its runs are computed again."""


def arrow_table(columns: dict[str, np.ndarray]):
    """A ``pyarrow.Table`` of numpy columns, equal (schema, values, IPC bytes) to
    ``pyarrow.table(columns)`` but built from the arrays' buffers.

    ``pyarrow.table`` and ``pyarrow.array`` look for pandas objects on every call, which
    imports pandas when it is installed (``import pandas`` after numpy and pyarrow: 0.25 s
    of CPU on this project's machine; a 200-run sweep process 0.06 s less CPU without it);
    tests/test_sweep_speed.py checks the bytes.
    Float and integer columns are their numpy buffers, bool columns the packed bits,
    non-empty string (object) columns their UTF-8 bytes and offsets; anything else goes through
    ``pyarrow.array``."""
    import pyarrow as pa

    arrays = []
    for values in columns.values():
        v = np.asarray(values)
        n = len(v)
        if v.dtype == bool:
            bits = np.packbits(v, bitorder="little")
            arrays.append(pa.Array.from_buffers(pa.bool_(), n, [None, pa.py_buffer(bits)]))
        elif v.dtype.kind in "fiu" and v.ndim == 1:
            data = pa.py_buffer(np.ascontiguousarray(v))
            arrays.append(pa.Array.from_buffers(pa.from_numpy_dtype(v.dtype), n, [None, data]))
        elif v.dtype == object and n and all(type(x) is str for x in v) and _fits(v):
            encoded = [x.encode() for x in v]
            offsets = np.zeros(n + 1, dtype=np.int32)
            np.cumsum([len(b) for b in encoded], out=offsets[1:])
            buffers = [None, pa.py_buffer(offsets), pa.py_buffer(b"".join(encoded))]
            arrays.append(pa.Array.from_buffers(pa.string(), n, buffers))
        else:
            arrays.append(pa.array(v))
    return pa.Table.from_arrays(arrays, names=list(columns))


def _fits(strings: np.ndarray) -> bool:
    """The strings' UTF-8 bytes fit 32-bit offsets (``pyarrow.string``): at most 4 bytes a
    character."""
    return 4 * sum(len(x) for x in strings) < 2**31


def output_format(out_path: str | Path) -> tuple[Path, str]:
    """``out_path`` checked (a known extension, a writable place) and its format."""
    out = Path(out_path)
    ext = out.suffix.lower()
    if ext not in (".parquet", ".pq", ".csv"):
        raise OutputError(
            f"--out {out}: unknown extension {ext or '(none)'}; use .parquet, .pq or .csv"
        )
    writable_file(out, "--out")  # its folder exists; not a folder itself
    return out, ("csv" if ext == ".csv" else "parquet")


def write_table(table, out_path: str | Path) -> Path:
    """Write Parquet (``.parquet``/``.pq``) or CSV (``.csv``), chosen by extension."""
    out, fmt = output_format(out_path)
    with atomic_output(out, "--out") as tmp:
        if fmt == "csv":
            import pyarrow.csv as pacsv

            pacsv.write_csv(table, str(tmp))
        else:
            import pyarrow.parquet as pq

            pq.write_table(table, str(tmp), compression="zstd")
    return out


class ForeignChunksError(OutputError):
    """``--resume`` found ``<out>.parts/`` holding the chunks of another spec or version."""


class Parts:
    """Finished chunks as files in ``<out>.parts/`` (written atomically), joined at the end."""

    def __init__(self, out: Path, fmt: str, meta: dict[str, Any], resume: bool):
        self.out, self.fmt = out, fmt
        self.dir = out.with_name(out.name + ".parts")
        self.meta = json.dumps(meta, sort_keys=True)
        stamp = self.dir / "spec.json"
        if self.dir.exists() and resume:
            if not stamp.is_file() or stamp.read_text() != self.meta:
                raise ForeignChunksError(
                    f"--resume: {self.dir} holds chunks of another spec or version; remove it"
                )
        else:
            if self.dir.exists():
                shutil.rmtree(self.dir)
            self.dir.mkdir()
            write_text(stamp, self.meta)
        self.tmp = out.with_name(out.name + ".tmp")
        self._writer = None
        self._order = None  # the chunks' (lo, hi) not yet in the output, in order
        self._next: tuple[int, int] | None = None

    def path(self, lo: int) -> Path:
        return self.dir / f"chunk-{lo:015d}.arrow"

    def done(self, lo: int) -> bool:
        return self.path(lo).is_file()

    def write(self, lo: int, table) -> None:
        import pyarrow as pa

        tmp = self.path(lo).with_suffix(".tmp")
        with pa.OSFile(str(tmp), "wb") as sink, pa.ipc.new_file(sink, table.schema) as w:
            w.write_table(table)
        os.replace(tmp, self.path(lo))
        self._advance(lo, table)

    def stream(self, bounds) -> None:
        """Append every chunk of ``bounds`` (in order) to the output as soon as it and every
        chunk before it are finished (:meth:`join` then only closes the file): the chunk in
        hand is written, not read back from its file after the last run (a local sweep's
        chunks come in order; Dask's as they finish, a later one read when its turn comes),
        and no output-sized join follows the runs. The file is the same."""
        self._order = iter(bounds)
        self._next = next(self._order, None)

    def _advance(self, lo: int | None = None, table=None) -> None:
        while self._order is not None and self._next is not None and self.done(self._next[0]):
            at = self._next[0]
            self._append(table if at == lo else self.read(at))
            self._next = next(self._order, None)

    def _append(self, table) -> None:
        table = table.replace_schema_metadata({"wmr_sym.run.sweep": self.meta})
        if self._writer is None:
            self._writer = self._make_writer(self.tmp, table.schema)
        self._writer.write_table(table)

    def abandon(self) -> None:
        """Close and delete a partly written output (an interrupted sweep; no-op after
        :meth:`join`); the finished chunks stay for ``--resume``."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
            self.tmp.unlink(missing_ok=True)

    def drop_damaged(self, bounds) -> int:
        """Delete every chunk file of ``bounds`` that cannot be read whole or does not hold
        its chunk's number of runs, with one :class:`DamagedChunkWarning` line naming it
        (its runs are then computed again); the number of such files."""
        import pyarrow as pa

        damaged = 0
        for lo, hi in bounds:
            path = self.path(lo)
            if not path.is_file():
                continue
            try:
                with pa.memory_map(str(path)) as src:
                    table = pa.ipc.open_file(src).read_all()
                    table.validate(full=True)
                    rows = table.num_rows
                why = None if rows == hi - lo else f"{rows} runs instead of {hi - lo}"
            except (pa.ArrowException, OSError, ValueError) as exc:
                why = f"unreadable: {_first_sentence(exc)}"
            if why is not None:
                warnings.warn(
                    f"--resume: {path} is damaged ({why}); deleted, its runs {lo}..{hi - 1} "
                    "are computed again",
                    DamagedChunkWarning,
                    stacklevel=2,
                )
                path.unlink()
                damaged += 1
        return damaged

    def read(self, lo: int):
        import pyarrow as pa

        with pa.memory_map(str(self.path(lo))) as src:
            return pa.ipc.open_file(src).read_all()

    def join(self, bounds) -> None:
        """Stream the chunks into the output file (one Parquet row group / CSV block each);
        after :meth:`stream`, the chunks not yet in it (``bounds`` is then not read)."""
        if self._order is None:
            self.stream(bounds)
        try:
            self._advance()
            if self._next is not None:
                raise OutputError(f"{self.out}: chunk {self._next[0]} is not finished")
        finally:
            if self._writer is not None:
                self._writer.close()
                self._writer = None
        os.replace(self.tmp, self.out)
        shutil.rmtree(self.dir)

    def _make_writer(self, path: Path, schema):
        if self.fmt == "csv":
            import pyarrow.csv as pacsv

            return pacsv.CSVWriter(str(path), schema)
        import pyarrow.parquet as pq

        return pq.ParquetWriter(str(path), schema, compression="zstd")


def _first_sentence(exc: BaseException) -> str:
    """The first sentence of ``exc``'s message on one line (pyarrow 27 appends advice to
    its 'Not an Arrow file' that 26 did not: the warning keeps the cause, not the advice),
    or the exception's type when it has no message."""
    text = " ".join(str(exc).split())
    return text.split(". ", 1)[0].rstrip(".") or type(exc).__name__
