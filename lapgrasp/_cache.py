"""The user's cache, trusted only if this user alone can write it.

lapgrasp keeps code in its cache: rendered robot descriptions, generated
modules that it executes, and numba's compiled machine code (whose index
numba unpickles before it checks anything). Whoever can write a file there
can run code in the next ``lapgrasp simulate``. So:

- folders are created ``0700``;
- before a folder is used, :func:`check_trusted` checks that it, every file
  and folder in it, and every ancestor of it belong to this user (or, for an
  ancestor, to root) and that no other user can write them (a shared ancestor
  such as ``/tmp`` must have its sticky bit); anything else raises
  :class:`~lapgrasp.exceptions.UntrustedCache` naming the path and the fix;
- a generated module is executed from the source lapgrasp generated in this
  process (:func:`load_module`), never from the file or a ``.pyc``: the file
  on disk is there for numba's cache, which keys on it.

The root is ``$LAPGRASP_CACHE``, or ``~/.cache/lapgrasp``; its sub-folders
are ``codegen`` (generated dynamics and loops) and ``urdf`` (rendered xacro).
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import stat
import sys
import threading
import time
import types
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

from ._io import atomic_write_text
from .exceptions import UntrustedCache

#: The environment variable naming the cache's root.
ENV = "LAPGRASP_CACHE"

#: What other users may not be able to do to a cache file or folder: write it.
_FOREIGN_WRITE = stat.S_IWGRP | stat.S_IWOTH


def root() -> Path:
    """The cache's root: ``$LAPGRASP_CACHE``, or ``~/.cache/lapgrasp``."""
    value = os.environ.get(ENV)
    return Path(value) if value else Path.home() / ".cache" / "lapgrasp"


def folder(name: str) -> Path:
    """The cache's sub-folder ``name`` (``codegen``, ``urdf``), as a path: nothing is created or checked.

    Args:
        name: The sub-folder's name.
    """
    return root() / name


def ensure_folder(path: Path) -> Path:
    """``path`` created (``0700``, and so are the parents it needs) if missing, then checked by :func:`check_trusted`.

    Args:
        path: A cache folder.

    Returns:
        The folder, resolved (symbolic links followed).

    Raises:
        UntrustedCache: another user can write it, a file in it or an ancestor.
        OSError: it cannot be created (a file in the way, a read-only file system).
    """
    missing = [p for p in (path, *path.parents) if not p.exists()]
    for p in reversed(missing):  # mkdir -p would create the parents with the default mode
        p.mkdir(mode=0o700, exist_ok=True)
    resolved = path.resolve()
    check_trusted(resolved, given=path)
    return resolved


def _problem(st: os.stat_result, *, ancestor: bool) -> str | None:
    """What makes a file or folder untrusted, or None."""
    uid = os.getuid()
    if st.st_uid != uid and not (ancestor and st.st_uid == 0):
        return f"belongs to user id {st.st_uid}, not to you ({uid})"
    if st.st_mode & _FOREIGN_WRITE and not (ancestor and st.st_mode & stat.S_ISVTX):
        return f"is writable by {'others' if st.st_mode & stat.S_IWOTH else 'its group'} " \
               f"(mode {stat.S_IMODE(st.st_mode):04o})"
    return None


def _refuse(path: Path, problem: str, given: Path) -> UntrustedCache:
    where = f"{path}" if path == given else f"{path} (of {given})"
    return UntrustedCache(
        f"the cache {where} {problem}: lapgrasp runs code from its cache, so only you may write it; "
        f"chmod go-w it, or set {ENV} to a folder of your own", str(path))


def check_trusted(path: Path, *, given: Path | None = None, entries: bool = True) -> None:
    """Raise unless only this user can write ``path``, what is in it and the folders above it.

    ``path`` and (with ``entries``) every file and folder below it must belong to
    this user and be writable by no one else. Each ancestor must belong to this
    user or root and be writable by no one else, unless its sticky bit is set
    (``/tmp``: others cannot rename or delete what is ours there). Symbolic links
    below ``path`` are refused: nothing of lapgrasp's or numba's makes one.

    Args:
        path: A cache folder, resolved.
        given: The path as the user gave it, named in the message (default ``path``).
        entries: Check what is in the folder too (its files, and its sub-folders' files).

    Raises:
        UntrustedCache: the first path that fails, and why.
    """
    given = given or path
    for ancestor in reversed(path.parents):
        problem = _problem(ancestor.stat(), ancestor=True)
        if problem:
            raise _refuse(ancestor, problem, given)
    problem = _problem(path.lstat(), ancestor=False)
    if problem:
        raise _refuse(path, problem, given)
    if entries:
        _check_entries(path, given)


def _check_entries(folder_path: Path, given: Path) -> None:
    with os.scandir(folder_path) as it:
        for entry in it:
            try:
                st = entry.stat(follow_symlinks=False)
            except FileNotFoundError:
                # gone since the listing: another process's temporary renamed onto its file (numba writes its
                # index so; two test workers on one cold cache do it). What is not there cannot be loaded, and
                # the folder, checked before its entries, is this user's alone: what replaced it is this user's
                continue
            if stat.S_ISLNK(st.st_mode):
                raise _refuse(Path(entry.path), "is a symbolic link", given)
            problem = _problem(st, ancestor=False)
            if problem:
                raise _refuse(Path(entry.path), problem, given)
            if stat.S_ISDIR(st.st_mode):
                _check_entries(Path(entry.path), given)


def load_module(path: Path | None, name: str, source: str, bindings: Mapping[str, Any] | None = None,
                ) -> types.ModuleType:
    """A generated module, executed from ``source`` (never from ``path`` or a ``.pyc`` of it).

    ``path`` is written with ``source`` when it does not hold it already, and is
    the module's ``__file__`` and its code's file name: numba's cache finds its
    entries by that file. ``None``: the module lives in memory only.

    Args:
        path: The module's file in a checked cache folder, or ``None``.
        name: The module's name, registered in ``sys.modules``: a hash, never a name from a model.
        source: Its source, as generated in this process.
        bindings: Names set in the module before its source runs.

    Raises:
        OSError: ``path`` cannot be written.
    """
    if path is not None:
        try:
            same = path.read_text(encoding="utf-8") == source
        except (FileNotFoundError, UnicodeDecodeError):
            same = False
        if not same:  # numba keys its cache on the file's time stamp: a file is rewritten only if it differs
            atomic_write_text(path, source)
    module = types.ModuleType(name)
    module.__dict__.update(bindings or {})
    module.__file__ = str(path) if path is not None else f"<{name}>"
    code = compile(source, module.__file__, "exec")
    sys.modules[name] = module
    exec(code, module.__dict__)  # noqa: S102 - lapgrasp's own generated source, never read back from disk
    return module


def numba_cache_folders(dispatchers: Iterable[Any]) -> set[Path]:
    """The folders numba's caching dispatchers keep their index and data in (numba's layout).

    Args:
        dispatchers: Numba dispatchers, made with ``cache=True``; others are passed over.

    Raises:
        UntrustedCache: numba's layout is not the one known here, so its cache cannot be checked.
    """
    from numba.core.dispatcher import Dispatcher

    found = set()
    for d in dispatchers:
        cache = getattr(d, "_cache", None) if isinstance(d, Dispatcher) else None
        if cache is None or type(cache).__name__ == "NullCache":
            continue
        try:
            found.add(Path(cache._cache_path))
        except AttributeError as e:  # pragma: no cover - another numba's internals
            raise UntrustedCache(f"cannot tell where numba {getattr(sys.modules.get('numba'), '__version__', '?')} "
                                 "keeps its cache, so it cannot be checked; install the numba version the "
                                 "lock file pins", "") from e
    return found


def check_numba_caches(dispatchers: Iterable[Any]) -> None:
    """Check, before any is loaded, every folder in which these dispatchers' machine code is cached.

    Numba unpickles its index before checking it: a file there that another
    user could write runs code. Its folder is checked as a cache folder
    (:func:`check_trusted`), wherever numba put it (beside the module, or
    under ``NUMBA_CACHE_DIR``).

    Args:
        dispatchers: Numba dispatchers; those that do not cache are passed over.

    Raises:
        UntrustedCache: another user can write one of those folders, or a file in it.
    """
    for path in sorted(numba_cache_folders(dispatchers)):
        if path.exists():
            check_trusted(path.resolve(), given=path)


def numba_index_exists(dispatcher: Any) -> bool:
    """Whether numba's cache holds an index for ``dispatcher`` (numba's layout; False if it changed).

    Args:
        dispatcher: A numba dispatcher made with ``cache=True``.
    """
    try:
        return os.path.exists(dispatcher._cache._cache_file._index_path)
    except AttributeError:  # pragma: no cover - another numba layout: assume a compile
        return False


#: Where compile messages go (``lapgrasp``, at INFO): the command line prints them on stderr; a script or a
#: notebook shows them only if it configures logging (``logging.basicConfig(level=logging.INFO)``).
LOG = logging.getLogger("lapgrasp")

#: Seconds between "still compiling" lines.
PROGRESS_SECONDS = 15.0
_TIMES = "compile-times.json"


def _recorded_seconds(folder: Path, what: str) -> float | None:
    """The last compile time of ``what`` recorded in ``folder`` [s], or None (a file read as data only)."""
    try:
        value = json.loads((folder / _TIMES).read_text(encoding="utf-8")).get(what)
    except (OSError, ValueError, AttributeError):
        return None
    return float(value) if isinstance(value, (int, float)) and math.isfinite(value) and 0 < value < 1e5 else None


def _record_seconds(folder: Path, what: str, seconds: float) -> None:
    try:
        times = json.loads((folder / _TIMES).read_text(encoding="utf-8"))
        times = times if isinstance(times, dict) else {}
    except (OSError, ValueError):
        times = {}
    times[what] = round(seconds, 2)
    with contextlib.suppress(OSError):
        atomic_write_text(folder / _TIMES, json.dumps(times, indent=1, sort_keys=True) + "\n")


@contextlib.contextmanager
def reporting_compile(what: str, folder: Path | None, estimate: float) -> Iterator[None]:
    """Say that ``what`` compiles, how long it should take, that it is still going, and how long it took.

    The estimate is the time of the last compile of ``what`` recorded in ``folder``, or ``estimate``
    (a rule of thumb) before there is one; the time taken is recorded there for the next estimate.
    A line every :data:`PROGRESS_SECONDS` says the compile is still going.

    Args:
        what: What compiles, as the messages name it (its kind and size; no path).
        folder: The cache folder it will be loaded from next time, or ``None`` (in memory).
        estimate: The rule of thumb [s].
    """
    recorded = _recorded_seconds(folder, what) if folder is not None else None
    guess = f"about {recorded:.0f} s, as last time" if recorded else f"about {estimate:.0f} s"
    later = f"later runs load it from {folder}" if folder is not None else "in memory, for this process only"
    LOG.info("lapgrasp: compiling %s once (%s); %s", what, guess, later)
    t0 = time.perf_counter()
    done = threading.Event()

    def progress() -> None:
        while not done.wait(PROGRESS_SECONDS):
            LOG.info("lapgrasp: still compiling %s: %.0f s so far", what, time.perf_counter() - t0)

    thread = threading.Thread(target=progress, name="lapgrasp-compile-progress", daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()
    seconds = time.perf_counter() - t0
    LOG.info("lapgrasp: compiled %s in %.1f s", what, seconds)
    if folder is not None:
        _record_seconds(folder, what, seconds)
