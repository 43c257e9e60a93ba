"""The files derive writes for a wheel-list robot: ``generated/robots/NAME/``.

CasADi functions (the runtime reads them with ``wmr_sym.load(name, robot=FOLDER)``, no
SymPy at run time), a manifest with the parameters and the class, and ``wheels.md``: the
class explained and the matrices.

* ``kinematics(z, u, p) -> zdot``: the posture kinematic model z' = B(z) u (eq. (18)-(19)),
  z = [x, y, theta, beta_s], u = [eta, zeta];
* ``wheel_rates(b, nu, p) -> rates``: [beta_c'; phi'] from the casters' no-slip and the
  rolling rows, b = [beta_s, beta_c];
* ``reduced_dynamics(b, nu, p) -> (Mbar, Cbar, Bbar)``;
* ``forward_dynamics(b, nu, tau, p) -> nudot = Mbar^-1 (Bbar tau - Cbar nu)``;
* ``state_rate(s, tau, p) -> sdot``, s = [x, y, theta, beta_s, beta_c, nu]: the whole
  configuration dynamic model as one ODE.
"""

from __future__ import annotations

import json

import casadi as ca
import sympy as sp

from derive.export.export import (
    HEADER,
    FunctionSpec,
    function_file,
    manifest_text,
    sha256,
    to_casadi,
)
from derive.wheels.control import claims, control_spec, errors_spec
from derive.wheels.dynamics import Dynamics
from derive.wheels.matrices import matmul
from derive.wheels.spec import WheeledRobot, WheelListError
from derive.wheels.theory import explain


def _col(m: sp.Matrix) -> sp.Matrix:
    return m if m.rows else sp.zeros(0, 1)


def functions(dyn: Dynamics) -> dict[str, tuple[ca.Function, FunctionSpec]]:
    """Every exported function of a wheel list, by name, with the spec its header names."""
    kin, rb = dyn.kin, dyn.robot
    p = rb.p
    b, nu = _col(dyn.angles), dyn.nu
    z, u = kin.z, kin.u
    Mbar, Cbar, Bbar = dyn.reduced
    zdot = matmul(kin.posture_model, u)
    rates = sp.Matrix.vstack(_col(kin.caster_rates()), kin.wheel_rates())
    out: dict[str, tuple[ca.Function, FunctionSpec]] = {}

    def add(spec: FunctionSpec) -> ca.Function:
        fn = to_casadi(spec)
        out[spec.name] = (fn, spec)
        return fn

    add(
        FunctionSpec(
            "kinematics",
            "posture kinematic model z' = B(z) u (Campion 1996 eq. 18-19)",
            [("z", z), ("u", u), ("p", p)],
            [("zdot", zdot)],
        )
    )
    add(
        FunctionSpec(
            "wheel_rates",
            "[beta_c'; phi'] = caster and wheel rates of nu",
            [("b", b), ("nu", nu), ("p", p)],
            [("rates", rates)],
        )
    )
    red = add(
        FunctionSpec(
            "reduced_dynamics",
            "Mbar nu' + Cbar nu = Bbar tau (S^T M S, S^T (M S' + C S), S^T E)",
            [("b", b), ("nu", nu), ("p", p)],
            [("Mbar", Mbar), ("Cbar", Cbar), ("Bbar", Bbar)],
        )
    )
    tau = (
        sp.Matrix(sp.symbols(f"tau_1:{Bbar.cols + 1}", real=True)) if Bbar.cols else sp.zeros(0, 1)
    )
    sb, snu = ca.SX.sym("b", b.rows), ca.SX.sym("nu", nu.rows)
    stau, sp_ = ca.SX.sym("tau", tau.rows), ca.SX.sym("p", p.rows)
    m, c, bb = red(sb, snu, sp_)
    nudot = ca.solve(m, ca.mtimes(bb, stau) - ca.mtimes(c, snu))
    fd = ca.Function(
        "forward_dynamics", [sb, snu, stau, sp_], [nudot], ["b", "nu", "tau", "p"], ["nudot"]
    )
    nudot_sym = sp.Matrix(sp.symbols(f"nudot_1:{nu.rows + 1}"))
    out["forward_dynamics"] = (
        fd,
        FunctionSpec(
            "forward_dynamics",
            "nu' = Mbar^-1 (Bbar tau - Cbar nu)",
            [("b", b), ("nu", nu), ("tau", tau), ("p", p)],
            [("nudot", nudot_sym)],
        ),
    )
    # the state s = [x, y, theta, beta_s, beta_c, nu]
    ns, nc = len(kin.leaders), len(kin.casters)
    s = ca.SX.sym("s", 3 + ns + nc + nu.rows)
    pose, bs, bc, v = s[:3], s[3 : 3 + ns], s[3 + ns : 3 + ns + nc], s[3 + ns + nc :]
    kfn, wfn = out["kinematics"][0], out["wheel_rates"][0]
    zd = kfn(ca.vertcat(pose, bs), v, sp_)
    wr = wfn(ca.vertcat(bs, bc), v, sp_)
    sdot = ca.vertcat(zd, wr[:nc], fd(ca.vertcat(bs, bc), v, stau, sp_))
    sfn = ca.Function("state_rate", [s, stau, sp_], [sdot], ["s", "tau", "p"], ["sdot"])
    ssym = sp.Matrix(sp.symbols(f"s_1:{s.numel() + 1}"))
    out["state_rate"] = (
        sfn,
        FunctionSpec(
            "state_rate",
            "s' for s = [x, y, theta, beta_s, beta_c, nu]",
            [("s", ssym), ("tau", tau), ("p", p)],
            [("sdot", ssym)],
        ),
    )
    return out


def manifest_robot(dyn: Dynamics) -> dict:
    """The manifest's ``robot`` entry: the parameters (as every robot's) and the class."""
    rb, kin = dyn.robot, dyn.kin
    c = kin.cls
    return {
        "name": rb.name,
        "description": rb.description,
        "wheel_list": {
            "class": [c.delta_m, c.delta_s],
            "explanation": explain(c),
            "wheels": [
                {"index": w.index, "kind": w.kind, "driven": w.driven, "tie": w.tie}
                for w in rb.wheels
            ],
            "tau": dyn.actuators,
            "b": [str(v) for v in dyn.angles],
            "nu": [str(v) for v in dyn.nu],
        },
        "parameters": [q.row() for q in rb.params],
    }


def report(dyn: Dynamics) -> str:
    """wheels.md: the class in words and the matrices."""
    kin = dyn.kin
    c = kin.cls
    lines = [f"# {dyn.robot.name}: class {c.name}", "", explain(c) + ".", ""]
    for name, m in (("C1*", kin.C1_star), ("Sigma", kin.Sigma), ("J1", kin.J1), ("J2", kin.J2)):
        lines += [f"{name} = {sp.sstr(m)}", ""]
    return "\n".join(lines)


def tree(rb: WheeledRobot) -> dict[str, str]:
    """Every file of ``--robot NAME --out DIR`` for a wheel-list robot."""
    dyn = Dynamics(rb)
    files, entries = {}, {}
    functions_cache = functions(dyn)
    for name, (fn, spec) in functions_cache.items():
        text = function_file(fn, spec)
        rel = f"{name}.casadi"
        files[rel] = text
        entries[name] = {
            "file": rel,
            "sha256": sha256(text),
            "doc": spec.doc,
            "inputs": [{"name": n, "shape": [m.rows, m.cols]} for n, m in spec.inputs],
            "outputs": [{"name": n, "shape": [m.rows, m.cols]} for n, m in spec.outputs],
            "n_instructions": int(fn.n_instructions()),
        }
    try:  # a car-like (1,1) robot: the tracking law and its claims
        spec = control_spec(dyn.kin)
    except WheelListError:
        spec = None
    if spec is not None:
        for one in (spec, errors_spec(dyn.kin)):  # the law, and the errors the runtime reports
            f_one = to_casadi(one)
            text = function_file(f_one, one)
            files[f"{one.name}.casadi"] = text
            entries[one.name] = {
                "file": f"{one.name}.casadi",
                "sha256": sha256(text),
                "doc": one.doc,
                "inputs": [{"name": n, "shape": [m.rows, m.cols]} for n, m in one.inputs],
                "outputs": [{"name": n, "shape": [m.rows, m.cols]} for n, m in one.outputs],
                "n_instructions": int(f_one.n_instructions()),
            }
            if one is spec:
                fn = f_one
        # the dynamic extension: the torques that servo nu to the law's u through the
        # derived Mbar, Cbar (least squares through Bbar when it has more columns than rows)
        fd = dynamic_extension(functions_cache or functions(dyn))
        text = function_file(fd, _shape_spec(fd, "car_dynamic_control", DYNAMIC_DOC))
        files["car_dynamic_control.casadi"] = text
        entries["car_dynamic_control"] = _entry(fd, "car_dynamic_control", DYNAMIC_DOC, text)
        car = {
            "car_control": fn,
            "car_dynamic_control": fd,
            "state_rate": functions_cache["state_rate"][0],
        }
        files.update(c_files(car))
        doc = {"header": HEADER, "claims": claims(dyn.kin)}
        files["claims.json"] = json.dumps(doc, indent=2) + "\n"
    files["wheels.md"] = f"<!-- {HEADER} -->\n\n" + report(dyn)
    hashed = {k: v for k, v in files.items() if not k.endswith(".casadi")}
    files["manifest.json"] = manifest_text(entries, hashed, manifest_robot(dyn))
    return files


DYNAMIC_DOC = (
    "tau = Bbar^+ (Mbar K (u_d - nu) + Cbar nu): nu' = K (u_d - nu) (the law's u_d reached "
    "through the derived reduced dynamics, Bbar^+ the pseudo-inverse)"
)


def dynamic_extension(fns: dict) -> ca.Function:
    """car_dynamic_control(b, nu, u_d, K, p) -> tau on the exported reduced_dynamics."""
    red = fns["reduced_dynamics"][0]
    b, nu = ca.SX.sym("b", red.size1_in(0)), ca.SX.sym("nu", red.size1_in(1))
    p = ca.SX.sym("p", red.size1_in(2))
    u_d, gain = ca.SX.sym("u_d", nu.numel()), ca.SX.sym("K", nu.numel())
    m, c, bb = red(b, nu, p)
    want = ca.mtimes(m, gain * (u_d - nu)) + ca.mtimes(c, nu)
    tau = ca.mtimes(ca.pinv(bb), want)
    return ca.Function(
        "car_dynamic_control", [b, nu, u_d, gain, p], [tau], ["b", "nu", "u_d", "K", "p"], ["tau"]
    )


def _shape_spec(fn: ca.Function, name: str, doc: str) -> FunctionSpec:
    """A spec naming a CasADi-built function's inputs and outputs (for its file header)."""

    def mat(i, n):
        return sp.zeros(*fn.size_in(i)) if n == "in" else sp.zeros(*fn.size_out(i))

    ins = [(fn.name_in(i), mat(i, "in")) for i in range(fn.n_in())]
    outs = [(fn.name_out(i), mat(i, "out")) for i in range(fn.n_out())]
    return FunctionSpec(name, doc, ins, outs)


def _entry(fn: ca.Function, name: str, doc: str, text: str) -> dict:
    return {
        "file": f"{name}.casadi",
        "sha256": sha256(text),
        "doc": doc,
        "inputs": [{"name": fn.name_in(i), "shape": list(fn.size_in(i))} for i in range(fn.n_in())],
        "outputs": [
            {"name": fn.name_out(i), "shape": list(fn.size_out(i))} for i in range(fn.n_out())
        ],
        "n_instructions": int(fn.n_instructions()),
    }


C_BASENAME = "car_controller"


def c_files(fns: dict[str, ca.Function]) -> dict[str, str]:
    """``c/car_controller.c`` and ``.h``: the car's law, its dynamic extension and the
    plant's state_rate as C99 (CasADi's code generation; ``int NAME(const casadi_real**
    arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem)``, 0 on success)."""
    import tempfile
    from pathlib import Path

    cg = ca.CodeGenerator(f"{C_BASENAME}.c", {"with_header": True})
    for fn in fns.values():
        cg.add(fn)
    with tempfile.TemporaryDirectory() as tmp:
        cg.generate(tmp + "/")
        c_text = (Path(tmp) / f"{C_BASENAME}.c").read_text()
        h_text = (Path(tmp) / f"{C_BASENAME}.h").read_text()
    sig = [
        f"  {f.name()}({', '.join(f.name_in())}) -> ({', '.join(f.name_out())})"
        for f in fns.values()
    ]
    top = (
        f"/* {HEADER}\n * CasADi {ca.__version__} code generation:\n *" + "\n *".join(sig) + " */\n"
    )
    return {f"c/{C_BASENAME}.c": top + c_text, f"c/{C_BASENAME}.h": top + h_text}
