"""Drawing in a worker thread, so a slow figure never holds up a tick (``plot.strain``'s background mode).

Design: one slot and one thread.  :meth:`BackgroundWriter.submit` puts the newest job in the slot
(replacing one not drawn yet: only the newest history matters) and wakes the worker, which draws
whatever the slot holds when it gets to it.  :meth:`BackgroundWriter.close` lets the worker draw
what is pending and waits for it, so the last figure is on disk when the graph stops.

The worker has no running node (:mod:`flowgraph.context`): it collects the warnings of each
drawing with :func:`flowgraph.capture_warnings` and keeps them, with the latest failure, until the
node asks for them (:meth:`BackgroundWriter.report`) at its next compute or at close, and reports
them as its own.  Nothing the worker does can land on another node.

Examples
--------
>>> drawn = []
>>> writer = BackgroundWriter(drawn.append, name="example")
>>> writer.submit(("job",))
>>> writer.close()
>>> drawn, writer.report()
([('job',)], (None, []))
"""
from __future__ import annotations

import threading
from typing import Any, Callable

from flowgraph import capture_warnings

__all__ = ["BackgroundWriter"]


class BackgroundWriter:
    """Runs ``draw(job)`` for the newest submitted job in a worker thread started on the first submit.

    Parameters
    ----------
    draw
        Called in the worker with one job at a time.
    name
        The worker thread's name (shown by debuggers and ``threading.enumerate``).
    """

    def __init__(self, draw: Callable[[Any], None], name: str):
        self._draw = draw
        self._name = name
        self._job: Any = None
        self._lock = threading.Lock()     # guards the slot, the failure and the warnings
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None
        self._stopping = False
        self._failure: BaseException | None = None
        self._warnings: list[str] = []

    def submit(self, job: Any) -> None:
        """Draw ``job`` soon, instead of any job not drawn yet."""
        with self._lock:
            self._job = job
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
            self._thread.start()
        self._wake.set()

    def report(self) -> tuple[BaseException | None, list[str]]:
        """The latest failure (or None) and the warnings of the drawings since the last report."""
        with self._lock:
            failure, self._failure = self._failure, None
            warnings, self._warnings = self._warnings, []
        return failure, warnings

    def close(self) -> None:
        """Draw the pending job, if any, then stop the worker; returns when it has stopped."""
        thread = self._thread
        if thread is None:
            return
        self._stopping = True
        self._wake.set()
        thread.join()
        self._thread = None

    def _run(self) -> None:
        while True:
            self._wake.wait()
            self._wake.clear()
            with self._lock:
                job, self._job = self._job, None
            if job is not None:
                self._draw_one(job)
            if self._stopping:
                with self._lock:
                    if self._job is None:
                        return
                self._wake.set()

    def _draw_one(self, job: Any) -> None:
        failure = None
        with capture_warnings() as caught:
            try:
                self._draw(job)
            except Exception as exc:        # reported through the node at its next compute (or close)
                failure = exc
        with self._lock:
            self._warnings += caught
            if failure is not None:
                self._failure = failure
