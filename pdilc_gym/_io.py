"""File output, JSON and git helpers shared by the scorer, the tuner, the reports and the benchmark.

A leaf module (standard library and numpy only):

* :func:`atomic_write` (and the ``_text`` / ``_bytes`` spellings): one file, old or new, never half;
* :func:`atomic_write_files`: a few files, each old or new, none replaced until all are written;
* :func:`atomic_output_dir`: a run's *set* of files, swapped in as a whole (a reader sees either the
  old set or the new one) with temporaries removed on any failure, ``KeyboardInterrupt`` included;
* :func:`check_output_dir`: refuse an output location before any work is done;
* :func:`made_dir`: a run's folder that a failure before anything is written does not leave behind;
* :func:`json_safe`, :func:`finite`, :func:`dumps_compact`: strict JSON (no NaN) of run results;
* :func:`git_commit`, :func:`git_dirty`: the provenance written into every data file.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import math
import os
import re
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "atomic_write",
    "atomic_write_text",
    "atomic_write_bytes",
    "atomic_write_files",
    "atomic_output_dir",
    "check_output_dir",
    "made_dir",
    "OutputLocationError",
    "json_safe",
    "finite",
    "dumps_compact",
    "git_commit",
    "git_dirty",
    "REPO_ROOT",
]

#: The repository (or installed tree) root: the parent of the ``pdilc_gym`` package.
REPO_ROOT = Path(__file__).resolve().parents[1]


def atomic_write(path: str | os.PathLike, data: bytes | str) -> None:
    """Write ``data`` to ``path`` atomically: a unique temporary file in the same directory,
    flushed to disk, then ``os.replace``; on any failure the temporary file is removed and the
    old ``path`` (if any) is left untouched. ``str`` is written as UTF-8.

    >>> import pathlib, tempfile
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> atomic_write(d / "a.txt", "µm"); (d / "a.txt").read_text(encoding="utf-8")
    'µm'
    """
    atomic_write_files({path: data})


def atomic_write_files(files: dict[str | os.PathLike, bytes | str]) -> None:
    """Write several files as :func:`atomic_write` does, each one old or new, and replace none of them
    until every one is written: a temporary file each (flushed to disk), then the ``os.replace`` of all,
    one after the other. On a failure before the replaces (a full disk, an interrupt), every temporary
    file is removed and every old file is left as it was, so the files do not end up from two runs.

    >>> import pathlib, tempfile
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> atomic_write_files({d / "a.json": "{}", d / "a.md": "# a"})
    >>> sorted(p.name for p in d.iterdir())
    ['a.json', 'a.md']
    """
    staged: list[tuple[str, Path]] = []
    try:
        for path, data in files.items():
            path = Path(path)
            path.parent.mkdir(parents=True, exist_ok=True)
            payload = data.encode("utf-8") if isinstance(data, str) else bytes(data)
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
            staged.append((tmp, path))
            with os.fdopen(fd, "wb") as fh:
                fh.write(payload)
                fh.flush()
                os.fsync(fh.fileno())
            os.chmod(tmp, 0o644)
        for tmp, path in staged:
            os.replace(tmp, path)
    except BaseException:
        for tmp, _ in staged:
            if os.path.exists(tmp):
                os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (:func:`atomic_write`)."""
    atomic_write(path, text)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (:func:`atomic_write`)."""
    atomic_write(path, data)


# ---------------------------------------------------------------------------- output directories
class OutputLocationError(ValueError):
    """The output location cannot hold a run's files (a file, under a file, or not writable)."""


def check_output_dir(path: str | os.PathLike, option: str = "--out", swapped: bool = False) -> Path:
    """Refuse an output directory that cannot be created or written, before any work is done.

    ``path`` may exist (a directory, or a link to one) or not (its nearest existing ancestor must be a
    writable directory). ``swapped``: the folder is written as a whole by :func:`atomic_output_dir`, so it
    must not be the current folder or one that holds it (:func:`check_swappable`). Returns the path;
    raises :class:`OutputLocationError` naming the problem (and ``option``, the command-line option that
    gives the folder).

    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> check_output_dir(d / "new" / "deeper") == d / "new" / "deeper"
    True
    >>> (d / "f").write_text("x") and None
    >>> try:
    ...     check_output_dir(d / "f" / "sub")
    ... except OutputLocationError as exc:
    ...     print("under the file" in str(exc))
    True
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputLocationError(f"output directory {str(p)!r} is a file; give a directory with {option}")
    if swapped:
        check_swappable(p, option)
    probe = p
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise OutputLocationError(f"output directory {str(p)!r} ({option}) is under the file {str(probe)!r}")
    # try a folder where the files will be made: in the folder itself, or for a swapped set beside it (a link's
    # target; inside a mount point, which cannot be renamed); the nearest existing one for a new folder
    real = Path(os.path.realpath(p))
    where = (real if not swapped or _mounted(real) else real.parent) if p.exists() else probe
    try:
        os.rmdir(tempfile.mkdtemp(dir=where, prefix=".pdilc-probe-"))
    except OSError as exc:
        raise OutputLocationError(f"output directory {str(p)!r} ({option}) is not writable "
                                  f"({exc.strerror or type(exc).__name__} in {str(where)!r})") from None
    return p


def check_output_file(path: str | os.PathLike, option: str) -> Path:
    """Refuse an output file path that is a folder or whose folder cannot be written (:func:`check_output_dir`),
    before any work is done.

    >>> import tempfile
    >>> try:
    ...     check_output_file(tempfile.mkdtemp(), "--report")
    ... except OutputLocationError as exc:
    ...     print(str(exc).split(";")[0].endswith("is a folder"))
    True
    """
    p = Path(path)
    if p.is_dir():
        raise OutputLocationError(f"{option} {str(p)!r} is a folder; give the path of a file, e.g. {str(p / 'REPORT.md')!r}")
    check_output_dir(p.parent, f"{option} (its folder)")
    return p


def check_swappable(path: str | os.PathLike, option: str = "--out") -> None:
    """Refuse (:class:`OutputLocationError`) a folder that :func:`atomic_output_dir` cannot swap in: the current
    folder or one that holds it (``.``, ``..``): renaming it would take the folder from under the shell.

    >>> try:
    ...     check_swappable(".")
    ... except OutputLocationError as exc:
    ...     print(str(exc).split(";")[0])
    output directory '.' (--out) is the current folder or holds it
    """
    real, here = Path(os.path.realpath(path)), Path(os.path.realpath(os.getcwd()))
    if real == here or real in here.parents:
        raise OutputLocationError(f"output directory {str(path)!r} ({option}) is the current folder or holds it; the "
                                  "run's files are swapped in as a whole by renaming the folder: give a subfolder, "
                                  "e.g. ./results, or run from another folder")


@contextlib.contextmanager
def made_dir(path: str | os.PathLike) -> Iterator[Path]:
    """Create the folder ``path`` (and missing parents) for the block; if the block raises
    (``KeyboardInterrupt`` included), the folders this created that are still empty are removed again
    (deepest first; a folder with anything in it, and every folder that was there before, stays)."""
    path = Path(path)
    created = []
    p = path
    while not p.exists() and p.parent != p:
        created.append(p)
        p = p.parent
    path.mkdir(parents=True, exist_ok=True)
    try:
        yield path
    except BaseException:
        for d in created:
            try:
                d.rmdir()  # an empty folder only: nothing written is ever removed
            except OSError:
                break
        raise


@contextlib.contextmanager
def atomic_output_dir(target: str | os.PathLike, replaces: Callable[[str], bool] | None = None) -> Iterator[Path]:
    """Build a run's files in a fresh hidden folder beside ``target``, then swap it in as a whole.

    Yields the staging folder; write every output file there. On normal exit the staging folder
    becomes ``target`` (an atomic exchange where the kernel offers one, else two renames a few
    microseconds apart), so a reader sees either the old set of files or the new one, never a mix.
    A mount point cannot be renamed: there the set is staged inside it and each file replaced in turn
    (each one old or new; :func:`_replace_in_place`). On any exception (``KeyboardInterrupt`` included)
    the staging folder is removed and ``target`` is left as it was. Staging folders of processes that no
    longer run (a ``kill -9``) are removed on the next call for the same ``target``.

    ``replaces``: which entries of an existing ``target`` belong to the previous run (a predicate
    on the relative POSIX path of each file). Those are dropped; every other file is copied into
    the new set, so a folder shared with other outputs (``docs/``) keeps them. ``None``: the whole
    old folder is replaced.

    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp()) / "out"
    >>> with atomic_output_dir(d) as tmp:
    ...     _ = (tmp / "a.txt").write_text("new")
    >>> sorted(p.name for p in d.parent.iterdir()), (d / "a.txt").read_text()
    (['out'], 'new')
    """
    check_swappable(target, "the output folder")
    given, target = Path(target), Path(os.path.realpath(target))  # a link to a folder: the folder gets the new set
    target.parent.mkdir(parents=True, exist_ok=True)
    mounted = _mounted(target)
    _remove_stale(target, target if mounted else target.parent)
    if given.is_symlink():
        _remove_stale(given)  # a former version's leftovers beside the link
    stage = Path(tempfile.mkdtemp(dir=target if mounted else target.parent, prefix=f".{target.name}.new-{os.getpid()}-"))
    try:
        yield stage
        if mounted:
            _replace_in_place(stage, target, replaces)
            return
        if target.exists() and replaces is not None:
            _carry_over(target, stage, replaces)
        os.chmod(stage, 0o755)
        if target.exists() and _exchange(stage, target):
            shutil.rmtree(stage, ignore_errors=True)  # it now holds the old set
            return
        old = None
        if target.exists():
            old = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.old-{os.getpid()}-"))
            os.rmdir(old)
            os.rename(target, old)
        try:
            os.rename(stage, target)
        except BaseException:
            if old is not None and not target.exists():
                os.rename(old, target)  # put the old set back
            raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    finally:
        if stage.exists():
            shutil.rmtree(stage, ignore_errors=True)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically with Linux ``renameat2(RENAME_EXCHANGE)``; False where unavailable."""
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd, rename_exchange = -100, 2
    return fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0


def _mounted(target: Path) -> bool:
    """Whether ``target`` is a mount point (a Docker volume, say): the kernel refuses to rename it (EBUSY)."""
    return target.is_dir() and os.path.ismount(target)


def _staging(name: str, target: Path) -> bool:
    return re.match(rf"^\.{re.escape(target.name)}\.(?:new|old)-\d+-", name) is not None


def _replace_in_place(stage: Path, target: Path, replaces: Callable[[str], bool] | None) -> None:
    """The new set into a folder that cannot be renamed (a mount point), staged inside it: each new file
    replaces its old one (``os.replace``: each file old or new, the set no longer swapped as a whole), then
    the previous run's files the new set does not have are removed (every file but the run's own staging
    folder with ``replaces=None``), and the folders that left empty."""
    new = sorted(p.relative_to(stage).as_posix() for p in stage.rglob("*") if p.is_symlink() or not p.is_dir())
    for rel in new:
        (target / rel).parent.mkdir(parents=True, exist_ok=True)
        os.replace(stage / rel, target / rel)
    keep = set(new)
    for src in sorted(target.rglob("*"), key=lambda p: len(p.parts), reverse=True):  # deepest first
        rel = src.relative_to(target).as_posix()
        if _staging(rel.split("/")[0], target) or rel in keep or (replaces is not None and not replaces(rel)):
            continue
        if src.is_symlink() or not src.is_dir():
            src.unlink()
        elif not any(src.iterdir()):
            src.rmdir()


def _remove_stale(target: Path, where: Path | None = None) -> None:
    """Remove the staging folders of ``target`` left by processes that no longer run (beside it, or in
    ``where``: inside a mount point)."""
    pattern = re.compile(rf"^\.{re.escape(target.name)}\.(?:new|old)-(\d+)-")
    for entry in (target.parent if where is None else where).iterdir():
        m = pattern.match(entry.name)
        if m and entry.is_symlink() and not _alive(int(m.group(1))):
            entry.unlink()  # left by a version that swapped a link to a folder out
        elif m and entry.is_dir() and not _alive(int(m.group(1))):
            shutil.rmtree(entry, ignore_errors=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _carry_over(target: Path, stage: Path, replaces: Callable[[str], bool]) -> None:
    """Copy the files of ``target`` that the run neither wrote nor replaces into ``stage``, and its empty folders."""
    for src in sorted(target.rglob("*")):
        rel = src.relative_to(target)
        dest = stage / rel
        if src.is_dir() and not src.is_symlink():
            if not any(src.iterdir()) and not replaces(rel.as_posix()):
                dest.mkdir(parents=True, exist_ok=True)  # an empty folder of the user's: kept too
            continue
        if dest.exists() or replaces(rel.as_posix()):
            continue
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dest, follow_symlinks=False)


# ---------------------------------------------------------------------------- JSON
def finite(x: Any) -> float | None:
    """``float(x)`` when it is a finite number, else None.

    >>> finite(1), finite(float("nan")), finite("x")
    (1.0, None, None)
    """
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def json_safe(obj: Any) -> Any:
    """Plain JSON values: numpy to Python, non-finite floats to None, objects with a ``name`` to it.

    >>> json_safe({"a": np.float32(1.5), "b": [np.inf, np.int64(2)], "c": np.bool_(True)})
    {'a': 1.5, 'b': [None, 2], 'c': True}
    """
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return finite(obj)
    if obj is None or isinstance(obj, str):
        return obj
    name = getattr(obj, "name", None)
    return name if isinstance(name, str) else repr(obj)


_NUM_LIST = re.compile(r"\[\s*((?:-?[0-9.eE+]+|null)(?:,\s*(?:-?[0-9.eE+]+|null))*)\s*\]")


def dumps_compact(doc: Any) -> str:
    """JSON (``allow_nan=False``) indented, with lists of numbers (and nulls) kept on one line.

    >>> print(dumps_compact({"a": [1, 2.5, None]}), end="")
    {
     "a": [1, 2.5, null]
    }
    """
    text = json.dumps(doc, indent=1, allow_nan=False)
    return _NUM_LIST.sub(lambda m: "[" + ", ".join(x.strip() for x in m.group(1).split(",")) + "]", text) + "\n"


# ---------------------------------------------------------------------------- git
def git_commit(path: str | os.PathLike | None = None) -> str | None:
    """The git commit of the source tree (None outside a repository or before the first commit)."""
    cwd = Path(path) if path is not None else REPO_ROOT
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else None


def git_dirty(path: str | os.PathLike | None = None) -> bool | None:
    """True when the package or baseline sources differ from the commit (None if git cannot tell)."""
    cwd = Path(path) if path is not None else REPO_ROOT
    try:
        out = subprocess.run(["git", "status", "--porcelain", "--", "pdilc_gym", "baselines"], cwd=cwd,
                             capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return bool(out.stdout.strip()) if out.returncode == 0 else None
