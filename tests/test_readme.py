"""The README's Python example runs as written and is the run it says it is."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import lapgrasp

README = Path(__file__).resolve().parents[1] / "README.md"


def test_the_readme_example_is_the_paper_fig8_scenario(tmp_path, monkeypatch):
    block = re.search(r"## Example\n\n```python\n(.*?)```", README.read_text(encoding="utf-8"), re.S)
    assert block, "the README has no Python example under ## Example"
    monkeypatch.chdir(tmp_path)  # it saves fig8.png and fig8.csv where it runs
    namespace: dict = {}
    exec(compile(block.group(1), "README.md", "exec"), namespace)  # noqa: S102 - our own README
    example = namespace["result"].metrics()
    scenario = lapgrasp.load_scenario("paper-fig8").run().metrics()
    assert example.keys() == scenario.keys()
    for key, value in scenario.items():
        assert example[key] == pytest.approx(value, rel=1e-12, abs=0.0), key
    assert (tmp_path / "fig8.png").is_file() and (tmp_path / "fig8.csv").is_file()
