"""A terminal progress bar for long sweeps: on stderr, only when it is a terminal (or forced), throttled."""
from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["Progress"]


class Progress:
    """``with Progress(total, "sweep") as bar: ... bar.update()`` draws ``sweep [####    ] 12/30 0.4 s``.

    ``enabled`` None means: when the stream is a terminal.  Redraws at most every
    ``interval`` seconds, so a fast sweep costs nothing; the last state is always drawn.
    """

    def __init__(self, total: int, label: str = "", *, enabled: bool | None = None, stream: TextIO | None = None,
                 width: int = 30, interval: float = 0.1):
        self.total = max(int(total), 0)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        if enabled is None:
            enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.enabled = enabled
        self.width = width
        self.interval = interval
        self.count = 0
        self.start = time.perf_counter()
        self._last = -1e9
        self.draws = 0

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def update(self, n: int = 1, note: str = "") -> None:
        self.count += n
        now = time.perf_counter()
        if self.enabled and (now - self._last >= self.interval or self.count >= self.total):
            self._last = now
            self._draw(now, note)

    def _draw(self, now: float, note: str = "") -> None:
        frac = self.count / self.total if self.total else 1.0
        fill = int(round(frac * self.width))
        elapsed = now - self.start
        eta = elapsed / frac - elapsed if 0 < frac < 1 else 0.0
        tail = f" eta {eta:.1f} s" if 0 < frac < 1 else ""
        self.stream.write(f"\r{self.label} [{'#' * fill}{' ' * (self.width - fill)}] {self.count}/{self.total} "
                          f"{elapsed:.1f} s{tail} {note}".rstrip() + "\x1b[K")
        self.stream.flush()
        self.draws += 1

    def close(self) -> None:
        if self.enabled and self.draws:
            self.stream.write("\n")
            self.stream.flush()
