"""A CasADi-generated C function evaluated for several inputs at once (lanes), in AVX-512 or AVX2.

The batch's runs share one step schedule, so a group of runs can take each RODAS4 step
together. :func:`lanes_source` turns the straight-line C that CasADi generates for a
function (its ``casadi_fN`` body: one scalar assignment per line) into a function of the
same arithmetic on GCC vector types of ``WMR_LANES`` doubles: every +, -, *, /,
comparison, select, fmax and fmin becomes one vector instruction on all lanes, each
correctly rounded as the scalar one (the library compiles with ``-ffp-contract=off``: no
fused multiply-adds), and sin, cos and floor are libm's, called once per lane. So every
lane equals the scalar function bit for bit. Inputs and outputs are interleaved: entry i
of lane l at ``WMR_LANES * i + l``.

**The width is the machine's** (:data:`WIDTH_C`, decided when the library is compiled:
the libraries are built with ``-march=native`` on the machine that runs them, and their
cache key holds its CPU): 8 lanes in AVX-512 registers where the compiler targets
AVX-512F, else 4 in AVX2, else the scalar function once per lane (no AVX2, or a body with
a statement the transform does not know). ``-DWMR_LANES=4`` among the compiler flags
forces the AVX2 width, ``-DWMR_SCALAR_LANES`` the scalar loop (the tests compare the
three, bit for bit).

**sin and cos**: a ``sin`` and a ``cos`` of the same variable in one body (the loop's
heading and the reference's at each stage) are evaluated together (:func:`vector_body`
pairs them; GCC turns the two libm calls of one lane into one ``sincos``), and an angle
that holds the same bits in every lane (the reference's heading, shared by the runs of a
Monte-Carlo batch) is evaluated once for the whole group: the same call on the same
double, so the same result, at a quarter (AVX2) or an eighth (AVX-512) of the calls.

``-DWMR_MVEC`` among the compiler flags (with ``-lmvec``, e.g.
``Batch(flags=(*DEFAULT_FLAGS, "-DWMR_MVEC", "-lmvec"))``) takes sin and cos from glibc's
vector library instead (``_ZGVdN4v_sin`` on 4 lanes, ``_ZGVeN8v_sin`` on 8: at most 4 ulp
against libm's 1); not the default, because the lanes then no longer equal the scalar
step (on rows that ride a wheel speed limit the last-bit difference grew to 1e-3 through
the kinks of the applied torque).
"""

from __future__ import annotations

import re

import casadi as ca

#: the C macro of the lanes' width (8 with AVX-512F, else 4; see :data:`WIDTH_C`): the
#: batch driver's groups of runs and every interleaved array are this wide
LANES = "WMR_LANES"

#: the width, decided by the compiler's target (once per library, before any lanes code)
WIDTH_C = r"""
#ifndef WMR_LANES_WIDTH  /* once per library */
#define WMR_LANES_WIDTH
#ifndef WMR_LANES
#if defined(__AVX512F__)
#define WMR_LANES 8
#else
#define WMR_LANES 4
#endif
#endif
#if !defined(WMR_SCALAR_LANES) && ((WMR_LANES == 8 && defined(__AVX512F__)) \
    || (WMR_LANES == 4 && defined(__AVX2__)))
#define WMR_VECTOR_LANES  /* the lanes in vector registers */
#endif
#endif
"""

_PRELUDE = r"""
#ifndef WMR_LANES_PRELUDE  /* once per library: every lanes function shares it */
#define WMR_LANES_PRELUDE
typedef double wmr_v __attribute__((vector_size(8 * WMR_LANES)));
typedef long long wmr_vi __attribute__((vector_size(8 * WMR_LANES)));
typedef double wmr_vu __attribute__((vector_size(8 * WMR_LANES), aligned(8)));
static inline wmr_v wmr_b(double x) {  /* x in every lane */
  wmr_v v = {0};
  int l;
  for (l = 0; l < WMR_LANES; ++l) v[l] = x;
  return v;
}
/* every lane holds the same bits (an angle the runs share): one libm call for all */
static inline int wmr_same(wmr_v a) {
  const wmr_vi b = (wmr_vi)a;
  int l;
  for (l = 1; l < WMR_LANES; ++l) if (b[l] != b[0]) return 0;
  return 1;
}
#ifdef WMR_MVEC
#if WMR_LANES == 8
extern wmr_v _ZGVeN8v_sin(wmr_v);
extern wmr_v _ZGVeN8v_cos(wmr_v);
#define wmr_sin _ZGVeN8v_sin
#define wmr_cos _ZGVeN8v_cos
#else
extern wmr_v _ZGVdN4v_sin(wmr_v);
extern wmr_v _ZGVdN4v_cos(wmr_v);
#define wmr_sin _ZGVdN4v_sin
#define wmr_cos _ZGVdN4v_cos
#endif
static inline void wmr_sincos(wmr_v a, wmr_v* s, wmr_v* c) { *s = wmr_sin(a); *c = wmr_cos(a); }
#else  /* libm's sin and cos in each lane: every lane equals the scalar step, bit for bit */
static inline wmr_v wmr_sin(wmr_v a) {
  wmr_v r = {0};
  int l;
  if (wmr_same(a)) return wmr_b(sin(a[0]));
  for (l = 0; l < WMR_LANES; ++l) r[l] = sin(a[l]);
  return r;
}
static inline wmr_v wmr_cos(wmr_v a) {
  wmr_v r = {0};
  int l;
  if (wmr_same(a)) return wmr_b(cos(a[0]));
  for (l = 0; l < WMR_LANES; ++l) r[l] = cos(a[l]);
  return r;
}
/* sin and cos of one angle: the two calls of a lane side by side (GCC makes them one
   sincos, as it does in the scalar step) */
static inline void wmr_sincos(wmr_v a, wmr_v* s, wmr_v* c) {
  double x, sx, cx;
  int l;
  if (wmr_same(a)) {
    x = a[0]; sx = sin(x); cx = cos(x);
    *s = wmr_b(sx); *c = wmr_b(cx);
    return;
  }
  for (l = 0; l < WMR_LANES; ++l) {
    x = a[l]; sx = sin(x); cx = cos(x);
    (*s)[l] = sx; (*c)[l] = cx;
  }
}
#endif
static inline wmr_v wmr_floor(wmr_v a) {
  wmr_v r = {0};
  int l;
  for (l = 0; l < WMR_LANES; ++l) r[l] = floor(a[l]);
  return r;
}
#define WMR_B(x) wmr_b(x)
#define WMR_ONE ((wmr_vi)wmr_b(1.0))
static inline wmr_v wmr_sel(wmr_vi m, wmr_v a, wmr_v b) {
  return (wmr_v)((m & (wmr_vi)a) | (~m & (wmr_vi)b));
}
/* fmax and fmin as libm's: a NaN argument loses */
static inline wmr_v wmr_max(wmr_v a, wmr_v b) { return wmr_sel((a > b) | (b != b), a, b); }
static inline wmr_v wmr_min(wmr_v a, wmr_v b) { return wmr_sel((a < b) | (b != b), a, b); }
static inline wmr_v wmr_abs(wmr_v a) {
  return (wmr_v)((wmr_vi)a & 0x7fffffffffffffffLL);
}
#endif
"""

_A = r"(a\d+)"
_N = r"(-?[0-9.]+(?:e[-+]?[0-9]+)?)"
_W = "WMR_LANES"
_ARG = re.compile(rf"^{_A}=arg\[(\d+)\]\? arg\[\2\]\[(\d+)\] : 0;$")  # an input's entry
#: CasADi's statement shapes (one per line of a casadi_fN body) and their vector forms
_RULES = (
    (rf"^{_A}=\({_A}([*+/-]){_A}\);$", lambda m: f"{m[1]}=({m[2]}{m[3]}{m[4]});"),
    (rf"^{_A}=\({_A}\?{_A}:{_N}\);$", lambda m: f"{m[1]}=wmr_sel({m[2]}!=0,{m[3]},WMR_B({m[4]}));"),
    (rf"^{_A}=casadi_fmax\({_A},{_A}\);$", lambda m: f"{m[1]}=wmr_max({m[2]},{m[3]});"),
    (rf"^{_A}=casadi_fmin\({_A},{_A}\);$", lambda m: f"{m[1]}=wmr_min({m[2]},{m[3]});"),
    (
        rf"^if \(res\[(\d+)\]!=0\) res\[\1\]\[(\d+)\]={_A};$",
        lambda m: f"*(wmr_vu*)(res[{m[1]}]+{_W}*{m[2]})={m[3]};",
    ),
    (_ARG.pattern, lambda m: f"{m[1]}=*(const wmr_vu*)(arg[{m[2]}]+{_W}*{m[3]});"),
    (
        rf"^{_A}=\({_A}(<=|<|>=|>|==|!=){_A}\);$",
        lambda m: f"{m[1]}=(wmr_v)(({m[2]}{m[3]}{m[4]})&WMR_ONE);",
    ),
    (rf"^{_A}={_N};$", lambda m: f"{m[1]}=WMR_B({m[2]});"),
    (rf"^{_A}=\(-{_A}\);$", lambda m: f"{m[1]}=(-{m[2]});"),
    (rf"^{_A}=(sin|cos)\({_A}\);$", lambda m: f"{m[1]}=wmr_{m[2]}({m[3]});"),
    (rf"^{_A}=casadi_sq\({_A}\);$", lambda m: f"{m[1]}=({m[2]}*{m[2]});"),
    (rf"^{_A}=floor\({_A}\);$", lambda m: f"{m[1]}=wmr_floor({m[2]});"),
    (rf"^{_A}=casadi_fabs\({_A}\);$", lambda m: f"{m[1]}=wmr_abs({m[2]});"),
    (rf"^{_A}=\({_N}([*/+-]){_A}\);$", lambda m: f"{m[1]}=(WMR_B({m[2]}){m[3]}{m[4]});"),
    (rf"^{_A}=\({_A}([*/+-]){_N}\);$", lambda m: f"{m[1]}=({m[2]}{m[3]}WMR_B({m[4]}));"),
    (rf"^{_A}=\(!{_A}\);$", lambda m: f"{m[1]}=(wmr_v)(({m[2]}==0)&WMR_ONE);"),
    (
        rf"^{_A}=\({_A}(&&|\|\|){_A}\);$",
        lambda m: (
            f"{m[1]}=(wmr_v)((({m[2]}!=0){'&' if m[3] == '&&' else '|'}({m[4]}!=0))&WMR_ONE);"
        ),
    ),
)
_TRIG = re.compile(rf"^{_A}=(sin|cos)\({_A}\);$")
_ASSIGN = re.compile(rf"^{_A}=")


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


def sincos_pairs(lines: list[str]) -> dict[int, int]:
    """The sin and cos statements of one angle, first line -> second: ``aX=cos(aY)`` and a
    later ``aZ=sin(aY)`` (or the other way round) with no assignment to aY between them
    (nor by the first statement itself), so both read the same value of aY."""
    pairs: dict[int, int] = {}
    taken: set[int] = set()
    for i, s in enumerate(lines):
        m = _TRIG.match(s)
        if m is None or i in taken or m[1] == m[3]:
            continue
        other = "cos" if m[2] == "sin" else "sin"
        for j in range(i + 1, len(lines)):
            n = _TRIG.match(lines[j])
            if n is not None and j not in taken and n[2] == other and n[3] == m[3]:
                pairs[i] = j
                taken.update((i, j))
                break
            a = _ASSIGN.match(lines[j])
            if a is not None and a[1] == m[3]:
                break  # the angle is overwritten first
    return pairs


def vector_body(source: str, fn: ca.Function, shared: tuple[int, ...] = ()) -> str | None:
    """The lines of ``fn``'s body on ``WMR_LANES`` lanes (None: a statement not in
    ``_RULES``); the sin and cos of one angle (:func:`sincos_pairs`) in one
    ``wmr_sincos``; the inputs numbered in ``shared`` are one value for every lane (not
    interleaved: entry i at i), read once and broadcast."""
    body = _body(source, fn)
    if body is None:
        return None
    lines = [line.strip() for line in body.split("\n")]
    pairs = sincos_pairs(lines)
    second = {j: i for i, j in pairs.items()}
    out = []
    for i, s in enumerate(lines):
        if s.startswith("casadi_real "):
            out.append("  " + s.replace("casadi_real ", "wmr_v ", 1))
            continue
        arg = _ARG.match(s)
        if arg is not None and int(arg[2]) in shared:
            out.append(f"  {arg[1]}=WMR_B(arg[{arg[2]}][{arg[3]}]);")
            continue
        if i in pairs:  # both of the angle's values now, into wmr_s<i> and wmr_c<i>
            m = _TRIG.match(s)
            assert m is not None
            out.append(f"  wmr_v wmr_s{i}, wmr_c{i};")
            out.append(f"  wmr_sincos({m[3]}, &wmr_s{i}, &wmr_c{i});")
            out.append(f"  {m[1]}=wmr_{m[2][0]}{i};")
            continue
        if i in second:
            m = _TRIG.match(s)
            assert m is not None
            out.append(f"  {m[1]}=wmr_{m[2][0]}{second[i]};")
            continue
        for pattern, vector in _RULES:
            m = re.match(pattern, s)
            if m:
                out.append("  " + vector(m))
                break
        else:
            return None
    return "\n".join(out)


def lanes_source(source: str, fn: ca.Function, name: str, shared: tuple[int, ...] = ()) -> str:
    """C of ``int name(const casadi_real** arg, casadi_real** res)``: ``fn`` (its code in
    ``source``, CasADi's generated C) on ``WMR_LANES`` lanes, inputs and outputs
    interleaved (entry i of lane l at ``WMR_LANES * i + l``; every input and output
    dense), but the inputs numbered in ``shared``: one value for all lanes (entry i at i).
    Vector code where the compiler's target and the body allow it (``WMR_VECTOR_LANES``,
    :data:`WIDTH_C`), otherwise the scalar ``fn`` once per lane."""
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
        f"  for (l = 0; l < {_W}; ++l) {{",
    ]
    off = 0
    for q, n in enumerate(n_in):
        if q in shared:
            scalar.append(f"    a1[{q}] = arg[{q}];")
        else:
            scalar.append(f"    for (i = 0; i < {n}; ++i) xa[{off} + i] = arg[{q}][{_W} * i + l];")
            scalar.append(f"    a1[{q}] = xa + {off};")
        off += n
    off = 0
    for q, _ in enumerate(n_out):
        scalar.append(f"    r1[{q}] = ra + {off};")
        off += n_out[q]
    scalar.append(f"    flag |= {fn.name()}(a1, r1, iw, w, 0);")
    off = 0
    for q, n in enumerate(n_out):
        scalar.append(f"    for (i = 0; i < {n}; ++i) res[{q}][{_W} * i + l] = ra[{off} + i];")
        off += n
    scalar += ["  }", "  return flag;", "}"]
    vector = vector_body(source, fn, shared)
    if vector is None:
        return WIDTH_C + "\n".join(scalar) + "\n"
    return (
        WIDTH_C
        + "#if defined(WMR_VECTOR_LANES)\n"
        + _PRELUDE
        + f"static int {name}(const casadi_real** arg, casadi_real** res) {{\n"
        + vector
        + "\n  return 0;\n}\n#else\n"
        + "\n".join(scalar)
        + "\n#endif\n"
    )
