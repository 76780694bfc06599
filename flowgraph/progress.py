"""The progress bar of long work (``flowgraph sweep``, and nodes' sweeps and tables): count, rate and ETA.

On a terminal it redraws one line at most every ``interval`` seconds; elsewhere (a log file, CI) it
prints a plain line at most every ``log_every`` seconds and at the end, so a long run's log still
shows how far it got.  Failures are counted apart (``update(failed=1)``).

>>> import io
>>> out = io.StringIO()
>>> bar = Progress(2, "sweep", stream=out, enabled=False)
>>> bar.update(); bar.update(failed=1); bar.close()
>>> out.getvalue()
''
"""
from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["Progress", "format_seconds"]


def format_seconds(s: float) -> str:
    """``42.0 s``, ``3 min 05 s``, ``2 h 07 min``.

    >>> format_seconds(4.25), format_seconds(185), format_seconds(7700)
    ('4.2 s', '3 min 05 s', '2 h 08 min')
    """
    if s < 60:
        return f"{s:.1f} s"
    if s < 3600:
        m, sec = divmod(int(round(s)), 60)
        return f"{m} min {sec:02d} s"
    h, m = divmod(int(round(s / 60)), 60)
    return f"{h} h {m:02d} min"


class Progress:
    """``bar = Progress(total, "sweep"); bar.update(); ...; bar.close()``.

    ``enabled`` None or True: a bar when the stream is a terminal, plain log lines otherwise;
    False: nothing.  ``tty`` overrides what the stream says of itself (True: draw the bar on any
    stream).  ``done`` counts items finished before this run (a resumed sweep): they show in the
    count, not in the rate.
    """

    def __init__(self, total: int, label: str = "", *, done: int = 0, enabled: bool | None = None,
                 stream: TextIO | None = None, width: int = 24, interval: float = 0.1, log_every: float = 10.0,
                 tty: bool | None = None):
        self.total = max(int(total), 0)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)()) if tty is None else bool(tty)
        self.enabled = True if enabled is None else bool(enabled)
        self.width = width
        self.interval = interval if self.tty else log_every
        self.before = int(done)
        self.count = int(done)
        self.failed = 0
        self.start = time.perf_counter()
        self._last = time.perf_counter() if not self.tty else -1e9
        self.draws = 0

    def update(self, n: int = 1, *, failed: int = 0) -> None:
        self.count += n
        self.failed += failed
        now = time.perf_counter()
        if self.enabled and (now - self._last >= self.interval or (self.tty and self.count >= self.total)):
            self._last = now
            self._draw(now)

    def line(self, now: float | None = None) -> str:
        """The current state as text: ``sweep [#####   ] 12/30 2.1/s 5.7 s eta 8.6 s (1 failed)``."""
        now = time.perf_counter() if now is None else now
        frac = self.count / self.total if self.total else 1.0
        fill = int(round(frac * self.width))
        elapsed = now - self.start
        ran = self.count - self.before
        rate = ran / elapsed if elapsed > 0 else 0.0
        left = self.total - self.count
        eta = f" eta {format_seconds(left / rate)}" if 0 < left and rate > 0 else ""
        failed = f" ({self.failed} failed)" if self.failed else ""
        rate_text = f"{rate:.1f}/s" if rate >= 1 or rate == 0 else f"{1 / rate:.1f} s each"
        return (f"{self.label} [{'#' * fill}{'.' * (self.width - fill)}] {self.count}/{self.total} "
                f"{rate_text} {format_seconds(elapsed)}{eta}{failed}")

    def _draw(self, now: float) -> None:
        if self.tty:
            self.stream.write("\r" + self.line(now) + "\x1b[K")
        else:
            self.stream.write(self.line(now) + "\n")
        self.stream.flush()
        self.draws += 1

    def close(self) -> None:
        if not self.enabled:
            return
        if self.tty:
            if self.draws:
                self._draw(time.perf_counter())
                self.stream.write("\n")
        elif self.count > self.before:
            self.stream.write(self.line() + "\n")
        self.stream.flush()

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
