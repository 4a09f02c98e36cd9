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
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import os
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from xml.etree.ElementTree import Element, ParseError

import defusedxml
import defusedxml.ElementTree as safe_et
import numpy as np

from .exceptions import DescriptionError, DescriptionNotFound, NameNotFound

ERD_PREFIX = "example-robot-data:"
_ERD_DISTRIBUTION = "example-robot-data"


@dataclass(frozen=True)
class Description:
    """A URDF on disk, ready for Pinocchio.

    Attributes:
        source: What the user asked for (path or name).
        urdf_path: The URDF file (rendered from xacro when the source is one).
        package_dirs: Folders that ``package://`` mesh URIs resolve against.
        args: The xacro arguments used (empty for a URDF).
    """

    source: str
    urdf_path: Path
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
    """lapgrasp's own descriptions by name (file name less ``.urdf.xacro``)."""
    return {p.name.removesuffix(".urdf.xacro"): p for p in sorted(data_dir().glob("*.urdf.xacro"))}


def cache_dir() -> Path:
    """Where rendered xacro files are cached: ``$LAPGRASP_CACHE`` or ``~/.cache/lapgrasp``."""
    root = os.environ.get("LAPGRASP_CACHE")
    path = Path(root) if root else Path.home() / ".cache" / "lapgrasp"
    return path / "urdf"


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

    ``name`` is a file stem; ``NAME_robot`` is tried too, so ``ur5`` finds
    ``ur5_robot.urdf`` as example-robot-data's own loaders do.
    """
    robots = example_robot_data_robots()
    for stem in (name, f"{name}_robot"):
        if stem in robots:
            return robots[stem]
    raise NameNotFound("example-robot-data robot", name, sorted(robots))


def _check_xml(path: Path) -> Element:
    """Parse ``path`` safely: no entity declarations, no external references."""
    try:
        return safe_et.parse(str(path), forbid_dtd=False, forbid_entities=True, forbid_external=True).getroot()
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


def xacro_arguments(path: str | Path) -> dict[str, str | None]:
    """The ``<xacro:arg>`` names a xacro file declares, with their defaults."""
    root = _check_xml(Path(path))
    return {
        el.get("name", ""): el.get("default")
        for el in root.iter()
        if isinstance(el.tag, str) and _local(el.tag) == "arg" and "xacro" in el.tag
    }


def _include_closure(path: Path, seen: set[Path] | None = None) -> list[Path]:
    """``path`` and the files it ``xacro:include``s by relative path, recursively."""
    seen = set() if seen is None else seen
    path = path.resolve()
    if path in seen or not path.is_file():
        return []
    seen.add(path)
    files = [path]
    for el in _check_xml(path).iter():
        if isinstance(el.tag, str) and _local(el.tag) == "include":
            name = el.get("filename", "")
            if name and "$" not in name:
                files += _include_closure(path.parent / name, seen)
    return files


def _cache_key(path: Path, args: Mapping[str, str]) -> str:
    h = hashlib.sha256()
    h.update(importlib.metadata.version("xacrodoc").encode())
    for f in _include_closure(path):
        h.update(f.read_bytes())
    for k in sorted(args):
        h.update(f"\0{k}={args[k]}".encode())
    return h.hexdigest()[:24]


def replace_atomically(tmp: str | Path, path: Path) -> None:
    """Move the finished temporary file ``tmp`` onto ``path``, with the mode a plain write would give.

    ``mkstemp`` creates files readable by their owner only; outputs are meant to be shared.
    """
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(tmp, 0o666 & ~mask)
    os.replace(tmp, path)


def atomic_write(path: Path, write: Callable[[str], object]) -> None:
    """Have ``write(tmp)`` write a temporary file beside ``path``, then move it onto ``path``.

    A reader never sees a half-written file, and ``path`` is untouched if
    writing fails. The temporary name keeps ``path``'s suffix, for writers
    that choose a format by it (matplotlib's ``savefig``).
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=f".tmp{path.suffix}")
    os.close(fd)
    try:
        write(tmp)
        replace_atomically(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (:func:`atomic_write`)."""
    atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def render_xacro(path: str | Path, args: Mapping[str, object] | None = None) -> str:
    """Render a xacro file to URDF text, rejecting unknown arguments.

    Args:
        path: The ``.xacro`` file.
        args: Values of its ``<xacro:arg>`` declarations.

    Raises:
        DescriptionError: unknown argument, malformed XML, a xacro error.
    """
    from xacrodoc import XacroDoc

    path = Path(path)
    str_args = {k: str(v) for k, v in (args or {}).items()}
    declared = xacro_arguments(path)
    for name in str_args:
        if name not in declared:
            raise DescriptionError(
                f"{path}: unknown xacro argument {name!r}; declared: {', '.join(sorted(declared)) or '(none)'}"
            )
    try:
        return XacroDoc.from_file(path, subargs=str_args).to_urdf_string()
    except Exception as e:  # xacro raises many types; report them alike
        detail = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise DescriptionError(f"{path}: xacro failed: {detail}") from e


def rendered_urdf(path: str | Path, args: Mapping[str, object] | None = None) -> Path:
    """The cached URDF rendered from a xacro file, rendering it if needed.

    The cache key hashes the file, the files it includes by relative path, the
    arguments and xacrodoc's version; the file is written atomically.
    """
    path = Path(path)
    str_args = {k: str(v) for k, v in (args or {}).items()}
    stem = path.name.removesuffix(".xacro").removesuffix(".urdf")
    target = cache_dir() / f"{stem}-{_cache_key(path, str_args)}.urdf"
    if not target.is_file():
        text = render_xacro(path, str_args)
        validate_urdf_text(text, str(path))
        atomic_write_text(target, text)
    return target


def _floats(el: Element, attr: str, path: str, what: str) -> np.ndarray:
    try:
        return np.array([float(x) for x in el.get(attr, "").split()])
    except ValueError as e:
        raise DescriptionError(f"{path}: {what} {attr}={el.get(attr)!r} is not a number") from e


def _attr_float(el: Element, attr: str, path: str, what: str, default: float | None = None) -> float:
    value = el.get(attr)
    if value is None:
        if default is None:
            raise DescriptionError(f"{path}: {what} has no {attr}")
        return default
    vals = _floats(el, attr, path, what)
    if vals.size != 1 or not np.isfinite(vals[0]):
        raise DescriptionError(f"{path}: {what} {attr}={value!r} is not one finite number")
    return float(vals[0])


def validate_urdf_root(root: Element, where: str) -> None:
    """Reject a URDF whose inertials or limits are physically meaningless.

    Checks every ``<inertial>``: mass > 0 (an all-zero ``<inertial>``, which
    many URDFs write for a massless frame, is accepted as no body); inertia tensor positive definite
    with principal moments obeying the triangle inequality
    (``I1 <= I2 + I3``, the condition for a real mass distribution); and every
    joint ``<limit>``: ``lower <= upper``.

    Raises:
        DescriptionError: naming the link or joint and what is wrong.
    """
    if _local(root.tag) != "robot":
        raise DescriptionError(f"{where}: the root element is <{root.tag}>, not <robot>: not a URDF")
    for link in root.iter("link"):
        name = link.get("name", "?")
        inertial = link.find("inertial")
        if inertial is None:
            continue
        mass_el = inertial.find("mass")
        if mass_el is None:
            raise DescriptionError(f"{where}: link {name!r} has an <inertial> without <mass>")
        mass = _attr_float(mass_el, "value", where, f"link {name!r} mass")
        inertia_el = inertial.find("inertia")
        if inertia_el is None:
            raise DescriptionError(f"{where}: link {name!r} has an <inertial> without <inertia>")
        c = {k: _attr_float(inertia_el, k, where, f"link {name!r} inertia", 0.0)
             for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        if mass == 0.0 and not any(c.values()):
            continue  # an all-zero <inertial> is how many URDFs write "massless frame"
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
    for joint in root.iter("joint"):
        limit = joint.find("limit")
        if limit is None:
            continue
        name = joint.get("name", "?")
        lower = _attr_float(limit, "lower", where, f"joint {name!r} limit", 0.0)
        upper = _attr_float(limit, "upper", where, f"joint {name!r} limit", 0.0)
        if lower > upper:
            raise DescriptionError(
                f"{where}: joint {name!r} has lower limit {lower:g} above its upper limit {upper:g}; swap them"
            )


def validate_urdf_text(text: str, where: str) -> None:
    """:func:`validate_urdf_root` on URDF text (parsed safely)."""
    try:
        root = safe_et.fromstring(text, forbid_dtd=False, forbid_entities=True, forbid_external=True)
    except defusedxml.DefusedXmlException as e:
        raise DescriptionError(f"{where}: XML entity declarations are not allowed ({type(e).__name__})") from e
    except ParseError as e:
        raise DescriptionError(f"{where}: malformed XML: {e}") from e
    validate_urdf_root(root, where)


def find_description(source: str | Path, args: Mapping[str, object] | None = None) -> Description:
    """Resolve and validate a source into a URDF on disk.

    Args:
        source: A ``.xacro`` or ``.urdf`` path, ``example-robot-data:NAME``, or
            the name of a description lapgrasp ships.
        args: xacro arguments (only for xacro sources).

    Raises:
        DescriptionNotFound: no such file or robot.
        DescriptionError: the document is malformed, unsafe or physically invalid.
    """
    args = dict(args or {})
    text = str(source)
    if text.startswith(ERD_PREFIX):
        if args:
            raise DescriptionError(f"{text}: xacro arguments only apply to .xacro sources")
        try:
            path = resolve_example_robot(text[len(ERD_PREFIX):])
        except NameNotFound as e:
            raise DescriptionNotFound(str(e)) from e
        validate_urdf_root(_check_xml(path), str(path))
        share = example_robot_data_share()
        return Description(text, path, (share,))
    path = Path(text)
    if not path.is_file() and text in builtin_descriptions():
        path = builtin_descriptions()[text]
    if not path.is_file():
        known = ", ".join(sorted(builtin_descriptions()))
        raise DescriptionNotFound(
            f"{text}: no such file; give a .urdf or .xacro path, example-robot-data:NAME, or one of: {known}"
        )
    _check_xml(path)
    if path.name.endswith(".xacro"):
        urdf = rendered_urdf(path, args)
        return Description(text, urdf, (path.parent.resolve(),), {k: str(v) for k, v in args.items()})
    if args:
        raise DescriptionError(f"{path}: xacro arguments only apply to .xacro sources")
    validate_urdf_root(_check_xml(path), str(path))
    return Description(text, path.resolve(), (path.parent.resolve(),))
