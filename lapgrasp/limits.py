"""Resource limits, checked before anything is allocated.

A request beyond a limit raises :class:`~lapgrasp.exceptions.LimitExceeded`
with what was asked, the limit, an estimate of what it would cost, and how to
raise the limit. Defaults (:data:`DEFAULTS`) suit any study of this field on a
laptop; raise one for a run that needs it:

- from Python: ``lapgrasp.limits.set_limits(max_steps=10**8)``, or
  ``with lapgrasp.limits.raised(max_steps=10**8): ...``;
- from the shell: ``lapgrasp --max-steps 100000000 simulate ...`` (also
  ``--max-points``, ``--max-joints``, ``--max-cells`` and ``--max-json-bytes``), or the
  environment variables ``LAPGRASP_MAX_STEPS``, ``LAPGRASP_MAX_POINTS``, ``LAPGRASP_MAX_JOINTS``,
  ``LAPGRASP_MAX_CELLS``, ``LAPGRASP_MAX_JSON_BYTES``.

Files are data from whoever wrote them: a run or study table read from a file
is checked against ``max_cells`` (rows x columns) from what the file says of
itself (a Parquet file's footer, a CSV's size and line count) before anything
is decompressed or parsed, and a JSON document against ``max_json_bytes``.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

from .exceptions import LimitExceeded

#: The limits in force unless raised: steps per run, points per study, joints per model, values in a table read
#: from a file (200,000,000 float64 are 1.6 GB; a 2-dof run of the most steps is 105,000,000), and the size of a
#: JSON document read (a run's sidecar is a few kB).
DEFAULTS = {"max_steps": 5_000_000, "max_points": 200_000, "max_joints": 500, "max_cells": 200_000_000,
            "max_json_bytes": 64_000_000}
_HOW = {name: "--" + name.replace("_", "-") for name in DEFAULTS}
_current: dict[str, int] = {}


def _from_env(name: str) -> int:
    text = os.environ.get(f"LAPGRASP_{name.upper()}")
    if text is None:
        return DEFAULTS[name]
    try:
        value = int(text)
    except ValueError:
        raise LimitExceeded(f"LAPGRASP_{name.upper()}={text!r} is not a whole number", name, 0, 0) from None
    if value < 1:
        raise LimitExceeded(f"LAPGRASP_{name.upper()}={value} must be >= 1", name, value, 0)
    return value


def get(name: str) -> int:
    """The limit ``name`` in force (a name of :data:`DEFAULTS`: ``max_steps``, ``max_points``...).

    Args:
        name: The limit's name.
    """
    return _current.get(name) or _from_env(name)


def set_limits(**values: int | None) -> None:
    """Set limits for this process (``None`` restores the default).

    Args:
        values: New limits by name (``max_steps=10**8``), each a whole number >= 1 or ``None``.

    Raises:
        KeyError: An unknown limit name.
        ValueError: A limit below 1.
    """
    for name, value in values.items():
        if name not in DEFAULTS:
            raise KeyError(f"unknown limit {name!r}; limits: {', '.join(DEFAULTS)}")
        if value is None:
            _current.pop(name, None)
            continue
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"limit {name} must be a whole number >= 1, got {value!r}")
        _current[name] = value


@contextlib.contextmanager
def raised(**values: int) -> Iterator[None]:
    """Set limits for the duration of a ``with`` block.

    Args:
        values: The limits to raise by name, as :func:`set_limits` takes them.
    """
    saved = dict(_current)
    set_limits(**values)
    try:
        yield
    finally:
        _current.clear()
        _current.update(saved)


def _check(name: str, value: float, what: str, cost: str = "") -> None:
    maximum = get(name)
    if value > maximum:
        raise LimitExceeded(
            f"{what} is {value:.4g}, over the limit of {maximum:,}{f' ({cost})' if cost else ''}; raise it with "
            f"{_HOW[name]} N, LAPGRASP_{name.upper()}, or lapgrasp.limits.set_limits({name}=N)",
            name, value, maximum)


def check_steps(steps: float, columns: int) -> None:
    """Refuse a run of ``steps`` plant steps recording ``columns`` floats per step beyond ``max_steps``.

    Args:
        steps: The number of plant steps of the run.
        columns: The floats recorded per step (for the memory estimate in the message).
    """
    _check("max_steps", steps, "the number of simulation steps",
           f"about {steps * max(columns, 1) * 8 / 1e9:.3g} GB of results")


def check_joints(joints: int, where: str) -> None:
    """Refuse a description with more than ``max_joints`` joints, before Pinocchio parses it.

    Args:
        joints: The number of ``<joint>`` elements in the description.
        where: The description, named in the message.
    """
    _check("max_joints", joints, f"{where}: the number of <joint> elements")


def check_cells(rows: int, columns: int, where: str) -> None:
    """Refuse a table of ``rows`` x ``columns`` values beyond ``max_cells``, before it is read.

    Args:
        rows: The table's rows, as its file says.
        columns: Its columns.
        where: The file, named in the message.
    """
    cells = rows * columns
    _check("max_cells", cells, f"{where}: the number of values in its table ({rows:,} rows x {columns:,} columns)",
           f"about {cells * 8 / 1e9:.3g} GB in memory")


def check_json_bytes(size: int, where: str, what: str = "JSON") -> None:
    """Refuse a JSON document of ``size`` bytes beyond ``max_json_bytes``, before it is parsed.

    Args:
        size: Its size [bytes].
        where: The file, named in the message.
        what: What in the file is that size, for the message (a Parquet file's footer, which holds its metadata).
    """
    _check("max_json_bytes", size, f"{where}: the size of its {what} [bytes]", "lapgrasp writes a few kB")
