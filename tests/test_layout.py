"""The package's layout keeps its rules: no import cycles, no private names across modules, old names that warn.

Imports are read from the source (``ast``): at module level and inside functions alike, so a function-level
import that dodges a cycle is a cycle here; only ``if TYPE_CHECKING:`` blocks (annotations) are left out.
"""

from __future__ import annotations

import ast
import importlib
import sys
import warnings
from pathlib import Path

import pytest

import lapgrasp
from lapgrasp._moved import MOVED

PACKAGE = Path(lapgrasp.__file__).resolve().parent


def module_name(path: Path) -> str:
    """``lapgrasp.x.y`` of ``lapgrasp/x/y.py`` (a package by its ``__init__.py``)."""
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in PACKAGE.rglob("*.py")}


def _annotations_only(tree: ast.AST) -> set[int]:
    """The ids of the nodes under ``if TYPE_CHECKING:``."""
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", getattr(node.test, "attr", None)) == "TYPE_CHECKING":
            skip.update(id(n) for n in ast.walk(node))
    return skip


def imports(name: str) -> list[tuple[str, str]]:
    """``(module, imported name)`` of every lapgrasp import in module ``name`` (``""`` for ``import x``)."""
    path = MODULES[name]
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skip = _annotations_only(tree)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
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
    assert "lapgrasp.loop" in edges["lapgrasp.controllers"]
    assert "lapgrasp.simulation" in edges["lapgrasp.experiments.compare"]


def test_no_import_cycles_even_through_function_level_imports():
    assert cycles(graph()) == []


def test_no_module_imports_the_package_root():
    # lapgrasp/__init__ imports every module: a module that imports it back closes a cycle through it
    assert [m for m, e in graph().items() if "lapgrasp" in e and m != "lapgrasp"] == []


def test_no_module_imports_another_modules_private_names():
    # the package's private modules (_io, _typing, _version, _moved) are shared by design; their names are public
    private = [(name, module, imported) for name in MODULES for module, imported in imports(name)
               if imported.startswith("_") and not imported.startswith("__") and module != name
               and f"{module}.{imported}" not in MODULES]
    assert private == []


@pytest.mark.parametrize("old", sorted(MOVED))
def test_an_old_module_name_warns_and_is_the_moved_module(old):
    sys.modules.pop(old, None)  # the shim runs again (the moved module itself stays loaded)
    with pytest.warns(DeprecationWarning, match=rf"{old} is now {MOVED[old]}; import it from there"):
        module = importlib.import_module(old)
    assert module is importlib.import_module(MOVED[old])
    assert sys.modules[old] is module
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the new name is quiet
        importlib.import_module(MOVED[old])


def test_keyword_only_arguments_given_by_position_still_work_with_a_warning():
    from lapgrasp._moved import keywords_were_positional

    @keywords_were_positional
    def f(a, b=0, *, flag=False, other=None):
        return a, b, flag, other

    assert f(1, 2, flag=True) == (1, 2, True, None)  # by keyword: quiet
    with pytest.warns(DeprecationWarning, match=r"f\(\): pass flag, other by keyword"):
        assert f(1, 2, True, "x") == (1, 2, True, "x")
    with pytest.raises(TypeError):  # more than it ever took: Python's own error
        f(1, 2, True, "x", 5)
    import inspect

    assert list(inspect.signature(f).parameters) == ["a", "b", "flag", "other"]  # help() shows the new signature


def test_the_public_functions_whose_booleans_became_keyword_only_accept_them_by_position_for_now():
    from lapgrasp.controllers import Gains

    gains = Gains.of(2, 1.0, 2.0, 0.5)
    with pytest.warns(DeprecationWarning, match="pass integral, allow_unstable by keyword"):
        gains.validate(True, False)
    from conftest import SECTION5_XACRO

    robot = lapgrasp.load_robot(SECTION5_XACRO)
    with pytest.warns(DeprecationWarning, match="pass saturate by keyword"):
        controller = lapgrasp.ComputedTorque(robot, Gains.of(2, 100.0, 20.0), True)
    assert controller.saturate and controller.limit is not None


def test_the_old_viewer_server_name_still_runs_as_a_script():
    import subprocess

    done = subprocess.run([sys.executable, "-m", "lapgrasp.viewer_server", "--help"], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0 and "--zmq-port" in done.stdout, done.stderr


def test_a_warning_inside_a_shimmed_function_points_at_its_caller(tmp_path):
    import pinocchio as pin

    from lapgrasp.codegen import compile_dynamics
    from lapgrasp.exceptions import CacheWarning

    folder = tmp_path / "not-a-folder"
    folder.write_text("a file where the cache would go")
    with pytest.warns(CacheWarning) as caught:
        compile_dynamics(pin.buildSampleModelManipulator(), cache_dir=folder, verify=False)
    assert caught[0].filename == __file__
