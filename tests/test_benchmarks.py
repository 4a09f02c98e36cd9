"""The benchmark script runs on tiny settings, prints its one table, and checks what it claims."""

from __future__ import annotations

import re
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"

COLUMNS = ("simulate()", "sim rk4", "loop", "1-step call", "reference", "straightfwd", "C++ rnea+aba",
           "batch N=1", "N=1,000", "N=10,000", "bare loop", "cold", "warm", "vs straightfwd", "vs C++")
TARGETS = ("Section 5 simulate() (Euler, 1 ms) >= 150x faster than the straightforward loop",
           "Section 5 loop alone <= 0.08 us/step (Euler)",
           "Section 5 simulate() RK4 <= 0.3 us/step",
           "Section 5 simulate() >= 3x under Pinocchio's C++ rnea + aba per step",
           "Section 5 batch <= 0.05 us/point-step at N = 1,000",
           "Section 5 batch <= 0.05 us/point-step at N = 10,000",
           "UR5 simulate() (Euler) <= 0.5 us/step",
           "UR5 batch <= 0.5 us/point-step",
           "a 10,000 gain sets x 10 s x 1 kHz study <= 15 s wall",
           "cold compile of one (robot, law) <= 10 s (2-DOF, section5)",
           "cold compile of one (robot, law) <= 10 s (2-DOF, wrist)",
           "cold compile of one (robot, law) <= 30 s (UR5)",
           "warm load <= 0.3 s")


def test_benchmark_prints_its_table(capsys):
    sys.path.insert(0, str(BENCH))
    try:
        import run as bench
    finally:
        sys.path.remove(str(BENCH))
    assert bench.main(["--plants", "section5", "--steps", "300", "--short-steps", "100", "--repeats", "1",
                       "--batch-point-steps", "20000", "--study-points", "20", "--study-seconds", "0.05",
                       "--no-compile-times"]) == 0
    lines = capsys.readouterr().out.splitlines()

    header = next(i for i, line in enumerate(lines) if line.startswith("plant"))
    for column in COLUMNS:
        assert column in lines[header], column
    assert "us/step" in lines[header + 1] and "us/pt-step" in lines[header + 1]
    row = lines[header + 2].split()
    assert lines[header + 2].startswith("section5 (2 dof)")
    cells = row[3:]  # after "section5 (2 dof)"
    assert len(cells) == len(COLUMNS)
    timed = [float(c) for c in cells[:11]]  # every timing of this run is a positive number
    assert all(t > 0 for t in timed)
    assert cells[11:13] == ["n/a", "n/a"]  # cold and warm were skipped, and say so
    assert float(cells[13]) > 0 and float(cells[14]) > 0

    # the reference back-end and the straightforward loop give the compiled loop's trajectory
    check = next(line for line in lines if line.startswith("trajectories, section5"))
    gaps = dict(re.findall(r"\|q_compiled - q_(\w+)\| = ([0-9.e+-]+) rad", check))
    assert set(gaps) == {"reference", "straightforward"}
    assert all(float(g) < 1e-12 for g in gaps.values()), gaps

    assert any(line.startswith("study: 20 gain sets x 0.05 s") for line in lines)
    block = lines[lines.index("targets:") + 1:]
    verdicts = [line for line in block if line.startswith("  ")]
    assert len(verdicts) == len(TARGETS)
    for target, line in zip(TARGETS, verdicts, strict=True):
        assert line.startswith(f"  {target}"), (target, line)
        assert re.search(r": (met|NOT met) \(.+\)$", line), line
    # what this run did not measure is never claimed met
    for line in verdicts:
        if "not measured" in line:
            assert ": NOT met (" in line, line
