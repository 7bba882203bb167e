"""Atomic outputs: a file or a folder is built under a temporary name and renamed when complete,
so nothing partial ever stands under the final name."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from binsight.io.errors import BinsightError


def umask() -> int:
    """The process's umask, read without changing it (os.umask would, for every thread at once)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_bytes(path: str | Path, data: bytes) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~umask())  # mkstemp makes 0600; the final file is as readable as open() makes it
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(e, OSError) and e.filename is None:
            e.filename = str(path)  # a failed write names its file (disk full, quota)
        raise


def remove_stale(folder: str | Path, name: str = "*") -> None:
    """The temporaries of `write_bytes` that a killed run left in `folder` (of files named `name`); call it
    where one command owns the folder, before it writes there."""
    for tmp in Path(folder).glob(f".{name}.*.tmp"):
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_text(path: str | Path, text: str) -> None:
    write_bytes(path, text.encode("utf-8"))


def write_json(path: str | Path, obj: Any) -> None:
    write_text(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def check_replaceable(final: Path, mine: str) -> None:
    """Refuses a non-empty `final` without `mine`: another's folder, which replacing would delete."""
    if final.is_dir() and any(final.iterdir()) and not (final / mine).exists():
        raise BinsightError(f"holds files that are not an earlier output of this command (no {mine}); the "
                            "output folder is replaced as a whole: give a new or empty folder", file=final)


@contextlib.contextmanager
def staged_dir(final: str | Path, mine: str | None = None) -> Iterator[Path]:
    """Yields a temporary sibling folder; on success it replaces `final` in one rename.

    On any exception the temporary folder is removed and `final` is left as it was. With `mine` (the
    file every earlier output of the command holds), a non-empty `final` without it is refused: it is
    someone else's folder, and replacing it would delete their files.
    """
    final = Path(final)
    if mine:
        check_replaceable(final, mine)
    final.parent.mkdir(parents=True, exist_ok=True)
    if mine:  # what a killed run of the same command left beside it
        for stale in [*final.parent.glob(f".{final.name}.*.partial"), final.with_name(f".{final.name}.old")]:
            shutil.rmtree(stale, ignore_errors=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", suffix=".partial", dir=final.parent))
    try:
        tmp.chmod(0o777 & ~umask())  # mkdtemp makes 0700; the final folder is as open as mkdir makes it
        yield tmp
        if final.exists():
            old = final.with_name(f".{final.name}.old")
            if old.exists():
                shutil.rmtree(old)
            os.replace(final, old)
            os.replace(tmp, final)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, final)
    except BaseException as e:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(e, OSError) and e.filename and str(e.filename).startswith(str(tmp)):
            e.filename = str(final) + str(e.filename)[len(str(tmp)):]  # the file as it would have been named
        raise
