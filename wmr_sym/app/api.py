"""The Python API of the command line: ``simulate``, ``sweep`` and ``study`` with a keyword
for every option of ``wmr-sym simulate``, ``sweep`` and ``study`` (``tests/test_api_parity.py``
walks the parser).

A robot is named as on the command line (``--robot``): a built-in (``wmr_sym.robots()``), a
folder written by ``wmr-sym derive --robot``, a robot file (``.toml``, derived on first use
and cached) or a URDF (``.urdf``, imported by ``derive/model/urdf.py`` with its defaults, then
derived and cached). :func:`robot_spec` turns the name into what
:meth:`~wmr_sym.loop.scenario.Scenario.with_robots` takes, for the CLI and the API alike:
one code path. Files need the derive package (SymPy), reached through
:mod:`wmr_sym.app.tools` only.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from wmr_sym.loop.car import CarLoopError
from wmr_sym.loop.errors import ScenarioError
from wmr_sym.loop.scenario import Scenario
from wmr_sym.run.car import CarResult
from wmr_sym.run.results import SimResult
from wmr_sym.run.sim import DEFAULT_ACCURACY, prepare
from wmr_sym.run.sim import simulate as _simulate_ideal

#: the plants ``simulate(plant=...)`` / ``--plant`` can integrate
PLANTS = ("ideal", "mujoco")
ROBOT_FILES = (".toml", ".urdf")

__all__ = [
    "PLANTS",
    "car_folder",
    "closed_loop_function",
    "robot_spec",
    "run_scenario",
    "simulate",
    "study",
    "sweep",
    "with_robots",
]


class RobotSpecError(ScenarioError):
    """A robot file or URDF that cannot be read or derived (one line naming it)."""


def robot_spec(value: str | Path | None, flag: str = "robot =") -> str | None:
    """A robot name or folder for ``value``: a robot file (``.toml``) or a URDF (``.urdf``)
    is derived (once, into the derive cache) through the tool layer; built-in names and
    folders pass through (checked by ``Scenario.with_robots``). ``flag`` names the argument
    in the one-line error (``--robot`` on the command line)."""
    if value is None:
        return None
    text = str(value)
    if not text.lower().endswith(ROBOT_FILES):
        return text
    from wmr_sym.app import tools

    try:
        if text.lower().endswith(".urdf"):
            text = tools.urdf_robot_file(text)[0]
        return tools.robot_folder(text)
    except ImportError as exc:
        raise RobotSpecError(f"{flag} {value}: deriving a robot file needs SymPy ({exc})") from None
    except Exception as exc:
        if isinstance(exc, (tools.robot_file_error(), tools.urdf_error())):
            raise RobotSpecError(f"{flag} {value}: {exc}") from None
        raise


def car_folder(robot: str | Path | None, flag: str = "robot =") -> str | None:
    """The folder of ``robot`` when it runs the car-like loop (its manifest says so:
    :func:`wmr_sym.loop.car.loop_kind`), else None (a two-wheel robot, or a name the
    two-wheel path reports on). A wheel-list robot of another class is refused in one line."""
    if robot is None:
        return None
    from wmr_sym.loop.car import runs_car_loop

    folder = robot_spec(robot, flag)
    try:
        car = runs_car_loop(folder)  # not a robot folder: False, the two-wheel path says so
    except CarLoopError as exc:  # named as the user gave it, not as the derived folder
        raise CarLoopError(f"{flag} {robot}: {str(exc).split(': ', 1)[-1]}") from None
    return folder if car else None


def with_robots(
    sc: Scenario, robot: str | Path | None = None, plant_robot: str | Path | None = None
) -> Scenario:
    """``sc`` on ``robot`` (the controller's model and the plant) and/or ``plant_robot``
    (the plant only), each a name, folder, robot file or URDF (:func:`robot_spec`)."""
    if robot is None and plant_robot is None:
        return sc
    return sc.with_robots(robot_spec(robot, "robot ="), robot_spec(plant_robot, "plant_robot ="))


def simulate(
    scenario: str | Path | Scenario = "paper",
    variant: str | None = None,
    point: str | None = None,
    backend: str = "vm",
    *,
    robot: str | Path | None = None,
    plant_robot: str | Path | None = None,
    plant: str = "ideal",
    traction: bool = False,
    validate: bool = True,
    accuracy: float = DEFAULT_ACCURACY,
    **overrides: Any,
) -> SimResult | CarResult:
    """Integrate the closed loop of a scenario; returns a :class:`SimResult` (what
    ``wmr-sym simulate`` runs).

    On a car-like (1,1) wheel-list robot (``robot=`` a folder written by ``wmr-sym derive
    --robot bicycle --out DIR``; its manifest's class picks the loop) the run is the car law
    along the scenario's reference as a path, a :class:`~wmr_sym.run.car.CarResult`
    (:mod:`wmr_sym.run.car`); its gains are ``car.k_e``, ``car.k_theta``, ``car.k_s``
    (``**{"car.k_s": 40}``), and the two-wheel options are refused in one line.

    Every run's ``summary()['traction']`` holds the largest ratio of commanded wheel force
    to mu N, and above 1 a one-line ``warning`` (also in the result's repr; ``wmr-sym
    simulate`` prints it on stderr); :func:`wmr_sym.run.sim.simulate` documents the rest.

    Parameters
    ----------
    scenario : str, Path or Scenario
        A built-in name (``'paper'``, ``'line'``, ``'figure8'``, ``'csv_path'``), a TOML
        path or a :class:`~wmr_sym.loop.scenario.Scenario`.
    variant : str, optional
        The control law (``'printed'``, ``'kanayama'``, ``'composite'``, ``'nmpc'``);
        default: the scenario's (``--variant``).
    point : str, optional
        The tracked point, ``'com'`` (C_c, as the paper) or ``'axle'`` (C_0); default: the
        scenario's (``--point``).
    backend : str
        ``'vm'`` (CasADi's virtual machine, the default) or ``'compiled'`` (the closed
        loop compiled to C, integrated by RODAS4; ``--backend``).
    robot : str or Path, optional
        Run on this robot (``--robot``): a built-in name (``'fareh_loaded'``), a derived
        folder, a robot file (``.toml``) or a URDF (``.urdf``); its parameters replace the
        scenario's ``[params]``. On another robot than the scenario's the gains are the
        robot file's ``[gains]`` or the scenario's with K scaled by the reduced mass matrix
        (the dynamic loop's rates kept), and the robot's ``[limits]`` become ``tau_max`` /
        ``wheel_speed_max``; keywords override both (:mod:`wmr_sym.loop.tuning`;
        ``settings['tuning']`` says what was done).
    plant_robot : str or Path, optional
        Simulate this robot instead while the controller keeps its own
        (``--plant-robot``): model mismatch.
    plant : str
        ``'ideal'`` (the default: the derived no-slip model (10)) or ``'mujoco'``
        (MuJoCo's contact dynamics of the robot's URDF, ``robot=PATH.urdf``, or, for any
        other robot, of primitive shapes built from its parameters; needs
        ``pip install "wmr-sym[mujoco]"``; :mod:`wmr_sym.run.mujoco_plant`).
    traction : bool
        ``True`` (``--traction``) clips the torques to the friction limit mu N r of the
        driven wheels (:mod:`wmr_sym.run.traction`), so the no-slip assumption of the
        model holds.
    validate : bool
        ``False`` lets settings through that the scenario rules refuse (tolerances above
        1e-3, ...).
    accuracy : float
        The largest accepted estimate of the final state's error of the compiled RODAS4
        run (steps are halved while the estimate is larger); default 1e-6.
    **overrides
        Any other keyword overrides a scenario field by name (``k_x=4``, ``tau_max=1``,
        ``**{'plant.m_c': 2.6}``; a robot's own parameters by bare name, e.g.
        ``m_p1=0.7``), after the robot is set (``--set NAME=VALUE``).
    """
    car = car_folder(robot, "robot =")
    if car is not None:  # a car-like (1,1) wheel-list robot: its own loop (wmr_sym.run.car)
        from wmr_sym.run.car import check_options, simulate_car, split_overrides

        check_options(
            variant=variant, point=point, backend=backend, plant=plant, traction=traction,
            plant_robot=plant_robot,
            accuracy=None if accuracy == DEFAULT_ACCURACY else accuracy,
        )  # fmt: skip
        fields, params, gains = split_overrides(overrides, car)
        sc = prepare(prepare(scenario, validate=validate), None, None, fields, validate)
        return simulate_car(sc, car, params, gains)
    sc = scenario
    if robot is not None or plant_robot is not None:
        sc = with_robots(prepare(scenario, validate=validate), robot, plant_robot)
    sc = prepare(sc, variant, point, overrides, validate)
    urdf = robot if robot is not None and str(robot).lower().endswith(".urdf") else None
    return run_scenario(
        sc, backend, plant=plant, traction=traction, urdf=urdf, plant_robot=plant_robot,
        validate=validate, accuracy=accuracy,
    )  # fmt: skip


def run_scenario(
    sc: Scenario,
    backend: str = "vm",
    *,
    plant: str = "ideal",
    traction: bool = False,
    urdf: str | Path | None = None,
    plant_robot: Any = None,
    validate: bool = True,
    accuracy: float = DEFAULT_ACCURACY,
) -> SimResult:
    """Run a prepared scenario (robots and overrides applied) on ``plant``, with the
    traction clip when ``traction``: what :func:`simulate` and ``wmr-sym simulate`` share.
    ``urdf``: the URDF the robot was imported from (its caster's position becomes
    ``sim.caster_behind`` when the scenario leaves it 0; the MuJoCo plant is built from it).
    A run whose wheel force exceeds mu N says so in ``summary()['traction']['warning']``
    and in its repr (the CLI prints it as a warning line)."""
    if plant not in PLANTS:
        raise ScenarioError(
            f"plant = {plant!r}: unknown plant; expected one of {', '.join(PLANTS)}"
        )
    if not isinstance(traction, bool):
        raise ScenarioError(f"traction = {traction!r}: must be True or False")
    if urdf is not None and float(sc.sim["caster_behind"]) == 0:
        behind = _urdf_caster_behind(urdf, sc)
        if behind > 0:
            sc = sc.with_overrides({"sim.caster_behind": behind})
    if traction:
        from wmr_sym.run.traction import traction_overrides

        sc = sc.with_overrides(traction_overrides(sc), "traction")
    if plant == "mujoco":
        from wmr_sym.run.mujoco_plant import simulate_mujoco

        model = _mujoco_model(urdf, plant_robot, sc)
        if urdf is None and model[1].caster_ahead < 0 and not float(sc.sim["caster_behind"]):
            # the ideal run's traction loads on the support the MuJoCo model stands on
            sc = sc.with_overrides({"sim.caster_behind": -model[1].caster_ahead}, "mujoco")
        ideal = _simulate_ideal(sc, backend=backend, validate=validate, accuracy=accuracy)
        res = simulate_mujoco(sc, ideal, *model)
    else:
        res = _simulate_ideal(sc, backend=backend, validate=validate, accuracy=accuracy)
    return res


def _urdf_caster_behind(urdf: str | Path, sc: Scenario) -> float:
    """How far the rearmost caster link of the URDF's import lies behind C_c (0: none),
    read off the imported robot file's payloads (data: ``tomllib``), which name the links
    in the importer's order (derive may combine them into one body afterwards)."""
    import tomllib

    from wmr_sym.app import tools

    path, report = tools.urdf_robot_file(str(urdf))
    with open(path, "rb") as fh:
        payloads = tomllib.load(fh).get("payload", [])
    if len(payloads) != len(report.payloads):
        return 0.0
    xs = [
        float(row.get("ahead", 0.0))
        for link, row in zip(report.payloads, payloads, strict=True)
        if link in report.casters
    ]
    return max(0.0, -min(xs)) if xs else 0.0


def _mujoco_model(urdf: str | Path | None, plant_robot: Any, sc: Scenario):
    """(source, report) the MuJoCo plant is built from: the URDF the robot was imported
    from and its import report, or else (a robot file, a built-in, a derived folder) the
    plant robot's parameters as primitive shapes
    (:func:`wmr_sym.run.mujoco_plant.robot_mjcf`, which is both)."""
    if urdf is not None:
        if plant_robot is not None:
            raise ScenarioError(
                f"plant_robot = {plant_robot!r}: with plant='mujoco' the plant is the URDF of "
                "robot=; give no plant_robot"
            )
        from wmr_sym.app import tools

        _, report = tools.urdf_robot_file(str(urdf))
        return Path(urdf).expanduser(), report
    from wmr_sym.model.loader import manifest
    from wmr_sym.run.mujoco_plant import robot_mjcf

    name = manifest(sc.plant_robot or sc.robot)["robot"]["name"]
    params = dict(zip(sc.plant_names, sc.p_plant, strict=True))
    built = robot_mjcf(name, params, float(sc.sim["caster_behind"]))
    return built, built


def sweep(
    spec: str | Path | Any,
    out: str | Path | None = None,
    scheduler: str | None = None,
    *,
    progress: bool = True,
    resume: bool = False,
    yes: bool = False,
    robot: str | Path | None = None,
    plant_robot: str | Path | None = None,
):
    """Run a sweep spec (``wmr-sym sweep``; :func:`wmr_sym.run.sweep.run_sweep`).

    Parameters
    ----------
    spec : str, Path or SweepSpec
        A built-in spec name (``'sweep_paper_mc'``), a TOML path or a loaded spec.
    out : str or Path, optional
        The output file (``.parquet`` or ``.csv``): written, and its path returned;
        without it the whole ``pyarrow.Table`` is returned (small sweeps).
    scheduler : str, optional
        None runs here on all cores; ``'local'`` starts a two-worker Dask LocalCluster;
        any other string is a Dask scheduler address (``tcp://host:8786``).
    progress : bool
        A progress bar on stderr.
    resume : bool
        Keep the chunks an interrupted run of the same spec finished (``--resume``).
    yes : bool
        Run a sweep above 1e7 runs or an estimated hour, refused otherwise (``--yes``).
    robot : str or Path, optional
        Replace the spec's robot (a name, a derived folder, a robot file or a URDF).
    plant_robot : str or Path, optional
        Replace the spec's plant robot, as ``robot``.
    """
    from dataclasses import replace

    from wmr_sym.run.sweep import SweepSpec, load_spec, run_sweep

    if robot is not None or plant_robot is not None:
        spec = spec if isinstance(spec, SweepSpec) else load_spec(spec)
        changes: Mapping[str, Any] = {
            k: robot_spec(v, f"{k} =")
            for k, v in (("robot", robot), ("plant_robot", plant_robot))
            if v is not None
        }
        spec = replace(spec, **changes)
    return run_sweep(spec, out, scheduler, progress=progress, resume=resume, yes=yes)


def study(
    name: str,
    out: str | Path,
    small: bool = False,
    scheduler: str | None = None,
    *,
    progress: bool = False,
    quiet: bool = True,
    yes: bool = False,
    robot: str | Path | None = None,
    plant_robot: str | Path | None = None,
):
    """Run a built-in study into folder ``out`` (``wmr-sym study``;
    :func:`wmr_sym.studies.study.run_study`): its table, figures, CSV tables and
    ``summary.md``.

    Parameters
    ----------
    name : str
        The study: ``'roa'``, ``'torque'`` or ``'mismatch'``.
    out : str or Path
        The output folder (created).
    small : bool
        The study's small grids (``--small``; a minute or two instead of many).
    scheduler : str, optional
        None runs on this machine's cores (compiled batch), ``'local'`` a two-worker Dask
        LocalCluster, else a Dask scheduler address.
    progress : bool
        A tqdm bar on stderr.
    quiet : bool
        Leave out the line with the estimated work on stderr (the default here).
    yes : bool
        Run a study above 1e7 runs or an estimated hour, refused otherwise (``--yes``).
    robot : str or Path, optional
        Run every case on this robot (as ``simulate(robot=...)``). A car-like (1,1)
        wheel-list robot runs the car's version of ``roa`` and ``mismatch``
        (:mod:`wmr_sym.studies.car_study`); ``torque`` is refused for it in one line.
    plant_robot : str or Path, optional
        Run every case on this plant, the controller keeping its robot.
    """
    from wmr_sym.studies.study import run_study

    car = car_folder(robot, "robot =")  # a wheel-list robot with no loop: named as given

    return run_study(
        name,
        out,
        small,
        scheduler,
        progress=progress,
        yes=yes,
        quiet=quiet,
        robot=car or robot_spec(robot, "robot ="),
        plant_robot=robot_spec(plant_robot, "plant_robot ="),
    )


def closed_loop_function(
    scenario: str | Path | Scenario = "paper",
    variant: str | None = None,
    point: str | None = None,
    *,
    robot: str | Path | None = None,
    plant_robot: str | Path | None = None,
    traction: bool = False,
    **overrides: Any,
):
    """The scenario's closed loop for CasADi's own integrators, in one call:
    ``(f, x0, p)`` with ``f(t, x, p) -> xdot`` a ``casadi.Function`` (SX, no freeze at the
    divergence bound), ``x0`` the initial state X = [x, y, phi, v, omega, x_r, y_r, phi_r]
    and ``p`` the packed parameter vector (the controller's and the plant's parameters,
    gains, limits and the reference's numbers: ``ClosedLoop.pack``). The same law, limits and
    plant (10) as :func:`simulate`; arguments as there. ::

        f, x0, p = wmr_sym.closed_loop_function("paper", tau_max=20)
        t, x, P = ca.SX.sym("t"), ca.SX.sym("x", 8), ca.SX.sym("p", p.size)
        F = ca.integrator("F", "cvodes", {"t": t, "x": x, "p": P, "ode": f(t, x, P)}, 0, 20.0)
        xf = F(x0=x0, p=p)["xf"]
    """
    from wmr_sym.loop.closed_loop import scenario_loop

    sc = scenario
    if robot is not None or plant_robot is not None:
        sc = with_robots(prepare(scenario), robot, plant_robot)
    sc = prepare(sc, variant, point, overrides)
    if traction:
        from wmr_sym.run.traction import traction_overrides

        sc = sc.with_overrides(traction_overrides(sc), "traction")
    loop, ref = scenario_loop(sc)
    x0, p = loop.pack(sc, ref)
    return loop.flow, x0, p
