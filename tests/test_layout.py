"""The package's layout keeps its rules: no import cycles, no private names across modules.

Imports are read from the source (``ast``): at module level, inside functions and under ``if TYPE_CHECKING:``
alike, and ``importlib.import_module("lapgrasp....")`` too, so an import that dodges a cycle at run time (in a
function, for annotations only, or by name) is a cycle here.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import numpy as np
import pytest

import lapgrasp

PACKAGE = Path(lapgrasp.__file__).resolve().parent


def module_name(path: Path) -> str:
    """``lapgrasp.x.y`` of ``lapgrasp/x/y.py`` (a package by its ``__init__.py``)."""
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in PACKAGE.rglob("*.py")}


def _imported_by_name(node: ast.Call) -> str | None:
    """The lapgrasp module ``importlib.import_module("lapgrasp....")`` names, as far as its text says.

    An f-string counts up to its first value: ``f"lapgrasp.controllers.{name}"`` imports the package
    ``lapgrasp.controllers`` (which Python imports before any module in it). ``None``: not such a call.
    """
    func = node.func
    if getattr(func, "attr", getattr(func, "id", None)) != "import_module" or not node.args:
        return None
    arg = node.args[0]
    if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
        return arg.value
    if isinstance(arg, ast.JoinedStr) and arg.values and isinstance(arg.values[0], ast.Constant):
        return str(arg.values[0].value).rsplit(".", 1)[0]  # the part before the computed name
    return None


def imports(name: str) -> list[tuple[str, str]]:
    """``(module, imported name)`` of every lapgrasp import in module ``name`` (``""`` for ``import x``)."""
    path = MODULES[name]
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] == "lapgrasp":
                found += [(target, alias.name) for alias in node.names]
        elif isinstance(node, ast.Import):
            found += [(alias.name, "") for alias in node.names if alias.name.split(".")[0] == "lapgrasp"]
        elif isinstance(node, ast.Call) and (target := _imported_by_name(node)) is not None:
            if target.split(".")[0] == "lapgrasp":
                found.append((target, ""))
    return found


def graph() -> dict[str, set[str]]:
    """Which lapgrasp modules each module imports (``from . import x`` of a module counts as importing it)."""
    edges: dict[str, set[str]] = {}
    for name in MODULES:
        targets = set()
        for module, imported in imports(name):
            sub = f"{module}.{imported}"
            targets.add(sub if sub in MODULES else module)
        edges[name] = {t for t in targets if t in MODULES and t != name}
    return edges


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while (w := stack.pop()) != v:
                component.append(w)
            component.append(v)
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return found


def test_the_cycle_check_finds_a_cycle_and_reads_relative_imports():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []
    edges = graph()
    # relative imports resolve: the loop's package imports its core, the controllers import the loop
    assert "lapgrasp.loop.core" in edges["lapgrasp.loop"]
    assert "lapgrasp.loop" in edges["lapgrasp.controllers.base"]
    assert "lapgrasp.simulation" in edges["lapgrasp.experiments.compare"]


def test_the_graph_counts_imports_in_functions_for_annotations_and_by_name(tmp_path, monkeypatch):
    source = tmp_path / "x.py"
    source.write_text("import importlib\nfrom typing import TYPE_CHECKING\n\nif TYPE_CHECKING:\n"
                      "    from .results import SimulationResult\n\n\ndef f(name):\n    from .loop import run\n\n"
                      "    return importlib.import_module(f'lapgrasp.controllers.{name}')\n", encoding="utf-8")
    monkeypatch.setitem(MODULES, "lapgrasp.x", source)
    assert sorted(imports("lapgrasp.x")) == [("lapgrasp.controllers", ""), ("lapgrasp.loop", "run"),
                                             ("lapgrasp.results", "SimulationResult")]


def test_no_import_cycles_even_through_function_level_annotation_or_by_name_imports():
    assert cycles(graph()) == []


def test_no_module_imports_the_package_root():
    # lapgrasp/__init__ imports every module: a module that imports it back closes a cycle through it
    assert [m for m, e in graph().items() if "lapgrasp" in e and m != "lapgrasp"] == []


def test_no_module_imports_another_modules_private_names():
    # the package's private modules (_io, _typing, _version, _cache) are shared by design; their names are public
    private = [(name, module, imported) for name in MODULES for module, imported in imports(name)
               if imported.startswith("_") and not imported.startswith("__") and module != name
               and f"{module}.{imported}" not in MODULES]
    assert private == []


def test_a_cache_warning_points_at_the_caller_of_compile_dynamics(tmp_path):
    import pinocchio as pin

    from lapgrasp.codegen import compile_dynamics
    from lapgrasp.exceptions import CacheWarning

    folder = tmp_path / "not-a-folder"
    folder.write_text("a file where the cache would go")
    with pytest.warns(CacheWarning) as caught:
        compile_dynamics(pin.buildSampleModelManipulator(), cache_dir=folder, verify=False)
    assert caught[0].filename == __file__


def test_no_function_of_the_loop_takes_more_than_13_parameters():
    """The loop's functions take their inputs grouped (the issue's bound is 15; ARCHITECTURE.md states 13)."""
    from lapgrasp.controllers.registry import LAW_FILES
    from lapgrasp.loop import core
    from lapgrasp.plant.registry import COMPONENT_FILES

    checked = {}
    for module in (core, *LAW_FILES.values(), *COMPONENT_FILES.values()):
        for name, function in vars(module).items():
            if callable(function) and getattr(function, "__module__", None) == module.__name__ \
                    and hasattr(function, "__code__"):
                code = function.__code__
                checked[f"{module.__name__}.{name}"] = code.co_argcount + code.co_kwonlyargcount
    assert {"lapgrasp.loop.core.integrate", "lapgrasp.loop.core.plant", "lapgrasp.plant.tissue.force"} <= set(checked)
    assert max(checked.values()) <= 13, {k: v for k, v in checked.items() if v > 13}


def test_the_loop_reads_its_grouped_inputs_at_the_rows_the_table_declares():
    """core's G_*, J_*, S_* are the positions of the inputs lapgrasp.loop.inputs declares, and a value of the
    wrong shape is refused by name before the loop sees it."""
    from lapgrasp.exceptions import LoopError
    from lapgrasp.loop import core
    from lapgrasp.loop.inputs import POINT_INPUTS, SHARED_INPUTS, pack, position

    rows = {"G_KP": "kp", "G_KD": "kd", "G_KI": "ki", "G_KO": "ko", "G_KB": "kb", "G_LIM": "lim",
            "J_PHASE": "phase", "J_OFFSET": "offset", "S_STEPS": "steps", "S_DT": "dt", "S_INV_EPS": "inv_eps",
            "S_BAND": "band", "S_K_SETTLE": "k_settle", "S_K_PAYLOAD": "k_payload", "S_RATIO": "ratio"}
    declared = {name for name in vars(core) if re.fullmatch(r"[GJS]_[A-Z_]+", name)} - {"G_SIZE", "J_SIZE"}
    assert declared == set(rows)
    for constant, name in rows.items():
        assert getattr(core, constant) == position(name), constant
    assert core.G_SIZE == sum(i.group == "gains" for i in POINT_INPUTS)
    assert core.J_SIZE == sum(i.group == "joint" for i in SHARED_INPUTS)

    sizes = {"n": 2, "nz": 2, "nx": 1, "pp": 3, "p_theta": 4, "steps": 10}
    values = {"x0": np.zeros((5, 7)), "c_theta": np.zeros((5, 4)), "p_payload": np.zeros((5, 4)),
              "lp": np.zeros((5, 0)), "pp": np.zeros((5, 3)), "dscale": np.ones(5),
              **{name: np.ones((5, 2)) for name in ("kp", "kd", "ki", "ko", "kb", "lim", "amp", "omega")}}
    x0, gains, *_, sine, dscale = pack(POINT_INPUTS, values, sizes, points=5)
    assert gains.shape == (5, core.G_SIZE, 2) and sine.shape == (5, 2, 2) and dscale.shape == (5,)
    with pytest.raises(LoopError, match=r"per-point input 'x0' has shape \(5, 6\); it takes \(5, 7\)"):
        pack(POINT_INPUTS, {**values, "x0": np.zeros((5, 6))}, sizes, points=5)
    with pytest.raises(LoopError, match="per-point input 'pp' is missing"):
        pack(POINT_INPUTS, {k: v for k, v in values.items() if k != "pp"}, sizes, points=5)
