"""Stop signals told apart from a node's own exceptions.

A node whose code raises ``SystemExit`` or ``KeyboardInterrupt`` (a library calling
``sys.exit``, a script pasted into a node) must fail *on the node* like any other error; only
the user's Ctrl-C, or a SIGTERM, stops the run.  Both arrive as ``KeyboardInterrupt``, so while
:func:`stop_signals` is active (``flowgraph run`` wraps its loop in it) SIGINT and SIGTERM raise
:class:`UserInterrupt`, a subclass the scheduler lets through.  Without it (a graph solved from
Python, where Python's own handler is in place) a ``KeyboardInterrupt`` cannot be told apart and
is taken as the user's.

>>> from_user(UserInterrupt("SIGINT")), from_user(SystemExit(3))
(True, False)
"""
from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Any, Iterator

__all__ = ["UserInterrupt", "stop_signals", "from_user"]


class UserInterrupt(KeyboardInterrupt):
    """The user (Ctrl-C) or the system (SIGTERM) asked the run to stop."""


def _handler(signum: int, frame: Any) -> None:
    raise UserInterrupt(signal.Signals(signum).name)


@contextmanager
def stop_signals() -> Iterator[None]:
    """While the block runs, SIGINT and SIGTERM raise :class:`UserInterrupt` (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    for s in previous:
        signal.signal(s, _handler)
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def from_user(exc: BaseException) -> bool:
    """Whether ``exc`` means "stop the run": a UserInterrupt, or any KeyboardInterrupt when no
    handler of ours is installed (then it cannot be told apart).  A SystemExit never is."""
    if isinstance(exc, UserInterrupt):
        return True
    if isinstance(exc, KeyboardInterrupt):
        return signal.getsignal(signal.SIGINT) is not _handler
    return False
