"""generated/c/wmr_controller.c: compiles warning-free as C99 and matches the Python functions."""

from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np
import pytest

from derive.codegen_c import CONTROLLER_FUNCTIONS
from tests.conftest import GENERATED, TABLE_I

C_DIR = GENERATED / "c"
CC = os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-Wno-unused-parameter", "-pedantic", "-O2"]

pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler (gcc/cc or $CC)")

FUNCTIONS = CONTROLLER_FUNCTIONS  # what derive compiles into the C file

# A driver as a user would write it: sizes from NAME_work, one input vector per argument in
# the documented order. Reads "NAME N" and then N sets of inputs from stdin, prints outputs.
DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "wmr_controller.h"

typedef int (*eval_t)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int);
typedef int (*work_t)(casadi_int*, casadi_int*, casadi_int*, casadi_int*);
typedef const casadi_int* (*sp_t)(casadi_int);
typedef casadi_int (*n_t)(void);
typedef struct { const char* name; eval_t f; work_t work; sp_t sp_in, sp_out; n_t n_in, n_out; } entry;
#define E(N) {#N, N, N##_work, N##_sparsity_in, N##_sparsity_out, N##_n_in, N##_n_out}
static const entry table[] = {
  E(tracking_error), E(tracked_point), E(kinematic_control), E(kinematic_control_rate),
  E(kinematic_control_rate_at), E(dynamic_control), E(dynamic_control_at),
  E(composite_control), E(composite_control_at)
};

static casadi_int numel(const casadi_int* sp) { return sp[0] * sp[1]; }

int main(void) {
  char name[64];
  long n_sets;
  size_t k;
  const entry* e = NULL;
  if (scanf("%63s %ld", name, &n_sets) != 2) return 2;
  for (k = 0; k < sizeof table / sizeof table[0]; ++k)
    if (strcmp(table[k].name, name) == 0) e = &table[k];
  if (!e) return 3;
  {
    casadi_int sz_arg, sz_res, sz_iw, sz_w, i, j, n_in = e->n_in(), n_out = e->n_out();
    const casadi_real** arg;
    casadi_real** res;
    casadi_int* iw;
    casadi_real* w;
    long s;
    e->work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    arg = malloc(sizeof(*arg) * (size_t)(sz_arg > 0 ? sz_arg : 1));
    res = malloc(sizeof(*res) * (size_t)(sz_res > 0 ? sz_res : 1));
    iw = malloc(sizeof(*iw) * (size_t)(sz_iw > 0 ? sz_iw : 1));
    w = malloc(sizeof(*w) * (size_t)(sz_w > 0 ? sz_w : 1));
    for (s = 0; s < n_sets; ++s) {
      for (i = 0; i < n_in; ++i) {
        casadi_real* x = malloc(sizeof(*x) * (size_t)numel(e->sp_in(i)));
        for (j = 0; j < numel(e->sp_in(i)); ++j)
          if (scanf("%lf", &x[j]) != 1) return 4;
        arg[i] = x;
      }
      for (i = 0; i < n_out; ++i) res[i] = malloc(sizeof(casadi_real) * (size_t)numel(e->sp_out(i)));
      if (e->f(arg, res, iw, w, 0) != 0) return 5;
      for (i = 0; i < n_out; ++i) {
        for (j = 0; j < numel(e->sp_out(i)); ++j) printf("%.17g\n", res[i][j]);
        free(res[i]);
      }
      for (i = 0; i < n_in; ++i) free((void*)arg[i]);
    }
    free(arg); free(res); free(iw); free(w);
  }
  return 0;
}
"""


@pytest.fixture(scope="module")
def driver(tmp_path_factory) -> str:
    d = tmp_path_factory.mktemp("c_controller")
    (d / "driver.c").write_text(DRIVER)
    exe = d / "driver"
    cmd = [CC, *CFLAGS, f"-I{C_DIR}", str(d / "driver.c"), str(C_DIR / "wmr_controller.c")]
    out = subprocess.run([*cmd, "-o", str(exe), "-lm"], capture_output=True, text=True)
    assert out.returncode == 0, f"{' '.join(cmd)} failed:\n{out.stderr}"
    return str(exe)


def _inputs(fn, rng: np.random.Generator) -> list[np.ndarray]:
    """Seeded inputs, physical where it matters (p near Table I, positive gains)."""
    draw = {
        "q": lambda: np.array([*rng.uniform(-5, 5, 2), rng.uniform(-2 * np.pi, 2 * np.pi)]),
        "q_r": lambda: np.array([*rng.uniform(-5, 5, 2), rng.uniform(-2 * np.pi, 2 * np.pi)]),
        "e": lambda: np.array([*rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi)]),
        "V": lambda: rng.uniform(-2, 2, 2),
        "V_r": lambda: rng.uniform(-2, 2, 2),
        "Vdot_r": lambda: rng.uniform(-1, 1, 2),
        "k": lambda: rng.uniform(0.5, 20, 3),
        "K": lambda: rng.uniform(1, 50, 2),
        "p": lambda: TABLE_I * rng.uniform(0.5, 2.0, 7),
        "a": lambda: rng.uniform(0.0, 0.05, 1),
    }
    return [draw[fn.name_in(i)]() for i in range(fn.n_in())]


@pytest.mark.parametrize("name", FUNCTIONS)
def test_c_matches_python(driver, name):
    import zlib

    from wmr_sym import load

    fn = load(name)
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    sets = [_inputs(fn, rng) for _ in range(50)]
    text = f"{name} {len(sets)}\n" + "\n".join(
        " ".join(repr(float(v)) for x in s for v in x) for s in sets
    )
    out = subprocess.run([driver], input=text, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    got = np.array([float(v) for v in out.stdout.split()]).reshape(len(sets), -1)
    want = np.array(
        [np.concatenate([np.array(r).ravel(order="F") for r in fn.call(s)]) for s in sets]
    )
    assert got.shape == want.shape
    scale = np.max(np.abs(want))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * scale)


def test_files_have_the_header_and_match_generated():
    from derive.codegen_c import controller_c_files

    files = controller_c_files()  # from wmr_sym.load: the functions on disk
    for rel, text in files.items():
        on_disk = (GENERATED / rel).read_text()
        assert on_disk.startswith("/* generated by derive, do not edit"), rel
        assert on_disk == text, f"{rel} is stale; regenerate with: python -m derive"
    header = files["c/wmr_controller.h"]
    for name in FUNCTIONS:
        assert f"int {name}(const casadi_real** arg" in header
        assert f"{name}_work(" in header
