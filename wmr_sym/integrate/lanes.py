"""A CasADi-generated C function evaluated for four inputs at once (lanes), in AVX2.

The batch's runs share one step schedule, so four runs can take each RODAS4 step
together. :func:`lanes_source` turns the straight-line C that CasADi generates for a
function (its ``casadi_fN`` body: one scalar assignment per line) into a function of the
same arithmetic on GCC vector types of four doubles: every +, -, *, /, comparison,
select, fmax and fmin becomes one AVX2 instruction on four lanes, each correctly rounded
as the scalar one (the library compiles with ``-ffp-contract=off``: no fused
multiply-adds), and sin, cos and floor are libm's, called once per lane. So every lane equals
the scalar function bit for bit. Inputs and outputs are interleaved: entry i of lane l at
``4 i + l``. Measured on the paper loop's step (one core of the 2-core development
machine, load 8): 262-268 ns per run and step against 564-580 ns for the scalar step,
2.2x, final states after 20,000 steps identical.

``-DWMR_MVEC`` among the compiler flags (with ``-lmvec``, e.g.
``Batch(flags=(*DEFAULT_FLAGS, "-DWMR_MVEC", "-lmvec"))``) takes sin and cos from glibc's
vector library instead (``_ZGVdN4v_sin``, ``_ZGVdN4v_cos``: at most 4 ulp against libm's
1): 139-141 ns per run and step, 4.0x, final states within 1.3e-13 (relative) of the
scalar step's after 20,000 steps; not the default, because the lanes then no longer equal the
scalar step (on rows that ride a wheel speed limit the last-bit difference grew to 1e-3
through the kinks of the applied torque).

Where the compiler has no AVX2 (``__AVX2__`` undefined) or the body holds a statement the
transform does not know, the same interface loops over the lanes with the scalar
function.
"""

from __future__ import annotations

import re

import casadi as ca

LANES = 4

_PRELUDE = r"""
#ifndef WMR_LANES_PRELUDE  /* once per library: every lanes function shares it */
#define WMR_LANES_PRELUDE
typedef double wmr_v4 __attribute__((vector_size(32)));
typedef long long wmr_v4i __attribute__((vector_size(32)));
typedef double wmr_v4u __attribute__((vector_size(32), aligned(8)));
#ifdef WMR_MVEC
extern wmr_v4 _ZGVdN4v_sin(wmr_v4);
extern wmr_v4 _ZGVdN4v_cos(wmr_v4);
#define wmr_sin _ZGVdN4v_sin
#define wmr_cos _ZGVdN4v_cos
#else  /* libm's sin and cos in each lane: every lane equals the scalar step, bit for bit */
static inline wmr_v4 wmr_sin(wmr_v4 a) {
  return (wmr_v4){sin(a[0]), sin(a[1]), sin(a[2]), sin(a[3])};
}
static inline wmr_v4 wmr_cos(wmr_v4 a) {
  return (wmr_v4){cos(a[0]), cos(a[1]), cos(a[2]), cos(a[3])};
}
#endif
static inline wmr_v4 wmr_floor(wmr_v4 a) {
  return (wmr_v4){floor(a[0]), floor(a[1]), floor(a[2]), floor(a[3])};
}
#define WMR_B(x) ((wmr_v4){(x), (x), (x), (x)})
#define WMR_ONE ((wmr_v4i)WMR_B(1.0))
static inline wmr_v4 wmr_sel(wmr_v4i m, wmr_v4 a, wmr_v4 b) {
  return (wmr_v4)((m & (wmr_v4i)a) | (~m & (wmr_v4i)b));
}
/* fmax and fmin as libm's: a NaN argument loses */
static inline wmr_v4 wmr_max(wmr_v4 a, wmr_v4 b) { return wmr_sel((a > b) | (b != b), a, b); }
static inline wmr_v4 wmr_min(wmr_v4 a, wmr_v4 b) { return wmr_sel((a < b) | (b != b), a, b); }
static inline wmr_v4 wmr_abs(wmr_v4 a) {
  const long long m = 0x7fffffffffffffffLL;
  return (wmr_v4)((wmr_v4i)a & (wmr_v4i){m, m, m, m});
}
#endif
"""

_A = r"(a\d+)"
_N = r"(-?[0-9.]+(?:e[-+]?[0-9]+)?)"
#: CasADi's statement shapes (one per line of a casadi_fN body) and their vector forms
_RULES = (
    (rf"^{_A}=\({_A}([*+/-]){_A}\);$", lambda m: f"{m[1]}=({m[2]}{m[3]}{m[4]});"),
    (rf"^{_A}=\({_A}\?{_A}:{_N}\);$", lambda m: f"{m[1]}=wmr_sel({m[2]}!=0,{m[3]},WMR_B({m[4]}));"),
    (rf"^{_A}=casadi_fmax\({_A},{_A}\);$", lambda m: f"{m[1]}=wmr_max({m[2]},{m[3]});"),
    (rf"^{_A}=casadi_fmin\({_A},{_A}\);$", lambda m: f"{m[1]}=wmr_min({m[2]},{m[3]});"),
    (
        rf"^if \(res\[(\d+)\]!=0\) res\[\1\]\[(\d+)\]={_A};$",
        lambda m: f"*(wmr_v4u*)(res[{m[1]}]+4*{m[2]})={m[3]};",
    ),
    (
        rf"^{_A}=arg\[(\d+)\]\? arg\[\2\]\[(\d+)\] : 0;$",
        lambda m: f"{m[1]}=*(const wmr_v4u*)(arg[{m[2]}]+4*{m[3]});",
    ),
    (
        rf"^{_A}=\({_A}(<=|<|>=|>|==|!=){_A}\);$",
        lambda m: f"{m[1]}=(wmr_v4)(({m[2]}{m[3]}{m[4]})&WMR_ONE);",
    ),
    (rf"^{_A}={_N};$", lambda m: f"{m[1]}=WMR_B({m[2]});"),
    (rf"^{_A}=\(-{_A}\);$", lambda m: f"{m[1]}=(-{m[2]});"),
    (rf"^{_A}=(sin|cos)\({_A}\);$", lambda m: f"{m[1]}=wmr_{m[2]}({m[3]});"),
    (rf"^{_A}=casadi_sq\({_A}\);$", lambda m: f"{m[1]}=({m[2]}*{m[2]});"),
    (rf"^{_A}=floor\({_A}\);$", lambda m: f"{m[1]}=wmr_floor({m[2]});"),
    (rf"^{_A}=casadi_fabs\({_A}\);$", lambda m: f"{m[1]}=wmr_abs({m[2]});"),
    (rf"^{_A}=\({_N}([*/+-]){_A}\);$", lambda m: f"{m[1]}=(WMR_B({m[2]}){m[3]}{m[4]});"),
    (rf"^{_A}=\({_A}([*/+-]){_N}\);$", lambda m: f"{m[1]}=({m[2]}{m[3]}WMR_B({m[4]}));"),
    (rf"^{_A}=\(!{_A}\);$", lambda m: f"{m[1]}=(wmr_v4)(({m[2]}==0)&WMR_ONE);"),
    (
        rf"^{_A}=\({_A}(&&|\|\|){_A}\);$",
        lambda m: (
            f"{m[1]}=(wmr_v4)((({m[2]}!=0){'&' if m[3] == '&&' else '|'}({m[4]}!=0))&WMR_ONE);"
        ),
    ),
)


def _body(source: str, fn: ca.Function) -> str | None:
    """The ``casadi_fN`` body that CasADi's exported ``fn`` calls, in ``source``."""
    signature = r"\(const casadi_real\*\* arg, casadi_real\*\* res, casadi_int\* iw, casadi_real\* w, int mem\)"
    call = re.search(
        "int " + re.escape(fn.name()) + signature
        + r"\{\n  return (casadi_f\d+)\(arg, res, iw, w, mem\);",
        source,
    )  # fmt: skip
    if call is None:
        return None
    body = re.search(
        "static int " + call.group(1) + signature + r" \{\n(.*?)\n  return 0;\n\}", source, re.S
    )
    return None if body is None else body.group(1)


def vector_body(source: str, fn: ca.Function) -> str | None:
    """The lines of ``fn``'s body on four lanes (None: a statement not in ``_RULES``)."""
    body = _body(source, fn)
    if body is None:
        return None
    out = []
    for line in body.split("\n"):
        s = line.strip()
        if s.startswith("casadi_real "):
            out.append("  " + s.replace("casadi_real ", "wmr_v4 ", 1))
            continue
        for pattern, vector in _RULES:
            m = re.match(pattern, s)
            if m:
                out.append("  " + vector(m))
                break
        else:
            return None
    return "\n".join(out)


def lanes_source(source: str, fn: ca.Function, name: str) -> str:
    """C of ``int name(const casadi_real** arg, casadi_real** res)``: ``fn`` (its code in
    ``source``, CasADi's generated C) on four lanes, inputs and outputs interleaved (entry
    i of lane l at ``4 i + l``; every input and output dense). AVX2 with libmvec where the
    compiler and the body allow it, otherwise the scalar ``fn`` once per lane."""
    n_in = [fn.nnz_in(i) for i in range(fn.n_in())]
    n_out = [fn.nnz_out(i) for i in range(fn.n_out())]
    scalar = [
        f"static int {name}(const casadi_real** arg, casadi_real** res) {{",
        f"  const casadi_real* a1[{max(1, fn.sz_arg())}] = {{0}};",
        f"  casadi_real* r1[{max(1, fn.sz_res())}] = {{0}};",
        f"  casadi_real xa[{max(1, sum(n_in))}], ra[{max(1, sum(n_out))}];",
        f"  casadi_real w[{max(1, fn.sz_w())}];",
        f"  casadi_int iw[{max(1, fn.sz_iw())}];",
        "  int l, i, flag = 0;",
        f"  for (l = 0; l < {LANES}; ++l) {{",
    ]
    off = 0
    for q, n in enumerate(n_in):
        scalar.append(f"    for (i = 0; i < {n}; ++i) xa[{off} + i] = arg[{q}][{LANES} * i + l];")
        scalar.append(f"    a1[{q}] = xa + {off};")
        off += n
    off = 0
    for q, _ in enumerate(n_out):
        scalar.append(f"    r1[{q}] = ra + {off};")
        off += n_out[q]
    scalar.append(f"    flag |= {fn.name()}(a1, r1, iw, w, 0);")
    off = 0
    for q, n in enumerate(n_out):
        scalar.append(f"    for (i = 0; i < {n}; ++i) res[{q}][{LANES} * i + l] = ra[{off} + i];")
        off += n
    scalar += ["  }", "  return flag;", "}"]
    vector = vector_body(source, fn)
    if vector is None:
        return "\n".join(scalar) + "\n"
    return (
        "#if defined(__AVX2__)\n"
        + _PRELUDE
        + f"static int {name}(const casadi_real** arg, casadi_real** res) {{\n"
        + vector
        + "\n  return 0;\n}\n#else\n"
        + "\n".join(scalar)
        + "\n#endif\n"
    )
