"""CasADi functions compiled to native code by the system C compiler, cached on disk.

:func:`compile_function` turns any ``casadi.Function`` into an equivalent one that runs
compiled C: CasADi writes the C source, the system compiler (``$CC``, else ``gcc`` or
``cc`` on ``PATH``) builds a shared library, and :func:`casadi.external` loads it. The
library is cached in :func:`cache_dir` under the sha256 of (the serialized function,
compiler path and version, flags, CasADi version), so only the first use compiles; later
processes load it in milliseconds without generating any C. :func:`compile_library`
does the same for several functions in one library, keyed by a caller's *recipe* (the
serialized ingredients), so a warm cache is loaded without even building the functions.
Without a compiler the VM functions are returned unchanged, after one warning per
process.

:func:`compiled_closed_loop` builds the integrator of a closed-loop ODE
``rhs(t, x, p) -> ode`` on an output grid, either CVODES calling the compiled
right-hand side (and its compiled Jacobian) or a fully compiled fixed-step RK4.
"""

from __future__ import annotations

import hashlib
import math
import os
import threading
import warnings
from collections.abc import Callable, Sequence
from functools import cache
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

__all__ = [
    "CompileError",
    "CompilerNotFoundWarning",
    "CorruptCacheWarning",
    "cache_dir",
    "compile_function",
    "DEFAULT_FLAGS",
    "build_library",
    "c_function",
    "compile_library",
    "work_sizes",
    "compiled_closed_loop",
    "compiler",
    "rk4_steps",
]

METHODS = ("cvodes", "idas", "rk4")


class CompilerNotFoundWarning(RuntimeWarning):
    """No C compiler: the CasADi virtual machine runs instead (correct, but slower)."""


class CorruptCacheWarning(RuntimeWarning):
    """A cached library did not match its recorded sha256 (truncated, emptied, damaged) or
    did not load: it was deleted and built again."""


class CompileError(RuntimeError):
    """The system compiler refused the generated C (the message holds its stderr)."""


_lock = threading.Lock()
_loaded: dict[str, list[ca.Function]] = {}  # library path -> its loaded externals
_warned = False


def cache_dir() -> Path:
    """Where compiled libraries live (created): ``$WMR_SYM_CACHE``, else ``~/.cache/wmr-sym``.

    (``$XDG_CACHE_HOME/wmr-sym`` when XDG_CACHE_HOME is set.)
    """
    from wmr_sym.model.checks import cache_folder  # created; a file or unwritable place: one line

    env = os.environ.get("WMR_SYM_CACHE")
    if env:
        return cache_folder(Path(env).expanduser())
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return cache_folder(base / "wmr-sym")


@cache
def _compiler_version(path: str) -> str | None:
    """``path --version``, remembered on disk per (path, size, mtime): no subprocess per process."""
    import json

    try:
        st = os.stat(path)
        stamp = f"{path}:{st.st_size}:{st.st_mtime_ns}"
    except OSError:
        return None
    memo = cache_dir() / "compilers.json"
    try:
        known = json.loads(memo.read_text())
    except (OSError, ValueError):
        known = {}
    if isinstance(known, dict) and isinstance(known.get(stamp), str):
        return known[stamp]
    try:
        import subprocess  # here: its import is a tenth of a first simulate() call

        out = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    version = out.stdout.strip()
    try:
        memo.parent.mkdir(parents=True, exist_ok=True)
        tmp = memo.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps({**known, stamp: version}) if isinstance(known, dict) else "{}")
        os.replace(tmp, memo)
    except OSError:
        pass  # an unwritable cache only costs the subprocess next time
    return version


def _which(cmd: str) -> str | None:
    """``shutil.which`` without importing shutil on POSIX (it pulls in bz2, lzma and zlib:
    a tenth of a first simulate() call)."""
    if os.name != "posix":
        import shutil

        return shutil.which(cmd)
    if os.sep in cmd:
        return cmd if os.path.isfile(cmd) and os.access(cmd, os.X_OK) else None
    for folder in os.environ.get("PATH", os.defpath).split(os.pathsep):
        path = os.path.join(folder or os.curdir, cmd)
        if os.path.isfile(path) and os.access(path, os.X_OK):
            return path
    return None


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
        path = _which(cand)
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
        f"wmr_sym.integrate.compiled: {why}; running on the CasADi virtual machine instead "
        "(same results, slower). Install a C compiler or set CC to compile.",
        CompilerNotFoundWarning,
        stacklevel=3,
    )


def c_source(fns: ca.Function | Sequence[ca.Function], derivatives: bool = False) -> str:
    """The C source CasADi generates for ``fns`` (and their Jacobians when ``derivatives``)."""
    fns = [fns] if isinstance(fns, ca.Function) else list(fns)
    cg = ca.CodeGenerator(f"{fns[0].name()}.c", {"with_header": False})
    for f in fns:
        cg.add(f)
        if derivatives:
            cg.add(f.jacobian())  # named jac_<name>: casadi.external finds it by that name
    return cg.dump()


DEFAULT_FLAGS = (
    "-O2",
    "-march=native",
    "-ffp-contract=off",
    "-fno-tree-slp-vectorize",
    "-fno-semantic-interposition",
)
_OPTIONAL_FLAGS = ("-march=native", "-fno-semantic-interposition")  # dropped if refused
"""The compiler flags of every compiled function unless a caller gives its own. The
libraries are built on the machine that runs them, so they target its CPU
(``-march=native``: 7-15 % less time per RODAS4 step and per batch run, interleaved in one
process on this project's 2-core test machine); ``-ffp-contract=off`` keeps IEEE
arithmetic without fused multiply-adds, so compiled results stay bit-identical to CasADi's
VM and to ``-O2``; ``-fno-tree-slp-vectorize`` because GCC 12's SLP vectorizer fuses
an add/sub pair into ``vfmsubadd`` even under ``-ffp-contract=off`` (found in the paper
loop's ``[e; tau]`` and in batch libraries: the final e of the figure8 run 1e-22 off the
VM's; no measurable cost). ``-fno-semantic-interposition`` lets the compiler inline CasADi's
helpers (``casadi_sq``, ``casadi_fmax``, ...) and a library's functions into its own C
loops instead of calling them through the PLT, twenty calls per evaluation of the paper
loop's outputs (the same IEEE operations, so the same doubles; measured interleaved on
the loaded 2-core machine: a batch run 0.44 -> 0.38-0.40 ms of CPU, summary()'s pass
~12 % less). A compiler that refuses ``-march=native`` or ``-fno-semantic-interposition``
gets the same build without them. The cache key holds the CPU (:func:`_host_cpu`): a cache shared by different machines
never hands one the other's instructions."""


@cache
def _host_cpu() -> str:
    """The CPU model and feature flags (Linux: /proc/cpuinfo), else the platform's names."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            keep = {}
            for line in fh:
                name, _, value = line.partition(":")
                name = name.strip()
                if name in ("model name", "flags", "Features", "CPU part") and name not in keep:
                    keep[name] = value.strip()
                if not line.strip() and keep:  # the first processor is enough
                    break
        if keep:
            return "\0".join(f"{k}={v}" for k, v in sorted(keep.items()))
    except OSError:
        pass
    import platform

    return f"{platform.machine()}\0{platform.processor()}"


def _key(recipe: str, cc: tuple[str, str], flags: Sequence[str]) -> str:
    h = hashlib.sha256()
    cpu = _host_cpu() if any(f.startswith(("-march=native", "-mcpu=native")) for f in flags) else ""
    for part in (recipe, cc[0], cc[1], "\0".join(flags), ca.__version__, cpu):
        h.update(part.encode())
        h.update(b"\0\0")
    return h.hexdigest()


def compile_function(
    f: ca.Function,
    flags: Sequence[str] = DEFAULT_FLAGS,
    *,
    derivatives: bool = False,
    verbose: bool = False,
) -> ca.Function:
    """``f`` as compiled native code (a ``casadi.external``), or ``f`` itself without a compiler.

    ``flags`` go to the compiler (``-fPIC -shared`` and ``-lm`` are always added).
    ``derivatives=True`` also compiles ``f.jacobian()``, which CVODES/IDAS need when
    they integrate an ODE calling the result. The shared library is cached in
    :func:`cache_dir` keyed by the sha256 of (serialized ``f``, ``derivatives``, compiler
    path + version, flags); the first call compiles, every later one (in any process)
    loads the cached file.
    """
    recipe = f"function derivatives={derivatives}\0{f.serialize()}"
    return compile_library(
        f.name(), recipe, lambda: [f], flags, derivatives=derivatives, verbose=verbose
    )[0]


def compile_library(
    name: str,
    recipe: str,
    build: Callable[[], Sequence[ca.Function]],
    flags: Sequence[str] = DEFAULT_FLAGS,
    *,
    derivatives: bool = False,
    verbose: bool = False,
    names: Sequence[str] | None = None,
    patch: Callable[[str, Sequence[ca.Function]], str] | None = None,
) -> list[ca.Function]:
    """The functions ``build()`` returns, compiled into one cached library.

    ``recipe`` identifies them (e.g. the serialized right-hand side they are made from
    plus the method): it is hashed with the compiler and flags into the cache key, and
    ``build`` is called only when the library is not cached yet. ``names`` are the
    functions' names (needed to load a cached library without calling ``build``).
    ``patch(source, functions)`` rewrites or extends the generated C of the built
    functions before it is compiled (its effect belongs in ``recipe``).
    Without a compiler, ``build()`` itself is returned (one warning per process).
    :func:`build_library` also returns the library's file.
    """
    return build_library(
        name,
        recipe,
        build,
        flags,
        derivatives=derivatives,
        verbose=verbose,
        names=names,
        patch=patch,
    )[0]


def build_library(
    name: str,
    recipe: str,
    build: Callable[[], Sequence[ca.Function]],
    flags: Sequence[str] = DEFAULT_FLAGS,
    *,
    derivatives: bool = False,
    verbose: bool = False,
    names: Sequence[str] | None = None,
    patch: Callable[[str, Sequence[ca.Function]], str] | None = None,
) -> tuple[list[ca.Function], Path | None]:
    """:func:`compile_library`, and the library's file (None without a compiler: then the
    functions are ``build()``'s, on the VM). For callers that load more of the library
    than CasADi functions (e.g. a C driver appended by ``patch``)."""
    cc = compiler()
    if cc is None:
        _warn_no_compiler()
        return list(build()), None
    flags = tuple(str(x) for x in flags)
    lib = cache_dir() / f"{name}-{_key(recipe, cc, flags)[:24]}.so"
    with _lock:
        loaded = _loaded.get(str(lib))
        if loaded is not None:
            return list(loaded), lib
        damage = _check_entry(lib)
        fns: Sequence[ca.Function] | None = None
        for attempt in (0, 1):
            if damage is not None:
                _drop_entry(lib, damage)
            if names is None or not lib.is_file():
                fns = list(build()) if fns is None else fns
                names = [f.name() for f in fns]
            if not lib.is_file():
                assert fns is not None
                source = c_source(fns, derivatives)
                _build(patch(source, fns) if patch else source, lib, cc[0], flags, verbose)
            try:
                out = [ca.external(n, str(lib)) for n in names]
                break
            except RuntimeError as err:  # matched its checksum yet does not load
                if attempt:
                    raise
                damage = f"it does not load ({' '.join(str(err).split())[:200]})"
        _loaded[str(lib)] = out
        return list(out), lib


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _stamp(lib: Path) -> Path:
    """The file beside a cached library holding its sha256 (written after it, atomically)."""
    return lib.with_name(lib.name + ".sha256")


def _check_entry(lib: Path) -> str | None:
    """Why the cached library ``lib`` must not be loaded (None: absent, or it matches its
    recorded sha256). A truncated library would crash the process in dlopen (SIGBUS), so
    its bytes are checked before it is loaded. An entry without a record (written before
    records existed, or by a build interrupted between library and record) is rebuilt
    silently."""
    if not lib.exists():
        return None
    try:
        recorded = _stamp(lib).read_text().strip()
    except OSError:
        recorded = None
    try:
        actual, size = _digest(lib), lib.stat().st_size
    except OSError as exc:
        return f"it cannot be read ({exc.strerror or exc})"
    if recorded is None:
        return ""  # no record: rebuild, without a warning
    if recorded != actual:
        return f"its sha256 does not match the one recorded when it was built ({size} bytes)"
    return None


def _drop_entry(lib: Path, why: str) -> None:
    """Delete a damaged cache entry (one warning naming it and why; none for a bare rebuild)."""
    if why:
        warnings.warn(
            f"corrupt cache entry {lib}: {why}; deleted and rebuilt",
            CorruptCacheWarning,
            stacklevel=4,
        )
    for path in (lib, _stamp(lib)):
        try:
            path.unlink()
        except FileNotFoundError:
            pass


def work_sizes(*fns: ca.Function) -> dict[str, int]:
    """The largest work vectors of ``fns`` (each at least 1, a valid C array length), for
    hand-written C that calls their generated code: sz_arg, sz_res, sz_iw, sz_w."""
    return {
        "sz_arg": max(1, *(f.sz_arg() for f in fns)),
        "sz_res": max(1, *(f.sz_res() for f in fns)),
        "sz_iw": max(1, *(f.sz_iw() for f in fns)),
        "sz_w": max(1, *(f.sz_w() for f in fns)),
    }


def c_function(lib: Path, name: str, argtypes: Sequence[Any]) -> tuple[Any, Any]:
    """``(library, function)``: the C function ``name`` of a built library through ctypes,
    returning int (keep the library object alive as long as the function is used)."""
    import ctypes

    loaded = ctypes.CDLL(str(lib))
    fn = getattr(loaded, name)
    fn.argtypes = list(argtypes)
    fn.restype = ctypes.c_int
    return loaded, fn


def _build(source: str, lib: Path, cc: str, flags: Sequence[str], verbose: bool) -> None:
    lib.parent.mkdir(parents=True, exist_ok=True)
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory(prefix="build-", dir=lib.parent) as tmp:
        src = Path(tmp) / (lib.stem + ".c")
        src.write_text(source)
        out = Path(tmp) / lib.name
        libs = [f for f in flags if f.startswith("-l")]  # after the source: linked as needed
        opts = [f for f in flags if not f.startswith("-l")]
        cmd = [cc, *opts, "-fPIC", "-shared", str(src), "-o", str(out), *libs, "-lm"]
        if verbose:
            print(" ".join(cmd))
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0 and any(c in _OPTIONAL_FLAGS for c in cmd):  # a compiler
            cmd = [c for c in cmd if c not in _OPTIONAL_FLAGS]  # without them: the same build
            res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise CompileError(
                f"compiling {lib.stem} failed ({' '.join(cmd)}):\n{res.stderr.strip()[-4000:]}"
            )
        stamp = Path(tmp) / "stamp"
        stamp.write_text(_digest(out) + "\n")
        # atomic renames: concurrent processes never see a partial library or record
        os.replace(out, lib)
        os.replace(stamp, _stamp(lib))


# --------------------------------------------------------------------------------------
# Closed-loop integrators
# --------------------------------------------------------------------------------------
def rk4_steps(rhs: ca.Function, m: int) -> ca.Function:
    """``step(x, t, h, p) -> x(t + m h)``: m classical RK4 steps of size h, inlined in SX."""
    from wmr_sym.loop.closed_loop import rk4_step

    nx, n_p = rhs.size1_in(1), rhs.size1_in(2)
    x, t, h, p = ca.SX.sym("x", nx), ca.SX.sym("t"), ca.SX.sym("h"), ca.SX.sym("p", n_p)
    xx = x
    for i in range(m):
        xx = rk4_step(rhs, t + i * h, xx, h, p)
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
    max_num_steps: int = 10_000,  # = wmr_sym.loop.closed_loop.MAX_NUM_STEPS, the SUNDIALS default
    max_step: float = 2e-3,
    options: dict | None = None,
    flags: Sequence[str] = DEFAULT_FLAGS,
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

    :func:`wmr_sym.simulate` and :mod:`wmr_sym.run.batch` use the compiled RODAS4 of
    :mod:`wmr_sym.integrate.rosenbrock` instead; these two remain for comparison (see wmr_sym.app.bench).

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
        from wmr_sym.loop.closed_loop import cvodes_options

        opts = cvodes_options(abstol, reltol, max_num_steps, **(options or {}))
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
