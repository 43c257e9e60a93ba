"""generated/c/wmr_controller.c: compiles warning-free as strict C99 and matches the Python
functions, for every built-in robot; the README's example compiles and prints what it says."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import wmr_sym
from derive.export.codegen_c import C_FUNCTIONS
from tests.conftest import GENERATED, ROOT

CC = os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
# strict: no warning switched off; -Wmissing-prototypes checks the file against its header
CFLAGS = [
    "-std=c99",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-pedantic",
    "-Wmissing-prototypes",
    "-O2",
]

pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler (gcc/cc or $CC)")

FUNCTIONS = C_FUNCTIONS  # what derive compiles into the C file: controller and plant
ROBOTS = wmr_sym.robots()


def c_dir(robot: str) -> Path:
    return (GENERATED if robot == "fareh" else GENERATED / "robots" / robot) / "c"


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
  E(composite_control), E(composite_control_at), E(kinematics), E(forward_dynamics)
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


@pytest.fixture(scope="module", params=ROBOTS)
def driver(request, tmp_path_factory) -> tuple[str, str]:
    """The driver compiled with one robot's C file: (robot, executable)."""
    robot = request.param
    d = tmp_path_factory.mktemp(f"c_{robot}")
    (d / "driver.c").write_text(DRIVER)
    exe = d / "driver"
    src = c_dir(robot)
    cmd = [CC, *CFLAGS, f"-I{src}", str(d / "driver.c"), str(src / "wmr_controller.c")]
    out = subprocess.run([*cmd, "-o", str(exe), "-lm"], capture_output=True, text=True)
    assert out.returncode == 0, f"{' '.join(cmd)} failed:\n{out.stderr}"
    assert out.stderr == ""  # not a single warning
    return robot, str(exe)


def _inputs(fn, rng: np.random.Generator, p0: np.ndarray) -> list[np.ndarray]:
    """Seeded inputs, physical where it matters (p near the robot's defaults, positive gains)."""
    draw = {
        "tau": lambda: rng.uniform(-1, 1, 2),
        "q": lambda: np.array([*rng.uniform(-5, 5, 2), rng.uniform(-2 * np.pi, 2 * np.pi)]),
        "q_r": lambda: np.array([*rng.uniform(-5, 5, 2), rng.uniform(-2 * np.pi, 2 * np.pi)]),
        "e": lambda: np.array([*rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi)]),
        "V": lambda: rng.uniform(-2, 2, 2),
        "V_r": lambda: rng.uniform(-2, 2, 2),
        "Vdot_r": lambda: rng.uniform(-1, 1, 2),
        "k": lambda: rng.uniform(0.5, 20, 3),
        "K": lambda: rng.uniform(1, 50, 2),
        "p": lambda: p0 * rng.uniform(0.5, 2.0, p0.size),
        "a": lambda: rng.uniform(0.0, 0.05, 1),
    }
    return [draw[fn.name_in(i)]() for i in range(fn.n_in())]


@pytest.mark.parametrize("name", FUNCTIONS)
def test_c_matches_python(driver, name):
    import zlib

    robot, exe = driver
    fn = wmr_sym.load(name, robot=robot)
    p0 = np.array(list(wmr_sym.parameters(robot).values()))
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    sets = [_inputs(fn, rng, p0) for _ in range(50)]
    text = f"{name} {len(sets)}\n" + "\n".join(
        " ".join(repr(float(v)) for x in s for v in x) for s in sets
    )
    out = subprocess.run([exe], input=text, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    got = np.array([float(v) for v in out.stdout.split()]).reshape(len(sets), -1)
    want = np.array(
        [np.concatenate([np.array(r).ravel(order="F") for r in fn.call(s)]) for s in sets]
    )
    assert got.shape == want.shape
    scale = np.max(np.abs(want))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * scale)


@pytest.mark.slow
def test_files_have_the_header_and_match_the_build():
    """The C files on disk are what derive builds from its specs now (no runtime involved)."""
    from derive.export.codegen_c import controller_c_files
    from derive.export.functions import control_functions, model_functions
    from derive.model.control import derive_control
    from derive.model.model import derive_model

    model = derive_model()
    files = controller_c_files(model_functions(model) + control_functions(model, derive_control()))
    for rel, text in files.items():
        on_disk = (GENERATED / rel).read_text()
        assert on_disk.startswith("/* generated by derive, do not edit"), rel
        assert on_disk == text, f"{rel} is stale; regenerate with: python -m derive"
    header = files["c/wmr_controller.h"]
    for name in FUNCTIONS:
        assert f"int {name}(const casadi_real** arg" in header
        assert f"{name}_work(" in header


@pytest.mark.parametrize("robot", ROBOTS)
def test_source_includes_its_own_header(robot):
    text = (c_dir(robot) / "wmr_controller.c").read_text()
    assert '#include "wmr_controller.h"' in text
    assert "-Wno" not in C_PAGE.read_text()


def test_the_strict_flags_can_fail(tmp_path):
    """The flags really reject an unused parameter and a function without a prototype."""
    src = tmp_path / "bad.c"
    src.write_text("int f(int x) { return 0; }\n")
    out = subprocess.run(
        [CC, *CFLAGS, "-c", str(src), "-o", str(tmp_path / "bad.o")], capture_output=True, text=True
    )
    assert out.returncode != 0
    assert "unused parameter" in out.stderr and "no previous prototype" in out.stderr


#: the C tutorial of the docs site (the README's C section moved there)
C_PAGE = ROOT / "docs" / "tutorials" / "08-c.md"


def _readme_c_example() -> tuple[str, str, str]:
    """The C tutorial's example, its build command and the output its comment promises."""
    section = C_PAGE.read_text()
    c_code = re.search(r"```c\n(.*?)```", section, re.S).group(1)
    bash = re.search(r"```bash\n(.*?)```", section, re.S).group(1)
    build = bash.split("./example")[0].replace("\\\n", " ")
    promised = bash.split("./example", 1)[1].split("#", 1)[1].strip()
    return c_code, build, promised


def test_readme_c_example_compiles_and_runs_as_printed(tmp_path):
    c_code, build, promised = _readme_c_example()
    assert "-Wno" not in build and "-Wextra" in build and "-pedantic" in build
    (tmp_path / "example.c").write_text(c_code)
    args = build.split()
    args = [a.replace("generated/", str(GENERATED) + "/") for a in args]
    args = [str(tmp_path / a) if a in ("example.c", "example") else a for a in args]
    if CC != shutil.which("gcc"):
        args[0] = CC
    out = subprocess.run(args, capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0 and out.stderr == "", out.stderr
    run = subprocess.run([str(tmp_path / "example")], capture_output=True, text=True)
    assert run.returncode == 0
    assert run.stdout.strip() == promised
