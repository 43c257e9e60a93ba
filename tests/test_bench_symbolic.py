"""The symbolic bench: each task divided by the baseline of its own round, medians judged."""

from __future__ import annotations

from pathlib import Path

from wmr_sym.app import bench_symbolic


def test_ratios_are_per_round_and_judged(monkeypatch):
    """Round 1 runs everything at 1x speed, round 2 at 3x slower: the ratios are the same
    in both rounds, so a machine that slows down between rounds does not move them."""
    base = {"baseline": 2.0, "check": 6.0, "verify": 4.0, "robot": 5.0}
    calls: list[tuple[str, Path]] = []

    def cpu(text: str) -> float:
        if text.endswith(".textbook"):
            return base["baseline"]
        if " derive --check" in text:
            return base["check"]
        if "--robot" in text:
            return base["robot"]
        if "--objects" in text or "--symbols" in text:
            return 0.5
        return base["verify"]

    def fake_run(cmd, cache):
        text = " ".join(cmd)
        calls.append((text, cache))
        slow = 3.0 if "r1-" in str(cache) else 1.0
        # (CPU, wall): the wall time also waits in a queue that only the baseline misses
        wait = 0.0 if text.endswith(".textbook") else 7.0 * slow
        return cpu(text) * slow, cpu(text) * slow + wait

    monkeypatch.setattr(bench_symbolic, "_run", fake_run)
    res = bench_symbolic.run_symbolic(small=False)
    assert res["rounds"] == 3
    assert res["ratios"]["derive_check"] == 3.0 and res["ratios"]["robot_cold"] == 2.5
    assert res["ratios"]["verify_objects"] == 0.25
    judged = {k: t["met"] for k, t in res["targets"].items()}
    assert judged == {
        "derive_check": True,  # 3 <= 3 (the bound itself is met)
        "verify_cold": True,  # 2 <= 3
        "verify_warm": False,  # 2 > 0.5
        "verify_objects": True,  # 0.25 <= 0.3
        "verify_symbols": True,
        "robot_cold": False,  # 2.5 > 2
    }
    # the wall ratios are shown, and moved by the queue; the verdicts are the CPU ratios'
    assert res["wall_ratios"]["derive_check"] == 6.5 and res["seconds"]["baseline"] == 2.0
    text = bench_symbolic.format_symbolic(res)
    assert text.count("MISSED") == 2 and text.count(" met") == 4
    # the warm verify reuses the cold run's cache folder; the cold tasks each get a new one
    caches = {c for t, c in calls if "verify --json" in t}
    assert len(caches) == 3  # one per round, shared by cold and warm
    cold = [c for t, c in calls if " derive --check" in t or "--robot" in t]
    assert len(set(cold)) == len(cold)
    # the judged commands run in one process, as the baseline; the default one is shown
    judged_cmds = [t for t, _ in calls if "wmr_sym.app.cli" in t]
    assert sum("--jobs 1" not in t for t in judged_cmds) == 3 * 3  # objects, symbols, all cores
    assert sum(t.endswith("derive --check --quiet") for t in judged_cmds) == 3
    assert res["ratios"]["derive_check_all_cores"] == 3.0
    assert "derive_check_all_cores" not in res["targets"]
    assert "shown, not judged" in text


def test_run_measures_the_commands_cpu_not_its_wait(tmp_path):
    """A command that computes for ~0.2 s of CPU and sleeps 0.4 s: ``_run`` gives its CPU
    (the sleep, like a wait for a core on a loaded machine, is not counted) and its wall
    time beside it."""
    import sys

    code = (
        "import time\n"
        "t = time.process_time()\n"
        "while time.process_time() - t < 0.2: pass\n"
        "time.sleep(0.4)\n"
    )
    cpu, wall = bench_symbolic._run([sys.executable, "-c", code], tmp_path)
    assert 0.2 <= cpu < 0.2 + 0.35  # its loop, plus the interpreter's start
    assert wall >= 0.6 and wall - cpu >= 0.35


def test_the_rounds_baseline_is_the_mean_of_a_run_before_and_one_after(monkeypatch):
    """The baseline runs first and last in each round; a task is divided by the mean of the
    two (here 1 s before and 3 s after: 2 s), not by either run alone."""
    order: list[str] = []

    def fake_run(cmd, cache):
        text = " ".join(cmd)
        if text.endswith(".textbook"):
            order.append("baseline")
            cpu = 3.0 if str(cache).endswith("-end") else 1.0
        else:
            order.append("task")
            cpu = 6.0 if " derive --check" in text else 1.0
        return cpu, cpu

    monkeypatch.setattr(bench_symbolic, "_run", fake_run)
    res = bench_symbolic.run_symbolic(small=True)
    assert order[0] == order[-1] == "baseline" and order.count("baseline") == 2
    assert res["seconds"]["baseline"] == 2.0
    assert res["ratios"]["derive_check"] == 3.0 and res["wall_ratios"]["derive_check"] == 3.0


def test_a_verdict_the_rounds_split_on_says_so(monkeypatch):
    """Rounds whose ratios fall on both sides of a target (2.5x, 3.5x, 2.9x against 3x) give
    the median's verdict, and say that the rounds split; rounds all on one side do not."""
    check = iter([2.5, 3.5, 2.9])

    def fake_run(cmd, cache):
        text = " ".join(cmd)
        if text.endswith(".textbook"):
            cpu = 1.0
        elif text.endswith("derive --check --quiet --jobs 1"):
            cpu = next(check)
        else:
            cpu = 0.01
        return cpu, cpu

    monkeypatch.setattr(bench_symbolic, "_run", fake_run)
    res = bench_symbolic.run_symbolic(small=False)
    assert res["ratio_range"]["derive_check"] == [2.5, 3.5]
    t = res["targets"]["derive_check"]
    assert t["met"] and t["split"] and not res["targets"]["verify_cold"]["split"]
    lines = bench_symbolic.format_symbolic(res).splitlines()
    check_line = next(x for x in lines if x.startswith(bench_symbolic.LABELS["derive_check"]))
    assert "2.50-3.50" in check_line and "met (the rounds fall on both sides" in check_line
    assert sum("both sides" in x for x in lines) == 1
