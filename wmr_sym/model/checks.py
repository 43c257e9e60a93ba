"""Checks of what a user hands in before any work starts: output paths, seeds, scheduler
addresses and the cache folder.

Each check raises an exception whose message is one line naming the setting and its
value; the CLI turns it into ``wmr-sym: error: ...`` and exit code 2.
"""

from __future__ import annotations

import numbers
import os
import re
from pathlib import Path
from typing import Any

from wmr_sym.model.errors import Error

STDOUT = "-"  # an output path of "-" means standard output, as for Unix tools


class InputError(Error, ValueError):
    """A setting (path, environment variable, address, size) the run cannot use."""


class OutputError(InputError):
    """An output path the run cannot write: a folder, a missing parent folder, no
    permission, or an output another sweep or study holds."""


def _first_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def writable_file(path: str | Path, what: str = "--out") -> Path | None:
    """Check, before running, that a file can be written at ``path``; None for ``-`` (stdout).

    Refuses a path that is a folder, lies under a regular file, or where the first existing
    folder on the way (or the existing file) is not writable.
    """
    if str(path) == STDOUT:
        return None
    p = Path(path).expanduser()
    if p.is_dir():
        raise InputError(f"{what} {path}: is a folder; give a file name")
    if p.exists():
        if not os.access(p, os.W_OK):
            raise InputError(f"{what} {path}: the file exists and is not writable")
        return p
    anc = _first_existing(p.parent if str(p.parent) else Path("."))
    if not anc.is_dir():
        raise InputError(f"{what} {path}: {anc} is a file, not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise InputError(f"{what} {path}: cannot create files in {anc} (permission denied)")
    return p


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


def is_number(value: object) -> bool:
    """The one test of "is this a number" for every field, override and argument: any
    ``numbers.Real`` (int, float, ``np.int64(4)``, ``np.float32(4)``, ...), never a bool
    (``True`` is an int to Python, not a gain to a user)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def is_integer(value: object) -> bool:
    """:func:`is_number` for whole-number settings: ``numbers.Integral`` (np.int64 too), no bool."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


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
