"""Load the generated CasADi functions (runtime side: casadi only, never SymPy).

Each robot's functions live in one folder with its ``manifest.json``: the paper's robot
(``fareh``) in the package's ``generated/``, the other built-in robots in
``generated/robots/NAME/``, and a robot a user derived with
``wmr-sym derive --robot FILE --out DIR`` in ``DIR``. The manifest records the robot's
parameters in calling order with their defaults, and per function the inputs and outputs
in calling order with element names and units.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
from functools import cache
from pathlib import Path

import casadi as ca

from wmr_sym.model.checks import ArgumentError, sign_problem
from wmr_sym.model.errors import Error
from wmr_sym.model.identity import PARAM_NAMES, VERSION  # noqa: F401 (re-exported)

PAPER_ROBOT = "fareh"
ROBOTS = "robots"  # generated/robots/NAME/: the built-in robots other than the paper's


class GeneratedFileError(Error, RuntimeError):
    """A generated file is missing, edited, or unreadable by the installed CasADi."""


class UnknownFunctionError(Error, KeyError):
    """``load(name)`` of a name the manifest does not list (a KeyError, as before)."""


class RobotError(Error, ValueError):
    """An unknown robot name or a folder without generated functions (one-line message)."""


class ParameterError(ArgumentError):
    """A physical parameter given to a generated function breaks its sign rule (a mass
    <= 0, a radius of 0, ...): the rule the simulator applies to a scenario, from the
    robot's manifest (:func:`wmr_sym.model.checks.sign_problem`)."""


def package_dir(name: str) -> Path | None:
    """The folder of package ``name`` (None: not importable). Read off its import spec, not
    with ``importlib.resources``, whose readers import zipfile (3.7 ms of a first call)."""
    try:
        spec = importlib.util.find_spec(name)
    except ModuleNotFoundError:
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations)))


def generated_dir() -> Path:
    """Folder holding the generated files (inside the installed package or the checkout)."""
    found = package_dir("wmr_sym.generated")
    if found is None:  # imported from a source checkout that is not installed
        return Path(__file__).resolve().parents[2] / "generated"
    return found


def _remedy(folder: Path) -> str:
    """How to regenerate ``folder``: in a checkout (derive/ beside generated/), installed
    from the wheel (derive ships as wmr_sym._derive), or a user's robot folder."""
    folder = folder.resolve()
    root = generated_dir().resolve()
    if folder != root and root not in folder.parents:
        return f"regenerate with: wmr-sym derive --robot ROBOT_FILE --out {folder}"
    if (root.parent / "derive" / "__main__.py").is_file():
        return f"regenerate with: wmr-sym derive (from the checkout {root.parent})"
    return "regenerate with: wmr-sym derive (or reinstall wmr-sym)"


def _built_in(wheel_list: bool) -> list[str]:
    """The folders of generated/robots/ whose manifest lists wheels (or does not)."""
    sub = generated_dir() / ROBOTS
    if not sub.is_dir():
        return []
    out = []
    for p in sorted(sub.iterdir()):
        m = p / "manifest.json"
        if not m.is_file():
            continue
        try:
            listed = "wheel_list" in json.loads(m.read_text(encoding="utf-8"))["robot"]
        except (ValueError, KeyError, TypeError):  # a damaged manifest: load() says why
            listed = False
        if listed == wheel_list:
            out.append(p.name)
    return out


def robots() -> list[str]:
    """Names of the built-in two-wheel robots, the paper's first (what a scenario's
    ``robot`` names; the wheel-list ones: :func:`wheel_list_robots`)."""
    return [PAPER_ROBOT, *_built_in(wheel_list=False)]


def wheel_list_robots() -> list[str]:
    """Names of the built-in robots derive wrote from a wheel list (one per class, in
    ``generated/robots/NAME/``): :func:`load` and :func:`manifest` take them by name."""
    return _built_in(wheel_list=True)


def robot_dir(robot: str | Path | None = None) -> Path:
    """The folder of a robot's generated functions: a built-in name or a folder path."""
    if robot is None or str(robot) == PAPER_ROBOT:
        return generated_dir()
    text = str(robot)
    if isinstance(robot, str) and (generated_dir() / ROBOTS / text / "manifest.json").is_file():
        return generated_dir() / ROBOTS / text
    path = Path(text).expanduser()
    if (path / "manifest.json").is_file():
        return path
    raise RobotError(
        f"robot = {text!r}: not a built-in robot ({', '.join(robots())}) and not a folder "
        "with a manifest.json (write one with: wmr-sym derive --robot FILE --out DIR)"
    )


@cache
def manifest(robot: str | Path | None = None) -> dict:
    """The manifest written by derive for ``robot``: versions, robot, functions, hashes."""
    folder = robot_dir(robot)
    path = folder / "manifest.json"
    if not path.is_file():
        raise GeneratedFileError(f"{path} not found; {_remedy(folder)}")
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise GeneratedFileError(f"{path} is unreadable ({exc}); {_remedy(folder)}") from None


def names(robot: str | Path | None = None) -> list[str]:
    """Names of every generated function of ``robot``."""
    return sorted(manifest(robot)["functions"])


def parameters(robot: str | Path | None = None) -> dict[str, float]:
    """The robot's parameters ``{name: default}`` in the order the functions take them in p
    (SI units; the paper's robot: Table I, p = [m_c, m_w, L, r, d, I_c, I_m])."""
    return {q["name"]: float(q["default"]) for q in manifest(robot)["robot"]["parameters"]}


def parameter_info(robot: str | Path | None = None) -> list[dict]:
    """Per parameter: name, default, unit, the robot-file field, meaning, sign rule."""
    return [dict(q) for q in manifest(robot)["robot"]["parameters"]]


def signature(name: str, robot: str | Path | None = None) -> dict[str, list[dict]]:
    """``{"inputs": [...], "outputs": [...]}`` of a function, in calling order; each entry has
    ``name``, ``shape``, ``elements`` (column-major) and ``units``."""
    entry = _entry(name, robot)
    return {"inputs": entry["inputs"], "outputs": entry["outputs"]}


def _entry(name: str, robot: str | Path | None) -> dict:
    entry = manifest(robot)["functions"].get(name)
    if entry is None:
        raise UnknownFunctionError(
            f"no generated function {name!r}; available: {', '.join(names(robot))}"
        )
    return entry


def _payload(path: Path, expected_sha: str, remedy: str) -> str:
    if not path.is_file():
        raise GeneratedFileError(f"{path} not found; {remedy}")
    text = path.read_text()
    if hashlib.sha256(text.encode()).hexdigest() != expected_sha:
        raise GeneratedFileError(
            f"{path} does not match the hash in manifest.json (edited by hand?); {remedy}"
        )
    lines = [ln for ln in text.splitlines() if ln and not ln.startswith("#")]
    if len(lines) != 1:
        raise GeneratedFileError(f"{path} is malformed; {remedy}")
    return lines[0]


def _version_ok(made_with: str) -> bool:
    return made_with.split(".")[:2] == ca.__version__.split(".")[:2]


@cache
def load(name: str, robot: str | Path | None = None) -> ca.Function:
    """The generated ``casadi.Function`` called ``name`` (e.g. ``'forward_dynamics'``), as a
    :class:`GeneratedFunction`: a numeric call is checked first (input names and shapes,
    the physical parameters in ``p`` by the simulator's sign rules), each problem one
    :class:`~wmr_sym.model.checks.ArgumentError` line (:class:`ParameterError` for ``p``).

    ``robot``: a built-in robot's name (:func:`robots`; default the paper's, ``fareh``) or a
    folder written by ``wmr-sym derive --robot FILE --out DIR``. Raises
    :class:`GeneratedFileError` naming the file and how to regenerate when the file is
    missing, does not match its manifest hash, or the installed CasADi cannot read it.
    """
    man = manifest(robot)
    entry = _entry(name, robot)
    folder = robot_dir(robot)
    remedy = _remedy(folder)
    path = folder / entry["file"]
    payload = _payload(path, entry["sha256"], remedy)
    if not _version_ok(man["casadi"]):
        raise GeneratedFileError(
            f"{path} was written by CasADi {man['casadi']}, installed is {ca.__version__}; "
            f"install casadi {man['casadi']} or {remedy}"
        )
    try:
        return GeneratedFunction(ca.Function.deserialize(payload), robot)
    except Exception as exc:  # CasADi raises RuntimeError with a C++ trace
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise GeneratedFileError(
            f"CasADi {ca.__version__} cannot read {path} ({first}); {remedy}"
        ) from None


def _input(f: ca.Function, name: str, key: str, value: object, finite: bool = True):
    """Input ``key`` of ``f`` as a float array of its shape: a vector of n entries may come
    as (n,), (n, 1) or (1, n), a 1 x 1 input as a number; ArgumentError naming the input,
    its shape and the expected one otherwise (CasADi's own message is a page); with
    ``finite``, NaN and inf refused too."""
    import numpy as np

    rows, cols = f.size_in(key)
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        shown = " ".join(repr(value).split())[:60]
        raise ArgumentError(f"{name}: input {key} = {shown}: must be numbers") from None
    vector = rows == 1 or cols == 1
    ok = a.shape == (rows, cols) or (
        vector and a.ndim <= 2 and a.size == rows * cols and max(a.shape, default=1) == a.size
    )
    if not ok:
        want = f"({rows * cols},)" if vector else f"({rows}, {cols})"
        raise ArgumentError(f"{name}: input {key} has shape {a.shape}; expected {want}")
    if finite and not np.all(np.isfinite(a)):
        raise ArgumentError(f"{name}: input {key} = {a.ravel().tolist()}: must be finite")
    return a.reshape(rows, cols) if vector else a


def check_parameters(name: str, p: object, robot: str | Path | None = None) -> None:
    """Refuse a parameter vector ``p`` (in calling order, :func:`parameters`) that the
    simulator would refuse: each parameter's sign rule from the robot's manifest
    (masses, lengths, the radius and inertias > 0, the axle offset d >= 0), checked by
    :func:`wmr_sym.model.checks.sign_problem`, the test a scenario's ``[params]`` and
    ``[plant]`` get. One :class:`ParameterError` line naming the parameter and its value."""
    import numpy as np

    info = parameter_info(robot)
    values = np.asarray(p, dtype=float).ravel()
    if values.size != len(info):
        return  # not this robot's p (its shape was checked against the function's)
    for i, (q, v) in enumerate(zip(info, values.tolist(), strict=True)):
        why = sign_problem(v, q["check"], f"{q['name']} ({q['doc']})")
        if why:
            raise ParameterError(f"{name}: input p[{i}] = {q['name']} = {v:g}: {why}")


def _named(f: ca.Function, name: str, args: tuple, kwargs: dict) -> dict[str, object]:
    """The inputs of a call by name; ArgumentError for too many, an unknown name, or one
    given twice."""
    if len(args) > f.n_in():
        raise ArgumentError(f"{name} takes {f.n_in()} inputs ({', '.join(f.name_in())})")
    named = dict(zip(f.name_in(), args, strict=False))
    for key in kwargs:
        if key not in f.name_in():
            raise ArgumentError(f"{name} has no input {key!r}; inputs: {', '.join(f.name_in())}")
        if key in named:
            raise ArgumentError(f"{name}: input {key!r} given twice")
    return {**named, **kwargs}


def _rebuild(serialized: str, robot: str | Path | None) -> GeneratedFunction:
    return GeneratedFunction(ca.Function.deserialize(serialized), robot)


class GeneratedFunction(ca.Function):
    """A generated ``casadi.Function`` (what :func:`load` returns; everything a
    ``casadi.Function`` does, symbolic calls included) whose numeric calls are checked
    before CasADi sees them: input names, count and shapes (one
    :class:`~wmr_sym.model.checks.ArgumentError` line naming the input, its shape and the
    expected one, instead of CasADi's page-long RuntimeError), and the physical parameters
    in ``p`` (:func:`check_parameters`: the simulator's rules; a negative mass or
    ``r = 0`` is a :class:`ParameterError`). A call with a symbolic input (``casadi.SX``,
    ``casadi.MX``) builds an expression and is not checked."""

    def __init__(self, fn: ca.Function, robot: str | Path | None = None):
        super().__init__(fn)
        self.robot = robot

    def __reduce__(self):
        return _rebuild, (self.serialize(), self.robot)

    def __call__(self, *args, **kwargs):
        name = self.name()
        named = _named(self, name, args, kwargs)
        if not any(isinstance(v, ca.SX | ca.MX) for v in named.values()):
            for key, value in named.items():
                _input(self, name, key, value, finite=False)
            if "p" in named:
                check_parameters(name, named["p"], self.robot)
        try:
            return super().__call__(*args, **kwargs)
        except RuntimeError as exc:  # a symbolic call of the wrong shape: CasADi's page
            for key, value in named.items():
                rows, cols = self.size_in(key)
                shape = tuple(getattr(value, "shape", ()))
                fits = shape == (rows, cols) or (
                    1 in shape and 1 in (rows, cols) and shape[0] * shape[1] == rows * cols
                )
                if len(shape) == 2 and not fits:
                    raise ArgumentError(
                        f"{name}: input {key} has shape {shape}; expected {(rows, cols)}"
                    ) from None
            lines = [ln.strip(" -") for ln in str(exc).splitlines() if ln.strip(" -")]
            raise ArgumentError(f"{name}: {lines[-1] if lines else exc}") from None


def load_numpy(name: str, robot: str | Path | None = None):
    """The generated function ``name`` with numpy in and numpy out (no CasADi types).

    ``load(name)`` returns a ``casadi.Function``, whose outputs are ``casadi.DM``
    matrices (``np.asarray(dm)`` converts one). This wrapper takes the same inputs
    (positional in the order of the table in the README, or by name) as anything
    ``numpy.asarray`` accepts, and returns a numpy array: a vector output as 1-D
    (``Vdot.shape == (2,)``), a matrix as 2-D, a 1 x 1 output as a float; several
    outputs as a tuple. Every input is checked first (names, shapes, finite values) and
    the physical parameters in ``p`` by the simulator's rules (:func:`check_parameters`):
    a negative mass or ``r = 0`` is a one-line :class:`ParameterError`, not numbers.
    """
    import numpy as np

    f = load(name, robot=robot)
    outputs = f.name_out()

    def call(*args, **kwargs):
        named = _named(f, name, args, kwargs)
        missing = [n for n in f.name_in() if n not in named]
        if missing:
            raise ArgumentError(f"{name}: missing input(s) {', '.join(missing)}")
        given = {k: _input(f, name, k, v) for k, v in named.items()}
        if "p" in given:
            check_parameters(name, given["p"], robot)
        res = ca.Function.__call__(f, **given)
        arrays = []
        for out in outputs:
            a = np.array(res[out], dtype=float)
            arrays.append(float(a[0, 0]) if a.size == 1 else a.ravel() if 1 in a.shape else a)
        return arrays[0] if len(arrays) == 1 else tuple(arrays)

    call.__name__ = name
    call.__doc__ = f"{name}({', '.join(f.name_in())}) -> {', '.join(outputs)} (numpy)"
    return call
