"""Writing outputs safely: atomic writes, and output paths checked before any work.

Every file lapgrasp writes goes through :func:`atomic_write`: a temporary
file beside the target, moved onto it when complete, so a reader never sees a
half-written file and a failed write leaves the old file as it was. The
temporary name carries the writer's process id; a write removes the
temporaries that writers no longer alive left behind (a SIGKILL mid-write).

Files that belong together (a run's CSV, JSON, figure and table) are written
inside :func:`write_together`: every one to its temporary first, and only
when all are complete are they moved onto their targets, so a failure (a
full disk, a file-size limit) leaves the previous set whole, never half old
and half new. A write that fails raises :class:`~lapgrasp.exceptions.OutputError`
naming the file, not its temporary.

:func:`output_file` and :func:`output_folder` check a command's outputs
before it does any work: not an input, not a folder where a file is meant
(nor a file where a folder is), a suffix that fits, and a place this process
may write.
"""

from __future__ import annotations

import contextlib
import contextvars
import errno
import math
import os
import re
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

from .exceptions import LapgraspError, OutputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

#: The largest TOML file lapgrasp reads [bytes]: scenarios and studies are a few hundred.
MAX_TOML_BYTES = 1_000_000

_TMP_MARK = ".tmp"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def remove_stale_temporaries(path: Path) -> list[Path]:
    """Remove the temporaries of ``path`` left by writers that are no longer running; return them.

    Args:
        path: The output file whose temporaries (``.NAME.PID-*.tmp.SUFFIX`` beside it) are looked for.
    """
    removed = []
    for tmp in path.parent.glob(f".{path.name}.*{_TMP_MARK}{path.suffix}"):
        pid_text = tmp.name[len(path.name) + 2:].split("-", 1)[0]
        if pid_text.isdigit() and int(pid_text) != os.getpid() and not _alive(int(pid_text)):
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
    return removed


def replace_atomically(tmp: str | Path, path: Path) -> None:
    """Move the finished temporary file ``tmp`` onto ``path``, with the mode a plain write would give.

    ``mkstemp`` creates files readable by their owner only; outputs are meant to be shared.

    Args:
        tmp: The complete temporary file, in ``path``'s folder.
        path: The output it becomes.
    """
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(tmp, 0o666 & ~mask)
    os.replace(tmp, path)


#: What to do about a write that failed with this errno, for the message.
_WRITE_FIXES = {
    errno.ENOSPC: "free some space on its disk and run again",
    errno.EDQUOT: "free some of your disk quota and run again",
    errno.EFBIG: "it is larger than the file-size limit (ulimit -f) or the file system allows: raise the limit "
                 "or write elsewhere",
    errno.EACCES: "choose a folder you can write to",
    errno.EPERM: "choose a folder you can write to",
    errno.EROFS: "the file system is read-only: choose another folder",
}


def _temporary(path: Path) -> str:
    """A new empty temporary file beside ``path``, named for :func:`remove_stale_temporaries`."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}-",
                               suffix=f"{_TMP_MARK}{path.suffix}")
    os.close(fd)
    return tmp


def _second_name(path: Path) -> str:
    """A temporary name beside ``path`` for its present content: a hard link (no copy), else a copy."""
    import shutil

    name = _temporary(path)
    os.unlink(name)
    try:
        os.link(path, name, follow_symlinks=False)
    except OSError:  # a file system without hard links
        shutil.copy2(path, name, follow_symlinks=False)
    return name


class WriteSet:
    """Files written together, all or nothing (:func:`write_together` makes one and commits it).

    Each :meth:`stage` writes one file to a temporary beside it; :meth:`commit`
    moves them all onto their targets once every one is complete, and
    :meth:`discard` removes them, leaving the targets as they were.
    """

    def __init__(self) -> None:
        self._staged: dict[Path, str] = {}  # target -> its complete temporary, in the order staged

    @property
    def paths(self) -> list[Path]:
        """The files staged so far, in order."""
        return list(self._staged)

    def stage(self, path: Path, write: Callable[[str], object]) -> Path:
        """Have ``write(tmp)`` write ``path``'s temporary now; ``path`` itself changes at :meth:`commit`.

        Args:
            path: The file to write (its folder is created if missing).
            write: Writes the whole file at the path it is given.

        Raises:
            OutputError: the write failed with an OSError (a full disk, a file-size limit), naming ``path``.
        """
        path = Path(path)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            remove_stale_temporaries(path)
            tmp = _temporary(path)
        except OSError as e:
            raise self._failed(path, e) from e
        try:
            write(tmp)
            mask = os.umask(0)
            os.umask(mask)
            os.chmod(tmp, 0o666 & ~mask)  # mkstemp's files are the owner's only; outputs are meant to be shared
        except BaseException as e:
            Path(tmp).unlink(missing_ok=True)
            if isinstance(e, OSError):  # pyarrow's and PIL's write errors are OSErrors too
                raise self._failed(path, e) from e
            raise
        previous = self._staged.pop(path, None)
        if previous is not None:  # staged twice: the later write is the file
            Path(previous).unlink(missing_ok=True)
        self._staged[path] = tmp
        return path

    def _failed(self, path: Path, e: OSError, *, moving: bool = False) -> OutputError:
        code = e.errno  # pyarrow's strerror is its own sentence ("Error writing bytes to file. Detail: ...")
        reason = os.strerror(code) if code else e.strerror or first_line(e)
        fix = _WRITE_FIXES.get(code or 0, "check the folder and run again")
        others = [p.name for p in self._staged if p != path]
        if others:
            kept = f"; no file of this set was replaced ({', '.join([*others, path.name])} keep what they held)"
        else:
            kept = "; the previous file keeps what it held"
        verb = "cannot replace it with its finished temporary" if moving else "cannot write it"
        return OutputError(f"{path}: {verb}: {reason}{kept}; {fix}")

    def commit(self) -> list[Path]:
        """Move every staged file onto its target; on any failure put every target back as it was.

        Returns:
            The files written, in the order staged.

        Raises:
            OutputError: a move failed (the targets are restored, the temporaries removed), naming the file.
        """
        backups: dict[Path, str] = {}  # target -> a second name of its previous content, while moving
        done: list[Path] = []
        current: Path | None = None
        try:
            for path in self._staged:  # keep what is there reachable, so that a failed move can be undone
                current = path
                if os.path.lexists(path):
                    backups[path] = _second_name(path)
            for path, tmp in self._staged.items():
                current = path
                os.replace(tmp, path)
                done.append(path)
        except BaseException as e:
            error = self._failed(current, e, moving=True) if isinstance(e, OSError) and current else None
            for path in reversed(done):  # undo: each target as it was
                with contextlib.suppress(OSError):
                    if path in backups:
                        os.replace(backups.pop(path), path)
                    else:
                        os.unlink(path)
            self.discard()
            for old in backups.values():
                Path(old).unlink(missing_ok=True)
            if error is not None:
                raise error from e
            raise
        for old in backups.values():
            Path(old).unlink(missing_ok=True)
        written = list(self._staged)
        self._staged.clear()
        return written

    def discard(self) -> None:
        """Remove every staged temporary: the targets stay as they were."""
        for tmp in self._staged.values():
            Path(tmp).unlink(missing_ok=True)
        self._staged.clear()


_WRITE_SET: contextvars.ContextVar[WriteSet | None] = contextvars.ContextVar("lapgrasp_write_set", default=None)


@contextlib.contextmanager
def write_together() -> Iterator[WriteSet]:
    """Write every file of the block all or nothing: each :func:`atomic_write` in it waits for the block's end.

    Inside the block, each write goes to a temporary beside its target; when
    the block ends without an error, they are all moved onto their targets. If
    any write fails, or the block raises, no target is touched and the
    temporaries are removed. A block inside another joins it: the outermost
    block moves the files. It holds for this thread (a :mod:`contextvars`
    variable).

    Yields:
        The set, whose :attr:`WriteSet.paths` are the files staged so far.

    Raises:
        OutputError: a write or a move failed, naming the file; the previous files are all as they were.
    """
    outer = _WRITE_SET.get()
    if outer is not None:
        yield outer
        return
    files = WriteSet()
    token = _WRITE_SET.set(files)
    try:
        yield files
    except BaseException:
        files.discard()
        raise
    finally:
        _WRITE_SET.reset(token)
    files.commit()


def atomic_write(path: Path, write: Callable[[str], object]) -> None:
    """Have ``write(tmp)`` write a temporary file beside ``path``, then move it onto ``path``.

    A reader never sees a half-written file, and ``path`` is untouched if
    writing fails. The temporary name keeps ``path``'s suffix, for writers
    that choose a format by it (matplotlib's ``savefig``), and carries this
    process's id, so that the next write removes it if this process dies
    before finishing (:func:`remove_stale_temporaries`). Inside
    :func:`write_together`, the move waits for the block's end, with the others'.

    Args:
        path: The file to write (its folder is created if missing).
        write: Writes the whole file at the path it is given.

    Raises:
        OutputError: the write failed with an OSError (a full disk, a file-size limit), naming ``path``.
    """
    files = _WRITE_SET.get()
    if files is not None:
        files.stage(Path(path), write)
        return
    with write_together() as alone:
        alone.stage(Path(path), write)


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (:func:`atomic_write`).

    Args:
        path: The file to write.
        text: Its content, written as UTF-8.
    """
    atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def _same(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve() or (a.exists() and b.exists() and os.path.samefile(a, b))
    except OSError:
        return False


def _writable_ancestor(path: Path) -> Path:
    """The nearest existing ancestor of ``path``, refused unless this process may create files in it."""
    here = path.absolute()
    while not here.exists():
        here = here.parent
    if not here.is_dir():
        raise OutputError(f"{path}: {here} is a file, so nothing can be created below it; choose another path")
    if not os.access(here, os.W_OK | os.X_OK):
        raise OutputError(f"{path}: {here} is not writable; choose a folder you can write to")
    return here


def output_file(path: str | Path, *, inputs: Iterable[str | Path] = (), suffixes: Iterable[str] = (),
                what: str = "output") -> Path:
    """``path`` as a file to write, checked before any work.

    Args:
        path: The file to write (its folder is created when written).
        inputs: Files the command reads; the output may not be one of them.
        suffixes: Allowed suffixes (``(".html",)``), empty for any.
        what: How the caller names this output in messages.

    Raises:
        OutputError: the output is an input, a folder, has the wrong suffix, or cannot be written.
    """
    if "\0" in str(path) or not str(path):
        raise OutputError(f"{what} {str(path)!r} is not a usable path")
    out = Path(path)
    for inp in inputs:
        if _same(out, Path(inp)):
            raise OutputError(f"{what} {out} is also an input; writing it would destroy the input: choose another")
    allowed = tuple(suffixes)
    if allowed and out.suffix.lower() not in allowed:
        raise OutputError(f"{what} {out} should end in {' or '.join(allowed)}")
    if out.is_dir():
        raise OutputError(f"{what} {out} is a folder; give a file name")
    if out.exists() and not os.access(out, os.W_OK):
        raise OutputError(f"{what} {out} exists and is not writable")
    _writable_ancestor(out.parent)
    return out


def output_folder(path: str | Path, *, inputs: Iterable[str | Path] = (), files: Iterable[str] = (),
                  what: str = "output folder") -> Path:
    """``path`` as a folder to write into, checked before any work.

    Args:
        path: The folder (created if missing).
        inputs: Files the command reads; none of ``files`` in the folder may be one of them.
        files: The names the command will write into the folder.
        what: How the caller names this output in messages.

    Raises:
        OutputError: the folder is a file, cannot be written, or would overwrite an input.
    """
    if "\0" in str(path) or not str(path):
        raise OutputError(f"{what} {str(path)!r} is not a usable path")
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{what} {out} is a file; give a folder (it is created if missing)")
    _writable_ancestor(out)
    input_paths = [Path(p) for p in inputs]
    for name in files:
        target = out / name
        for inp in input_paths:
            if _same(target, inp):
                raise OutputError(f"{what} {out} would overwrite the input {inp} with {name}; choose another folder")
        if target.is_dir():
            raise OutputError(f"{what} {out} holds a folder {name} where a file is to be written; move it away")
    return out


def plain_name(value: object, where: str) -> str:
    """``value`` as a plain file name (no folders, no hidden or special names), for names that become files.

    Args:
        value: The name read from a file or the command line.
        where: Where it was read, for the message.

    Raises:
        OutputError: naming ``where`` and what is wrong.
    """
    if not isinstance(value, str):
        raise OutputError(f"{where} must be a string, got {type(value).__name__}")
    bad = (not value or value in (".", "..") or value.startswith(".") or len(value) > 200
           or any(c in value for c in "/\\\0:") or any(ord(c) < 32 for c in value))
    if bad:
        raise OutputError(f"{where} = {value!r} is not a plain file name: use letters, digits, '-', '_' and '.', "
                          "without folders, a leading '.' or control characters")
    return value


def read_toml(path: str | Path, *, what: str = "TOML file of lapgrasp's", max_bytes: int = MAX_TOML_BYTES,
              error: type[LapgraspError] = LapgraspError) -> dict[str, Any]:
    """The parsed TOML file ``path``, or one ``error`` line for any file that is not one.

    The one TOML reader of scenarios and studies. Refused: unreadable files, files over ``max_bytes``, text
    that is not UTF-8, invalid TOML, and nesting too deep to parse.

    Args:
        path: The TOML file.
        what: What the file should be, for the messages (``"scenario file"``, ``"study file"``).
        max_bytes: The largest file read [bytes].
        error: The exception class to raise.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise error(f"{path}: {size:,} bytes is too large for a {what} (at most {max_bytes:,}); is it one?")
        data = path.read_bytes()
    except OSError as e:
        raise error(f"{path}: cannot read: {e.strerror or e}") from e
    try:
        return tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise error(f"{path}: not UTF-8 text (byte {e.start}); a {what} is TOML") from e
    except tomllib.TOMLDecodeError as e:
        raise error(f"{path}: not valid TOML: {str(e).splitlines()[0]}") from e
    except RecursionError:
        raise error(f"{path}: nested too deeply to be a {what}") from None


# -- run files and tables read: sized before they are parsed ------------------------------------------


def read_parquet(path: str | Path) -> Any:
    """The Parquet file ``path`` as a pyarrow Table, once its footer says it fits the limits.

    What the file says of itself is checked before any data is decompressed: the
    footer's size (``max_json_bytes``: it holds the metadata, lapgrasp's JSON
    among it), then its rows x columns (``max_cells``). A file of 50,000,000
    rows of one constant compresses to a few MB, and would take GB to read.
    Needs pyarrow. Its own errors (a file that is not Parquet) are raised as they are.

    Args:
        path: The file.

    Raises:
        LimitExceeded: the footer or the table is over a limit; the message names the file and how to raise it.
    """
    import pyarrow.parquet as pq

    from . import limits

    path = Path(path)
    with open(path, "rb") as f:  # a Parquet file ends with its footer's length and b"PAR1"
        size = f.seek(0, os.SEEK_END)
        tail = b""
        if size >= 12:
            f.seek(size - 8)
            tail = f.read(8)
    if tail[4:] == b"PAR1":  # else not Parquet: pyarrow says so below
        limits.check_json_bytes(int.from_bytes(tail[:4], "little"), str(path), "Parquet footer (its metadata)")
    with pq.ParquetFile(path) as parquet:  # reads the footer alone
        meta = parquet.metadata
        limits.check_cells(int(meta.num_rows), int(meta.num_columns), str(path))
        return parquet.read()


def check_csv(path: str | Path) -> None:
    r"""Refuse the CSV file ``path`` if its rows x columns are over ``max_cells``, before it is parsed.

    Each value takes at least a byte (its separator), so a file no larger than
    the limit in bytes passes at once; a larger one's lines are counted
    (streamed, a MB at a time; ``\n``, ``\r\n`` or ``\r``, as pandas reads them)
    against its header's columns.

    Args:
        path: The file.

    Raises:
        LimitExceeded: naming the file, its rows and columns, and how to raise the limit.
        OSError: it cannot be read.
    """
    from . import limits

    path = Path(path)
    if path.stat().st_size <= limits.get("max_cells"):
        return
    ends = re.compile(rb"\r\n|\r|\n")
    with open(path, "rb") as f:
        chunk = f.read(1 << 24)  # the header is in there, or it is the whole line of a file of one row
        first = ends.search(chunk)
        columns = chunk[:first.start() if first else len(chunk)].count(b",") + 1
        lines, last = 0, b""
        while chunk:  # a \r\n split across two chunks counts twice: a line too many at most
            lines += chunk.count(b"\n") + chunk.count(b"\r") - chunk.count(b"\r\n")
            last = chunk[-1:]
            chunk = f.read(1 << 20)
        lines += last not in (b"\n", b"\r", b"")  # a last line without its end
    limits.check_cells(max(lines - 1, 0), columns, str(path))  # the header is no row


def read_json_text(path: str | Path) -> str:
    """The text of the JSON file ``path``, once its size is within ``max_json_bytes``.

    Args:
        path: The file.

    Raises:
        LimitExceeded: naming the file, its size and how to raise the limit.
        OSError: it cannot be read; UnicodeDecodeError: it is not UTF-8.
    """
    from . import limits

    path = Path(path)
    with open(path, "rb") as f:
        limits.check_json_bytes(os.fstat(f.fileno()).st_size, str(path))
        return f.read().decode("utf-8")


# -- values read from files: one set of helpers for scenarios and studies ---------------------------


def magnitude(n: int) -> str:
    """``n`` written for a person: ``20,000,000``, or ``10^400`` past what digits help with.

    Args:
        n: The whole number (its sign is dropped).
    """
    n = abs(int(n))
    if n < 10 ** 15:
        return f"{n:,}"
    return f"10^{math.floor(math.log10(n))}"  # math.log10 takes integers of any size


def show(value: Any, limit: int = 60) -> str:
    """``repr(value)`` for a one-line message: short, and safe for huge integers and deep nests.

    Args:
        value: Any value, as read from a file.
        limit: The longest text returned [characters]; longer ends in ``...``.
    """
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 64:
        return f"an integer of about {magnitude(value)}"
    try:
        text = repr(value)
    except (RecursionError, ValueError):
        return f"a {type(value).__name__}"
    text = " ".join(text.split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


def finite_number(where: str, value: Any, error: type[LapgraspError], *, positive: bool = False) -> float:
    """``value`` as a finite float (a TOML int or float, not a bool), or ``error`` naming ``where``.

    Args:
        where: The value's place in the file, for the message (``setup.duration``).
        value: The value read.
        error: The exception class raised for a value that is not a finite number.
        positive: Also refuse values <= 0.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise error(f"{where} must be a finite number, got {show(value)}")
    try:
        x = float(value)
    except OverflowError:
        x = math.inf
    if not math.isfinite(x):
        raise error(f"{where} must be a finite number, got {show(value)}")
    if positive and x <= 0:
        raise error(f"{where} must be > 0, got {show(value)}")
    return x


def require(module: str, extra: str, what: str) -> None:
    """Import ``module``, which the optional extra ``extra`` installs, or say in one line how to install it.

    Args:
        module: The module to import (``meshcat``, ``pyarrow``, ...).
        extra: The extra of lapgrasp that depends on it (``viewer``, ``studies``, ``tune``).
        what: What needs it, for the message (``"the viewer"``).

    Raises:
        MissingExtra: ``module`` is not installed; the message names the ``pip install``.
    """
    import importlib

    from .exceptions import MissingExtra

    try:
        importlib.import_module(module)
    except ImportError:
        package = {"distributed": "dask[distributed]", "tomli_w": "tomli-w"}.get(module, module)
        raise MissingExtra(f"{what} needs {package}, which is not installed: pip install 'lapgrasp[{extra}]'",
                           extra) from None


def builtin(value: Any, *, null_nonfinite: bool = False) -> Any:
    """``value`` with numpy arrays and scalars as Python lists and numbers, through mappings, lists and tuples.

    That is what JSON and TOML writers take.

    Args:
        value: The value to convert.
        null_nonfinite: A float that is not finite becomes ``None``.
    """
    import math

    if isinstance(value, Mapping):  # a dict, or a mapping such as a run's RunInfo
        return {str(k): builtin(v, null_nonfinite=null_nonfinite) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [builtin(v, null_nonfinite=null_nonfinite) for v in value]
    if hasattr(value, "tolist") and callable(value.tolist):  # numpy arrays and scalars
        return builtin(value.tolist(), null_nonfinite=null_nonfinite)
    if null_nonfinite and isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def strict_json(value: Any, **kwargs: Any) -> str:
    """``value`` as strict JSON (RFC 8259), which browsers and strict parsers read.

    JSON has no Infinity or NaN: a non-finite number is written as ``null``. Where a
    quantity can be either, the field's own documentation says what ``null`` stands for
    (a rejection time is ``inf`` when the error never settled, ``nan`` when the run diverged).
    numpy scalars and arrays become numbers and lists (:func:`builtin`); any other object its ``str``.

    Args:
        value: The value to write.
        kwargs: Passed to :func:`json.dumps` (``indent``, ``sort_keys``...).
    """
    import json

    return json.dumps(builtin(value, null_nonfinite=True), allow_nan=False, default=str, **kwargs)


def first_line(e: BaseException) -> str:
    """The first line of an error's message (its type's name if it has none), for one-line errors.

    Args:
        e: The error.
    """
    text = str(e).strip()
    return text.splitlines()[0][:300] if text else type(e).__name__


#: Library arguments whose command-line flags are the same words: a message names one in backticks
#: (```zmq_port```), and the command line says ``--zmq-port`` (:func:`command_line`).
CLI_ARGUMENTS = ("host", "port", "zmq_port", "browser_timeout", "scheduler", "workers", "dask_local", "out")
_ARGUMENT = re.compile(r"`(" + "|".join(CLI_ARGUMENTS) + r")`")
_FLAG = re.compile(r"(?<![\w-])--(" + "|".join(a.replace("_", "-") for a in CLI_ARGUMENTS) + r")(?![\w-])")


def command_line(message: str) -> str:
    """A library message as the command line says it: each backticked argument becomes its flag.

    Library messages name library arguments (```zmq_port``` of :class:`lapgrasp.viewer.server.ViewerServer`);
    the command line's user typed ``--zmq-port``.

    Args:
        message: The library's message.
    """
    return _ARGUMENT.sub(lambda m: "--" + m[1].replace("_", "-"), message)


def library_words(message: str) -> str:
    """The inverse of :func:`command_line`: each flag of :data:`CLI_ARGUMENTS` back to its backticked argument.

    For a message a command-line process wrote that the library passes on (the viewer server's).

    Args:
        message: The command line's message.
    """
    return _FLAG.sub(lambda m: f"`{m[1].replace('-', '_')}`", message)
