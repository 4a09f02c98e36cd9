"""Every notebook runs, end to end, in a real kernel (short-run setting)."""

from __future__ import annotations

import time
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def test_notebooks_are_committed_without_outputs():
    assert [p.name[:3] for p in NOTEBOOKS] == ["01_", "02_", "03_", "04_", "05_", "06_", "07_"]
    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=4)
        for cell in nb.cells:
            if cell.cell_type == "code":
                assert not cell.outputs and cell.execution_count is None, f"{path.name} has outputs: strip them"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path, monkeypatch):
    monkeypatch.setenv("LAPGRASP_SHORT", "1")
    monkeypatch.setenv("LAPGRASP_NOTEBOOK_OUT", str(tmp_path))
    nb = nbformat.read(path, as_version=4)
    start = time.monotonic()
    # the kernel inherits this process's environment, short-run setting included
    NotebookClient(nb, timeout=300, kernel_name="python3",
                   resources={"metadata": {"path": str(path.parent)}}).execute()  # a failing cell raises
    elapsed = time.monotonic() - start
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
    # every matplotlib figure a cell shows is rendered as an image, not as its text repr
    shown = [o.data for c in nb.cells if c.cell_type == "code" for o in c.outputs
             if o.output_type in ("display_data", "execute_result")]
    figures = [d for d in shown if d.get("text/plain", "").startswith("<Figure")]
    assert all("image/png" in d for d in figures), f"{path.name} shows figures as text: add %matplotlib inline"
    print(f"{path.name}: {elapsed:.1f} s")


def test_notebooks_use_only_the_public_api():
    """A student copies from the notebooks: no CLI internals, no private names, no model mutated in place."""
    import re

    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=4)
        code = "\n".join(c.source for c in nb.cells if c.cell_type == "code")
        assert "lapgrasp.cli" not in code, path.name
        assert not re.search(r"from lapgrasp[.\w]* import [^\n]*\b_\w+", code), path.name
        assert not re.search(r"\.\s*_\w+\(", code), f"{path.name} calls a private method"
        assert not re.search(r"\.(effortLimit|inertias|armature)\s*(\[.*\])?\s*=", code), f"{path.name} mutates a model"


def test_the_html_index_links_every_notebook_with_its_title(tmp_path):
    import runpy

    index = runpy.run_path(str(NOTEBOOKS[0].parent / "make_index.py"))["write_index"](tmp_path)
    page = index.read_text(encoding="utf-8")
    for path in NOTEBOOKS:
        title = next(line for line in nbformat.read(path, as_version=4).cells[0].source.splitlines()
                     if line.startswith("#")).lstrip("# ").strip()
        assert f'href="{path.stem}.html"' in page and title.replace("&", "&amp;") in page, path.name
