"""The benchmark script runs, and its straightforward baseline computes the same loop."""

from __future__ import annotations

import re
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def test_benchmark_prints_its_table(capsys):
    sys.path.insert(0, str(BENCH))
    try:
        import run as bench
    finally:
        sys.path.remove(str(BENCH))
    assert bench.main(["--steps", "200", "--repeats", "1", "--study-points", "50", "--study-seconds", "0.2"]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if "dof)" in line]
    assert len(rows) == 5
    for row in rows:  # the baseline and the kernel agree on every plant
        agree = float(re.search(r"\|q - q_plain\| = ([0-9.e+-]+) rad", row).group(1))
        assert agree < 1e-12
    assert "target: loop <= 6 us/step on the Section 5 plant" in out
    assert "at N = 1000" in out and "study: 50 gain sets" in out
    assert len([line for line in out.splitlines() if line.startswith("computed-torque")]) == 4
