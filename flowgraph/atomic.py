"""Atomic file writes: write a temporary file beside the target, then rename it over the target.

Why: a reader never sees a half-written file (it sees the old file or the new one, whole), and a
write that fails (an exception, a full disk, a crashed renderer) leaves the previous file as it
was and no temporary file behind.

How: the temporary file is in the target's own folder, so :func:`os.replace` is a rename within
one file system, which is atomic on POSIX (a temporary file elsewhere, e.g. in ``/tmp``, could be
on another file system, where a "rename" is a copy).  Its name is hidden (dot-prefixed: no glob
or directory listing of ordinary files picks it up) and unique (:func:`tempfile.mkstemp`, so two
writers of one target never share it), and it keeps the target's extension
(``.table.csv.k3j9x1.tmp.csv``), because some writers look at the name they are given: numpy's
``savez`` appends ``.npz`` to a name without it, matplotlib's ``savefig`` and trimesh's
``export`` pick the format from the extension.

Permissions: a target that already exists keeps its permission bits; a new file gets ``0o644``
less the process's umask (where the umask can be read without changing it, else ``0o644``), not
:func:`tempfile.mkstemp`'s private ``0o600``; ``mode=`` sets them explicitly.

:func:`atomic_path` yields the temporary path, for writers that want a file name (a library that
opens the file itself); :func:`write_atomic` writes bytes or text in one call.  This module is
the engine's and imports nothing of the node library, which uses it too.
"""
from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from typing import Iterator

__all__ = ["atomic_path", "write_atomic"]

#: the permission bits of a new file, before the umask
NEW_FILE_MODE = 0o644


def _umask() -> int:
    """The process's umask, read without changing it (Linux: /proc); 0o022 if it cannot be read.

    ``os.umask`` can only be read by setting it, which races with other threads creating files.
    """
    try:
        with open("/proc/self/status", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return 0o022


@contextmanager
def atomic_path(path: str | os.PathLike[str], *, fsync: bool = False, mode: int | None = None) -> Iterator[str]:
    """A temporary path beside ``path``, renamed over ``path`` when the block ends without an error.

    The parent folder is created if missing.  The block writes the temporary file by its name
    (it exists, empty; a writer may truncate or replace it).  On a normal exit the file is
    flushed to disk first if ``fsync`` is true, given its permission bits (``mode`` if given, else
    those of the existing ``path``, else ``0o644`` less the umask), then renamed over ``path``
    (:func:`os.replace`).  On any exception (``KeyboardInterrupt`` too) the temporary file is
    removed, ``path`` is left as it was, and the exception propagates unchanged.

    Parameters
    ----------
    path
        The target file.
    fsync
        Flush the new file's data to disk before the rename (durability across a power loss, at
        the cost of a disk sync).
    mode
        The new file's permission bits (e.g. ``0o600``); by default an existing file's are kept.

    Example
    -------
    ::

        with atomic_path("out/result.npz") as tmp:     # tmp: "out/.result.npz.<random>.tmp.npz"
            np.savez(tmp, x=x)                         # the extension is kept: no ".npz" added

        with atomic_path(report, fsync=True) as tmp, open(tmp, "w", newline="") as fh:
            csv.writer(fh).writerows(rows)
    """
    target = os.path.abspath(os.fspath(path))
    folder, name = os.path.split(target)
    os.makedirs(folder, exist_ok=True)
    ext = os.path.splitext(name)[1]
    fd, tmp = tempfile.mkstemp(prefix="." + name + ".", suffix=".tmp" + ext, dir=folder)
    try:
        os.close(fd)
        yield tmp
        if fsync:
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
        if mode is not None:
            os.chmod(tmp, mode)
        else:
            try:
                bits = os.stat(target).st_mode & 0o777
            except OSError:       # no file yet
                bits = NEW_FILE_MODE & ~_umask()
            try:
                os.chmod(tmp, bits)
            except OSError:       # a file system without POSIX modes: its default will do
                pass
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def write_atomic(path: str | os.PathLike[str], data: bytes | str, *, encoding: str = "utf-8",
                 fsync: bool = False, mode: int | None = None) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_path` for ``fsync`` and ``mode``).

    ``str`` data is encoded with ``encoding`` and written as is: no newline translation.

    Example
    -------
    ::

        write_atomic("out/manifest.json", json.dumps(manifest) + "\\n", fsync=True)
    """
    raw = data.encode(encoding) if isinstance(data, str) else bytes(data)
    with atomic_path(path, fsync=fsync, mode=mode) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(raw)
