"""verify --claim-timeout: a claim SymPy cannot finish reads undecided, the report survives."""

from __future__ import annotations

import json
import time

import pytest

from tests.test_cli import _one_error_line, run

ENDLESS = """
[[claim]]
id = "endless"
kind = "nonnegative"
expression = "(e_x + e_y + e_phi + v + omega + d)**40"

[[claim]]
id = "quick"
kind = "nonnegative"
expression = "e_x**2"
"""


def test_a_claim_past_its_time_limit_reads_undecided(tmp_path):
    claims = tmp_path / "endless.toml"
    claims.write_text(ENDLESS)
    t0 = time.perf_counter()
    proc = run("verify", "--claims", str(claims), "--claim-timeout", "2", "--no-cache", "--json")
    assert proc.returncode == 0, proc.stderr
    assert time.perf_counter() - t0 < 60
    rows = {c["id"]: c for c in json.loads(proc.stdout)["claims"]}
    assert rows["endless"]["status"] == "undecided" and "time limit" in rows["endless"]["note"]
    assert rows["quick"]["status"] == "holds"  # the next claim is checked as usual
    gate = run("verify", "--claims", str(claims), "--claim-timeout", "2", "--fail-on", "undecided")
    assert gate.returncode == 1


def test_a_bad_time_limit_is_one_line():
    for args in (("verify",), ("verify", "--mutations")):  # the mutation run reads it too
        proc = run(*args, "--claim-timeout", "-1")
        assert proc.returncode == 2 and "--claim-timeout -1" in _one_error_line(proc)


def test_a_bad_jobs_count_is_one_line():
    for args in (("verify", "--jobs", "0"), ("verify", "--mutations", "--jobs", "0")):
        proc = run(*args)
        assert proc.returncode == 2 and "--jobs 0: must be at least 1" in _one_error_line(proc)


def test_a_cpu_time_limit_counts_cpu_and_fires_again_if_swallowed():
    """time_limit(cpu=True) interrupts busy work after its CPU seconds; a handler that
    swallows the first TimeLimit does not lift the limit (the timer fires again)."""
    from derive.process.timelimit import TimeLimit, time_limit

    t0 = time.process_time()
    with pytest.raises(TimeLimit, match="timed out after 0.2 s of CPU time"):
        with time_limit(0.2, cpu=True):
            try:
                while True:
                    pass
            except TimeLimit:  # swallowed, as library code might
                pass
            while True:
                pass
    assert 0.2 <= time.process_time() - t0 < 5
    with time_limit(5, cpu=True):  # left in time: nothing raised, the timer cancelled
        sum(range(1000))
    time.sleep(0.05)


def test_the_mutation_runs_json_names_a_timed_out_check(monkeypatch, capsys):
    """verify --mutations --json: a mutant whose own check timed out is not judged, not
    caught, and named with its note; the progress line per claim goes to stderr."""
    import derive.pipeline.verify as verify
    from derive.checker.mutation import Mutant, Outcome, Site, score
    from wmr_sym.app.cli import main

    note = "the check timed out after 60 s of CPU time (its time limit)"
    m = Mutant("eq3", Site("claim", "printed", (), "x"), "flip", "-x", "flip term 'x'")
    outs = [Outcome(m, True, "undecided", "", note, False, False, {}, {"eq3": note})]

    def fake(seed, workers, timeout, progress, paths=(), with_paper=False):
        assert (list(paths), with_paper) == ([], False)
        assert timeout == 60.0  # --claim-timeout's default, read as CPU seconds per check
        progress("eq3", outs, 1.0)
        return {**score(outs), "reads": [], "outcomes": outs}

    monkeypatch.setattr(verify, "mutation_report", fake)
    assert main(["verify", "--mutations", "--json", "--jobs", "1"]) == 0
    out, err = capsys.readouterr()
    doc = json.loads(out)
    assert (doc["mutants"], doc["judged"], doc["caught"]) == (1, 0, 0)
    assert doc["stopped"] == [["eq3", "flip term 'x'", {"eq3": note}]]
    assert "eq3: 1 mutants, caught 0/1" in err
