"""CasADi functions compiled to native code by the system C compiler, cached on disk.

:func:`compile_function` turns any ``casadi.Function`` into an equivalent one that runs
compiled C: CasADi writes the C source, the system compiler (``$CC``, else ``gcc`` or
``cc`` on ``PATH``) builds a shared library, and :func:`casadi.external` loads it. The
library is cached in :func:`cache_dir` under the sha256 of (C source, compiler path and
version, flags), so only the first use compiles; later processes load it in
milliseconds. Without a compiler the VM function is returned unchanged, after one
warning per process.

:func:`compiled_closed_loop` builds the integrator of a closed-loop ODE
``rhs(t, x, p) -> ode`` on an output grid, either CVODES calling the compiled
right-hand side (and its compiled Jacobian) or a fully compiled fixed-step RK4.
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import subprocess
import tempfile
import threading
import warnings
from collections.abc import Sequence
from functools import cache
from pathlib import Path

import casadi as ca
import numpy as np

__all__ = [
    "CompilerNotFoundWarning",
    "cache_dir",
    "compile_function",
    "compiled_closed_loop",
    "compiler",
    "rk4_steps",
]

METHODS = ("cvodes", "idas", "rk4")


class CompilerNotFoundWarning(RuntimeWarning):
    """No C compiler: the CasADi virtual machine runs instead (correct, but slower)."""


_lock = threading.Lock()
_loaded: dict[str, ca.Function] = {}  # library path -> loaded external
_warned = False


def cache_dir() -> Path:
    """Where compiled libraries live (created): ``$WMR_SYM_CACHE``, else ``~/.cache/wmr-sym``.

    (``$XDG_CACHE_HOME/wmr-sym`` when XDG_CACHE_HOME is set.)
    """
    from wmr_sym.checks import cache_folder  # created; a file or unwritable place: one line

    env = os.environ.get("WMR_SYM_CACHE")
    if env:
        return cache_folder(Path(env).expanduser())
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return cache_folder(base / "wmr-sym")


@cache
def _compiler_version(path: str) -> str | None:
    try:
        out = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    return out.stdout.strip()


def compiler() -> tuple[str, str] | None:
    """``(path, version text)`` of the C compiler used, or None when there is none.

    ``$CC`` wins when set (a name on PATH or a path; ``CC=none`` disables compilation),
    then ``gcc``, then ``cc``.
    """
    env = os.environ.get("CC", "").strip()
    candidates = [env] if env else ["gcc", "cc"]
    for cand in candidates:
        if cand.lower() == "none":
            return None
        path = shutil.which(cand)
        if path is None:
            continue
        version = _compiler_version(path)
        if version is not None:
            return path, version
    return None


def _warn_no_compiler() -> None:
    global _warned
    if _warned:
        return
    _warned = True
    cc = os.environ.get("CC", "").strip()
    why = f"CC={cc!r} is not a working compiler" if cc else "no gcc or cc on PATH"
    warnings.warn(
        f"wmr_sym.compiled: {why}; running on the CasADi virtual machine instead "
        "(same results, slower). Install a C compiler or set CC to compile.",
        CompilerNotFoundWarning,
        stacklevel=3,
    )


def c_source(f: ca.Function, derivatives: bool = False) -> str:
    """The C source CasADi generates for ``f`` (and its Jacobian when ``derivatives``)."""
    cg = ca.CodeGenerator(f"{f.name()}.c", {"with_header": False})
    cg.add(f)
    if derivatives:
        cg.add(f.jacobian())  # named jac_<name>: casadi.external finds it by that name
    return cg.dump()


def _key(source: str, cc: tuple[str, str], flags: Sequence[str]) -> str:
    h = hashlib.sha256()
    for part in (source, cc[0], cc[1], "\0".join(flags), ca.__version__):
        h.update(part.encode())
        h.update(b"\0\0")
    return h.hexdigest()


def compile_function(
    f: ca.Function,
    flags: Sequence[str] = ("-O2",),
    *,
    derivatives: bool = False,
    verbose: bool = False,
) -> ca.Function:
    """``f`` as compiled native code (a ``casadi.external``), or ``f`` itself without a compiler.

    ``flags`` go to the compiler (``-fPIC -shared`` and ``-lm`` are always added).
    ``derivatives=True`` also compiles ``f.jacobian()``, which CVODES/IDAS need when
    they integrate an ODE calling the result. The shared library is cached in
    :func:`cache_dir` keyed by the sha256 of (source, compiler path + version, flags);
    the first call compiles, every later one (in any process) loads the cached file.
    """
    cc = compiler()
    if cc is None:
        _warn_no_compiler()
        return f
    flags = tuple(str(x) for x in flags)
    source = c_source(f, derivatives)
    key = _key(source, cc, flags)
    folder = cache_dir()
    lib = folder / f"{f.name()}-{key[:24]}.so"
    with _lock:
        loaded = _loaded.get(str(lib))
        if loaded is not None:
            return loaded
        if not lib.is_file():
            _build(source, lib, cc[0], flags, verbose)
        fn = ca.external(f.name(), str(lib))
        _loaded[str(lib)] = fn
        return fn


def _build(source: str, lib: Path, cc: str, flags: Sequence[str], verbose: bool) -> None:
    lib.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="build-", dir=lib.parent) as tmp:
        src = Path(tmp) / (lib.stem + ".c")
        src.write_text(source)
        out = Path(tmp) / lib.name
        cmd = [cc, *flags, "-fPIC", "-shared", str(src), "-o", str(out), "-lm"]
        if verbose:
            print(" ".join(cmd))
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise RuntimeError(
                f"compiling {lib.stem} failed ({' '.join(cmd)}):\n{res.stderr.strip()[-4000:]}"
            )
        os.replace(out, lib)  # atomic: concurrent processes never see a partial library


# --------------------------------------------------------------------------------------
# Closed-loop integrators
# --------------------------------------------------------------------------------------
def rk4_steps(rhs: ca.Function, m: int) -> ca.Function:
    """``step(x, t, h, p) -> x(t + m h)``: m classical RK4 steps of size h, inlined in SX."""
    nx, n_p = rhs.size1_in(1), rhs.size1_in(2)
    x, t, h, p = ca.SX.sym("x", nx), ca.SX.sym("t"), ca.SX.sym("h"), ca.SX.sym("p", n_p)
    xx, tt = x, t
    for _ in range(m):
        k1 = rhs(tt, xx, p)
        k2 = rhs(tt + h / 2, xx + h / 2 * k1, p)
        k3 = rhs(tt + h / 2, xx + h / 2 * k2, p)
        k4 = rhs(tt + h, xx + h * k3, p)
        xx = xx + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        tt = tt + h
    return ca.Function("rk4_steps", [x, t, h, p], [ca.cse(xx)], ["x", "t", "h", "p"], ["xf"])


def _substeps(grid: np.ndarray, max_step: float) -> int:
    return max(1, int(math.ceil(float(np.max(np.diff(grid))) / max_step - 1e-9)))


def compiled_closed_loop(
    rhs: ca.Function,
    grid: Sequence[float] | np.ndarray,
    method: str = "cvodes",
    *,
    abstol: float = 1e-10,
    reltol: float = 1e-10,
    max_num_steps: int = 10_000,
    max_step: float = 2e-3,
    options: dict | None = None,
    flags: Sequence[str] = ("-O2",),
) -> ca.Function:
    """Integrator of ``x' = rhs(t, x, p)`` on ``grid``, compiled: ``F(x0=, p=)["xf"]``.

    ``rhs`` is a ``casadi.Function (t, x[nx], p[np]) -> ode[nx]`` (e.g. the simulator's
    closed loop); ``xf`` is ``nx x len(grid)``, column k the state at ``grid[k]`` (column 0
    is ``x0``), like ``casadi.integrator(..., grid[0], grid)``.

    * ``method="cvodes"`` (or ``"idas"``): SUNDIALS (adaptive BDF; ``abstol``, ``reltol``,
      ``max_num_steps`` plus any ``options``) calling ``rhs`` and its Jacobian compiled to
      C. The result is a ``casadi.integrator``, so ``stats()`` reports nsteps etc. This is
      the one for :func:`wmr_sym.simulate`: same tolerances and answers as the VM.
    * ``method="rk4"``: classical RK4 with ``ceil(max(diff(grid)) / max_step)`` equal
      substeps per output interval, the whole time loop (``mapaccum``) compiled to C.
      Fixed step: ``max_step`` must resolve the fastest mode (RK4 is stable for
      ``|lambda| h < 2.78``; the paper loop has lambda = -1207 1/s, so h <= 2.3 ms).
      Tolerances are ignored. At h = 2 ms the paper run ends 9e-9 off, but the first
      0.05 s of the trajectory (the fast transient) are off by up to 3 rad/s in omega.

    Measured on the paper run (2001 output points, final-state accuracy 1e-6): cvodes at
    tol 1e-7 takes 1.7 ms, RK4 at 2 ms 3.2 ms, cvodes on the VM 1.8 ms: the SUNDIALS
    bookkeeping, not the right-hand side, dominates a single run (see wmr_sym.bench).

    Without a C compiler both run on the CasADi VM (one warning).
    """
    grid = np.asarray(grid, dtype=float).ravel()
    if grid.size < 2 or np.any(np.diff(grid) <= 0):
        raise ValueError("grid: need at least two strictly increasing times")
    nx, n_p = rhs.size1_in(1), rhs.size1_in(2)
    if method in ("cvodes", "idas"):
        crhs = compile_function(rhs, flags, derivatives=True)
        t, x, p = ca.MX.sym("t"), ca.MX.sym("x", nx), ca.MX.sym("p", n_p)
        dae = {"t": t, "x": x, "p": p, "ode": crhs(t, x, p)}
        opts = {
            "abstol": float(abstol),
            "reltol": float(reltol),
            "max_num_steps": int(max_num_steps),
            "show_eval_warnings": False,
            "disable_internal_warnings": True,
            **(options or {}),
        }
        return ca.integrator(f"closed_loop_{method}", method, dae, grid[0], grid.tolist(), opts)
    if method == "rk4":
        m = _substeps(grid, max_step)
        step = rk4_steps(rhs, m)
        n = grid.size - 1
        traj = step.mapaccum("rk4_traj", n)
        x0, p = ca.MX.sym("x0", nx), ca.MX.sym("p", n_p)
        t_k = ca.DM(grid[:-1]).T
        h_k = ca.DM(np.diff(grid) / m).T
        xs = traj(x0, t_k, h_k, p)
        F = ca.Function("closed_loop_rk4", [x0, p], [ca.horzcat(x0, xs)], ["x0", "p"], ["xf"])
        return compile_function(F, flags)
    raise ValueError(f"method = {method!r}: expected one of {', '.join(METHODS)}")
