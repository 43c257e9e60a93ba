"""Load the generated CasADi functions (runtime side: casadi only, never SymPy)."""

from __future__ import annotations

import hashlib
import json
from functools import cache
from importlib import resources
from pathlib import Path

import casadi as ca

REGENERATE = "regenerate with: python -m derive"


class GeneratedFileError(RuntimeError):
    """A generated file is missing, edited, or unreadable by the installed CasADi."""


def generated_dir() -> Path:
    """Folder holding the generated files (inside the installed package or the checkout)."""
    try:
        return Path(str(resources.files("wmr_sym.generated")))
    except ModuleNotFoundError:  # imported from a source checkout that is not installed
        return Path(__file__).resolve().parent.parent / "generated"


@cache
def manifest() -> dict:
    """The manifest written by derive: versions and per-file hashes."""
    path = generated_dir() / "manifest.json"
    if not path.is_file():
        raise GeneratedFileError(f"{path} not found; {REGENERATE}")
    return json.loads(path.read_text())


def names() -> list[str]:
    """Names of every generated function."""
    return sorted(manifest()["functions"])


def _payload(path: Path, expected_sha: str) -> str:
    if not path.is_file():
        raise GeneratedFileError(f"{path} not found; {REGENERATE}")
    text = path.read_text()
    if hashlib.sha256(text.encode()).hexdigest() != expected_sha:
        raise GeneratedFileError(
            f"{path} does not match the hash in manifest.json (edited by hand?); {REGENERATE}"
        )
    lines = [ln for ln in text.splitlines() if ln and not ln.startswith("#")]
    if len(lines) != 1:
        raise GeneratedFileError(f"{path} is malformed; {REGENERATE}")
    return lines[0]


def _version_ok(made_with: str) -> bool:
    return made_with.split(".")[:2] == ca.__version__.split(".")[:2]


@cache
def load(name: str) -> ca.Function:
    """The generated ``casadi.Function`` called ``name`` (e.g. ``'forward_dynamics'``).

    Raises :class:`GeneratedFileError` naming the file and how to regenerate when the file
    is missing, does not match its manifest hash, or the installed CasADi cannot read it.
    """
    man = manifest()
    entry = man["functions"].get(name)
    if entry is None:
        raise KeyError(f"no generated function {name!r}; available: {', '.join(names())}")
    path = generated_dir() / entry["file"]
    payload = _payload(path, entry["sha256"])
    if not _version_ok(man["casadi"]):
        raise GeneratedFileError(
            f"{path} was written by CasADi {man['casadi']}, installed is {ca.__version__}; "
            f"install casadi {man['casadi']} or {REGENERATE}"
        )
    try:
        return ca.Function.deserialize(payload)
    except Exception as exc:  # CasADi raises RuntimeError with a C++ trace
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise GeneratedFileError(
            f"CasADi {ca.__version__} cannot read {path} ({first}); {REGENERATE}"
        ) from None


def load_numpy(name: str):
    """The generated function ``name`` with numpy in and numpy out (no CasADi types).

    ``load(name)`` returns a ``casadi.Function``, whose outputs are ``casadi.DM``
    matrices (``np.asarray(dm)`` converts one). This wrapper takes the same inputs
    (positional in the order of the table in the README, or by name) as anything
    ``numpy.asarray`` accepts, and returns a numpy array: a vector output as 1-D
    (``Vdot.shape == (2,)``), a matrix as 2-D, a 1 x 1 output as a float; several
    outputs as a tuple.
    """
    import numpy as np

    f = load(name)
    outputs = f.name_out()

    def call(*args, **kwargs):
        if len(args) > f.n_in():
            raise TypeError(f"{name} takes {f.n_in()} inputs ({', '.join(f.name_in())})")
        named = dict(zip(f.name_in(), args, strict=False))
        for key in kwargs:
            if key not in f.name_in():
                raise TypeError(f"{name} has no input {key!r}; inputs: {', '.join(f.name_in())}")
            if key in named:
                raise TypeError(f"{name}: input {key!r} given twice")
        named.update(kwargs)
        missing = [n for n in f.name_in() if n not in named]
        if missing:
            raise TypeError(f"{name}: missing input(s) {', '.join(missing)}")
        res = f(**{k: np.asarray(v, dtype=float) for k, v in named.items()})
        arrays = []
        for out in outputs:
            a = np.array(res[out], dtype=float)
            arrays.append(float(a[0, 0]) if a.size == 1 else a.ravel() if 1 in a.shape else a)
        return arrays[0] if len(arrays) == 1 else tuple(arrays)

    call.__name__ = name
    call.__doc__ = f"{name}({', '.join(f.name_in())}) -> {', '.join(outputs)} (numpy)"
    return call
