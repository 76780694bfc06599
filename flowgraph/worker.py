"""Worker processes for nodes: a function of a module, run in a fresh interpreter, over a pipe.

A node that must not share the GIL with the tick (a physics solve, a figure) runs its work in a
process.  :mod:`multiprocessing`'s ``spawn`` re-imports the user's ``__main__`` in the child, so a
script without an ``if __name__ == "__main__"`` guard would run again there (and ``fork`` is not
safe in a process with threads, which a live graph has).  So :func:`start_worker` starts
``python -m flowgraph.worker`` with two pipes of its own, and the child imports nothing but the
named function's module: ``function(conn, *args)`` is called with a
:class:`multiprocessing.connection.Connection` (``send``/``recv``/``poll`` of picklable values).
The child's end closes when the parent goes away (the pipe's other end is gone: ``EOFError``),
so a killed host leaves no orphan working for nobody.

>>> conn, proc = start_worker("flowgraph.worker:echo")
>>> conn.send("hello"); conn.recv()
'hello'
>>> stop_worker(conn, proc)
"""
from __future__ import annotations

import importlib
import os
import pickle
import subprocess
import sys
import threading
from multiprocessing.connection import Connection
from typing import Any

__all__ = ["start_worker", "stop_worker"]


def start_worker(target: str, *args: Any, nice: int = 0) -> tuple[Connection, subprocess.Popen]:
    """Run ``module:function(conn, *args)`` in a new interpreter; the parent's end of the pipe and the process.

    ``nice`` lowers the child's priority (Unix), so that on a busy machine the tick comes first.
    """
    down_r, down_w = os.pipe()      # parent -> child
    up_r, up_w = os.pipe()          # child -> parent
    try:
        proc = subprocess.Popen([sys.executable, "-m", "flowgraph.worker", str(down_r), str(up_w), str(nice)],
                                pass_fds=(down_r, up_w), close_fds=True)
    except BaseException:
        for fd in (down_r, down_w, up_r, up_w):
            os.close(fd)
        raise
    os.close(down_r)
    os.close(up_w)
    conn = _Duplex(up_r, down_w)
    conn.send((target, args))
    return conn, proc


def stop_worker(conn: Any, proc: subprocess.Popen, timeout: float = 0.5, wait: bool = True) -> None:
    """Ask the worker to end (``None``), wait ``timeout`` s, then terminate it; close the pipe.

    ``wait=False`` (a caller that must not block, such as a tick dropping work it no longer
    needs): terminate it at once and reap it from a daemon thread.
    """
    try:
        conn.send(None)
    except (OSError, EOFError):
        pass
    if not wait:
        proc.terminate()
        conn.close()
        threading.Thread(target=_reap, args=(proc,), name="flowgraph-worker-reaper", daemon=True).start()
        return
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.terminate()
        try:
            proc.wait(timeout + 2.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    conn.close()


def _reap(proc: subprocess.Popen) -> None:
    try:
        proc.wait(5.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


class _Duplex:
    """Two one-way pipes as one connection: ``send`` down one, ``recv``/``poll`` from the other."""

    def __init__(self, read_fd: int, write_fd: int):
        self._r = Connection(read_fd, writable=False)
        self._w = Connection(write_fd, readable=False)

    def send(self, obj: Any) -> None:
        self._w.send(obj)

    def recv(self) -> Any:
        return self._r.recv()

    def poll(self, timeout: float = 0.0) -> bool:
        return self._r.poll(timeout)

    def close(self) -> None:
        self._r.close()
        self._w.close()


def echo(conn: Any) -> None:
    """A worker that answers every message with itself (for tests and the example above)."""
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        if msg is None:
            return
        conn.send(msg)


def _main(argv: list[str]) -> int:
    read_fd, write_fd, nice = int(argv[0]), int(argv[1]), int(argv[2])
    if nice:
        try:
            os.nice(nice)
        except (AttributeError, OSError):
            pass
    conn = _Duplex(read_fd, write_fd)
    try:
        target, args = conn.recv()
    except (EOFError, pickle.UnpicklingError):
        return 1
    module, _, name = target.partition(":")
    function = getattr(importlib.import_module(module), name)
    function(conn, *args)
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
