"""``core.csv_write``: a CSV log that is safe in a live run and costs a tick next to nothing.

What the node promises (issue 13, the live loop):

* **The tick does no file I/O.**  ``compute`` turns its input into a row (arrays flattened into
  lists: a copy, so a value changed later is not logged changed) and appends it to a bounded
  queue; it formats nothing and touches no file.  One writer thread per node (a daemon, started
  with the first row) takes every row waiting, formats them as CSV and writes them with a single
  write call of whole lines, then waits for more.  The file is opened unbuffered, so a batch is
  with the operating system as soon as it is written: a process killed at any moment leaves
  complete lines only (the rows still queued are lost with it).
* **Never a silent loss.**  A row that finds ``queue`` rows already waiting is dropped: it counts
  in the output ``dropped`` and the node warns once per burst (the first drop after a row got in;
  at most one warning every :data:`_BURST_GAP` seconds, as a writer that cannot keep up makes a
  burst of every batch); rows a failed write lost count there too, with a warning.  ``close()``
  lets the writer write every queued row and waits for it (at most
  :attr:`CsvWrite.close_timeout` seconds; rows still queued then are reported), so a normal end
  loses nothing, and warns the total dropped.  A process that exits without closing the graph
  drains its logs the same way (``atexit``, a few seconds at most).  The rows of a run reach the
  file a moment after their tick: read it after ``close()``, or after the node's ``flush()``.
* **A log is truncated at most once per run, and never before the first row.**
  ``overwrite: true`` empties the file when its first row is written, not in ``setup``: a run
  killed after setup and before its first row leaves the previous file byte for byte.  The files
  started in this process are recorded (:data:`_STARTED`, by absolute path): a node rebuilt by a
  ``--watch`` reload (or ``Graph.set`` of a param, or a second graph in the same process) appends
  to the file its predecessor started instead of truncating it again.  :func:`forget_started`
  clears the record (for a notebook that wants ``overwrite`` to start afresh on its next run).
* **A changed header starts a new file beside it.**  Rows go to the first of ``log.csv``,
  ``log-2.csv``, ``log-3.csv``, ... (the number before the extension) that is new (missing or
  empty), has this header already, or (with ``overwrite``) is not yet started in this run.  So a
  header edited while appending, or after a reload, never mixes two kinds of rows in one file;
  the node says so with a warning and its ``file`` output names the file actually written.  A
  row without any header (a list with no ``header`` param) fits any file.

``setup`` opens the configured file for appending (it is created if missing; an unwritable path
fails the node) and reads the first line of it and of its numbered siblings, so that ``compute``
chooses the file in memory.  Choosing and recording a file is done under one lock, in
``compute``, before its row is queued; the writer that started a file (truncated it, or wrote
its header) signals the others through the record before they append to it.
"""
from __future__ import annotations

import atexit
import csv
import io
import math
import os
import threading
import time
import weakref
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from flowgraph.node import Input, Node, Output, Param

__all__ = ["CsvWrite", "forget_started"]


@dataclass
class _Started:
    """A file this process has started writing: the header it holds and when it is ready for appends."""

    header: list[str]
    ready: threading.Event = field(default_factory=threading.Event)


#: Files started in this process (by absolute path); guarded by :data:`_LOCK`.
_STARTED: dict[str, _Started] = {}
_LOCK = threading.Lock()

#: The nodes whose writer is running, drained at interpreter exit if nobody closed them.
_LIVE: "weakref.WeakSet[CsvWrite]" = weakref.WeakSet()

_MAX_SIBLINGS = 10_000           # log-2.csv ... log-10000.csv: far more than anyone keeps
_HEADER_PEEK = 1 << 16           # the first line of a file is read up to this many characters
_BURST_GAP = 5.0                 # seconds: a burst of dropped rows is warned about at most this often


def forget_started(path: str | None = None) -> None:
    """Forget that this process started ``path`` (an absolute path), or every file if None.

    ``overwrite: true`` then truncates the file again at the next first row.  For notebooks and
    tests that run the same graph twice in one process; a running node is not affected.
    """
    with _LOCK:
        if path is None:
            _STARTED.clear()
        else:
            _STARTED.pop(os.path.abspath(path), None)


@dataclass(eq=False)
class _Target:
    """Where rows go: the file, how to start it, and the record of it (shared with other nodes)."""

    path: str
    header: list[str]
    start: str                     # "truncate", "new" (write the header) or "append"
    started: _Started
    owner: bool                    # this node started the file: it must signal ``started.ready``


class CsvWrite(Node):
    """Append one CSV row per evaluation; a background thread writes them, so a tick does no file I/O.

    ``values`` is a list (one column each) or a mapping of column name to value.
    The header is ``header`` if given, else the mapping's keys; it is written
    only when the file is new or empty.  Arrays in a row are flattened.

    The file is never truncated unless ``overwrite``, and then once per run (per
    process), when the first row is written: a node rebuilt by ``--watch`` appends.
    A header that differs from the one in the file starts a new file beside it
    (``log.csv``, ``log-2.csv``, ...), with a warning; ``file`` names the file
    written.  Rows reach the file a moment after their tick, and all of them by
    ``close``.  A row that finds ``queue`` rows waiting for the writer is dropped,
    counted in ``dropped`` and warned about.
    """

    type_name = "core.csv_write"
    path = Param(type=str, doc="file to append to (relative to the graph file)")
    header = Param([], type=list[str], doc="column names (default: keys of a mapping input)")
    overwrite = Param(False, type=bool, doc="start a new file instead of appending (once per run, at the first row)")
    queue = Param(1000, type=int, doc="rows that may wait for the writer thread; more are dropped (and counted)")
    values = Input(access="list", doc="the row: list of values, or {column: value}")
    rows = Output(type=int, doc="rows accepted for the file by this node since it was built")
    file = Output(type=str, doc="absolute path of the file written")
    dropped = Output(type=int, doc="rows that did not reach the file: queue full, or a failed write")

    #: seconds ``close`` waits for the writer to write what is queued
    close_timeout: float = 10.0

    def setup(self) -> None:
        self.count = 0
        self.dropped = 0
        self._thread: threading.Thread | None = None
        self._cond = threading.Condition()     # guards the queue, the counters and the notes
        self._queue: list[tuple[_Target, list[Any]]] = []
        self._done = 0                         # rows the writer has finished with (written or lost)
        self._stopping = False
        self._burst = False                    # dropping rows since the last accepted one
        self._warned_drop = -math.inf          # when the last burst was warned about
        self._notes: list[str] = []            # the writer's warnings, reported by the next compute
        self._target: _Target | None = None
        self._owned: list[_Started] = []
        self._fh: Any = None
        self._fh_path = ""
        size = self.params.get("queue", 1000)
        if isinstance(size, bool) or not isinstance(size, int) or size < 1:
            raise ValueError(f"param 'queue' must be a whole number of rows, at least 1, not {size!r}")
        self._size = size
        self._header = [str(h) for h in self.params.get("header") or []]
        self._overwrite = bool(self.params.get("overwrite", False))
        path = os.path.join(self.base_dir, os.path.expanduser(self.params["path"]))
        self.filename = os.path.abspath(path)
        folder = os.path.dirname(self.filename)
        if folder:
            os.makedirs(folder, exist_ok=True)
        # Appending changes nothing until a row is written: a run killed now leaves the file as it was.
        self._fh = _open_log(self.filename)
        self._fh_path = self.filename
        self._on_disk = {} if self._overwrite else _scan_headers(self.filename)

    # -- the tick: no file I/O ---------------------------------------------------------------------
    def compute(self, values: Any) -> dict[str, Any]:
        if isinstance(values, Mapping):
            header = self._header or [str(k) for k in values]
            row = [values.get(k) for k in header] if self._header else list(values.values())
        else:
            header = self._header
            row = list(values) if isinstance(values, (list, tuple)) else [values]
        row = _flatten(row)
        with self._cond:
            if len(self._queue) >= self._size:
                self.dropped += 1
                warn_drop = not self._burst and time.monotonic() - self._warned_drop >= _BURST_GAP
                if warn_drop:
                    self._warned_drop = time.monotonic()
                self._burst = True
            else:
                warn_drop, self._burst = False, False
                target = self._target
                if target is None or (header is not target.header and header != target.header):
                    target = self._target = self._choose(header)
                self._queue.append((target, row))
                self.count += 1
                self._cond.notify()
            notes, self._notes = self._notes, []
            dropped = self.dropped
        if self._thread is None:
            self._start_writer()
        for note in notes:
            self.warn(note)
        if warn_drop:
            waiting = f"{self._size} row{'s' * (self._size != 1)}"
            self.warn(f"the log queue is full ({waiting} waiting for the writer): dropping rows "
                      f"until it catches up ({dropped} dropped so far, see the output 'dropped')")
        file = self._target.path if self._target is not None else self.filename
        return {"rows": self.count, "file": file, "dropped": dropped}

    def _choose(self, header: list[str]) -> _Target:
        """The file for rows with this header, recorded as started in this run; warns if it is another."""
        first_other: tuple[str, Any] | None = None
        with _LOCK:
            for path in _siblings(self.filename):
                started = _STARTED.get(path)
                if started is not None:
                    if _fits(started.header, header):
                        target = _Target(path, header, "append", started, owner=False)
                        break
                    existing: Any = started.header
                elif self._overwrite:
                    target = self._claim(path, header, "truncate")
                    break
                elif path not in self._on_disk or self._on_disk[path] is None:   # missing or empty
                    target = self._claim(path, header, "new")
                    break
                elif _fits(self._on_disk[path], header):
                    target = self._claim(path, header, "append")
                    break
                else:
                    existing = self._on_disk[path]
                if first_other is None:
                    first_other = (path, existing)
            else:      # pragma: no cover - ten thousand siblings with other headers
                raise RuntimeError(f"no file for the header {header} among {_MAX_SIBLINGS} siblings of {self.filename}")
        previous = self._target.path if self._target is not None else self.filename
        if target.path != previous:
            if first_other is not None:
                shown = ", ".join(first_other[1]) if first_other[1] else "no header"
                self.warn(f"the header [{', '.join(header)}] differs from the one in "
                          f"{os.path.basename(first_other[0])} ([{shown}]): writing {target.path} instead")
            else:
                self.warn(f"the header [{', '.join(header)}] is {os.path.basename(target.path)}'s: writing it again")
        return target

    def _claim(self, path: str, header: list[str], start: str) -> _Target:
        started = _STARTED[path] = _Started(header)
        self._owned.append(started)
        return _Target(path, header, start, started, owner=True)

    # -- the writer thread -------------------------------------------------------------------------
    def _start_writer(self) -> None:
        self._thread = threading.Thread(target=self._run, name=f"csv-{self.id or 'log'}", daemon=True)
        self._thread.start()
        _LIVE.add(self)

    def _run(self) -> None:
        current: _Target | None = None
        while True:
            with self._cond:
                while not self._queue and not self._stopping:
                    self._cond.wait()
                batch, self._queue = self._queue, []
            if not batch:
                break                                  # stopping, and everything is written
            start = 0
            for k in range(1, len(batch) + 1):         # one write per run of rows to the same file
                if k == len(batch) or batch[k][0] is not batch[start][0]:
                    target = batch[start][0]
                    current = self._write(target, current, [row for _, row in batch[start:k]])
                    start = k
            with self._cond:
                self._done += len(batch)
                self._cond.notify_all()                # wakes flush()
        self._release()
        fh, self._fh = self._fh, None
        if fh is not None:
            try:
                fh.close()
            except OSError as exc:
                self._note(f"closing {self._fh_path} failed: {exc}")

    def _write(self, target: _Target, current: _Target | None, rows: list[list[Any]]) -> _Target | None:
        """Write ``rows`` to ``target`` (starting it first if new to this writer); the target now current."""
        try:
            text = io.StringIO()
            if target is not current:
                self._switch_to(target, text)
            out = csv.writer(text)
            for row in rows:
                out.writerow([_cell(v) for v in row])
            self._fh.write(text.getvalue().encode("utf-8"))     # whole lines, in one call
            self._fh.flush()
            target.start = "append"                              # its header, if any, is in the file
        except Exception as exc:          # the thread goes on: the next batch may succeed (disk space freed)
            with self._cond:
                self.dropped += len(rows)
                total = self.dropped
            self._note(f"writing {target.path} failed ({type(exc).__name__}: {exc}): {len(rows)} row(s) lost "
                       f"({total} dropped so far)")
            return None                   # the next batch starts the file again where this one failed
        finally:
            if target.owner:              # other nodes appending to it may go on now
                target.started.ready.set()
        return target

    def _switch_to(self, target: _Target, text: io.StringIO) -> None:
        """Open ``target`` if it is not the open file; truncate it, or put its header or a line end in ``text``."""
        if not target.owner:                     # another node starts it: wait for its truncation or header
            target.started.ready.wait(self.close_timeout)
        if target.path != self._fh_path or self._fh is None:
            old, self._fh = self._fh, None
            if old is not None:
                old.close()
            self._fh = _open_log(target.path)
            self._fh_path = target.path
        if target.start == "truncate":
            self._fh.truncate(0)
            target.start = "new"                 # done once: a retry after a failed write must not truncate again
        if not target.owner:
            return
        size = self._fh.seek(0, os.SEEK_END)
        if target.start == "new" and target.header:
            if size:
                self._note(f"{target.path} was expected to be new but holds {size} bytes: appending without a header")
            else:
                csv.writer(text).writerow(target.header)
        elif size:
            self._fh.seek(size - 1)
            if self._fh.read(1) != b"\n":       # the last line is incomplete (not written by this node): end it
                text.write("\r\n")

    def _note(self, message: str) -> None:
        with self._cond:
            self._notes.append(message)

    def _release(self) -> None:
        for started in self._owned:              # no other node may wait on a file this one never began
            started.ready.set()

    # -- the end -------------------------------------------------------------------------------------
    def flush(self, timeout: float | None = None) -> bool:
        """Wait until every row accepted so far is written (or reported lost); False if ``timeout`` passed first.

        Not called by the engine: for a test or a notebook that reads the file while the graph runs on.
        """
        cond = getattr(self, "_cond", None)
        if cond is None or self._thread is None:
            return True
        with cond:
            return cond.wait_for(lambda: self._done >= self.count or not self._thread.is_alive(), timeout)

    def close(self) -> None:
        """Write every queued row (waiting at most ``close_timeout`` seconds), then close the file."""
        thread = getattr(self, "_thread", None)
        if thread is not None:
            self._finish(self.close_timeout)
            if thread.is_alive():
                with self._cond:
                    waiting = len(self._queue)
                self.warn(f"the writer did not finish within {self.close_timeout:g} s: {waiting} queued row(s) "
                          f"of {self._fh_path} not written")
        else:
            fh, self._fh = getattr(self, "_fh", None), None
            if fh is not None:
                fh.close()
            self._release_if_set_up()
        cond = getattr(self, "_cond", None)
        if cond is None:
            return
        with cond:
            notes, self._notes = self._notes, []
            dropped = self.dropped
        for note in notes:
            self.warn(note)
        if dropped:
            self.warn(f"{dropped} row(s) did not reach {self._fh_path or self.filename} in this run "
                      f"(queue full or a failed write)")
            self.dropped = 0                     # a second close does not report them again

    def _release_if_set_up(self) -> None:
        if hasattr(self, "_owned"):
            self._release()

    def _finish(self, timeout: float) -> None:
        """Stop the writer after it wrote everything queued; wait at most ``timeout`` seconds."""
        thread = self._thread
        if thread is None:
            return
        with self._cond:
            self._stopping = True
            self._cond.notify()
        thread.join(timeout)
        _LIVE.discard(self)


def _open_log(path: str) -> Any:
    """The file opened to append (and read its tail), unbuffered: each write goes to the OS whole."""
    return open(path, "a+b", buffering=0)


def _siblings(path: str) -> Iterator[str]:
    """``log.csv``, then ``log-2.csv``, ``log-3.csv``, ...: where rows with another header go."""
    yield path
    stem, ext = os.path.splitext(path)
    for k in range(2, _MAX_SIBLINGS + 1):
        yield f"{stem}-{k}{ext}"


def _scan_headers(path: str) -> dict[str, list[str] | None]:
    """The first line (parsed) of ``path`` and its siblings up to the first missing one; None: empty."""
    found: dict[str, list[str] | None] = {}
    for p in _siblings(path):
        with _LOCK:
            started = p in _STARTED
        if started:
            continue                      # the record knows its header
        try:
            with open(p, newline="", encoding="utf-8", errors="replace") as fh:
                line = fh.readline(_HEADER_PEEK)
        except FileNotFoundError:
            break
        except OSError:
            found[p] = ["<unreadable>"]   # fits no header: rows go to a sibling
            continue
        found[p] = next(csv.reader([line]), []) if line else None
    return found


def _fits(existing: list[str] | None, header: list[str]) -> bool:
    """Rows with ``header`` may go to a file beginning with ``existing`` (None: an empty file)."""
    return not header or existing is None or list(existing) == list(header)


def _drain_all() -> None:
    """At interpreter exit: let every running writer write what is queued (a few seconds at most)."""
    deadline = time.monotonic() + 5.0
    for log in list(_LIVE):
        log._finish(max(0.0, deadline - time.monotonic()))


atexit.register(_drain_all)


_SCALAR = (int, float, str)     # numpy's float64 is a float; bool an int


def _flatten(row: list[Any]) -> list[Any]:
    """The row with arrays, lists and tuples spread into their elements (numpy scalars kept as they are)."""
    out: list[Any] = []
    for v in row:
        if v is None or isinstance(v, _SCALAR):     # the common case first: cheap on the tick
            out.append(v)
            continue
        if hasattr(v, "tolist"):
            v = v.tolist()
        if isinstance(v, (list, tuple)):
            out.extend(_flatten(list(v)))
        else:
            out.append(v)
    return out


def _cell(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return "" if v is None else v
