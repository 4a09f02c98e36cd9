"""The keys of a scenario's tables, declared beside the classes they build, and read from TOML as data.

A class that a scenario names by its TOML type (a :class:`Typed`: a reference, a disturbance, a controller
law) declares, in its own module:

- ``TOML_TYPE``: the name ``type = "..."`` gives it;
- ``KEYS``: its keys, each a :class:`Key` with its meaning, unit, default and kind;
- ``from_table(table, ...)``: the object, from a validated table. :class:`Declared`'s, for references and
  disturbances, reads every key by its kind (:func:`read_keys`) for ``n`` joints and passes them to the
  class; a controller law's takes its model too (:meth:`lapgrasp.controllers.Controller.from_table`).

:func:`registry` collects the subclasses of a base that declare a type, so that adding one (a chirp
reference, say) is one class: the scenario reader, its checks and the generated schema reference
(:func:`markdown`, ``docs/schema.md``, written by ``make schema``) follow from it. Values are parsed as
literals, never evaluated.
"""

from __future__ import annotations

from collections.abc import Mapping
from collections.abc import Set as AbstractSet
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

import numpy as np

from ._io import finite_number, show
from .exceptions import LapgraspError, ScenarioError

if TYPE_CHECKING:
    from ._typing import FloatArray

#: A key without a default: the table must give it.
REQUIRED = object()

#: The kinds a key's value can be: a number, a per-joint vector (a scalar applies to every joint), a point or
#: a vector in x, y, z (a scalar applies to all three), a vector of any length, a list of per-joint rows, a
#: rotational inertia (3 rows of 3, or Pinocchio's 6 numbers ixx, ixy, iyy, ixz, iyz, izz), a string, a
#: boolean, a seed (a whole number from 0 to 2^63 - 1), a sub-table (read by the class that declares it).
KINDS = ("number", "positive", "joints", "xyz", "vector", "rows", "joint-rows", "inertia", "text", "names", "bool",
         "seed", "table")


@dataclass(frozen=True)
class Key:
    """One key of a table.

    Attributes:
        doc: What it is, in a few words.
        unit: Its unit (``"rad"``, ``"s"``; ``""``, the default, for none).
        default: Its value when absent, or :data:`REQUIRED`.
        kind: One of :data:`KINDS`: how it is read (``joints``: a scalar or one per joint).
    """

    doc: str
    unit: str = ""
    default: Any = REQUIRED
    kind: str = "joints"

    @property
    def required(self) -> bool:
        """Whether the table must give it (it has no default)."""
        return self.default is REQUIRED


def number(where: str, value: Any, *, positive: bool = False) -> float:
    """A finite number (an int or float, not a bool), or a :class:`ScenarioError` naming ``where``.

    Args:
        where: The value's place in the file, for the message.
        value: The value read.
        positive: Also refuse values <= 0.
    """
    return finite_number(where, value, ScenarioError, positive=positive)


def vector(where: str, value: Any, n: int | None = None) -> FloatArray:
    """A list of finite numbers, or one number; with ``n``, one number stands for all ``n`` entries.

    Args:
        where: The value's place in the file, for the messages.
        value: The value read.
        n: The number of entries it must have, or ``None`` (any).
    """
    items = value if isinstance(value, list) else [value]
    arr = np.array([number(f"{where}[{i}]" if isinstance(value, list) else where, x) for i, x in enumerate(items)])
    if n is not None:
        if arr.size == 1 and not isinstance(value, list):
            return np.full(n, arr[0])
        if arr.size != n:
            raise ScenarioError(f"{where} has {arr.size} entries; the robot has {n} free joints")
    return arr


def rows(where: str, value: Any, n: int | None = None) -> FloatArray:
    """A list of lists of finite numbers, one row per entry (``n`` rows if given), all of one length.

    Args:
        where: The value's place in the file, for the messages.
        value: The value read.
        n: The number of rows it must have, or ``None`` (any).
    """
    if not isinstance(value, list) or not value or not all(isinstance(r, list) and r for r in value):
        raise ScenarioError(f"{where} must be a list of lists of numbers" + (f", {n} of them" if n else ""))
    if n is not None and len(value) != n:
        raise ScenarioError(f"{where} must have {n} lists (one per joint), got {len(value)}")
    out = [vector(f"{where}[{i}]", r) for i, r in enumerate(value)]
    if len({r.size for r in out}) != 1:
        raise ScenarioError(f"{where}: every list must have the same length")
    return np.array(out)


def check_keys(section: str, table: Mapping[str, Any], allowed: AbstractSet[str],
               required: AbstractSet[str] = frozenset(), error: type[LapgraspError] = ScenarioError) -> None:
    """Raise ``error`` naming unknown keys (and the allowed ones) or missing ones of ``[section]``.

    Args:
        section: The table's name, for the messages.
        table: The table read.
        allowed: The keys it may have.
        required: The keys it must have.
        error: The exception class to raise.
    """
    if not isinstance(table, Mapping):
        raise error(f"[{section}] must be a table, got {type(table).__name__}")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise error(f"unknown key{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))} "
                    f"in [{section}]; allowed: {', '.join(sorted(allowed))}")
    missing = sorted(required - set(table))
    if missing:
        raise error(f"[{section}] needs {', '.join(map(repr, missing))}")


def choice(where: str, value: Any, choices: Mapping[str, Any] | tuple[str, ...]) -> str:
    """``value`` if it is one of ``choices`` (names), else a :class:`ScenarioError` listing them.

    Args:
        where: The key, for the message.
        value: The value read.
        choices: The names it may be.
    """
    if not isinstance(value, str) or value not in choices:
        raise ScenarioError(f"{where} {show(value)} is unknown; choose one of {', '.join(choices)}")
    return value


def boolean(where: str, value: Any) -> bool:
    """``value`` if it is ``true`` or ``false``, else a :class:`ScenarioError`.

    Args:
        where: The key, for the message.
        value: The value read.
    """
    if not isinstance(value, bool):
        raise ScenarioError(f"{where} must be true or false, got {value!r}")
    return value


def subtable(section: str, value: Any) -> Mapping[str, Any]:
    """``value`` if it is a table, else a :class:`ScenarioError` naming ``[section]``.

    Args:
        section: The table's name, for the message.
        value: The value read.
    """
    if not isinstance(value, Mapping):
        raise ScenarioError(f"[{section}] must be a table, got {type(value).__name__}")
    return value


def read_key(where: str, key: Key, value: Any, n: int) -> Any:
    """The value of one key, read by its kind.

    Args:
        where: The key's place in the file, for the messages (``reference.amplitude``).
        key: The key's declaration.
        value: The value read.
        n: The number of joints.

    Raises:
        ScenarioError: a value of the wrong kind.
    """
    if key.kind == "number":
        return number(where, value)
    if key.kind == "positive":
        return number(where, value, positive=True)
    if key.kind == "joints":
        return vector(where, value, n)
    if key.kind == "xyz":
        return _xyz(where, value)
    if key.kind == "vector":
        return vector(where, value)
    if key.kind == "rows":
        return rows(where, value)
    if key.kind == "joint-rows":
        return rows(where, value, n)
    if key.kind == "inertia":
        if isinstance(value, list) and value and isinstance(value[0], list):
            return rows(where, value, 3)
        return vector(where, value, 6)
    return _literal(where, key, value)


def _xyz(where: str, value: Any) -> FloatArray:
    """A point or a vector in x, y, z (one number stands for all three)."""
    arr = vector(where, value)
    if arr.size == 1 and not isinstance(value, list):
        return np.full(3, arr[0])
    if arr.size != 3:
        raise ScenarioError(f"{where} must be 3 numbers (x, y, z), or one for all three, got {show(value)}")
    return arr


def _literal(where: str, key: Key, value: Any) -> Any:
    """A value of a kind that is not numbers (a boolean, a seed, a sub-table, a string), checked."""
    if key.kind == "bool":
        if not isinstance(value, bool):
            raise ScenarioError(f"{where} must be true or false, got {show(value)}")
        return value
    if key.kind == "seed":
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 2 ** 63:
            raise ScenarioError(f"{where} must be a whole number from 0 to 2^63 - 1, got {show(value)}")
        return value
    if key.kind == "table":
        if not isinstance(value, Mapping):
            raise ScenarioError(f"[{where}] must be a table, got {type(value).__name__}")
        return value
    if key.kind == "names":
        if not isinstance(value, list) or not value or not all(isinstance(v, str) and "\0" not in v for v in value):
            raise ScenarioError(f"{where} must be a list of names (strings), got {show(value)}")
        return tuple(value)
    if not isinstance(value, str) or "\0" in value:
        raise ScenarioError(f"{where} must be a string without NUL characters, got {show(value)}")
    return value


def read_keys(section: str, keys: Mapping[str, Key], table: Mapping[str, Any], n: int) -> dict[str, Any]:
    """Every key of ``keys`` from ``table`` (its default when absent), as keyword arguments.

    Args:
        section: The table's name, for the messages.
        keys: The keys it may have.
        table: The table read.
        n: The number of joints.

    Raises:
        ScenarioError: an unknown key, a missing required one, or a value of the wrong kind.
    """
    unknown = sorted(set(table) - set(keys) - {"type"})
    if unknown:
        raise ScenarioError(f"unknown key{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))} in "
                            f"[{section}]; allowed: {', '.join(sorted(set(keys) | {'type'}))}")
    require_keys(section, keys, table)
    return {name: read_key(f"{section}.{name}", key, table[name], n) if name in table else key.default
            for name, key in keys.items()}


def require_keys(section: str, keys: Mapping[str, Key], table: Mapping[str, Any]) -> None:
    """Refuse a table that lacks a key it must have, naming the first one and what it is.

    Args:
        section: The table's name, for the message.
        keys: The keys it may have.
        table: The table read.

    Raises:
        ScenarioError: ``[section] type 'X' needs 'key' (its meaning)``.
    """
    for name, key in keys.items():
        if key.required and name not in table:
            kind = f" type {table['type']!r}" if "type" in table else ""
            raise ScenarioError(f"[{section}]{kind} needs {name!r} ({key.doc})")


class Typed:
    """A class a scenario's table names by ``type``: its ``TOML_TYPE`` and its ``KEYS``.

    ``SECTION`` is the table's name (``reference``, ``disturbance``, ``controller``), for messages. Each
    declaring class reads its table with a ``from_table`` of its own arguments (:class:`Declared`'s for
    the tables that need only the number of joints).
    """

    #: The name a scenario's ``type = "..."`` gives this class (``None``: not in scenarios).
    TOML_TYPE: ClassVar[str | None] = None
    #: Its keys in a scenario (:class:`Key`), in the order of its arguments.
    KEYS: ClassVar[dict[str, Key]] = {}
    #: The scenario table it is read from.
    SECTION: ClassVar[str] = ""


class Declared(Typed):
    """A :class:`Typed` class whose table, and the number of joints, is all it needs: :meth:`from_table`."""

    @classmethod
    def from_table(cls, table: Mapping[str, Any], n: int, section: str | None = None) -> Any:
        """The object a scenario's table describes, for ``n`` joints (every key read by its kind).

        Args:
            table: The table read.
            n: The number of joints.
            section: The table's name for the messages (default :data:`SECTION`).

        Raises:
            ScenarioError: an unknown or missing key, or a value of the wrong kind.
        """
        return cls(**read_keys(section or cls.SECTION, cls.KEYS, table, n))


_D = TypeVar("_D", bound=Typed)


def registry(base: type[_D]) -> dict[str, type[_D]]:
    """Every subclass of ``base`` (at any depth) that declares a ``TOML_TYPE``, by that name.

    Args:
        base: The class whose subclasses to collect.

    Raises:
        TypeError: two classes declare the same type.
    """
    out: dict[str, type[_D]] = {}
    todo: list[type[_D]] = list(base.__subclasses__())
    while todo:
        cls = todo.pop(0)
        todo += cls.__subclasses__()
        name = cls.__dict__.get("TOML_TYPE")
        if name:
            if name in out and out[name] is not cls:
                raise TypeError(f"TOML type {name!r} is declared by {out[name].__name__} and {cls.__name__}")
            out[name] = cls
    return dict(sorted(out.items()))


def markdown(section: str, base: type[Typed]) -> str:
    """The schema reference of one table: every type ``base``'s registry holds, its keys, units and defaults.

    Args:
        section: The table's name (``reference``).
        base: The class whose declared subclasses the table's types are.
    """
    lines = [f"## [{section}]", ""]
    for name, cls in registry(base).items():
        summary = (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
        lines += [f"### type = \"{name}\"", "", f"{summary} (`{cls.__module__}.{cls.__name__}`)", "",
                  *keys_table(cls.KEYS), ""]
    return "\n".join(lines)


def keys_table(keys: Mapping[str, Key]) -> list[str]:
    """The Markdown rows of ``keys``: meaning, unit, default.

    Args:
        keys: The keys of a table.
    """
    lines = ["| key | meaning | unit | default |", "|---|---|---|---|"]
    for key_name, key in keys.items():
        default = "required" if key.required else f"`{key.default!r}`"
        lines.append(f"| `{key_name}` | {key.doc} | {key.unit or '-'} | {default} |")
    return lines


def json_type(key: Key) -> dict[str, Any]:
    """The JSON Schema of one key's value, by its kind.

    TOML's values are JSON's, for editors that validate TOML against a JSON Schema.

    Args:
        key: The key's declaration.
    """
    number = {"type": "number"}
    numbers = {"type": "array", "items": number, "minItems": 1}
    kinds: dict[str, dict[str, Any]] = {
        "number": number, "positive": {"type": "number", "exclusiveMinimum": 0},
        "joints": {"anyOf": [number, numbers]},
        "xyz": {"anyOf": [number, {"type": "array", "items": number, "minItems": 3, "maxItems": 3}]},
        "vector": {"anyOf": [number, numbers]}, "rows": {"type": "array", "items": numbers, "minItems": 1},
        "joint-rows": {"type": "array", "items": numbers, "minItems": 1}, "text": {"type": "string"},
        "names": {"type": "array", "items": {"type": "string"}, "minItems": 1},
        "inertia": {"anyOf": [{"type": "array", "items": numbers, "minItems": 3, "maxItems": 3},
                              {"type": "array", "items": number, "minItems": 6, "maxItems": 6}]},
        "bool": {"type": "boolean"}, "seed": {"type": "integer", "minimum": 0, "maximum": 2 ** 63 - 1},
        "table": {"type": "object"},
    }
    out = dict(kinds[key.kind])
    out["description"] = key.doc + (f" [{key.unit}]" if key.unit else "")
    if not key.required and key.default is not None:
        out["default"] = list(key.default) if isinstance(key.default, tuple) else key.default
    return out


def json_table(keys: Mapping[str, Key], type_name: str | None = None) -> dict[str, Any]:
    """The JSON Schema of a table of declared ``keys`` (with ``type = type_name`` when it has a type).

    Args:
        keys: The table's keys.
        type_name: Its ``type``, or ``None`` (a table without one).
    """
    properties = {name: json_type(key) for name, key in keys.items()}
    required = [name for name, key in keys.items() if key.required]
    if type_name is not None:
        properties = {"type": {"const": type_name}} | properties
        required = ["type", *required]
    return {"type": "object", "properties": properties, "required": required, "additionalProperties": False}


def json_types(base: type[Typed]) -> dict[str, Any]:
    """One of the tables the declared types of ``base`` describe (``[reference]``, ``[disturbance]``).

    Args:
        base: The class whose declared subclasses the table's types are.
    """
    return {"oneOf": [json_table(cls.KEYS, name) for name, cls in registry(base).items()]}
