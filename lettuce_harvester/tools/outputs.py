"""Output paths of the CLI (``--out``, ``--save-field``, ``--bag``): checked before a run,
never silently overwritten, written atomically.

* :func:`prepare_dir` -- a folder for named outputs: it is a folder or can be created, it can
  be written, and none of the named files exists unless ``force`` (``--force``);
* :func:`check_new_file` -- one output file (``--save-field``): its folder exists and can be
  written, and the file does not exist unless ``force``;
* :func:`check_new_dir` -- a folder that must not exist yet (``--bag``) in a writable folder;
* :func:`atomic_path` / :func:`write_text` -- write to a temporary file beside the target and
  rename it over the target only when complete, so a reader never sees a half-written file.

Every refusal is an :class:`OutputError` (a ``ValueError``: the CLI prints it and exits 2)
naming the argument, the path and what was expected.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path


class OutputError(ValueError):
    """An output path cannot be used; the message names the argument and the path."""


def _writable_dir(d: Path, arg: str, what: Path) -> None:
    """Raise unless a file can be created in the existing folder ``d`` (a real probe: access
    bits say nothing for root or on a read-only file system)."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".lh-probe-", dir=d)
    except OSError as exc:
        raise OutputError(f"{arg} {what}: cannot write into {d} ({exc.strerror or exc})") \
            from None
    os.close(fd)
    os.unlink(probe)


def _existing_ancestor_problem(p: Path) -> str | None:
    """Why the folder ``p`` cannot be created, judged from its nearest existing ancestor."""
    for parent in p.parents:
        if parent.exists():
            return None if parent.is_dir() else f"{parent} is a file, not a folder"
    return None


def _make_dir(p: Path, failure: str) -> None:
    """Create folder ``p`` with its parents; OutputError ``failure (why)`` if it cannot be."""
    problem = _existing_ancestor_problem(p)
    if problem:
        raise OutputError(f"{failure} ({problem})")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{failure} ({exc.strerror or exc})") from None


def prepare_dir(path: str | Path, arg: str, names: Iterable[str], force: bool = False) -> Path:
    """Check the output folder ``path`` of ``arg`` before a run and create it: it must be a
    folder (or creatable), writable, and none of ``names`` may exist unless ``force``."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputError(f"{arg} {p}: is a file; expected a folder (existing or new)")
    _make_dir(p, f"{arg} {p}: cannot create the folder")
    _writable_dir(p, arg, p)
    targets = [p / n for n in names]
    dirs = [t for t in targets if t.is_dir()]
    if dirs:
        raise OutputError(f"{arg} {p}: {dirs[0]} is a folder; expected a file name free for "
                          "an output")
    existing = [t for t in targets if t.exists()]
    if existing and not force:
        raise OutputError(f"{arg} {p}: {', '.join(str(t) for t in existing)} exist"
                          f"{'s' if len(existing) == 1 else ''} already; pass --force to "
                          "replace, or choose another folder")
    return p


def check_new_file(path: str | Path, arg: str, force: bool = False) -> Path:
    """Check the output file ``path`` of ``arg`` before a run: its folder exists and is
    writable, it is not a folder, and it does not exist unless ``force``."""
    p = Path(path)
    if p.is_dir():
        raise OutputError(f"{arg} {p}: is a folder; expected a file name")
    parent = p.parent
    if not parent.is_dir():
        what = "is a file" if parent.exists() else "does not exist"
        raise OutputError(f"{arg} {p}: its folder {parent} {what}")
    _writable_dir(parent, arg, p)
    if p.exists() and not force:
        raise OutputError(f"{arg} {p}: exists already; pass --force to replace it, or choose "
                          "another name")
    return p


def check_new_dir(path: str | Path, arg: str) -> Path:
    """Check a folder that the command creates (``--bag``): it must not exist, and its parent
    must be a writable folder (created, with its own parents, if it does not exist yet)."""
    p = Path(path)
    if p.exists():
        kind = "a folder" if p.is_dir() else "a file"
        raise OutputError(f"{arg} {p}: exists already ({kind}); a bag is written to a new "
                          "folder")
    parent = p.parent
    if parent.exists() and not parent.is_dir():
        raise OutputError(f"{arg} {p}: its folder {parent} is a file")
    if not parent.exists():
        _make_dir(parent, f"{arg} {p}: cannot create its folder {parent}")
    _writable_dir(parent, arg, p)
    return p


@contextlib.contextmanager
def atomic_path(target: str | Path) -> Iterator[Path]:
    """A temporary path beside ``target`` (same suffix) to write; renamed over ``target`` when
    the block ends without an exception, removed otherwise. OSError -> OutputError."""
    target = Path(target)
    tmp_path: Path | None = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=target.suffix,
                                   dir=target.parent)
        os.close(fd)
        tmp_path = Path(tmp)
        yield tmp_path
        os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual mode
        os.replace(tmp_path, target)
    except OSError as exc:
        raise OutputError(f"{target}: cannot write ({exc.strerror or exc})") from None
    finally:
        if tmp_path is not None:
            with contextlib.suppress(FileNotFoundError):
                tmp_path.unlink()


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_text(target: str | Path, text: str) -> Path:
    """Write ``text`` to ``target`` atomically (see :func:`atomic_path`)."""
    with atomic_path(target) as tmp:
        tmp.write_text(text)
    return Path(target)
