"""Every notebook runs, end to end, in a real kernel (short-run setting)."""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
#: An absolute path of this machine in an output; not inside base64 (images, meshes), where "/tmp/" can occur.
ABSOLUTE_PATH = re.compile(r"(?<![A-Za-z0-9+/])/(?:work|tmp|root|home|Users|private|var/folders)/[^\s\"'<>]*")


def _output_texts(nb) -> list[str]:
    """The text of every output of every code cell: streams, tracebacks and every MIME type but images."""
    texts = []
    for cell in nb.cells:
        for out in cell.get("outputs", []) if cell.cell_type == "code" else []:
            if out.output_type == "stream":
                texts.append(out.text)
            elif out.output_type == "error":
                texts.append("\n".join(out.traceback))
            else:
                texts += [v if isinstance(v, str) else json.dumps(v) for k, v in out.get("data", {}).items()
                          if not k.startswith("image/")]
    return texts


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
    # outputs are for anyone's machine: no path of this one (the output folder, the repository, a cache)
    leaks = sorted({m.group(0) for text in _output_texts(nb) for m in ABSOLUTE_PATH.finditer(text)})
    assert not leaks, f"{path.name} prints absolute paths: {leaks[:5]}"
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


def test_notebooks_read_as_lessons():
    """A student can follow each notebook: a Markdown introduction first, the maths in LaTeX, and a Markdown
    conclusion last that quotes the numbers (no execution)."""
    math = re.compile(r"\$[^$\n]+\$")
    for path in NOTEBOOKS:
        cells = nbformat.read(path, as_version=4).cells
        first, last = cells[0], cells[-1]
        assert first.cell_type == "markdown", f"{path.name}: the first cell is not Markdown"
        title, _, intro = first.source.strip().partition("\n")
        assert title.startswith("# "), f"{path.name}: the introduction has no title"
        assert len(intro.split()) >= 40, f"{path.name}: the introduction says too little ({len(intro.split())} words)"
        markdown = "\n".join(c.source for c in cells if c.cell_type == "markdown")
        assert math.search(markdown), f"{path.name}: no LaTeX maths ($...$) in its Markdown"
        assert last.cell_type == "markdown", f"{path.name}: the last cell is not a Markdown conclusion"
        heading, _, body = last.source.strip().partition("\n")
        assert heading.startswith("#") and "conclusion" in heading.lower(), \
            f"{path.name}: the last cell is not headed as a conclusion: {heading!r}"
        assert re.search(r"\d", body), f"{path.name}: the conclusion quotes no number"
