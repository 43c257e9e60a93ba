"""wmr_sym.integrate.compiled (C compilation, cache, fallback) and wmr_sym.run.batch (compiled RK4 runs)."""

from __future__ import annotations

import math
import warnings

import casadi as ca
import numpy as np
import pytest

from wmr_sym.integrate import compiled
from wmr_sym.integrate.compiled import (
    CompilerNotFoundWarning,
    compile_function,
    compiled_closed_loop,
)
from wmr_sym.integrate.rosenbrock import DEFAULT_STEP

needs_cc = pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler")


def _toy() -> ca.Function:
    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 2)
    y = ca.vertcat(ca.sin(x[0]) * p[0], x[1] * x[2] + p[1], ca.atan2(x[2], x[0]))
    return ca.Function("toy", [x, p], [y], ["x", "p"], ["y"])


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A private, empty compile cache; counts the compiler invocations."""
    monkeypatch.setenv("WMR_SYM_CACHE", str(tmp_path / "cache"))
    calls = []
    real = compiled._build
    monkeypatch.setattr(compiled, "_build", lambda *a, **k: (calls.append(a[1]), real(*a, **k)))
    return tmp_path / "cache", calls


@needs_cc
def test_compiled_function_equals_the_vm(cache):
    f = _toy()
    g = compile_function(f)
    assert g.class_name() == "External" or "External" in str(g)
    rng = np.random.default_rng(1)
    for _ in range(20):
        x, p = rng.normal(size=3), rng.normal(size=2)
        np.testing.assert_allclose(np.array(g(x, p)), np.array(f(x, p)), rtol=1e-14, atol=1e-15)


@needs_cc
def test_only_the_first_use_compiles(cache):
    folder, calls = cache
    compile_function(_toy())
    assert len(calls) == 1 and len(list(folder.glob("toy-*.so"))) == 1
    compiled._loaded.clear()  # as a new process would: only the disk cache is left
    compile_function(_toy())
    assert len(calls) == 1
    compile_function(_toy(), flags=("-O1",))  # other flags: another library
    assert len(calls) == 2 and len(list(folder.glob("toy-*.so"))) == 2


def test_native_builds_are_keyed_on_the_cpu(monkeypatch):
    """-march=native code runs only where it was built: the CPU is part of the cache key
    (and only for native flags)."""
    cc = ("/usr/bin/cc", "cc 1.0")
    native = compiled.DEFAULT_FLAGS
    assert "-march=native" in native and "-ffp-contract=off" in native
    here = compiled._key("r", cc, native)
    assert compiled._key("r", cc, ("-O2",)) != here
    monkeypatch.setattr(compiled, "_host_cpu", lambda: "another cpu")
    assert compiled._key("r", cc, native) != here
    assert compiled._key("r", cc, ("-O2",)) == compiled._key("r", cc, ("-O2",))


def _picky_compiler(tmp_path, monkeypatch, refused: str):
    """CC set to the real compiler behind a script that fails on ``refused``; returns the
    file where the script logs its command lines."""
    real = compiled.compiler()[0]
    fake = tmp_path / "picky-cc"
    log = tmp_path / "calls.log"
    fake.write_text(
        "#!/bin/sh\n"
        f'echo "$*" >> {log}\n'
        f'for a in "$@"; do [ "$a" = "{refused}" ] && echo "unknown: $a" >&2 && exit 1; done\n'
        f'exec {real} "$@"\n'
    )
    fake.chmod(0o755)
    monkeypatch.setenv("CC", str(fake))
    return log


@needs_cc
@pytest.mark.parametrize("refused", ["-march=native", "-fno-semantic-interposition"])
def test_a_compiler_without_march_native_builds_without_it(cache, tmp_path, monkeypatch, refused):
    """A compiler that rejects -march=native or -fno-semantic-interposition (some cross or
    old compilers) gets the same build without them, and the result equals the VM's."""
    log = _picky_compiler(tmp_path, monkeypatch, refused)
    f = _toy()
    g = compile_function(f)
    assert "External" in str(g)
    x, p = [0.3, -1.2, 0.7], [2.0, 0.5]
    np.testing.assert_array_equal(np.array(g(x, p)), np.array(f(x, p)))
    builds = [line for line in log.read_text().splitlines() if "-shared" in line]
    assert len(builds) == 2 and refused in builds[0].split()
    assert refused not in builds[1].split() and "-ffp-contract=off" in builds[1]


@needs_cc
def test_jacobian_is_compiled_too(cache):
    g = compile_function(_toy(), derivatives=True)
    x, p = ca.MX.sym("x", 3), ca.MX.sym("p", 2)
    jac = ca.Function("j", [x, p], [ca.jacobian(g(x, p), x)])
    ref = ca.Function("r", [x, p], [ca.jacobian(_toy()(x, p), x)])
    np.testing.assert_allclose(
        np.array(jac([0.3, 1.2, -0.4], [2, 3])), np.array(ref([0.3, 1.2, -0.4], [2, 3])), rtol=1e-13
    )


def test_no_compiler_falls_back_with_one_warning(cache, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    monkeypatch.setattr(compiled, "_warned", False)
    f = _toy()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert compile_function(f) is f
        assert compile_function(f) is f
    ours = [w for w in caught if issubclass(w.category, CompilerNotFoundWarning)]
    assert len(ours) == 1
    assert "CC='/nonexistent/cc'" in str(ours[0].message) and "virtual machine" in str(
        ours[0].message
    )


# --------------------------------------------------------------------------------------
# The closed loop
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def paper():
    from wmr_sym.loop.closed_loop import cvodes_options, scenario_loop
    from wmr_sym.run.sim import output_grid, prepare

    sc = prepare("paper")
    loop, ref = scenario_loop(sc)
    grid = output_grid(20.0, 0.01)
    X0, P = loop.pack(sc, ref)  # the one packing of P and X0
    t, x, p = ca.SX.sym("t"), ca.SX.sym("x", 8), ca.SX.sym("p", loop.n_p)
    dae = {"t": t, "x": x, "p": p, "ode": loop.rhs(t, x, p)}
    opts = cvodes_options(1e-12, 1e-12)
    tight = ca.integrator("ref", "cvodes", dae, 0.0, grid.tolist(), opts)
    xref = np.array(tight(x0=X0, p=P)["xf"])
    return loop, grid, X0, P, xref


def test_parameter_layout_comes_from_the_manifest(paper):
    from wmr_sym import manifest

    loop, _, X0, P, _ = paper
    law = {i["name"]: i["shape"] for i in manifest()["functions"][loop.law]["inputs"]}
    sizes = dict(loop.layout)
    assert sizes["p_c"] == law["p"][0] and sizes["k"] == law["k"][0] and sizes["K"] == law["K"][0]
    off = loop.offsets()
    assert P[off["k"]].tolist() == [8.0, 10.0, 12.0] and P[off["K"]].tolist() == [25.0, 25.0]
    assert P[off["tau_max"]][0] == math.inf and X0[5:].tolist() == [2.0, 2.0, math.pi / 4]


@needs_cc
@pytest.mark.parametrize("method, tol", [("cvodes", 1e-7), ("rk4", 1e-7)])
def test_compiled_closed_loop_reaches_the_reference(paper, method, tol):
    loop, grid, X0, P, xref = paper
    F = compiled_closed_loop(loop.rhs, grid, method, abstol=1e-9, reltol=1e-9)
    xf = np.array(F(x0=X0, p=P)["xf"])
    assert xf.shape == xref.shape
    np.testing.assert_array_equal(xf[:, 0], X0)
    assert np.max(np.abs(xf[:5, -1] - xref[:5, -1])) < tol


def test_compiled_closed_loop_checks_its_arguments(paper):
    loop, grid, *_ = paper
    with pytest.raises(ValueError, match="method"):
        compiled_closed_loop(loop.rhs, grid, "euler")
    with pytest.raises(ValueError, match="grid"):
        compiled_closed_loop(loop.rhs, [0.0])


# --------------------------------------------------------------------------------------
# Batch
# --------------------------------------------------------------------------------------
RUNS = [  # (initial [x, y, phi_deg], overrides for simulate, plant factors, gains)
    ([0.0, 0.0, 0.0], {}),
    ([0.4, -0.3, 20.0], {"plant.m_c": 2.3 * 1.1, "plant.I_m": 0.0021 * 0.9, "k_x": 6.0}),
    ([-0.5, 0.2, -30.0], {"plant.I_c": 0.01 * 0.85, "K_1": 35.0, "K_2": 30.0, "k_phi": 0.0}),
]


@pytest.fixture(scope="module")
def batch():
    from wmr_sym.run.batch import Batch

    return Batch("paper")


def _batch_inputs(b, runs):
    from wmr_sym import PARAM_NAMES
    from wmr_sym.run.sim import prepare

    initial, plant, gains = [], [], []
    for (x, y, ph), over in runs:
        sc = prepare("paper", overrides=over)
        initial.append([x, y, math.radians(ph), 0.0, 0.0])
        plant.append([sc.p_plant[i] for i in range(len(PARAM_NAMES))])
        gains.append([*sc.k, *sc.K])
    return np.array(initial), np.array(plant), np.array(gains)


@needs_cc
def test_batch_agrees_with_cvodes(batch):
    """RODAS4 at H = 80 ms (refined when the estimate says so) vs CVODES at tol 1e-12."""
    from wmr_sym import simulate
    from wmr_sym.run.batch import MAX_REFINE

    initial, plant, gains = _batch_inputs(batch, RUNS)
    res = batch.run(initial=initial, plant=plant, gains=gains)
    for i, ((x, y, ph), over) in enumerate(RUNS):
        s = simulate("paper", x0=x, y0=y, phi0_deg=ph, abstol=1e-12, reltol=1e-12, **over)
        err = np.max(np.abs(res["final_state"][i] - s.final_state()))
        assert err < 1e-6 and err <= res["error_estimate"][i]  # the estimate bounds it
        assert res["final_error_estimate"][i] <= res["error_estimate"][i]  # t_final is one
        # over a tolerance only after every refinement, and then flagged (trajectory: tol)
        within = res["final_error_estimate"][i] <= 1e-6 and res["error_estimate"][i] <= 1e-3
        assert res["accurate"][i] == within
        assert res["accurate"][i] or res["step"][i] < DEFAULT_STEP / 2**MAX_REFINE * 1.01
        assert np.max(np.abs(res["final_error"][i] - s.final_error())) < 1e-6
        assert np.max(np.abs(res["rms_error"][i] - s.rms_error())) < 1e-4
        np.testing.assert_allclose(res["peak_torque"][i], s.peak_torque(), rtol=1e-6)
        assert res["outcome"][i] == s.outcome(1e-3)["outcome"]
        for tol in (1e-2, 1e-1):
            one = batch.run(initial=initial[i], plant=plant[i], gains=gains[i], tol=tol)
            assert one["outcome"][0] == s.outcome(tol)["outcome"]
            assert bool(one["converged"][0]) == (one["outcome"][0] == "converged")
    assert not res["diverged"].any()


@needs_cc
def test_batch_is_independent_of_chunks_and_threads():
    from wmr_sym.app.bench import monte_carlo_inputs
    from wmr_sym.run.batch import Batch

    inputs = monte_carlo_inputs(11, seed=5)
    a = Batch("paper", chunk=3, n_threads=2, overrides={"t_final": 2.0}).run(**inputs)
    b = Batch("paper", n_threads=1, overrides={"t_final": 2.0}).run(**inputs)  # one chunk
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@needs_cc
def test_batch_without_openmp_runs_the_same_code_on_one_thread(monkeypatch):
    """A compiler that refuses -fopenmp: one warning, then the same blocks built serial."""
    from wmr_sym.integrate import compiled
    from wmr_sym.run import batch as bm

    real = compiled.build_library

    def no_openmp(name, recipe, build, flags=("-O2",), **kw):
        if "-fopenmp" in flags:
            raise compiled.CompileError("compiling x failed (cc -fopenmp): unsupported option")
        return real(name, recipe, build, flags, **kw)

    monkeypatch.setattr(compiled, "build_library", no_openmp)
    inputs = {"initial": np.array([[0.1, -0.2, 0.3, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0]])}
    with pytest.warns(RuntimeWarning, match="-fopenmp failed, running on one thread"):
        serial = bm.Batch("paper", overrides={"t_final": 1.0}).run(**inputs)
    monkeypatch.setattr(compiled, "build_library", real)
    omp = bm.Batch("paper", overrides={"t_final": 1.0}).run(**inputs)
    for k in serial:
        np.testing.assert_array_equal(serial[k], omp[k], err_msg=k)


@needs_cc
def test_batch_with_a_compiler_that_refuses_openmp(cache, tmp_path, monkeypatch):
    """The real retry: a compiler that fails on -fopenmp, one warning, the steps built a
    second time for the serial library, and the answers of the OpenMP build."""
    from wmr_sym.run import batch as bm

    inputs = {"initial": np.array([[0.1, -0.2, 0.3, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0]])}
    over = {"t_final": 0.5}
    omp = bm.Batch("paper", overrides=over).run(**inputs)
    log = _picky_compiler(tmp_path, monkeypatch, "-fopenmp")
    with pytest.warns(RuntimeWarning, match="-fopenmp failed, running on one thread"):
        serial = bm.Batch("paper", overrides=over).run(**inputs)
    builds = [line for line in log.read_text().splitlines() if "-shared" in line]
    # with -fopenmp (and again without -march=native), then the serial build
    assert len(builds) == 3 and all("-fopenmp" in b for b in builds[:2])
    assert "-fopenmp" not in builds[2] and "-march=native" in builds[2]
    for k in serial:
        np.testing.assert_array_equal(serial[k], omp[k], err_msg=k)


def test_batch_driver_source_loops_over_runs_with_the_openmp_schedule():
    from wmr_sym.loop.closed_loop import scenario_loop
    from wmr_sym.run.batch import (
        OMP_SCHEDULE,
        driver_source,
        output_error,
        output_metrics,
        run_step,
    )
    from wmr_sym.run.sim import prepare

    loop, _ = scenario_loop(prepare("paper"))
    inv = loop.offsets()["wheel_speed_inv"].start
    plain = output_metrics(loop, "m_out", kinks=False)
    err = output_error(loop, "m_err")
    src = driver_source(
        run_step(loop, "s_step"), plain, output_metrics(loop, "m_k"), err, "drv", inv
    )
    # one parallel region (each thread's buffers allocated once), the groups handed out
    assert src.count("#pragma omp parallel ") == 1
    assert src.count(f"#pragma omp for {OMP_SCHEDULE}") == 1
    # the steps of a group of runs at once (wmr_sym.integrate.lanes), not one run's step
    assert "int drv(" in src and "drv_lanes(larg, lres)" in src
    assert "s_step(arg, res, iw, work, 0)" not in src
    # the law too, in lanes (the scalar one only through them)
    assert "drv_mlanes(larg, lres)" in src and "m_out(arg, res, iw, work, 0)" not in src
    assert "m_k(arg, res, iw, work, 0)" in src  # under a wheel speed limit: the kink search
    assert "m_err(arg, res, iw, work, 0)" in src  # e alone at a long step's output times
    # and it is the cheaper function: the law's torque is not in it
    assert err.n_instructions() < plain.n_instructions() / 2


def test_the_step_in_lanes_is_vector_code():
    """The paper loop's RODAS4 step, CasADi's C, becomes vector code on WMR_LANES lanes
    (AVX-512 or AVX2): every statement of its body has a vector form (none left to the
    scalar loop), and each sin of an angle shares its evaluation with the cos of it."""
    import casadi as ca

    from wmr_sym.integrate.lanes import lanes_source, vector_body
    from wmr_sym.loop.closed_loop import scenario_loop
    from wmr_sym.run.batch import run_step
    from wmr_sym.run.sim import prepare

    loop, _ = scenario_loop(prepare("paper"))
    step = run_step(loop, "s_step")
    cg = ca.CodeGenerator("s.c", {"with_header": False})
    cg.add(step)
    source = cg.dump()
    body = vector_body(source, step)
    assert body is not None and "wmr_sincos(" in body and "arg[" in body
    assert body.count("=") >= source.count("=") // 2  # every statement kept
    # the paper step's 12 headings (the loop's and the reference's at six stages): each
    # one sincos, no sin or cos left alone
    assert body.count("wmr_sincos(") == source.count("=sin(") == source.count("=cos(") == 12
    assert "=wmr_sin(" not in body and "=wmr_cos(" not in body
    lanes = lanes_source(source, step, "s_lanes")
    assert "#if defined(WMR_VECTOR_LANES)" in lanes and "s_step(a1, r1, iw, w, 0)" in lanes
    # a statement the transform does not know: the scalar loop alone
    odd = source.replace("=sin(", "=atan(", 1)  # one statement of the step's body
    assert vector_body(odd, step) is None
    assert "WMR_VECTOR_LANES)" not in lanes_source(odd, step, "s_lanes")


def test_batch_without_a_compiler_runs_the_same_steps_on_the_vm(monkeypatch):
    """No compiler: one CompilerNotFoundWarning, the steps chained on CasADi's VM, and the
    answers of the compiled driver."""
    from wmr_sym.integrate import compiled
    from wmr_sym.run import batch as bm

    inputs = {"initial": np.array([[0.1, -0.2, 0.3, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0]])}
    over = {"t_final": 0.5}
    monkeypatch.setenv("CC", "none")
    monkeypatch.setattr(compiled, "_warned", False)
    with pytest.warns(compiled.CompilerNotFoundWarning):
        vm = bm.Batch("paper", overrides=over)
        res_vm = vm.run(**inputs)
    assert isinstance(vm.functions(), bm._VMDriver)
    monkeypatch.delenv("CC")
    if compiled.compiler() is None:
        return
    res_c = bm.Batch("paper", overrides=over).run(**inputs)
    for k in res_c:
        if res_c[k].dtype == object:
            np.testing.assert_array_equal(res_vm[k], res_c[k], err_msg=k)
        else:
            np.testing.assert_allclose(res_vm[k], res_c[k], rtol=1e-12, atol=1e-14, err_msg=k)


@needs_cc
def test_runs_over_the_tolerance_are_redone_with_a_smaller_step():
    from wmr_sym.run.batch import Batch

    loose = Batch("paper", tol_error=1e-3, tol_trajectory=1e-2, overrides={"t_final": 3.0})
    loose = loose.run(n=2)
    strict = Batch("paper", tol_error=1e-12, overrides={"t_final": 3.0}).run(n=2)
    assert np.all(loose["step"] == pytest.approx(DEFAULT_STEP, rel=1e-5))
    assert np.all(loose["accurate"]) and not np.any(strict["accurate"])  # 1e-12: unreachable
    assert np.all(strict["step"] < loose["step"])
    assert np.all(strict["error_estimate"] < loose["error_estimate"])


@needs_cc
def test_new_t_final_does_not_recompile(cache):
    from wmr_sym.run.batch import Batch

    _, calls = cache
    Batch("paper", overrides={"t_final": 1.0}).run(n=1)
    n = len(calls)
    Batch("paper", overrides={"t_final": 1.7, "dt": 0.02}).run(n=1)
    assert len(calls) == n


def test_batch_rejects_bad_inputs(batch):
    with pytest.raises(ValueError, match="initial: expected 5 columns"):
        batch.run(initial=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="disagree"):
        batch.run(initial=np.zeros((2, 5)), gains=np.ones((3, 5)))


@needs_cc
def test_runs_past_the_bound_freeze_there_and_are_flagged():
    """The per-step freeze of RODAS4: the heading of the paper run (omega_r = 0.3 rad/s)
    passes a bound of 30 near t = 97 s (omega peaks at 25.6 rad/s at t = 3 ms); the state
    stops just past it, finite, the run is diverged, and simulate reports the crossing
    where CVODES (frozen inside the right-hand side) does."""
    import re

    from wmr_sym import simulate
    from wmr_sym.run.batch import Batch
    from wmr_sym.run.sim import DivergenceError

    over = {"bound": 30.0, "t_final": 100.0}
    res = Batch("paper", overrides=over).run(n=2)
    assert res["diverged"].all() and not res["converged"].any()
    phi = res["final_state"][:, 2]
    assert np.all((phi > 30.0) & (phi < 30.1)), phi
    for key in ("final_state", "rms_error", "peak_torque"):
        assert np.all(np.isfinite(res[key])), key
    assert np.all(res["error_estimate"] == np.inf)  # no final state to estimate
    assert res["accurate"].all() and np.all(res["step"] < DEFAULT_STEP)  # confirmed one level down
    times = []
    for backend in ("compiled", "vm"):
        with pytest.raises(DivergenceError, match=r"diverged at t = 9\d\.\d+ s") as info:
            simulate("paper", backend=backend, **over)
        times.append(float(re.search(r"t = ([\d.]+) s", str(info.value)).group(1)))
    assert abs(times[0] - times[1]) <= 0.011, times


@needs_cc
def test_a_blow_up_of_the_fixed_step_is_redone_not_called_a_divergence():
    """Under a 20 N m limit the 80 ms step blows up where the torque leaves saturation
    (the Jacobian there misses the stiff mode); CVODES converges. The batch and the
    compiled simulate redo it with smaller steps instead of reporting a divergence."""
    from wmr_sym import simulate
    from wmr_sym.run.batch import Batch

    phi = math.radians(-130.0)
    x0, y0 = math.cos(phi + 1), math.sin(phi + 1)
    over = {"variant": "kanayama", "point": "axle", "tau_max": 20.0}
    ref = simulate("paper", x0=x0, y0=y0, phi0_deg=-130.0, abstol=1e-12, reltol=1e-12, **over)
    b = Batch("paper", variant="kanayama", point="axle", overrides={"tau_max": 20.0})
    one = b.run(initial=np.array([[x0, y0, phi, 0.0, 0.0]]))
    assert not one["diverged"][0] and one["step"][0] < DEFAULT_STEP
    # a saturated (kinked) row: accurate only if its estimate, 4 x the larger of its last
    # two doublings (Batch._bounded), is within the tolerance; else flagged for a re-run
    within = one["error_estimate"][0] <= 1e-3 and one["final_error_estimate"][0] <= 1e-6
    assert one["accurate"][0] == within
    assert np.abs(one["final_state"][0] - ref.final_state()).max() < 1e-6
    fast = simulate("paper", x0=x0, y0=y0, phi0_deg=-130.0, backend="compiled", **over)
    assert fast.settings["integrator"]["refinements"] >= 1
    assert np.abs(fast.final_state() - ref.final_state()).max() < 1e-6


@needs_cc
def test_peak_torque_includes_the_maxima_between_output_times():
    """A high-gain row peaks 0.5 ms after the start, between the first output times: the
    batch samples inside its start-up steps and finds the peak of the continuous solution
    (CVODES at 1 us: 243.96 and 187.96 N m); the 10 ms output grid reads 239.8 and 172.5."""
    from wmr_sym import simulate
    from wmr_sym.run.batch import Batch

    gains = {"k_x": 32.0, "k_y": 40.0, "k_phi": 3.0, "K_1": 25.0, "K_2": 12.5}
    over = {f"gains.{k}": v for k, v in gains.items()}
    fine = simulate("paper", "composite", "com", t_final=0.01, dt=1e-6, **over)
    peak = np.abs(fine.tau).max(axis=0)
    b = Batch("paper", variant="composite", point="com", overrides={"t_final": 0.5})
    got = b.run(gains=np.array([list(gains.values())]))["peak_torque"][0]
    np.testing.assert_allclose(got, peak, rtol=1e-5)  # 4 samples a step: within 3.3e-6
    grid = simulate("paper", "composite", "com", t_final=0.5, **over).peak_torque()
    assert grid[0] < 0.99 * peak[0]


@needs_cc
def test_the_trajectory_estimate_sees_what_the_final_state_hides(monkeypatch):
    """Under a 20 N m limit a run's final state is right to 1e-10 at 20 ms steps while its
    transient is not (the estimate along the trajectory: 0.54); the final-state rule alone
    accepted it, with RMS errors 0.1-0.2 % off CVODES. The trajectory rule refines it to
    5 ms, and the RMS error agrees with CVODES at 1e-10 to 1e-4."""
    from wmr_sym import simulate
    from wmr_sym.run.batch import Batch

    phi = math.radians(-130.0)
    x0, y0 = math.cos(phi + 1), math.sin(phi + 1)
    start = np.array([[x0, y0, phi, 0.0, 0.0]])
    over = {"variant": "kanayama", "point": "axle"}
    ref = simulate("paper", x0=x0, y0=y0, phi0_deg=-130.0, tau_max=20.0, abstol=1e-10,
                   reltol=1e-10, **over).rms_error()  # fmt: skip
    # one doubling per row (the kinked rows' rule off): the trajectory rule on its own
    monkeypatch.setattr(Batch, "kinked", lambda self, out, P: np.zeros(out.shape[0], bool))
    final_only = Batch("paper", **over, overrides={"tau_max": 20.0}, tol_trajectory=1e9)
    old = final_only.run(initial=start)
    assert old["final_error_estimate"][0] < 1e-6 and old["error_estimate"][0] > 0.1
    assert np.max(np.abs(old["rms_error"][0] - ref) / ref) > 1e-3
    new = Batch("paper", **over, overrides={"tau_max": 20.0}).run(initial=start)
    assert new["accurate"][0] and new["error_estimate"][0] <= 1e-3
    assert new["step"][0] < old["step"][0]
    np.testing.assert_allclose(new["rms_error"][0], ref, rtol=1e-4)
