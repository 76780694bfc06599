"""Where ``flowgraph.warn`` goes: the running node's own context.

A warning belongs to the node whose code raised it, in the graph that runs it.  There is no
global list: a context variable (:mod:`contextvars`) holds, per context and thread, the stack
of running *collectors* (plain lists of messages), and :func:`warn` appends to the innermost.

* Each scheduler has a collector of its own.  It is pushed for the length of each ``solve()``
  (and of the ``tick()`` calls of a tick) and popped after; the scheduler moves what it holds
  onto a node's status right after that node's compute, before the next node runs.  So a
  warning from node ``a`` never lands on node ``b``, and two graphs solving at once (in two
  threads, or one graph inside a node of another) never see each other's warnings.  Pushing
  once per solve, not once per compute, keeps the per-node cost of the hot path at one truth
  test of a list; the stack itself is set in a context once, as setting and resetting a
  context variable per solve costs about as much as a short solve.
* :class:`~flowgraph.Graph` collects the warnings of a node's ``setup()`` (shown through its
  first compute) and ``close()`` (added to its status) the same way, with
  :func:`capture_warnings`.
* The stack answers only to the thread that made it.  A thread a node starts has no running
  node: it collects its own warnings with :func:`capture_warnings` and reports them *through the
  node* (``self.warn`` at the node's next compute), as ``plot.strain``'s background drawing does.
  A copied context (:func:`contextvars.copy_context`) does not make another thread's warnings
  land on whichever node happens to run meanwhile.
* :func:`warn` with no running node (a node function called as a plain function, code outside
  any graph, another thread) logs the message on the ``flowgraph`` logger at WARNING level, so
  it is neither lost nor pinned on the wrong node.

Examples
--------
>>> with capture_warnings() as caught:
...     warn("check the units")
>>> caught
['check the units']
"""
from __future__ import annotations

import logging
from contextlib import contextmanager
from contextvars import ContextVar
from threading import get_ident
from typing import Iterator

__all__ = ["warn", "capture_warnings"]

_log = logging.getLogger("flowgraph")


class _Running:
    """A context's stack of running collectors (innermost last); it answers only to its own thread."""

    __slots__ = ("stack", "thread")

    def __init__(self, first: list[str] | None = None) -> None:
        self.stack: list[list[str]] = [] if first is None else [first]
        self.thread = get_ident()


_running: ContextVar[_Running | None] = ContextVar("flowgraph_warnings", default=None)


def _enter(collector: list[str]) -> list[list[str]]:
    """Make ``collector`` the running one in this context and thread; pop it from the returned stack.

    The stack object is set in the context once (per context and thread) and then only pushed
    and popped: setting and resetting a context variable around every solve would cost more
    than a short solve itself.
    """
    running = _running.get()
    if running is None or running.thread != get_ident():
        running = _new_running()
    running.stack.append(collector)
    return running.stack


def _new_running() -> _Running:
    """A stack for this thread, set in the current context (it stays there)."""
    running = _Running()
    _running.set(running)
    return running


def warn(message: str, *, node: str | None = None) -> None:
    """Attach a warning to the node that is being computed (shown in ``--json`` and the log).

    With no running node in this thread (see the module docstring) the warning is logged on the
    ``flowgraph`` logger instead; ``node`` (an id, given by :meth:`Node.warn`) then names it.
    """
    running = _running.get()
    if running is not None and running.stack and running.thread == get_ident():
        running.stack[-1].append(str(message))
        return
    who = f"node {node!r}" if node else "flowgraph.warn()"
    _log.warning("warning from %s with no running node: %s", who, message)


@contextmanager
def capture_warnings() -> Iterator[list[str]]:
    """Collect the :func:`warn` calls of the block, in this thread, into a list.

    For code that runs outside a node's compute: the engine uses it around ``setup`` and
    ``close``; a worker thread started by a node uses it and hands the list to its node.
    Blocks nest: the innermost collects.
    """
    caught: list[str] = []
    token = _running.set(_Running(caught))   # a fresh stack: nothing outside the block sees it
    try:
        yield caught
    finally:
        _running.reset(token)
