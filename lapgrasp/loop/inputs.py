"""The loop's inputs, declared once: each array's name, shape, dtype, and whether it is per point or shared.

:data:`POINT_INPUTS` and :data:`SHARED_INPUTS` give every value a caller hands the loop
(:class:`~lapgrasp.loop.abi.Points`, :class:`~lapgrasp.loop.abi.Shared`) with its shape over the run's sizes
and the argument of :func:`lapgrasp.loop.core.run` it goes into, in order. From them come:

- the rows of the grouped arguments, which :mod:`lapgrasp.loop.core` reads by index: ``G_*`` (the gains),
  ``J_*`` (the joints' constants), ``S_*`` (the shared scalars) are their positions here;
- :func:`pack`, which checks every value's shape and dtype (a wrong one is refused by name, before the loop
  sees it) and builds the arguments.

The record's fields are declared the same way, in :mod:`lapgrasp.loop.layout`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..exceptions import LoopError

if TYPE_CHECKING:
    from collections.abc import Mapping


@dataclass(frozen=True)
class Input:
    """One value the loop takes.

    Attributes:
        name: Its name (the field of :class:`~lapgrasp.loop.abi.Points` or :class:`~lapgrasp.loop.abi.Shared`).
        shape: Its shape (a point's, for a per-point value), each entry a sum of sizes: ``"n"``,
            ``"2n+nz+nx"``, ``"steps+1"``, a number, or ``"*"`` (any).
        group: The argument it is part of: ``""`` (an argument of its own) or the name of a group of
            :data:`GROUPS`.
        dtype: ``"float64"`` or ``"int64"``.
    """

    name: str
    shape: tuple[str, ...]
    group: str = ""
    dtype: str = "float64"


#: How a group's members are packed: ``"rows"`` stacked into one array (a point's rows: ``(rows, n)``),
#: ``"tuple"`` kept as a tuple (of arrays of different shapes, or of scalars).
GROUPS = {"gains": "rows", "sine": "rows", "joint": "rows", "signals": "tuple", "scalars": "tuple"}

#: What varies from point to point, in :func:`lapgrasp.loop.core.run`'s order (each with N rows).
POINT_INPUTS = (
    Input("x0", ("2n+nz+nx",)),  # the initial q, v, the law's z and the plant components' x
    Input("kp", ("n",), "gains"), Input("kd", ("n",), "gains"), Input("ki", ("n",), "gains"),
    Input("ko", ("n",), "gains"), Input("kb", ("n",), "gains"), Input("lim", ("n",), "gains"),
    Input("c_theta", ("*",)),  # the controller's parameters (any width on the reference back-end)
    Input("p_payload", ("p_theta",)),  # the plant's once it holds its payload
    Input("lp", ("*",)),  # the law's own parameters
    Input("pp", ("pp",)),  # the plant components' parameters
    Input("amp", ("n",), "sine"), Input("omega", ("n",), "sine"),  # a sinusoid reference's, per joint
    Input("dscale", ()),  # the disturbance's factor
)
#: What the points share, in :func:`lapgrasp.loop.core.run`'s ``shared`` order.
SHARED_INPUTS = (
    Input("p_theta", ("p_theta",)),
    Input("basis", ("*",), dtype="int64"),
    Input("phase", ("n",), "joint"), Input("offset", ("n",), "joint"),
    Input("ref", ("*", "3n"), "signals"), Input("ref_mid", ("*", "3n"), "signals"),
    Input("dist", ("steps+1", "*"), "signals"), Input("dist_mid", ("*", "*"), "signals"),
    Input("meas", ("*", "n"), "signals"), Input("tref", ("*", "*"), "signals"),
    Input("tref_mid", ("*", "*"), "signals"),
    Input("steps", (), "scalars", "int64"), Input("dt", (), "scalars"), Input("inv_eps", (), "scalars"),
    Input("band", (), "scalars"), Input("k_settle", (), "scalars", "int64"),
    Input("k_payload", (), "scalars", "int64"), Input("ratio", (), "scalars", "int64"),
)


def position(name: str) -> int:
    """The position of input ``name`` in its group: the index :mod:`lapgrasp.loop.core` reads it at (``G_KP``).

    Args:
        name: An input of a group (``"kp"``, ``"phase"``, ``"dt"``).
    """
    item = next(i for i in (*POINT_INPUTS, *SHARED_INPUTS) if i.name == name)
    return [i.name for i in (*POINT_INPUTS, *SHARED_INPUTS) if i.group == item.group].index(name)


_TERM = re.compile(r"(\d*)([a-z_]\w*)|(\d+)")


def size(expression: str, sizes: Mapping[str, int]) -> int | None:
    """The number a shape entry stands for (``"2n+nz+nx"``), or ``None`` for ``"*"``; parsed, never evaluated.

    Args:
        expression: A sum of terms, each a number, a size's name, or a number times a name.
        sizes: The run's sizes by name.
    """
    if expression == "*":
        return None
    total = 0
    for term in expression.split("+"):
        m = _TERM.fullmatch(term.strip())
        if m is None or (m[2] and m[2] not in sizes):
            raise LoopError(f"the loop's input shape {expression!r} has a term {term!r} that is no size")
        total += int(m[3]) if m[3] else int(m[1] or 1) * sizes[m[2]]
    return total


def _checked(where: str, item: Input, value: Any, lead: tuple[int, ...], sizes: Mapping[str, int]) -> Any:
    """``value`` as the loop takes it (a C-ordered array, or a Python scalar), after its shape's check."""
    if not item.shape and not lead:
        return int(value) if item.dtype == "int64" else float(value)
    arr = np.ascontiguousarray(value, dtype=np.int64 if item.dtype == "int64" else float)
    want = [*lead, *(size(s, sizes) for s in item.shape)]
    if arr.ndim != len(want) or any(w is not None and w != got for w, got in zip(want, arr.shape, strict=True)):
        shown = ", ".join("*" if w is None else str(w) for w in want)
        raise LoopError(f"the loop's {where} input {item.name!r} has shape {arr.shape}; it takes ({shown})")
    return arr


def pack(table: tuple[Input, ...], values: Mapping[str, Any], sizes: Mapping[str, int], *,
         points: int | None = None) -> tuple[Any, ...]:
    """The arguments of ``table``'s values, in order: each checked, each group packed as :data:`GROUPS` says.

    Args:
        table: :data:`POINT_INPUTS` or :data:`SHARED_INPUTS`.
        values: Every input of the table, by name.
        sizes: The run's sizes by name (``n``, ``nz``, ``nx``, ``pp``, ``p_theta``, ``steps``).
        points: The number of points of a per-point table (each value has that many rows); ``None``: shared.

    Raises:
        LoopError: a value missing, or of another shape than the table's.
    """
    lead = () if points is None else (points,)
    where = "shared" if points is None else "per-point"
    out: list[Any] = []
    groups: dict[str, list[Any]] = {}
    for item in table:
        if item.name not in values:
            raise LoopError(f"the loop's {where} input {item.name!r} is missing")
        value = _checked(where, item, values[item.name], lead, sizes)
        if not item.group:
            out.append(value)
            continue
        if item.group not in groups:
            groups[item.group] = []
            out.append(item.group)  # its place, filled below
        groups[item.group].append(value)
    return tuple((np.ascontiguousarray(np.stack(groups[x], axis=len(lead))) if GROUPS[x] == "rows"
                  else tuple(groups[x])) if isinstance(x, str) else x for x in out)
