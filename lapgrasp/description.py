"""Robot descriptions: find them, render xacro, and validate the URDF.

A *source* is one of:

- a ``.xacro`` file, rendered with xacrodoc (no ROS needed) into a cache;
- a ``.urdf`` file;
- ``example-robot-data:NAME``, a robot shipped by the example-robot-data
  wheel (``ur5``, ``panda``, ``double_pendulum``, ...);
- the name of a description shipped with lapgrasp (``lapgrasp``,
  ``section5_two_link``).

Every XML document is read with defusedxml first, so a document that declares
entities ("billion laughs") is rejected before any expansion, and the URDF
is checked for physically meaningless inertials and limits before Pinocchio
sees it.

A xacro file is a program: its ``${...}`` expressions are Python, evaluated by
xacro, which is no sandbox. lapgrasp keeps *values* out of that program and
narrows what the program itself can reach:

- every xacro argument (from ``--arg``, a scenario, a study or a result
  sidecar) must be a literal of the kind its declared default implies (a
  finite number, a boolean, or a plain identifier-like string), checked by
  :func:`check_xacro_args` before xacro sees it;
- xacro's expression evaluator (``${...}`` and ``$(eval ...)``) runs, while
  lapgrasp renders, behind :func:`check_expression`: no names or attributes
  that start with ``_``, no frame or code attributes, no ``python`` namespace
  (it holds ``type`` and ``vars``), no builtins beyond arithmetic ones, and no
  string constant holding ``__``;
- a ``.xacro`` from outside lapgrasp's own folder and the working directory
  is loaded with a warning, once, that it runs as code.

While rendering, ``$(find example-robot-data)`` (and the ``package://`` mesh
URIs of its robots) resolve to the installed example-robot-data wheel when no
ROS package path provides that package, so a xacro file can include its URDFs
on a fresh install: ``<xacro:include filename="$(find
example-robot-data)/robots/panda_description/urdf/panda.urdf"/>``. The
arguments a file may be given are those it declares and those declared by the
files it includes by a literal path (relative, or ``$(find PKG)/...``).

xacro cannot delete what an included file declares, so a description may ask
lapgrasp to, in its own namespace ``xmlns:lapgrasp="https://lapgrasp.dev/urdf"``
(:data:`LAPGRASP_NS`)::

    <lapgrasp:remove_subtree link="panda_hand"/>

removes, from the rendered URDF before it is validated and cached, the link
``panda_hand``, every link below it, the joints into those links and the
``<transmission>``s of those joints; then the ``remove_subtree`` elements
themselves (:func:`remove_subtrees`). This is data, not code: one link name per
element, nothing evaluated. It applies to ``.xacro`` sources; a ``.urdf`` that
holds lapgrasp elements is refused.
"""

from __future__ import annotations

import ast
import atexit
import builtins
import contextlib
import functools
import hashlib
import importlib.metadata
import json
import math
import os
import re
import shutil
import tempfile
import threading
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import CodeType
from typing import Any, TypeVar, cast
from xml.dom import Node, minidom
from xml.etree.ElementTree import Element, ParseError
from xml.parsers.expat import ExpatError

import defusedxml
import defusedxml.ElementTree as safe_et
import defusedxml.minidom as safe_minidom
import numpy as np

from . import _cache, limits
from ._io import atomic_write as atomic_write  # re-exported: lapgrasp.description.atomic_write
from ._io import atomic_write_text as atomic_write_text
from ._io import replace_atomically as replace_atomically
from .exceptions import (
    CacheWarning,
    DescriptionError,
    DescriptionNotFound,
    NameNotFound,
    UntrustedDescriptionWarning,
)

ERD_PREFIX = "example-robot-data:"
_ERD_DISTRIBUTION = "example-robot-data"
#: The ROS package name by which ``$(find ...)`` and ``package://`` name example-robot-data.
ERD_PACKAGE = "example-robot-data"
#: The XML namespace of lapgrasp's own elements in a description (``<lapgrasp:remove_subtree .../>``).
LAPGRASP_NS = "https://lapgrasp.dev/urdf"
#: What lapgrasp does to xacro's output (:func:`remove_subtrees`); part of the cache key.
_POSTPROCESSING = "remove_subtree/1"


@dataclass(frozen=True)
class Description:
    """A URDF on disk, ready for Pinocchio.

    Attributes:
        source: What the user asked for (path or name).
        urdf_path: The URDF file (rendered from xacro when the source is one); ``None`` for a robot built
            from an in-memory Pinocchio model.
        package_dirs: Folders that ``package://`` mesh URIs resolve against.
        args: The xacro arguments used (empty for a URDF).
    """

    source: str
    urdf_path: Path | None
    package_dirs: tuple[Path, ...] = ()
    args: Mapping[str, str] = field(default_factory=dict)


def data_dir() -> Path:
    """The folder holding lapgrasp's own descriptions (``urdf/``)."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "urdf", here.parent / "urdf"):
        if candidate.is_dir():
            return candidate
    raise DescriptionNotFound(f"lapgrasp's urdf/ folder is missing beside {here}; reinstall lapgrasp")


def builtin_descriptions() -> dict[str, Path]:
    """The descriptions lapgrasp ships, by name (file name less ``.urdf.xacro``)."""
    return {p.name.removesuffix(".urdf.xacro"): p for p in sorted(data_dir().glob("*.urdf.xacro"))}


def cache_dir() -> Path:
    """Where rendered xacro files are cached: ``$LAPGRASP_CACHE/urdf`` or ``~/.cache/lapgrasp/urdf``."""
    return _cache.folder("urdf")


def example_robot_data_share() -> Path:
    """The ``share`` folder of the installed example-robot-data wheel.

    Its 6.x wheel has no Python module: the URDFs live under
    ``cmeel.prefix/share/example-robot-data`` among the distribution's files.
    """
    try:
        dist = importlib.metadata.distribution(_ERD_DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError as e:
        raise DescriptionNotFound(
            "example-robot-data is not installed; pip install example-robot-data"
        ) from e
    for f in dist.files or ():
        parts = Path(str(f)).parts
        if len(parts) >= 3 and parts[-1] == "package.xml" and parts[-2] == "example-robot-data" \
                and parts[-3] == "share":
            return Path(str(dist.locate_file(Path(*parts[:-2])))).resolve()
    raise DescriptionNotFound("example-robot-data is installed but ships no share/example-robot-data folder")


def example_robot_data_robots() -> dict[str, Path]:
    """Every URDF that example-robot-data ships, by file stem (``ur5_robot``, ``panda``, ...)."""
    robots_dir = example_robot_data_share() / "example-robot-data" / "robots"
    found: dict[str, Path] = {}
    for p in sorted(robots_dir.glob("*/*/*.urdf")):
        found.setdefault(p.stem, p)
    return found


def resolve_example_robot(name: str) -> Path:
    """The URDF path of example-robot-data robot ``name``.

    Args:
        name: A file stem; ``NAME_robot`` is tried too, so ``ur5`` finds
            ``ur5_robot.urdf`` as example-robot-data's own loaders do.

    Raises:
        NameNotFound: no such robot, listing those there are.
    """
    robots = example_robot_data_robots()
    for stem in (name, f"{name}_robot"):
        if stem in robots:
            return robots[stem]
    aliases = example_robot_aliases()
    shown = [f"{stem} (or {alias})" if (alias := stem.removesuffix("_robot")) in aliases else stem
             for stem in sorted(robots)]
    error = NameNotFound("example-robot-data robot", name, sorted(robots))
    suggestion = did_you_mean(close_names(name, [*robots, *aliases]))
    error.args = (f"unknown example-robot-data robot {name!r}{f' ({suggestion})' if suggestion else ''}; "
                  f"valid names: {', '.join(shown)}",)
    raise error


def example_robot_aliases() -> dict[str, str]:
    """The short names of example-robot-data robots: ``ur5`` for ``ur5_robot``, as its own loaders take them.

    Returns:
        Each alias and the file stem it names (a stem that is itself a robot's is not an alias).
    """
    robots = example_robot_data_robots()
    return {stem.removesuffix("_robot"): stem for stem in sorted(robots)
            if stem.endswith("_robot") and stem.removesuffix("_robot") not in robots}


def close_names(name: str, names: Iterable[str], n: int = 3) -> list[str]:
    """The names of ``names`` closest to ``name`` (:func:`difflib.get_close_matches`), the closest first.

    Args:
        name: The name asked for.
        names: The names that exist.
        n: The most names returned.
    """
    import difflib

    return difflib.get_close_matches(name, list(dict.fromkeys(names)), n=n, cutoff=0.6)


def did_you_mean(names: Sequence[str]) -> str:
    """``did you mean 'a', 'b' or 'c'?`` for a refusal's message; empty when there is nothing to suggest.

    Args:
        names: The suggestions (:func:`close_names`), the likeliest first.
    """
    if not names:
        return ""
    quoted = [repr(n) for n in names]
    return f"did you mean {' or '.join([', '.join(quoted[:-1]), quoted[-1]] if len(quoted) > 1 else quoted)}?"


def check_xml(path: Path) -> Element:
    """Parse ``path`` safely: no entity declarations, no external references.

    Args:
        path: The XML file.

    Returns:
        Its root element.
    """
    try:
        root = safe_et.parse(str(path), forbid_dtd=False, forbid_entities=True, forbid_external=True).getroot()
        return cast(Element, root)
    except defusedxml.DefusedXmlException as e:
        raise DescriptionError(
            f"{path}: XML entity declarations are not allowed in robot descriptions ({type(e).__name__}); "
            "remove the <!DOCTYPE>/<!ENTITY> block"
        ) from e
    except ParseError as e:
        raise DescriptionError(f"{path}: malformed XML: {e}") from e
    except OSError as e:
        raise DescriptionNotFound(f"{path}: cannot read: {e.strerror}") from e


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _is_xacro(el: Element, name: str) -> bool:
    return isinstance(el.tag, str) and _local(el.tag) == name and "xacro" in el.tag


_FIND_INCLUDE = re.compile(r"\$\(find\s+([A-Za-z0-9_-]+)\)(/[^$]*)")


def _literal_include(spec: str, beside: Path) -> Path | None:
    """The file a ``<xacro:include filename=...>`` names, if it is a literal path; ``None`` otherwise.

    Literal: a path without ``$`` (relative to the including file, as xacro resolves it), or
    ``$(find PKG)/rest`` without any other substitution. Globs and expressions are not followed.
    """
    spec = spec.strip()
    if any(c in spec for c in "*?["):
        return None
    if "$" not in spec:
        return (beside / spec).resolve()
    m = _FIND_INCLUDE.fullmatch(spec)
    if m is None:
        return None
    from xacrodoc import packages

    _register_packages()
    try:
        return (Path(packages.get_path(m.group(1))) / m.group(2).lstrip("/")).resolve()
    except Exception:  # noqa: BLE001 - rospkg and xacrodoc raise their own types; xacro reports it when rendering
        return None


def xacro_arguments(path: str | Path) -> dict[str, str | None]:
    """The ``<xacro:arg>`` names a xacro file declares, with their defaults.

    Arguments declared by the files it includes by a literal path (:func:`_literal_include`) count too:
    xacro arguments are global, so an included file's are set through the including one. Where two files
    declare the same argument, the first declaration in document order gives the default, as in xacro.

    Args:
        path: The xacro file.
    """
    found: dict[str, str | None] = {}
    seen: set[Path] = set()

    def scan(file: Path) -> None:
        file = file.resolve()
        if file in seen or not file.is_file():
            return
        seen.add(file)
        for el in check_xml(file).iter():
            if _is_xacro(el, "arg"):
                found.setdefault(el.get("name", ""), el.get("default"))
            elif _is_xacro(el, "include") and el.get("filename"):
                included = _literal_include(el.get("filename", ""), file.parent)
                if included is not None:
                    scan(included)

    path = Path(path)
    if not path.is_file():
        check_xml(path)  # the usual "cannot read" error
    scan(path)
    return found


# -- xacro arguments: values are data ------------------------------------------

#: A plain string argument: what a name, a mesh stem, a colour or a relative folder (``.``) can need, and nothing
#: xacro would evaluate: 1 to 256 ASCII letters, digits and ``. _ + -``, any of them first, as the refusal says.
_PLAIN_ARG = re.compile(r"[A-Za-z0-9_.+-]{1,256}")
_BOOLEANS = {"true": "true", "false": "false", "True": "true", "False": "false"}


def _argument_kind(default: str | None) -> str:
    """``number``, ``boolean`` or ``string``: what a xacro argument's declared default implies."""
    if default is None:
        return "string"
    text = default.strip()
    if text in _BOOLEANS:
        return "boolean"
    if text.startswith("${") and text.endswith("}"):
        return "number"  # lapgrasp's own defaults such as ${80*pi/180}
    try:
        float(text)
    except ValueError:
        return "string"
    return "number"


def _literal(path: Path, name: str, value: object, kind: str) -> str:
    """``value`` as the xacro text of a literal ``kind``, or a :class:`DescriptionError` naming ``name``."""
    where = f"xacro argument {name!r} of {path.name}"
    refuse = (f"{where} = {value!r} is not a literal {kind}; xacro would evaluate it as Python, so expressions, "
              "'$', '(', '[' and quotes are refused")
    if kind == "boolean":
        if isinstance(value, bool):
            return "true" if value else "false"
        if isinstance(value, str) and value.strip() in _BOOLEANS:
            return _BOOLEANS[value.strip()]
        raise DescriptionError(f"{refuse}; give true or false")
    if kind == "number":
        if isinstance(value, bool):
            raise DescriptionError(f"{refuse}; give a number such as 0.35")
        if isinstance(value, (int, float)):
            number = value
        elif isinstance(value, str) and re.fullmatch(r"\s*[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?\s*", value):
            number = float(value)
        else:
            raise DescriptionError(f"{refuse}; give a number such as 0.35")
        try:
            x = float(number)
        except OverflowError:
            x = math.inf
        if not math.isfinite(x):
            raise DescriptionError(f"{where} = {value!r} is not finite; give a finite number")
        return repr(x)
    if isinstance(value, str) and _PLAIN_ARG.fullmatch(value):
        return value
    raise DescriptionError(f"{refuse}; give a plain name of letters, digits and . _ + - (at most 256)")


def check_xacro_args(path: str | Path, args: Mapping[str, object] | None) -> dict[str, str]:
    """Validate ``args`` of the xacro file ``path`` as literals and return them as xacro text.

    Each argument must be declared by the file, and its value must be a literal
    of the kind its declared default implies: a finite number (default ``0.35``
    or ``${80*pi/180}``), a boolean (default ``true``/``false``), or a plain
    string of letters, digits and ``. _ + -``. Anything else would be pasted
    into a ``${...}`` expression and run.

    Args:
        path: The xacro file that declares the arguments.
        args: The arguments' values, by name.

    Raises:
        DescriptionError: naming the argument and what it must be.
    """
    path = Path(path)
    declared = xacro_arguments(path)
    out: dict[str, str] = {}
    for name, value in (args or {}).items():
        if name not in declared:
            raise DescriptionError(
                f"{path}: unknown xacro argument {name!r}; declared: {', '.join(sorted(declared)) or '(none)'}"
            )
        out[name] = _literal(path, name, value, _argument_kind(declared[name]))
    return out


# -- xacro expressions: a narrower evaluator ---------------------------------------

#: Builtins an expression may name: arithmetic and conversions, nothing that reaches objects or files.
_SAFE_BUILTINS = frozenset({
    "True", "False", "None", "abs", "all", "any", "bool", "divmod", "float", "int", "len", "list", "dict",
    "map", "max", "min", "pow", "range", "round", "sorted", "str", "sum", "tuple", "zip", "enumerate",
    "reversed", "set", "frozenset", "filter", "repr", "ord", "chr", "isinstance", "slice", "complex", "hash",
})
_BANNED_NAMES = (frozenset(dir(builtins)) - _SAFE_BUILTINS) | {"python"}
#: Attributes that lead from a value to frames, code or globals.
_BANNED_ATTRIBUTE_PREFIXES = ("_", "gi_", "cr_", "ag_", "f_", "tb_", "co_", "func_", "im_")
_BANNED_ATTRIBUTES = frozenset({"format", "format_map", "mro"})
_XACRO_LOCK = threading.RLock()


def check_expression(expr: str) -> CodeType:
    """Compile a xacro expression after refusing what could reach Python's internals.

    Refused: names and attributes starting with ``_``; frame, generator and
    code attributes (``gi_frame``, ``f_globals``, ...); ``format``; string
    constants holding ``__``; the ``python`` namespace (its ``type`` and
    ``vars`` reach ``object.__subclasses__``); and builtins other than
    arithmetic and conversions (``exec``, ``open``, ``getattr``, ...).

    Args:
        expr: The expression's text (what ``${...}`` or ``$(eval ...)`` holds).

    Returns:
        The compiled code object.

    Raises:
        DescriptionError: naming what was refused.
    """
    text = expr.strip()
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as e:
        raise DescriptionError(f"xacro expression {text!r} is not a Python expression: {e.msg}") from e
    for node in ast.walk(tree):
        bad = None
        if isinstance(node, ast.Name) and (node.id.startswith("_") or node.id in _BANNED_NAMES):
            bad = f"the name {node.id!r}"
        elif isinstance(node, ast.Attribute) and (node.attr.startswith(_BANNED_ATTRIBUTE_PREFIXES)
                                                  or node.attr in _BANNED_ATTRIBUTES):
            bad = f"the attribute {node.attr!r}"
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and "__" in node.value:
            bad = "a string holding '__'"
        if bad is not None:
            raise DescriptionError(f"xacro expression {text!r} uses {bad}, which lapgrasp refuses: "
                                   "xacro expressions are arithmetic on properties and arguments")
    return compile(tree, "<xacro expression>", "eval")


@contextlib.contextmanager
def restricted_xacro() -> Iterator[None]:
    """While active, xacro evaluates ``${...}`` and ``$(eval ...)`` behind :func:`check_expression`.

    xacro's own check refuses only names that start with ``__``, which
    ``python.vars(python.type)['__subclasses__']`` gets round; and ``$(eval)``
    runs with every builtin. Both entry points are replaced for the duration
    (xacro is module-global, hence the lock), then restored.
    """
    import xacro
    from xacro import substitution_args

    def safe_eval(expr: str, globals: dict[str, Any],  # noqa: A002 - xacro's signature
                  locals: Mapping[str, Any] | None = None) -> Any:
        code = check_expression(expr)
        globals.update(__builtins__={})
        return eval(code, globals, locals)  # noqa: S307 - checked above, no builtins

    original_eval = substitution_args._eval

    def substitution_eval(expr: str, context: Any) -> Any:
        check_expression(expr)
        return original_eval(expr, context)

    with _XACRO_LOCK:
        saved = xacro.safe_eval, substitution_args._eval
        xacro.safe_eval, substitution_args._eval = safe_eval, substitution_eval
        try:
            yield
        finally:
            xacro.safe_eval, substitution_args._eval = saved


_warned_untrusted: set[Path] = set()


def _warn_if_untrusted(path: Path) -> None:
    """Warn once per file when a xacro file from outside lapgrasp and the working directory is loaded."""
    path = path.resolve()
    trusted = (data_dir().resolve(), Path.cwd().resolve())
    if any(path.is_relative_to(root) for root in trusted) or path in _warned_untrusted:
        return
    _warned_untrusted.add(path)
    warnings.warn(UntrustedDescriptionWarning(
        f"{path} is a xacro file from outside lapgrasp and the working directory: xacro files run Python, like "
        "any code; lapgrasp narrows what its expressions can reach, but load only files you trust"), stacklevel=3)


# -- rendering and the cache -------------------------------------------------------

_ENV_REFERENCE = re.compile(r"\$\((?:env|optenv)\s+([A-Za-z_][A-Za-z0-9_]*)")


def render_xacro(path: str | Path, args: Mapping[str, object] | None = None) -> str:
    """Render a xacro file to URDF text, rejecting unknown or non-literal arguments.

    Args:
        path: The ``.xacro`` file.
        args: Values of its ``<xacro:arg>`` declarations (literals: :func:`check_xacro_args`).

    Raises:
        DescriptionError: unknown or non-literal argument, malformed XML, a refused expression, a xacro error.
    """
    return _render(Path(path), check_xacro_args(path, args))[0]


def _register_packages() -> None:
    """Make ``example-robot-data`` findable by xacrodoc (``$(find ...)``, ``package://``) if nothing else finds it.

    The wheel's share folder has no ``package.xml`` named ``example-robot-data`` (6.0's is
    ``example_robot_descriptions``), so a package search path (``packages.look_in``) would not find it
    under the name its URDFs use; the name is mapped to the folder in xacrodoc's package table instead.
    A package that ROS's own search (``ROS_PACKAGE_PATH``) or an earlier mapping finds is left alone.
    """
    from xacrodoc import packages

    try:
        packages.get_path(ERD_PACKAGE)
        return
    except Exception:  # noqa: BLE001 - rospkg and xacrodoc raise their own "not found" types
        pass
    try:
        folder = example_robot_data_share() / "example-robot-data"
    except DescriptionNotFound:
        return  # not installed: a $(find example-robot-data) fails in xacro, naming the package
    packages.update_package_cache({ERD_PACKAGE: folder})


def _render(path: Path, str_args: Mapping[str, str]) -> tuple[str, list[Path]]:
    """URDF text of ``path`` and every file it read (itself and its includes, resolved).

    The text is xacro's output after :func:`remove_subtrees`.
    """
    import xacro
    from xacrodoc import XacroDoc

    check_xml(path)
    with restricted_xacro():
        _register_packages()
        xacro.all_includes = []
        xacro.init_stacks(str(path.resolve()))  # relative includes resolve beside the file, not the cwd
        try:
            text = XacroDoc.from_file(path, subargs=dict(str_args)).to_urdf_string()
        except DescriptionError as e:
            raise DescriptionError(f"{path}: {e}") from e
        except Exception as e:  # xacro raises many types; report them alike
            refused: BaseException | None = e
            while refused is not None and not isinstance(refused, DescriptionError):
                refused = getattr(refused, "exc", None) or refused.__cause__ or refused.__context__
            if refused is not None:
                raise DescriptionError(f"{path}: {refused}") from e
            detail = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise DescriptionError(f"{path}: xacro failed: {detail}") from e
        finally:
            xacro.init_stacks(None)
        includes = [Path(f).resolve() for f in xacro.all_includes]
    files = [path.resolve()] + [f for f in dict.fromkeys(includes) if f.is_file() and f != path.resolve()]
    return remove_subtrees(text, str(path)), files


def _children(parent: minidom.Element, tag: str) -> list[minidom.Element]:
    """The child elements ``<tag>`` (no namespace) of a minidom element."""
    return [n for n in parent.childNodes
            if isinstance(n, minidom.Element) and n.namespaceURI is None and n.tagName == tag]


def _strip_indentation(node: minidom.Element) -> None:
    """Remove the whitespace-only text nodes below a minidom element, so that it pretty-prints afresh."""
    for child in list(node.childNodes):
        if isinstance(child, minidom.Text) and child.nodeType == Node.TEXT_NODE and not child.data.strip():
            node.removeChild(child)
        elif isinstance(child, minidom.Element):
            _strip_indentation(child)


def remove_subtrees(text: str, where: str) -> str:
    """Apply the ``<lapgrasp:remove_subtree link="LINK"/>`` elements of URDF text.

    Each removes ``LINK``, every link below it, the joints into those links and the ``<transmission>``s
    naming those joints; then the ``remove_subtree`` elements and the ``xmlns`` declaration of
    :data:`LAPGRASP_NS` go. Subtrees are taken in the tree as written, so one may lie inside another.
    Text without lapgrasp's namespace is returned unchanged.

    Args:
        text: The URDF text (xacro's output).
        where: The description, named in messages.

    Raises:
        DescriptionError: a ``remove_subtree`` names no link of the robot, or its root link, or has
            attributes other than ``link``; a lapgrasp element other than ``remove_subtree``; a joint
            left in the robot mimics a removed one; or the XML is unsafe or malformed.
    """
    if LAPGRASP_NS not in text:
        return text
    dom: minidom.Document = _parse_safely(
        where, lambda: safe_minidom.parseString(text, forbid_dtd=False, forbid_entities=True, forbid_external=True),
        ExpatError)
    root = dom.documentElement
    assert root is not None  # a parsed document has its root element
    requests, targets = _subtree_requests(root, where)
    links = {el.getAttribute("name"): el for el in _children(root, "link")}
    joints = _children(root, "joint")

    def link_of(joint: minidom.Element, end: str) -> str:
        ends = _children(joint, end)
        return ends[0].getAttribute("link") if ends else ""

    below: dict[str, list[str]] = {}
    into = set()
    for j in joints:
        below.setdefault(link_of(j, "parent"), []).append(link_of(j, "child"))
        into.add(link_of(j, "child"))
    removed_links: set[str] = set()
    for name in targets:
        if name not in links:
            raise DescriptionError(f"{where}: <lapgrasp:remove_subtree link={name!r}/>: the robot has no link "
                                   f"{name!r}")
        if name not in into:
            raise DescriptionError(f"{where}: <lapgrasp:remove_subtree link={name!r}/>: {name!r} is the root "
                                   "link; removing it would remove the robot")
        stack = [name]
        while stack:
            link = stack.pop()
            if link not in removed_links:
                removed_links.add(link)
                stack.extend(below.get(link, ()))
    removed_joints = [j for j in joints
                      if link_of(j, "child") in removed_links or link_of(j, "parent") in removed_links]
    gone = {j.getAttribute("name") for j in removed_joints}
    for j in joints:
        mimic = _children(j, "mimic")
        if j not in removed_joints and mimic and mimic[0].getAttribute("joint") in gone:
            raise DescriptionError(f"{where}: joint {j.getAttribute('name')!r} mimics "
                                   f"{mimic[0].getAttribute('joint')!r}, which remove_subtree removes")
    transmissions = [tr for tr in _children(root, "transmission")
                     if any(jt.getAttribute("name") in gone for jt in _children(tr, "joint"))]
    for node in [links[n] for n in links if n in removed_links] + removed_joints + transmissions + requests:
        parent = node.parentNode
        assert parent is not None  # each is in the document
        parent.removeChild(node)
    for attr in [a for a, v in root.attributes.items() if a.startswith("xmlns:") and v == LAPGRASP_NS]:
        root.removeAttribute(attr)
    _strip_indentation(root)
    return dom.toprettyxml(indent="  ")  # as xacrodoc writes it


def _subtree_requests(root: minidom.Element, where: str) -> tuple[list[minidom.Element], list[str]]:
    """The lapgrasp elements of a URDF document and the links their ``remove_subtree``s name, checked."""
    requests = list(root.getElementsByTagNameNS(LAPGRASP_NS, "*"))
    targets: list[str] = []
    for el in requests:
        if el.localName != "remove_subtree":
            raise DescriptionError(f"{where}: <{el.tagName}> is not a lapgrasp element; the only one is "
                                   '<lapgrasp:remove_subtree link="LINK"/>')
        names = sorted(el.attributes.keys())
        if names != ["link"] or not el.getAttribute("link").strip():
            raise DescriptionError(f'{where}: <{el.tagName}> takes one attribute, link="LINK"; got '
                                   f"{', '.join(names) or 'none'}")
        targets.append(el.getAttribute("link").strip())
    return requests, targets


def _dependencies(files: list[Path]) -> dict[str, object]:
    """What a rendering depended on: each file's hash, and the environment variables the files name."""
    names: set[str] = set()
    hashes = {}
    for f in files:
        data = f.read_bytes()
        hashes[str(f)] = hashlib.sha256(data).hexdigest()
        names.update(_ENV_REFERENCE.findall(data.decode("utf-8", "replace")))
    return {"files": hashes, "env": {k: os.environ.get(k) for k in sorted(names)}}


def _dependencies_unchanged(manifest: Path, target: Path) -> bool:
    """Whether ``target``, a cached rendering, is the one ``manifest`` recorded, from the same inputs.

    The manifest must name at least one input (the xacro file itself) and hold the hash of the
    rendered URDF: an edited rendering, or a manifest that lists nothing, is rendered again.
    """
    try:
        recorded = json.loads(manifest.read_text(encoding="utf-8"))
        files = [Path(f) for f in recorded["files"]]
        if not files or recorded.get("urdf") != hashlib.sha256(target.read_bytes()).hexdigest():
            return False
        return all(f.is_file() for f in files) and {**_dependencies(files), "urdf": recorded["urdf"]} == recorded
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return False


def _cache_key(path: Path, args: Mapping[str, str]) -> str:
    h = hashlib.sha256()
    h.update(importlib.metadata.version("xacrodoc").encode())
    h.update(_POSTPROCESSING.encode())
    h.update(str(path.resolve()).encode())
    h.update(path.read_bytes())
    for k in sorted(args):
        h.update(f"\0{k}={args[k]}".encode())
    return h.hexdigest()[:24]


def rendered_urdf(path: str | Path, args: Mapping[str, object] | None = None) -> Path:
    """The cached URDF rendered from a xacro file, rendering it if needed.

    The cache entry is keyed by the file, its arguments (checked as literals)
    and xacrodoc's version, and is reused only while every file the rendering
    read (includes by any route: relative, ``$(find ...)``, ``$(arg ...)``,
    ``${...}``) has the same hash and the environment variables named by
    ``$(env ...)``/``$(optenv ...)`` have the same values, as recorded in a
    manifest beside it, and while the rendering itself still has the hash the
    manifest recorded (a manifest that names no input is invalid). Both are
    written atomically, into a folder that only this user can write
    (:func:`lapgrasp._cache.ensure_folder`); if it cannot be written, into a
    temporary folder of this process's, with a :class:`CacheWarning`.

    Args:
        path: The xacro file.
        args: Its arguments (literals: :func:`check_xacro_args`).

    Raises:
        UntrustedCache: another user can write the cache folder.
    """
    path = Path(path)
    str_args = check_xacro_args(path, args)
    stem = "".join(c if c.isascii() and (c.isalnum() or c in "-_.") else "_" for c in
                   path.name.removesuffix(".xacro").removesuffix(".urdf"))[:48]
    name = f"{stem}-{_cache_key(path, str_args)}.urdf"
    try:
        folder = _cache.ensure_folder(cache_dir())
    except OSError as e:
        folder = _memory_folder(cache_dir(), e)
    target = folder / name
    manifest = target.with_suffix(".deps.json")
    if target.is_file() and _dependencies_unchanged(manifest, target):
        return target
    text, files = _render(path, str_args)
    validate_urdf_text(text, str(path))
    deps = {**_dependencies(files), "urdf": hashlib.sha256(text.encode("utf-8")).hexdigest()}
    atomic_write_text(target, text)
    atomic_write_text(manifest, json.dumps(deps, indent=1, sort_keys=True) + "\n")
    return target


@functools.lru_cache(maxsize=1)
def _process_folder() -> Path:
    folder = Path(tempfile.mkdtemp(prefix="lapgrasp-urdf-"))  # 0700, this process's alone
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    return folder


def _memory_folder(wanted: Path, e: OSError) -> Path:
    """A private temporary folder for this process's renderings, with a warning, when ``wanted`` fails."""
    warnings.warn(f"lapgrasp: cannot cache rendered xacro in {wanted} ({e.strerror or e}); rendering it again "
                  f"in every process. Set {_cache.ENV} to a writable folder of your own.",
                  CacheWarning, stacklevel=4)
    return _process_folder()


#: The heaviest link (or body) lapgrasp accepts [kg]: a thousand tonnes, beyond any robot. A larger number is a
#: unit mistake, and its squares in the dynamics (M's entries times each other, tau^2 in the metrics) overflow.
MAX_MASS = 1e6
#: The largest entry of a link's inertia tensor, or of a joint's armature, that lapgrasp accepts [kg m^2].
MAX_INERTIA = 1e6
#: The range of a mimic joint's ``|multiplier|``: at 0 the joint never moves (it is a fixed joint), and beyond
#: either end the coupling is a typo, not a gear.
MIMIC_MULTIPLIER_RANGE = (1e-6, 1e6)
#: The largest ``|offset|`` of a mimic joint [rad or m].
MAX_MIMIC_OFFSET = 1e6
#: The components of a URDF ``<inertia>``: urdfdom needs all six, and drops an ``<inertial>`` that lacks one.
INERTIA_COMPONENTS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
#: The joint types whose ``<axis>`` Pinocchio reads (and normalizes).
_AXIS_JOINTS = frozenset({"revolute", "continuous", "prismatic", "planar"})


def _floats(el: Element, attr: str, path: str, what: str) -> np.ndarray:
    try:
        return np.array([float(x) for x in el.get(attr, "").split()])
    except ValueError as e:
        raise DescriptionError(f"{path}: {what} {attr}={el.get(attr)!r} is not a number; give {attr} as "
                               "numbers") from e


def _attr_float(el: Element, attr: str, path: str, what: str, default: float | None = None) -> float:
    value = el.get(attr)
    if value is None:
        if default is None:
            raise DescriptionError(f"{path}: {what} has no {attr}")
        return default
    vals = _floats(el, attr, path, what)
    if vals.size != 1 or not np.isfinite(vals[0]):
        raise DescriptionError(f"{path}: {what} {attr}={value!r} is not one finite number; give {attr} one")
    return float(vals[0])


def validate_urdf_root(root: Element, where: str) -> None:
    """Reject a URDF whose inertials or limits are physically meaningless.

    Checks every ``<inertial>``: mass > 0 (an all-zero ``<inertial>``, which
    many URDFs write for a massless frame, is accepted as no body); inertia tensor positive definite
    with principal moments obeying the triangle inequality
    (``I1 <= I2 + I3``, the condition for a real mass distribution); and every
    joint ``<limit>``: ``lower <= upper``. An element in lapgrasp's namespace (:data:`LAPGRASP_NS`) left in
    the document is refused: it is applied only when lapgrasp renders a ``.xacro``. Non-finite and degenerate
    numbers are refused where they enter: every ``<inertia>`` has all six components
    (:data:`INERTIA_COMPONENTS`, as urdfdom needs); masses are at most :data:`MAX_MASS` and inertia entries
    :data:`MAX_INERTIA`; a joint ``<axis xyz>`` is three finite numbers Pinocchio can normalize (not ``0 0 0``,
    ``0 0 1e-320`` or ``0 0 1e308``); a ``<mimic>`` multiplier's size is within :data:`MIMIC_MULTIPLIER_RANGE`
    and its offset at most :data:`MAX_MIMIC_OFFSET`.

    Args:
        root: The URDF's root element.
        where: The description, named in messages.

    Raises:
        DescriptionError: naming the link or joint and what is wrong.
    """
    if _local(root.tag) != "robot":
        raise DescriptionError(f"{where}: the root element is <{root.tag}>, not <robot>: not a URDF")
    for el in root.iter():
        if isinstance(el.tag, str) and el.tag.startswith(f"{{{LAPGRASP_NS}}}"):
            raise DescriptionError(f"{where}: <lapgrasp:{_local(el.tag)}> is applied only when lapgrasp renders "
                                   "a .xacro file; give the description as .xacro, or remove the element")
    limits.check_joints(sum(1 for _ in root.iter("joint")), where)
    for link in root.iter("link"):
        _check_inertial(link, where)
    for joint in root.iter("joint"):
        name = joint.get("name", "?")
        if joint.get("type") in _AXIS_JOINTS:
            _check_axis(joint, name, where)
        if joint.get("type") is not None:  # a <transmission>'s <joint> has no type
            _check_mimic(joint, name, where)
        limit = joint.find("limit")
        if limit is None:
            continue
        lower = _attr_float(limit, "lower", where, f"joint {name!r} limit", 0.0)
        upper = _attr_float(limit, "upper", where, f"joint {name!r} limit", 0.0)
        if lower > upper:
            raise DescriptionError(
                f"{where}: joint {name!r} has lower limit {lower:g} above its upper limit {upper:g}; swap them"
            )


def _check_inertial(link: Element, where: str) -> None:
    """Refuse a link's ``<inertial>`` that is incomplete, out of range or physically meaningless."""
    name = link.get("name", "?")
    inertial = link.find("inertial")
    if inertial is None:
        return
    mass_el = inertial.find("mass")
    if mass_el is None:
        raise DescriptionError(f"{where}: link {name!r} has an <inertial> without <mass>")
    mass = _attr_float(mass_el, "value", where, f"link {name!r} mass")
    inertia_el = inertial.find("inertia")
    if inertia_el is None:
        raise DescriptionError(f"{where}: link {name!r} has an <inertial> without <inertia>")
    missing = [k for k in INERTIA_COMPONENTS if inertia_el.get(k) is None]
    if missing:
        raise DescriptionError(
            f"{where}: link {name!r} has an <inertia> without {', '.join(missing)}; give all six of "
            f"{', '.join(INERTIA_COMPONENTS)} (0 for a product of inertia that vanishes): urdfdom drops the "
            "whole <inertial> otherwise"
        )
    c = {k: _attr_float(inertia_el, k, where, f"link {name!r} inertia") for k in INERTIA_COMPONENTS}
    if mass > MAX_MASS:
        raise DescriptionError(
            f"{where}: link {name!r} has mass {mass:g} kg, beyond the {MAX_MASS:g} kg of any robot; give its "
            "<mass value> in kg"
        )
    big = [k for k in INERTIA_COMPONENTS if abs(c[k]) > MAX_INERTIA]
    if big:
        raise DescriptionError(
            f"{where}: link {name!r} has inertia {big[0]}={c[big[0]]:g} kg m^2, beyond the {MAX_INERTIA:g} "
            "kg m^2 of any robot's link; give its <inertia> in kg m^2"
        )
    if mass == 0.0 and not any(c.values()):
        return  # an all-zero <inertial> is how many URDFs write "massless frame"
    if mass <= 0.0:
        raise DescriptionError(
            f"{where}: link {name!r} has non-positive mass {mass:g} kg; give it a positive mass "
            "or remove its <inertial>"
        )
    inertia = np.array([[c["ixx"], c["ixy"], c["ixz"]],
                        [c["ixy"], c["iyy"], c["iyz"]],
                        [c["ixz"], c["iyz"], c["izz"]]])
    moments = np.linalg.eigvalsh(inertia)
    scale = max(float(np.max(np.abs(moments))), 1e-300)
    if moments[0] <= 1e-12 * scale or moments[0] <= 0.0:
        raise DescriptionError(
            f"{where}: link {name!r} inertia is not positive definite (principal moments "
            f"{', '.join(f'{m:.3g}' for m in moments)} kg m^2)"
        )
    if moments[2] > (moments[0] + moments[1]) * (1.0 + 1e-9):
        raise DescriptionError(
            f"{where}: link {name!r} inertia breaks the triangle inequality "
            f"({moments[2]:.3g} > {moments[0]:.3g} + {moments[1]:.3g} kg m^2): no body has it"
        )


def _check_axis(joint: Element, name: str, where: str) -> None:
    """Refuse a joint ``<axis xyz>`` that is not three finite numbers Pinocchio can normalize."""
    axis = joint.find("axis")
    if axis is None or axis.get("xyz") is None:
        return  # urdfdom's default, (1, 0, 0)
    text = axis.get("xyz", "")
    xyz = _floats(axis, "xyz", where, f"joint {name!r} axis")
    if xyz.size != 3 or not np.all(np.isfinite(xyz)):
        raise DescriptionError(f"{where}: joint {name!r} has axis xyz={text!r}, not three finite numbers; give a "
                               "unit vector such as '0 0 1'")
    x, y, z = (float(c) for c in xyz)
    # Pinocchio divides by sqrt(x^2 + y^2 + z^2): the sum of squares must be a normal float, neither 0 (no
    # direction) nor below float's smallest (1e-320 gives a wrong axis) nor an overflow (1e308 gives 0 0 0)
    if not float(np.finfo(float).tiny) <= x * x + y * y + z * z < math.inf:
        raise DescriptionError(f"{where}: joint {name!r} has axis xyz={text!r} of length {math.hypot(x, y, z):.3g}, "
                               "which is no direction Pinocchio can normalize; give a unit vector such as '0 0 1'")


def _check_mimic(joint: Element, name: str, where: str) -> None:
    """Refuse a ``<mimic>`` whose multiplier or offset is non-finite or degenerate."""
    mimic = joint.find("mimic")
    if mimic is None:
        return
    what = f"joint {name!r} <mimic>"
    multiplier = _attr_float(mimic, "multiplier", where, what, 1.0)
    offset = _attr_float(mimic, "offset", where, what, 0.0)
    lo, hi = MIMIC_MULTIPLIER_RANGE
    if not lo <= abs(multiplier) <= hi:
        raise DescriptionError(
            f"{where}: joint {name!r} mimics {mimic.get('joint')!r} with multiplier {multiplier:g}; give a "
            f"multiplier of size {lo:g} to {hi:g} (a joint that does not move is a fixed joint)"
        )
    if abs(offset) > MAX_MIMIC_OFFSET:
        raise DescriptionError(
            f"{where}: joint {name!r} mimics {mimic.get('joint')!r} with offset {offset:g}, beyond "
            f"{MAX_MIMIC_OFFSET:g} rad or m; give the offset in rad (revolute) or m (prismatic)"
        )


_Parsed = TypeVar("_Parsed")


def _parse_safely(where: str, parse: Callable[[], _Parsed], malformed: type[Exception]) -> _Parsed:
    """``parse()`` (a defusedxml parser), with its refusals and syntax errors as :class:`DescriptionError`."""
    try:
        return parse()
    except defusedxml.DefusedXmlException as e:
        raise DescriptionError(f"{where}: XML entity declarations are not allowed ({type(e).__name__})") from e
    except malformed as e:
        raise DescriptionError(f"{where}: malformed XML: {e}") from e


def validate_urdf_text(text: str, where: str) -> None:
    """:func:`validate_urdf_root` on URDF text (parsed safely).

    Args:
        text: The URDF text.
        where: The description, named in messages.
    """
    root: Element = _parse_safely(where, lambda: safe_et.fromstring(text, forbid_dtd=False, forbid_entities=True,
                                                                    forbid_external=True), ParseError)
    validate_urdf_root(root, where)


def ros_package_path() -> tuple[Path, ...]:
    """The folders of ``ROS_PACKAGE_PATH`` (``os.pathsep``-separated), where ROS looks for packages."""
    return tuple(Path(p) for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p)


def find_description(source: str | Path, args: Mapping[str, object] | None = None,
                     package_dirs: Sequence[str | Path] = ()) -> Description:
    """Resolve and validate a source into a URDF on disk.

    Args:
        source: A ``.xacro`` or ``.urdf`` path, ``example-robot-data:NAME``, or
            the name of a description lapgrasp ships.
        args: xacro arguments (only for xacro sources).
        package_dirs: Folders holding the packages that ``package://PKG/...`` mesh URIs name, searched
            first; then the description's own folder and ``ROS_PACKAGE_PATH``.

    Raises:
        DescriptionNotFound: no such file or robot.
        DescriptionError: the document is malformed, unsafe or physically invalid.
    """
    desc = _find_description(source, args)
    given = tuple(Path(p).resolve() for p in package_dirs)
    for folder in given:
        if not folder.is_dir():
            raise DescriptionNotFound(f"package_dirs: {folder} is not a folder; give folders that hold the "
                                      "packages package:// URIs name")
    extra = given + tuple(p.resolve() for p in ros_package_path() if p.is_dir())  # ROS skips stale entries too
    if not extra:
        return desc
    return replace(desc, package_dirs=tuple(dict.fromkeys(extra + desc.package_dirs)))


def _close_sources(text: str) -> list[str]:
    """Sources close to ``text``, a name that is no file: shipped names, and for a bare name example-robot-data's."""
    close = close_names(text, builtin_descriptions())
    if text and not any(c in text for c in "/\\.:"):  # a name, not a path or a prefixed name
        try:
            robots = [*example_robot_data_robots(), *example_robot_aliases()]
        except DescriptionNotFound:  # not installed
            robots = []
        close += [ERD_PREFIX + name for name in ([text] if text in robots else close_names(text, robots))]
    return close[:3]


def _find_description(source: str | Path, args: Mapping[str, object] | None) -> Description:
    args = dict(args or {})
    text = str(source)
    if text.startswith(ERD_PREFIX):
        if args:
            raise DescriptionError(f"{text}: xacro arguments only apply to .xacro sources")
        try:
            path = resolve_example_robot(text[len(ERD_PREFIX):])
        except NameNotFound as e:
            raise DescriptionNotFound(str(e)) from e
        validate_urdf_root(check_xml(path), str(path))
        share = example_robot_data_share()
        return Description(text, path, (share,))
    path = Path(text)
    if not path.is_file() and text in builtin_descriptions():
        path = builtin_descriptions()[text]
    if not path.is_file():
        known = ", ".join(sorted(builtin_descriptions()))
        suggestion = did_you_mean(_close_sources(text))
        raise DescriptionNotFound(
            f"{text}: no such file{f' ({suggestion})' if suggestion else ''}; give a .urdf or .xacro path, "
            f"example-robot-data:NAME, or one of: {known}"
        )
    check_xml(path)
    if path.name.endswith(".xacro"):
        _warn_if_untrusted(path)
        str_args = check_xacro_args(path, args)
        return Description(text, rendered_urdf(path, str_args), (path.parent.resolve(),), str_args)
    if args:
        raise DescriptionError(f"{path}: xacro arguments only apply to .xacro sources")
    validate_urdf_root(check_xml(path), str(path))
    return Description(text, path.resolve(), (path.parent.resolve(),))
