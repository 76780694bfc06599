"""Drawing in a worker, so a slow figure never holds up a tick (``plot.strain``'s background mode).

Two workers with one interface (``submit``, ``report``, ``close``): :class:`BackgroundWriter`, a
thread, and :class:`ProcessWriter`, a process.  A live loop wants the process: drawing a figure
holds the GIL for tens of milliseconds at a time, which a thread would take from the tick.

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

import functools
import threading
from typing import Any, Callable

from flowgraph import capture_warnings
from flowgraph.worker import start_worker, stop_worker

from .output import check_formats, planned_files, resolve_path

__all__ = ["BackgroundWriter", "ProcessWriter"]


def _collect(writer: Any, results: list[Any], warn: Callable[[str], None], what: str) -> list[Any]:
    """What :meth:`BackgroundWriter.collect` and :meth:`ProcessWriter.collect` share."""
    failure, warnings = writer.report()
    done, results[:] = list(results), []
    for message in warnings:
        warn(message)
    if failure is not None:
        raise RuntimeError(f"writing {what} in the background failed: {failure}") from failure
    return done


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

    def collect(self, warn: Callable[[str], None], what: str) -> list[Any]:
        """Pass the drawings' warnings since the last call to ``warn``, raise their failure (naming
        ``what``) as the node's own; what the drawings returned (a thread's: nothing)."""
        return _collect(self, [], warn, what)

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


def _process_worker(conn: Any, draw: Callable[[Any], Any]) -> None:
    """The drawing process: draw each job received, answer ``(result, warnings, failure)``; stop on None or EOF."""
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        result, failure = None, ""
        with capture_warnings() as caught:
            try:
                result = draw(job)
            except Exception as exc:
                failure = f"{type(exc).__name__}: {exc}"
        try:
            conn.send((result, list(caught), failure))
        except (EOFError, OSError):
            return


class ProcessWriter:
    """Runs ``draw(job)`` for the newest submitted job in a worker process started on the first submit.

    Like :class:`BackgroundWriter`, but in a process (:func:`flowgraph.worker.start_worker`, at a
    lower priority than the loop's), so the drawing shares no GIL with the tick.  ``draw`` must be picklable (a module-level
    function, or a :func:`functools.partial` of one); what it returns comes back in
    :meth:`report`.  At most one job is in flight; a newer job submitted meanwhile replaces the
    one waiting.
    """

    def __init__(self, draw: Callable[[Any], Any], name: str):
        self._draw = draw
        self._name = name
        self._conn: Any = None
        self._process: Any = None
        self._in_flight = False
        self._waiting: Any = None
        self._failure: BaseException | None = None
        self._warnings: list[str] = []
        self.results: list[Any] = []           # what each finished drawing returned, oldest first

    def submit(self, job: Any) -> None:
        """Draw ``job`` soon, instead of any job not drawn yet."""
        if self._process is None:
            self._conn, self._process = start_worker(f"{__name__}:_process_worker", self._draw, nice=10)
        self._waiting = job
        self._pump(block=False)

    def collect(self, warn: Callable[[str], None], what: str) -> list[Any]:
        """Pass the drawings' warnings since the last call to ``warn``, raise their failure (naming
        ``what``) as the node's own; what the drawings finished since then returned, oldest first."""
        return _collect(self, self.results, warn, what)

    def report(self) -> tuple[BaseException | None, list[str]]:
        """The latest failure (or None) and the warnings of the drawings since the last report."""
        self._pump(block=False)
        failure, self._failure = self._failure, None
        warnings, self._warnings = self._warnings, []
        return failure, warnings

    def close(self) -> None:
        """Draw the pending job, if any, then stop the worker; returns when it has stopped."""
        if self._process is None:
            return
        while self._in_flight or self._waiting is not None:
            if not self._pump(block=True):
                break
        stop_worker(self._conn, self._process, timeout=10.0)
        self._process = None

    def _pump(self, block: bool) -> bool:
        """Collect a finished drawing and send the waiting job; False when the worker is gone."""
        try:
            if self._in_flight and (block or self._conn.poll()):
                result, warnings, failure = self._conn.recv()
                self._in_flight = False
                self._warnings += warnings
                if failure:
                    self._failure = RuntimeError(failure)
                else:
                    self.results.append(result)
            if not self._in_flight and self._waiting is not None:
                job, self._waiting = self._waiting, None
                self._conn.send(job)
                self._in_flight = True
        except (EOFError, OSError):
            self._failure = RuntimeError("the drawing process ended")
            self._in_flight, self._waiting = False, None
            return False
        return True


class FigureOutput:
    """A figure node's images: where they go (its ``path`` and ``formats`` params), what has been written,
    and, with its ``background`` param true, the :class:`ProcessWriter` that draws them.

    ``write(target, formats, job)`` draws ``job`` and saves it, returning the files written; it runs here, or
    in the worker (so it must be picklable: a module-level function, or a :func:`functools.partial` of one).
    ``files`` are the images' absolute paths (planned ones until the first write), ``writes`` how many
    drawings finished.
    """

    def __init__(self, node: Any, write: Callable[[str, list[str], Any], list[str]], name: str):
        self._node = node
        self.formats = check_formats(node.params["formats"])
        self.target = resolve_path(node.base_dir, node.params["path"])
        self.files: list[str] = planned_files(self.target, self.formats)
        self.writes = 0
        self._write = functools.partial(write, str(self.target), self.formats)
        self._writer = ProcessWriter(self._write, name) if node.params["background"] else None

    def write(self, job: Any) -> None:
        """Draw ``job`` and save it: here, or submitted to the worker (replacing a job not drawn yet)."""
        if self._writer is not None:
            self._writer.submit(job)
        else:
            self.files = self._write(job)
            self.writes += 1

    def collect(self) -> None:
        """The background drawings finished since the last call; their warnings and failure as the node's."""
        if self._writer is None:
            return
        done = self._writer.collect(self._node.warn, self.target)
        if done:
            self.files = done[-1]
            self.writes += len(done)

    def close(self) -> None:
        """Finish the drawing in flight (and the one waiting), stop the worker, collect."""
        if self._writer is not None:
            self._writer.close()
            self.collect()
