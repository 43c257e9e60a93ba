"""Checks of what a user hands in before any work starts: output paths, seeds, scheduler
addresses and the cache folder.

Each check raises an exception whose message is one line naming the setting and its
value; the CLI turns it into ``wmr-sym: error: ...`` and exit code 2.
"""

from __future__ import annotations

import math
import numbers
import os
import re
import threading
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from wmr_sym.model.errors import Error

STDOUT = "-"  # an output path of "-" means standard output, as for Unix tools


class InputError(Error, ValueError):
    """A setting (path, environment variable, address, size) the run cannot use."""


class OutputError(InputError):
    """An output path the run cannot write: a folder, a missing parent folder, no
    permission, or an output another sweep or study holds."""


class ArgumentError(InputError, TypeError):
    """An argument of a public function of the wrong kind, count or shape (``res.converged('a')``,
    a loaded function given a vector of the wrong length)."""


def _first_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def writable_file(path: str | Path, what: str = "--out") -> Path | None:
    """Check, before running, that a file can be written at ``path``; None for ``-`` (stdout).

    Refuses a path that is a folder, lies under a regular file, whose parent folder does
    not exist (nothing is created above an output file), or where the parent folder (or
    the existing file) is not writable.
    """
    if isinstance(path, str | os.PathLike) and str(path) == STDOUT:
        return None
    if not isinstance(path, str | os.PathLike) or not str(path):
        raise ArgumentError(f"{what} = {path!r}: must be a file path (str or Path)")
    p = Path(path).expanduser()
    if p.is_dir():
        raise OutputError(f"{what} {path}: is a folder; give a file name")
    if p.exists():
        if not os.access(p, os.W_OK):
            raise OutputError(f"{what} {path}: the file exists and is not writable")
        return p
    parent = p.parent if str(p.parent) else Path(".")
    anc = _first_existing(parent)
    if not anc.is_dir():
        raise OutputError(f"{what} {path}: {anc} is a file, not a folder")
    if anc != parent:
        raise OutputError(f"{what} {path}: the folder {parent} does not exist; create it first")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise OutputError(f"{what} {path}: cannot create files in {anc} (permission denied)")
    return p


def same_file(a: str | Path, b: str | Path) -> bool:
    """Whether ``a`` and ``b`` name one existing file: :func:`os.path.samefile` (the same
    device and inode, so a symlink or hard link to it counts), else their resolved paths."""
    try:
        return os.path.samefile(Path(a).expanduser(), Path(b).expanduser())
    except OSError:  # one of them does not exist (yet)
        return Path(a).expanduser().resolve() == Path(b).expanduser().resolve()


def not_an_input(
    path: str | Path | None, inputs: Iterable[tuple[str, str | Path | None]], what: str = "--out"
) -> None:
    """Refuse, in one OutputError line, an output ``path`` that is one of the ``inputs``
    (``(name, path)`` pairs, e.g. ``("the URDF", "x.urdf")``; None entries are skipped):
    writing it would replace the user's own file. Symlinks and hard links count."""
    if path is None or str(path) == STDOUT:
        return
    for name, src in inputs:
        if src is not None and str(src) and Path(src).expanduser().is_file():
            if same_file(path, src):
                raise OutputError(
                    f"{what} {path}: is {name} {src}, an input of this command; writing it "
                    "would overwrite your file; choose another output"
                )


@contextmanager
def atomic_output(path: str | Path, what: str = "path") -> Iterator[Path]:
    """Write an output file atomically: yields a temporary path beside ``path`` (same
    folder and suffix, so writers that go by the extension pick the right format), which
    replaces ``path`` in one rename when the block ends without an error (a reader never
    sees half a file; an interrupted write leaves the old file). Checked first by
    :func:`writable_file`; an OSError on the way is one OutputError line."""
    p = writable_file(path, what)
    if p is None:
        raise ArgumentError(f"{what} = {path!r}: standard output is not a file here")
    tmp = p.with_name(f".{p.stem}.{os.getpid()}.{threading.get_ident()}.tmp{p.suffix}")
    try:
        yield tmp
        os.replace(tmp, p)
    except OSError as exc:
        raise OutputError(f"{what} {path}: cannot write it ({exc.strerror or exc})") from None
    finally:
        if tmp.exists():
            tmp.unlink()


@contextmanager
def exclusive(out: Path, what: str = "--out", holder: str = "a sweep or study") -> Iterator[Path]:
    """Hold an exclusive lock on the output ``out`` while the block runs: ``fcntl.flock`` on
    ``OUT.lock`` beside it (the ``.parts`` folder and the temporary file of ``out`` are
    covered by the same lock). A second holder on the same output is refused at once with
    one OutputError line, so two runs never interleave their chunks. The lock file is
    removed when the block ends."""
    lock = out.with_name(out.name + ".lock")
    try:
        import fcntl
    except ImportError:  # not POSIX: no locking, the rest works
        yield lock
        return
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise OutputError(f"{what} {out}: cannot create {lock} ({exc.strerror or exc})") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise OutputError(
                f"{what} {out}: {holder} is already writing it (it holds {lock}); "
                "wait for it to finish or choose another output"
            ) from None
        try:
            yield lock
        finally:
            # removed while still held: a newcomer that opened the old file fails its
            # non-blocking lock; one that opens after the removal finds the output done
            lock.unlink(missing_ok=True)
    finally:
        os.close(fd)


def write_text(path: str | Path, text: str, what: str = "path") -> Path:
    """``text`` written to ``path`` atomically (:func:`atomic_output`); the path."""
    with atomic_output(path, what) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path).expanduser()


def sign_problem(value: float, rule: str, what: str = "it") -> str | None:
    """Why ``value`` breaks a sign rule (``">0"``, ``">=0"``; ``""``: any finite number),
    or None: the one test of a physical parameter, for a scenario's ``[params]`` and
    ``[plant]`` (the simulator) and for the generated functions a user calls
    (``load``, ``load_numpy``), with the rule each robot's manifest records."""
    if not math.isfinite(value):
        return f"{what} must be a finite number"
    if rule == ">0" and not value > 0:
        return f"{what} must be > 0"
    if rule == ">=0" and not value >= 0:
        return f"{what} must be >= 0"
    return None


def positive_number(value: object, where: str) -> float:
    """A finite number > 0 as float; ArgumentError ``where = value: ...`` otherwise."""
    if not is_number(value) or not math.isfinite(value) or not value > 0:  # type: ignore[operator,arg-type]
        raise ArgumentError(f"{where} = {value!r}: must be a finite number > 0")
    return float(value)  # type: ignore[arg-type]


def _make_folder(path: Path, shown: str, what_it_is: str = "", remedy: str = "") -> Path:
    """Create ``path`` as a folder unless something in the way is a file or not writable;
    every message starts with ``shown``."""
    if path.exists() and not path.is_dir():
        raise InputError(f"{shown}: is a file, not a folder{what_it_is}")
    anc = _first_existing(path)
    if not anc.is_dir():
        raise InputError(f"{shown}: {anc} is a file, not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise InputError(f"{shown}: cannot write in {anc} (permission denied){remedy}")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{shown}: cannot create it ({exc.strerror or exc})") from None
    return path


def writable_folder(path: str | Path, what: str = "--out") -> Path:
    """Check that ``path`` is (or can be created as) a writable folder; create it."""
    return _make_folder(Path(path).expanduser(), f"{what} {path}")


def cache_folder(path: Path, variable: str = "WMR_SYM_CACHE") -> Path:
    """The compiled-library cache folder, created if needed; one line naming ``variable``."""
    shown = f"{variable} = {os.environ[variable]}" if os.environ.get(variable) else str(path)
    _make_folder(path, shown, " (the cache of compiled libraries)", f"; set {variable}")
    if not os.access(path, os.W_OK | os.X_OK):
        raise InputError(f"{shown}: the folder is not writable; set {variable}")
    return path


def _scalar_array(value: object, kinds: str) -> bool:
    """A 0-d numpy array (``np.array(0.5)``) whose dtype kind is one of ``kinds``; read
    without importing numpy (``import wmr_sym`` stays light)."""
    if type(value).__name__ != "ndarray" or getattr(value, "ndim", None) != 0:
        return False
    return getattr(getattr(value, "dtype", None), "kind", "") in kinds


def is_number(value: object) -> bool:
    """The one test of "is this a number" for every field, override and argument: any
    ``numbers.Real`` (int, float, ``np.int64(4)``, ``np.float32(4)``, ...) or a 0-d numpy
    array of one (``np.array(0.5)``), never a bool (``True`` is an int to Python, not a gain
    to a user; ``np.array(True)`` neither) nor a string."""
    if isinstance(value, numbers.Real):
        return not isinstance(value, bool) and type(value).__name__ != "bool_"
    return _scalar_array(value, "iuf")


def is_integer(value: object) -> bool:
    """:func:`is_number` for whole-number settings: ``numbers.Integral`` (np.int64 too) or
    a 0-d integer array, no bool."""
    if isinstance(value, numbers.Integral):
        return not isinstance(value, bool)
    return _scalar_array(value, "iu")


def plain(value: Any) -> Any:
    """A number as Python's own type (``np.int64(4)`` -> 4, ``np.float32(4)`` -> 4.0), so
    settings stay JSON-ready; anything else unchanged."""
    if is_integer(value):
        return int(value)
    if is_number(value):
        return float(value)
    return value


def seed(value: object, where: str = "seed") -> int:
    """A seed for ``numpy.random.default_rng``: an integer >= 0."""
    if not is_integer(value):
        raise InputError(f"{where} = {value!r}: must be an integer >= 0")
    if value < 0:  # type: ignore[operator]
        raise InputError(f"{where} = {value}: must be an integer >= 0")
    return int(value)  # type: ignore[call-overload]


_ADDRESS = re.compile(r"^(?:(?P<proto>[a-z][a-z0-9+.-]*)://)?(?P<host>[^:/\s]+):(?P<port>\d+)$")


def scheduler_address(value: str | None) -> str | None:
    """``None``, ``'local'``, or a Dask scheduler address ``[proto://]host:port``."""
    if value is None or value == "local":
        return value
    m = _ADDRESS.match(value)
    if not m or not 0 < int(m["port"]) < 65536:
        raise InputError(
            f"--scheduler {value}: expected 'local' or a scheduler address "
            "[tcp://]host:port (e.g. tcp://10.0.0.5:8786)"
        )
    return value
