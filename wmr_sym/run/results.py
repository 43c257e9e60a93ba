"""The result of a run, :class:`SimResult`: the trajectory on the output grid, its summary
metrics, and its conveniences (a one-line repr, CSV and JSON, a pandas DataFrame, the
standard panels as a figure by :mod:`wmr_sym.run.plots`)."""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from wmr_sym.loop.closed_loop import STATE_NAMES
from wmr_sym.model.checks import (
    OutputError,
    atomic_output,
    positive_number,
    writable_file,
    write_text,
)
from wmr_sym.run.outcome import classify_trajectory, classify_windows

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["SimResult", "plot", "summary_repr", "to_dataframe"]


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


@dataclass
class SimResult:
    """A closed-loop trajectory on the output grid (time along the first axis).

    Units: m, rad, m/s, rad/s, N m. ``e`` is the Kanayama error (12) of the tracked point
    (raw phi~ = phi_r - phi, not wrapped); the summary metrics wrap phi~ into (-pi, pi].
    """

    t: np.ndarray  # (N,) s
    state: np.ndarray  # (N, 5) [x, y, phi, v, omega] of C_c
    q: np.ndarray  # (N, 3) pose of C_c
    V: np.ndarray  # (N, 2) [v, omega]
    q_p: np.ndarray  # (N, 3) pose of the tracked point (C_c or C_0)
    q_r: np.ndarray  # (N, 3) reference pose
    V_r: np.ndarray  # (N, 2) reference velocities
    Vdot_r: np.ndarray  # (N, 2)
    e: np.ndarray  # (N, 3) [x~, y~, phi~]
    V_c: np.ndarray  # (N, 2) kinematic (velocity) command
    z: np.ndarray  # (N, 2) V - V_c
    tau: np.ndarray  # (N, 2) applied torques [tau_r, tau_l] (after saturation)
    tau_cmd: np.ndarray  # (N, 2) commanded torques (before saturation)
    wheel_speeds: np.ndarray  # (N, 2) [omega_R, omega_L], rad/s
    W: np.ndarray  # (N,) eq. (15) with k_y
    Vz: np.ndarray  # (N,) eq. (20), 1/2 z^T Mbar z with the plant's Mbar
    Wc: np.ndarray  # (N,) W + Vz
    constraint: np.ndarray  # (N,) A(q) qdot along the trajectory
    settings: dict[str, Any] = field(default_factory=dict)
    #: wall-clock seconds of the run's phases (not part of summary/to_dict: not reproducible)
    timing: dict[str, float] = field(default_factory=dict, repr=False)

    @classmethod
    def lazy(
        cls,
        t: np.ndarray,
        fill,
        settings: dict,
        timing: dict,
        final: np.ndarray | None = None,
        fill_states=None,
        reductions=None,
    ) -> SimResult:
        """A result whose series are computed together by ``fill()`` on first access
        (``final``: the state at t_final, when known without them; ``fill_states``: the
        state series alone, cheaper, for a first access to one of them; ``reductions()``:
        what :meth:`summary` needs of e and tau, computed without the series, or None, see
        :func:`wmr_sym.integrate.rosenbrock.grid_reductions`: the same doubles as from the
        series)."""
        res = object.__new__(cls)
        res.__dict__.update(t=t, settings=settings, timing=timing, _fill=fill)
        if fill_states is not None:
            res.__dict__["_fill_states"] = fill_states
        if reductions is not None:
            res.__dict__["_reductions"] = reductions
        if final is not None:
            res.__dict__["_final"] = np.asarray(final, dtype=float)
        return res

    def __getattr__(self, name: str) -> Any:
        fill = self.__dict__.get("_fill")
        if fill is None or name not in _SERIES_FIELDS:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        fill_states = self.__dict__.pop("_fill_states", None)
        if fill_states is not None and name in _STATE_FIELDS:
            self.__dict__.update(fill_states())
            return self.__dict__[name]
        # every series; state series read before keep their arrays (the values are equal)
        self.__dict__.update({k: v for k, v in fill().items() if k not in self.__dict__})
        self.__dict__["_fill"] = None
        return self.__dict__[name]

    def __getstate__(self) -> dict[str, Any]:
        for name in _SERIES_FIELDS:
            getattr(self, name)
        private = ("_fill", "_final", "_wrapped", "_reductions")
        return {k: v for k, v in self.__dict__.items() if k not in private}

    def final_state(self) -> np.ndarray:
        """[x, y, phi, v, omega] at t_final."""
        if self.__dict__.get("_fill") is not None and "_final" in self.__dict__:
            return self.__dict__["_final"][:5].copy()  # known without the series
        return self.state[-1].copy()

    def _reduced(self) -> dict[str, np.ndarray] | None:
        """The summary's reductions while the series are not computed (None: use them)."""
        if self.__dict__.get("_fill") is None:
            return None
        red = self.__dict__.get("_reductions")
        if callable(red):
            red = self.__dict__["_reductions"] = red()  # None: not finite, the series decide
        return red

    def _e_wrapped(self) -> np.ndarray:
        """e with phi~ wrapped into (-pi, pi] (computed once per e array; read-only)."""
        e = self.e
        cached = self.__dict__.get("_wrapped")
        if cached is not None and cached[0] is e:
            return cached[1]
        w = np.array(e, dtype=float, copy=True)
        w[:, 2] = _wrap(w[:, 2])
        w.flags.writeable = False
        self.__dict__["_wrapped"] = (e, w)
        return w

    def final_error(self) -> np.ndarray:
        """[x~, y~, phi~] at t_final (phi~ wrapped into (-pi, pi])."""
        red = self._reduced()
        return red["e_final"].copy() if red is not None else self._e_wrapped()[-1].copy()

    def rms_error(self) -> np.ndarray:
        """Root mean square of [x~, y~, phi~] over the output grid (phi~ wrapped)."""
        red = self._reduced()
        if red is not None:  # np.mean's sum in time order, divided by the count
            return np.sqrt(red["sq"] / len(self.t))
        return np.sqrt(np.mean(self._e_wrapped() ** 2, axis=0))

    def peak_torque(self) -> np.ndarray:
        """max |tau| per wheel [right, left] of the applied torque, N m."""
        # each wheel's column contiguous: numpy's max along a long row is ~7x faster than
        # down the columns of an (N, 2) array (the same maxima: max is exact)
        red = self._reduced()
        if red is not None:
            return red["peak"].copy()
        return np.abs(np.ascontiguousarray(self.tau.T)).max(axis=1)

    def converged(self, tol: float = 1e-3) -> bool:
        """Whether every component of the final tracking error is below ``tol`` (> 0)."""
        tol = positive_number(tol, "tol")  # NaN is not below it, as in numpy
        return all(abs(v) < tol for v in self.final_error().tolist())

    def outcome(self, tol: float = 1e-3) -> dict[str, Any]:
        """The run's outcome class from its trajectory (:func:`wmr_sym.run.outcome.classify`
        on the output grid: converged, offset, limit_cycle, slow, diverged) and the
        quantities it reports (offset_m/_rad, amplitude_m/_rad, decay_rate, time_constant;
        NaN where the class reports none)."""
        tol = positive_number(tol, "tol")
        red = self._reduced()
        if red is not None:
            return classify_windows(red["wmax"], red["wmin"], self.t[-1], red["e_final"], tol)
        return classify_trajectory(self.t, self._e_wrapped(), tol)

    def limit_warnings(self) -> list[str]:
        """One line per limit of the plant robot the run exceeded (its [limits], or the
        traction its weight gives; none for the paper's robot): :mod:`wmr_sym.run.limits`."""
        from wmr_sym.run.limits import limit_warnings

        def peak_wheel_speed() -> float:  # the series, only when the robot has the limit
            speeds = np.asarray(self.wheel_speeds, dtype=float)
            return float(np.nanmax(np.abs(speeds))) if speeds.size else 0.0

        return limit_warnings(self.settings, self.peak_torque, peak_wheel_speed)

    def summary(self, tol: float = 1e-3) -> dict[str, Any]:
        """The figures `wmr-sym simulate --json` writes (NaN quantities as null); a run that
        exceeds its robot's limits adds ``warnings`` (:meth:`limit_warnings`)."""
        cls = self.outcome(tol)
        warnings = self.limit_warnings()
        out = {
            "final_state": self.final_state().tolist(),
            "final_error": self.final_error().tolist(),
            "rms_error": self.rms_error().tolist(),
            "peak_torque": self.peak_torque().tolist(),
            "converged": self.converged(tol),
            "converged_tol": tol,
            "outcome": {
                k: (None if isinstance(v, float) and v != v else v) for k, v in cls.items()
            },
            "traction": self.traction(),
            "settings": self.settings,
        }
        if warnings:
            out["warnings"] = warnings
        return out

    def traction(self) -> dict[str, Any] | None:
        """The largest ratio of wheel force |tau| / r to mu N over the run and the loads
        it used (:func:`wmr_sym.run.traction.traction_summary`; None without ``mu``)."""
        if "mu" not in self.settings:
            return None
        from wmr_sym.run.traction import traction_summary

        return traction_summary(self.settings, self.peak_torque())

    _SERIES = (
        ("state", STATE_NAMES),
        ("q_p", ("x_p", "y_p", "phi_p")),
        ("q_r", ("x_r", "y_r", "phi_r")),
        ("V_r", ("v_r", "omega_r")),
        ("Vdot_r", ("vdot_r", "omegadot_r")),
        ("e", ("e_x", "e_y", "e_phi")),
        ("V_c", ("v_c", "omega_c")),
        ("z", ("z_v", "z_omega")),
        ("tau", ("tau_r", "tau_l")),
        ("tau_cmd", ("tau_cmd_r", "tau_cmd_l")),
        ("wheel_speeds", ("omega_R", "omega_L")),
        ("W", ("W",)),
        ("Vz", ("Vz",)),
        ("Wc", ("Wc",)),
        ("constraint", ("constraint",)),
    )

    def columns(self) -> dict[str, np.ndarray]:
        """Every series as named 1-D columns (the CSV layout)."""
        cols = {"t": self.t}
        for attr, names in self._SERIES:
            arr = np.asarray(getattr(self, attr)).reshape(len(self.t), -1)
            cols.update({n: arr[:, i] for i, n in enumerate(names)})
        return cols

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable: the summary plus every series as lists."""
        out = self.summary()
        out["series"] = {k: v.tolist() for k, v in self.columns().items()}
        return out

    def to_json(self, path: str | Path | None = None) -> str:
        text = json.dumps(self.to_dict(), indent=2)
        if path is not None:
            write_text(path, text + "\n")  # atomic; its folder must exist
        return text

    def to_csv(self, path: str | Path | None = None) -> str:
        """The trajectory as CSV (header line, full double precision); written if ``path``."""
        cols = self.columns()
        buf = io.StringIO()
        import csv

        w = csv.writer(buf, lineterminator="\n")
        w.writerow(cols)
        for row in zip(*cols.values(), strict=True):
            w.writerow([repr(float(v)) for v in row])
        text = buf.getvalue()
        if path is not None:
            write_text(path, text)  # atomic; its folder must exist
        return text

    # conveniences: a one-line repr, pandas, the standard panels
    def __repr__(self) -> str:
        return summary_repr(self)

    def to_dataframe(self):
        """Every series as a ``pandas.DataFrame`` indexed by t (needs the pandas extra)."""
        return to_dataframe(self)

    def plot(self, path: str | Path | None = None):
        """The standard panels (path, errors linear and log, V, torques, Lyapunov) as a
        matplotlib Figure; saved to ``path`` when given, in its extension's format (PNG,
        PDF, SVG, ...; PNG without one; an unknown one is a one-line OutputError)."""
        return plot(self, path)


_SERIES_FIELDS = frozenset(
    f for f in SimResult.__dataclass_fields__ if f not in ("t", "settings", "timing")
)


def state_series(X: np.ndarray) -> dict[str, np.ndarray]:
    """SimResult's state series from the closed loop's states on the grid (rows)."""
    return {"state": X[:, :5], "q": X[:, 0:3], "V": X[:, 3:5], "q_r": X[:, 5:8]}


_STATE_FIELDS = frozenset(state_series(np.zeros((1, 8))))


def _vec(values: Any, digits: int = 3) -> str:
    return "[" + ", ".join(f"{float(v):.{digits}g}" for v in np.ravel(values)) + "]"


def summary_repr(res: SimResult) -> str:
    """``SimResult(paper: kanayama law at com, t = 0..20 s in 2001 points, ...)``, one line."""
    s = res.settings
    n = len(res.t)
    span = f"t = {res.t[0]:g}..{res.t[-1]:g} s in {n} points" if n else "empty"
    if not n:
        return f"SimResult({span})"
    return (
        f"SimResult({s.get('scenario', '?')}: {s.get('variant', '?')} law at "
        f"{s.get('point', '?')}, {span}; final e [x~, y~, phi~] = {_vec(res.final_error())}, "
        f"peak |tau| = {_vec(res.peak_torque())} N m, converged(1e-3) = {res.converged()}"
        f"{_traction_note(res)})"
    )


def _traction_note(res: SimResult) -> str:
    """``; wheels slip: traction 272 x mu N`` when a wheel's force exceeds mu N."""
    tr = res.traction()
    if not tr or not tr["max_ratio"] > 1:
        return ""
    return f"; wheels slip: traction {tr['max_ratio']:.3g} x mu N"


def to_dataframe(res: SimResult):
    """Every series as a ``pandas.DataFrame`` indexed by t (the CSV columns); needs pandas."""
    try:
        import pandas as pd
    except ImportError:
        raise ImportError(
            "SimResult.to_dataframe needs pandas: pip install 'wmr-sym[dataframe]' "
            "(or use res.columns(), a dict of numpy arrays)"
        ) from None
    cols = res.columns()
    t = cols.pop("t")
    df = pd.DataFrame(cols, index=pd.Index(t, name="t"))
    df.attrs["settings"] = res.settings
    return df


def figure_format(path: str | Path, what: str = "path") -> str:
    """The image format of ``path`` by its extension (none: PNG), one matplotlib writes;
    an OutputError line listing the supported extensions otherwise, before any drawing."""
    from matplotlib.backend_bases import FigureCanvasBase

    ext = Path(path).suffix.lower().lstrip(".")
    known = FigureCanvasBase.get_supported_filetypes()
    if ext and ext not in known:
        raise OutputError(
            f"{what} {path}: unknown image format .{ext}; supported: "
            + ", ".join(f".{k}" for k in sorted(known))
        )
    return ext or "png"


def plot(res: SimResult, path: str | Path | None = None) -> Figure:
    """The standard panels of one run in one figure; saved to ``path`` when given, in the
    format of its extension (PNG without one; an unknown extension is a one-line
    OutputError naming the supported ones, raised before the drawing)."""
    from wmr_sym.run.plots import overview

    if path is not None:
        fmt = figure_format(path)
        writable_file(path, "path")
    fig = overview(res)
    if path is not None:
        with atomic_output(path) as tmp:
            fig.savefig(tmp, dpi=110, format=fmt)
    return fig
