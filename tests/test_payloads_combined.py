"""Payloads fixed to the platform are one rigid body (derive/model/rigid.py): a robot file's two or
more [[payload]] tables are combined before anything symbolic (issue 31, item 7). The
combined model is the uncombined one (its kinetic energy, hence M, C, Mbar, Cbar, Vdot), and
30 payloads derive in the time of one."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest
import sympy as sp

from derive.algebra import symbols as s
from derive.model.model import kinetic_energy
from derive.model.rigid import PlanarBody, combine
from derive.model.robot import Payload, from_dict

BASE = {
    "platform": {"mass": 2.3, "inertia": 0.01, "axle_ahead": -0.02},
    "wheels": {
        "radius": 0.04,
        "half_track": 0.1,
        "mass": 0.28,
        "inertia_diameter": 0.0021,
        "inertia_spin": 0.0002,
    },
}


def _payloads(n: int, seed: int) -> list[dict]:
    rng = np.random.default_rng(seed)
    return [
        {
            "mass": float(rng.uniform(0.01, 2)),
            "inertia": float(rng.uniform(0, 0.01)),
            "ahead": float(rng.uniform(-0.3, 0.3)),
            "left": float(rng.uniform(-0.2, 0.2)),
        }
        for _ in range(n)
    ]


def test_combine_is_the_parallel_axis_theorem():
    """Two point masses 1 kg at (+-1, 0): mass 2 at the origin, inertia 2 (+ their own)."""
    both = combine([PlanarBody(1.0, 1.0, 0.0, 0.1), PlanarBody(1.0, -1.0, 0.0, 0.2)])
    assert (both.mass, both.ahead, both.left) == (2.0, 0.0, 0.0)
    assert both.inertia == pytest.approx(2.3, rel=1e-15)
    lopsided = combine([PlanarBody(3.0, 1.0, 2.0, 0.0), PlanarBody(1.0, -3.0, 2.0, 0.0)])
    assert (lopsided.ahead, lopsided.left) == (0.0, 2.0)
    assert lopsided.inertia == pytest.approx(3 * 1 + 1 * 9)


@pytest.mark.parametrize("n", [2, 3])
def test_combined_kinetic_energy_is_the_uncombined_one(n):
    """T of the file's payloads, each its own body, equals T of the combined one exactly (as
    polynomials in qdot, sin phi, cos phi, at the file's numbers): M, C and everything after
    it follow from T."""
    items = _payloads(n, 10 + n)
    rb = from_dict({**BASE, "payload": items}, "many")
    assert len(rb.payloads) == 1 and rb.combined is not None
    assert rb.combined.mass == pytest.approx(sum(p["mass"] for p in items), rel=1e-15)
    separate = tuple(
        Payload(*(sp.Float(p[k], 30) for k in ("mass", "inertia", "ahead", "left"))) for p in items
    )
    defaults = {q.symbol: sp.Float(q.default, 30) for q in rb.params}
    T_separate = kinetic_energy(separate).subs(defaults)
    T_combined = kinetic_energy(rb.payloads).subs(defaults)
    diff = sp.expand(T_separate - T_combined)
    coeffs = sp.Poly(diff, *s.qdot, sp.sin(s.phi), sp.cos(s.phi)).coeffs() if diff != 0 else []
    assert (
        max((abs(float(c)) for c in coeffs), default=0.0) < 1e-14
    )  # the combination is in doubles
    # and the comparison can fail: one payload moved by 1 mm changes T
    items[0]["ahead"] += 1e-3
    moved = from_dict({**BASE, "payload": items}, "moved")
    T_moved = kinetic_energy(moved.payloads).subs(
        {q.symbol: sp.Float(q.default, 30) for q in moved.params}
    )
    assert (
        max(
            abs(float(c))
            for c in sp.Poly(
                sp.expand(T_moved - T_combined), *s.qdot, sp.sin(s.phi), sp.cos(s.phi)
            ).coeffs()
        )
        > 1e-6
    )


def test_combined_parameters_are_named_and_signed():
    rb = from_dict({**BASE, "payload": _payloads(3, 1)}, "three")
    names = [q.name for q in rb.params]
    assert names[-4:] == ["m_p1", "I_p1", "x_p1", "y_p1"] and "m_p2" not in names
    fields = {q.name: q.field for q in rb.params}
    assert fields["m_p1"] == "payload[1..3] combined.mass"
    checks = {q.name: q.check for q in rb.params}
    assert (checks["m_p1"], checks["I_p1"], checks["x_p1"], checks["d"]) == (">0", ">=0", "", "")
    one = from_dict({**BASE, "payload": _payloads(1, 1)}, "one")
    assert one.combined is None and {q.field for q in one.params} >= {"payload[1].mass"}


def _robot_file(path, n: int, seed: int) -> None:
    lines = [f'name = "p{n}"', "[platform]"]
    lines += [f"{k} = {v!r}" for k, v in BASE["platform"].items()]
    lines += ["[wheels]"] + [f"{k} = {v!r}" for k, v in BASE["wheels"].items()]
    for item in _payloads(n, seed):
        lines += ["[[payload]]"] + [f"{k} = {v!r}" for k, v in item.items()]
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.slow
def test_thirty_payloads_derive_in_the_time_of_one(tmp_path):
    """Issue 31: 4 payloads took 7 s, 8 took 123 s, 30 were killed after 900 s. Combined, 30
    cost what 1 does: `derive --robot FILE` (functions, claims, C; a fresh process and an
    empty cache each) under 2x, the best of two runs each against load on a shared machine."""
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache")}

    def best(n: int) -> float:
        times = []
        for k in range(2):
            robot = tmp_path / f"p{n}_{k}.toml"
            _robot_file(robot, n, 100 + k)
            cmd = [sys.executable, "-m", "derive", "--robot", str(robot), "--jobs", "1"]
            cmd += ["--out", str(tmp_path / f"out{n}_{k}"), "--quiet"]
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, env=env, capture_output=True)
            times.append(time.perf_counter() - t0)
        claims = json.loads((tmp_path / f"out{n}_0" / "claims.json").read_text())
        assert "holds" in json.dumps(claims)
        return min(times)

    one, thirty = best(1), best(30)
    print(f"\nderive --robot: 1 payload {one:.2f} s, 30 payloads {thirty:.2f} s")
    assert thirty < 2 * one, (one, thirty)
