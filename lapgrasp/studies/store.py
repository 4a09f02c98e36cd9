"""A study's results on disk: one Parquet part per finished chunk, merged into one table (:class:`Store`)."""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._io import atomic_write, first_line, read_parquet
from ..exceptions import LimitExceeded, StudyError
from .spec import KEY_PARTS, Study, lapgrasp_version, metric_names

if TYPE_CHECKING:  # pragma: no cover

    import pandas as pd
    from filelock import BaseFileLock





def parts_dir(out: str | Path) -> Path:
    """The folder of finished chunks of a sweep into ``out`` still running or interrupted: ``OUT.parts``.

    Args:
        out: The sweep's results table.
    """
    out = Path(out)
    return out.with_name(out.name + ".parts")


def lock_path(out: str | Path) -> Path:
    """The lock file of a sweep into ``out``: ``OUT.lock``.

    Args:
        out: The sweep's results table.
    """
    out = Path(out)
    return out.with_name(out.name + ".lock")


def _ids(ids: Iterable[int], limit: int = 5) -> str:
    ids = sorted(int(i) for i in ids)
    return ", ".join(map(str, ids[:limit])) + (f" and {len(ids) - limit} more" if len(ids) > limit else "")


class Store:
    """The files of a sweep into ``out``: its parts, its lock and the merged table (see :mod:`lapgrasp.studies`).

    Args:
        out: The table to write (``.parquet``); the parts go beside it (:func:`parts_dir`).
        study: The study whose points the table holds.
    """

    def __init__(self, out: Path, study: Study) -> None:
        import pyarrow as pa

        self.out, self.study = out, study
        self.parts, self.lock = parts_dir(out), lock_path(out)
        self.meta = {
            b"lapgrasp_study_key": study.key.encode(),
            b"lapgrasp_key_parts": json.dumps(study.key_parts).encode(),
            b"lapgrasp_version": lapgrasp_version().encode(),
            b"lapgrasp_study": json.dumps(study.spec).encode(),
            b"lapgrasp_study_name": study.name.encode(),
        }
        params = [c for c in study.points.columns if c != "point"]
        self.params = params
        self.schema = pa.schema(
            [("point", pa.int64())] + [(c, pa.float64()) for c in params]
            + [(m, pa.float64()) for m in metric_names(study)]
            + [("stable", pa.bool_()), ("diverged", pa.bool_()), ("status", pa.string()), ("reason", pa.string()),
               ("run_time", pa.float64())],
            metadata=self.meta)
        self.tables: list[Any] = []  # pyarrow Tables of the finished rows: OUT's, then each chunk's
        self.pending = False  # finished rows that OUT does not hold yet

    # the lock

    def acquire(self) -> BaseFileLock:
        """Take the sweep's lock (``OUT.lock``) or refuse at once; the lock, to release."""
        from filelock import FileLock, Timeout

        try:
            self.out.parent.mkdir(parents=True, exist_ok=True)
            lock = FileLock(str(self.lock), timeout=0)
            lock.acquire()
        except Timeout:
            raise StudyError(f"{self.out} is being written by another sweep (lock {self.lock}); wait for it or "
                             "choose another `out`") from None
        except OSError as e:
            raise StudyError(f"cannot write beside {self.out}: {e.strerror or e}") from e
        return lock

    # reading what is there

    def _refuse(self, what: str) -> StudyError:
        also = f" and {self.parts}" if self.parts.exists() else ""
        return StudyError(f"{self.out}: {what}; choose another `out` or delete it{also} to start again")

    def _read(self, path: Path) -> Any:  # a pyarrow Table
        try:
            table = read_parquet(path)  # sized from its footer first (lapgrasp.limits: max_cells)
        except LimitExceeded:
            raise
        except Exception as e:  # noqa: BLE001 - any unreadable file
            hint = "delete it to run its chunk again" if path.parent == self.parts else \
                "move it away or choose another `out`"
            raise StudyError(f"{path}: not a readable Parquet file ({first_line(e)}); {hint}") from e
        self._check_key(table.schema.metadata or {})
        names = set(table.schema.names)
        if names != set(self.schema.names):
            missing, extra = sorted(set(self.schema.names) - names), sorted(names - set(self.schema.names))
            raise self._refuse(f"{path.name} does not have this study's columns (missing: {', '.join(missing) or '-'}"
                               f"; extra: {', '.join(extra) or '-'})")
        try:
            return table.select(self.schema.names).cast(self.schema)
        except Exception as e:  # noqa: BLE001 - pyarrow's cast errors
            raise self._refuse(f"{path.name} has columns of other types ({first_line(e)})") from e

    def _check_key(self, meta: Mapping[bytes, bytes]) -> None:
        key = meta.get(b"lapgrasp_study_key", b"").decode(errors="replace")
        if key == self.study.key:
            return
        try:
            old = json.loads(meta[b"lapgrasp_key_parts"])
            if not isinstance(old, dict):
                raise TypeError
        except (KeyError, ValueError, TypeError):
            raise self._refuse("it holds the results of another study (or of this one before lapgrasp recorded "
                               "what a table was made from)") from None
        new = self.study.key_parts
        changed = [k for k in KEY_PARTS if old.get(k) != new[k]]
        if not changed:
            raise self._refuse("it holds the results of another study")
        version = meta.get(b"lapgrasp_version", b"?").decode(errors="replace")
        labels = {"study spec": "the study spec", "base scenario": f"the base scenario {self.study.base.name!r}",
                  "robot description": "the robot description",
                  "lapgrasp version": f"the lapgrasp version ({' '.join(version.split())[:30]} then, "
                                      f"{lapgrasp_version()} now)"}
        said = [labels[k] for k in changed]
        text = said[0] if len(said) == 1 else ", ".join(said[:-1]) + " and " + said[-1]
        same = [k for k in KEY_PARTS if k not in changed]
        raise StudyError(f"{self.out}: {text} changed since this table was started"
                         + (f" ({', '.join(same)} unchanged)" if same else "")
                         + "; choose another `out` or delete it"
                         + (f" and {self.parts}" if self.parts.exists() else "") + " to start again")

    def _clean(self) -> None:
        """Remove the temporary files of writes that a kill interrupted (the lock is held: no one else writes)."""
        leftovers = list(self.out.parent.glob(f".{self.out.name}.*.tmp{self.out.suffix}"))
        if self.parts.is_dir():
            leftovers += self.parts.glob(".chunk-*.tmp.parquet")
        for path in leftovers:
            path.unlink(missing_ok=True)

    def load(self) -> set[int]:
        """Read OUT and the finished chunks, check they belong to the study; the finished point ids."""
        import pandas as pd

        if self.out.is_dir():
            raise StudyError(f"`out` {self.out} is a folder; give the path of the table (a .parquet file)")
        if self.parts.exists() and not self.parts.is_dir():
            raise StudyError(f"{self.parts} is a file, where this sweep keeps its finished chunks; move it away")
        self._clean()
        tables = []
        out_frame = None
        if self.out.exists():
            tables.append(self._read(self.out))
            out_frame = tables[0].to_pandas().set_index("point")
        for path in sorted(self.parts.glob("chunk-*.parquet")) if self.parts.is_dir() else ():
            table = self._read(path)
            if out_frame is not None and len(table):
                frame = table.to_pandas().set_index("point")
                if frame.index.isin(out_frame.index).all() and out_frame.loc[frame.index].equals(frame):
                    continue  # a chunk OUT holds: a kill came after OUT was written, before the parts went
            tables.append(table)
            self.pending = True
        if self.parts.is_dir() and not self.pending:
            shutil.rmtree(self.parts, ignore_errors=True)
        if not tables:
            return set()
        rows = pd.concat([t.select(["point", *self.params]).to_pandas() for t in tables], ignore_index=True)
        self._check_rows(rows)
        self.tables = tables
        return set(rows["point"].tolist())

    def _check_rows(self, rows: pd.DataFrame) -> None:
        ids = rows["point"].to_numpy()
        count = len(self.study.points)
        values, counts = np.unique(ids, return_counts=True)
        repeated = values[counts > 1]
        outside = ids[(ids < 0) | (ids >= count)]
        inside = rows[(ids >= 0) & (ids < count)]
        expected = self.study.points.set_index("point").loc[inside["point"], self.params].to_numpy()
        differ = inside["point"].to_numpy()[np.any(inside[self.params].to_numpy() != expected, axis=1)]
        problems = []
        if outside.size or differ.size:
            kinds = []
            if outside.size:
                kinds.append(f"{outside.size} with point ids the study does not have ({_ids(outside)})")
            if differ.size:
                kinds.append(f"{differ.size} whose parameters differ from the study's points ({_ids(differ)})")
            problems.append(f"{outside.size + differ.size} rows are not points of this study: " + "; ".join(kinds))
        if repeated.size:
            problems.append(f"{repeated.size} point ids appear more than once ({_ids(repeated)})")
        if problems:
            raise self._refuse("; ".join(problems))

    # writing

    def add(self, rows: list[dict[str, Any]]) -> None:
        """Write a finished chunk into ``OUT.parts``, atomically: its cost depends on the chunk alone.

        Args:
            rows: The chunk's rows, one per point (the study's columns).
        """
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pylist(rows, schema=self.schema)
        first = min(int(r["point"]) for r in rows)
        self.parts.mkdir(parents=True, exist_ok=True)
        atomic_write(self.parts / f"chunk-{first:08d}.parquet", lambda tmp: pq.write_table(table, tmp))
        self.tables.append(table)
        self.pending = True

    def finish(self) -> pd.DataFrame:
        """Write OUT (if it lacks rows), remove ``OUT.parts``; the table as a pandas DataFrame."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        if not self.tables:
            return self.schema.empty_table().to_pandas()
        table = pa.concat_tables(self.tables).sort_by("point").replace_schema_metadata(self.meta)
        if self.pending or not self.out.exists():
            atomic_write(self.out, lambda tmp: pq.write_table(table, tmp))
            self.pending = False
        shutil.rmtree(self.parts, ignore_errors=True)
        return table.to_pandas()


# -- executors -------------------------------------------------------------------
