"""Write ``index.html`` beside the notebooks' HTML (``make notebooks-html``): a link to each, with its title.

Usage: ``python notebooks/make_index.py OUT_DIR`` (the folder nbconvert wrote into). Each notebook's title is
its first Markdown heading; the page lists them in file order with the first sentence after the heading.
"""

from __future__ import annotations

import html
import json
import re
import sys
from pathlib import Path

NOTEBOOKS = Path(__file__).resolve().parent


def entries(folder: Path = NOTEBOOKS) -> list[tuple[str, str, str]]:
    """``(html name, title, first sentence)`` of every notebook in ``folder``, in file order."""
    out = []
    for path in sorted(folder.glob("*.ipynb")):
        cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
        text = next(("".join(c["source"]) for c in cells if c["cell_type"] == "markdown"), "")
        title = next((line.lstrip("# ").strip() for line in text.splitlines() if line.startswith("#")), path.stem)
        body = " ".join(line for line in text.splitlines() if line and not line.startswith("#"))
        # the first sentence: a stop followed by a capital, not the stop of "Figs." or "eq."
        first = re.split(r"(?<!\bFigs)(?<!\bFig)(?<!\beq)(?<=[.!?])\s+(?=[A-Z])", body, maxsplit=1)[0] if body else ""
        # plain text for the page: no Markdown marks, TeX spacing or math delimiters
        first = re.sub(r"\\[,;!]", " ", first).replace("\\theta", "theta")
        first = re.sub(r"[`*$]", "", first)
        out.append((f"{path.stem}.html", title, first))
    return out


def write_index(out_dir: Path, folder: Path = NOTEBOOKS) -> Path:
    """Write ``out_dir/index.html`` linking every notebook's HTML; return its path."""
    items = "\n".join(f'  <li><a href="{html.escape(name)}">{html.escape(title, quote=False)}</a><br>'
                      f"{html.escape(first, quote=False)}</li>" for name, title, first in entries(folder))
    page = ("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>lapgrasp notebooks</title></head>\n"
            f"<body>\n<h1>lapgrasp notebooks</h1>\n<ol>\n{items}\n</ol>\n</body></html>\n")
    path = Path(out_dir) / "index.html"
    path.write_text(page, encoding="utf-8")
    return path


if __name__ == "__main__":
    print(f"wrote {write_index(Path(sys.argv[1]))}")
