"""The tick loop: fixed-rate pacing without drift, statistics, clean stops.

Deadlines are ``start + k / rate``, never "now + period", so sleeping late in
one tick does not push every later tick back (no drift).  A tick that runs past
its deadline is *slow*: it is counted and reported (``on_slow``).  Late by less
than a period (a tick preempted by another thread or process: at 200 Hz a
period is 5 ms, one switch of the GIL), the next tick starts at once and the
schedule stands, so the rate holds through jitter; later than that, the loop
does not try to catch up with a burst of ticks: the schedule restarts from now.

With a rate, each tick's ``dt`` is the nominal period (simulation time advances
deterministically); without one it is the wall time since the previous tick,
unless ``dt`` is given.  Ctrl-C (KeyboardInterrupt) or ``stop()`` ends the loop
after the current tick; the caller closes the graph.
"""
from __future__ import annotations

import time
from array import array
from dataclasses import dataclass, field
from typing import Any, Callable

__all__ = ["LoopStats", "TICK_HISTORY", "run_loop"]

#: How many tick times a run keeps for its percentiles (the latest).
TICK_HISTORY = 1 << 20


@dataclass
class LoopStats:
    """What a run did: ticks, wall time, achieved rate, tick times (worst, percentiles), slow ticks."""

    ticks: int = 0
    elapsed: float = 0.0
    worst_tick: float = 0.0
    slow_ticks: int = 0
    target_rate: float | None = None
    interrupted: bool = False
    scheduled: float = 0.0   # with a rate: from the start to the end of the last tick's period
    # seconds each tick took (the last TICK_HISTORY of them): a flat array, no object per tick
    tick_times: array = field(default_factory=lambda: array("d"), repr=False)

    def record(self, took: float) -> None:
        times = self.tick_times
        if len(times) >= TICK_HISTORY:
            del times[:TICK_HISTORY // 2]   # amortised: halve rarely rather than shift every tick
        times.append(took)

    def percentile(self, q: float, skip: int = 0) -> float:
        """The ``q``-th percentile (0..100) of the recorded tick times after the first ``skip``, in seconds."""
        times = sorted(self.tick_times[skip:])
        if not times:
            return 0.0
        return times[min(len(times) - 1, max(0, round(q / 100 * (len(times) - 1))))]

    @property
    def achieved_rate(self) -> float:
        # No sleep follows the last tick, so N ticks at R Hz end after (N - 1) / R s plus one
        # tick's work; counting the last period in full reports R, not about N / (N - 1) * R.
        span = max(self.elapsed, self.scheduled)
        return self.ticks / span if span > 0 else 0.0

    def as_dict(self) -> dict[str, Any]:
        return {"ticks": self.ticks, "elapsed_s": round(self.elapsed, 6),
                "achieved_rate_hz": round(self.achieved_rate, 3), "target_rate_hz": self.target_rate,
                "worst_tick_ms": round(self.worst_tick * 1e3, 3), "p50_tick_ms": round(self.percentile(50) * 1e3, 3),
                "p99_tick_ms": round(self.percentile(99) * 1e3, 3), "slow_ticks": self.slow_ticks,
                "interrupted": self.interrupted}

    def summary(self) -> str:
        rate = f"{self.achieved_rate:.1f} Hz" + (f" (target {self.target_rate:g} Hz)" if self.target_rate else "")
        slow = f", {self.slow_ticks} slow" if self.slow_ticks else ""
        spread = (f", ticks p50 {self.percentile(50) * 1e3:.2f} / p99 {self.percentile(99) * 1e3:.2f} ms"
                  if self.ticks >= 10 else "")
        return (f"{self.ticks} ticks in {self.elapsed:.3f} s, {rate}, worst tick {self.worst_tick * 1e3:.2f} ms"
                f"{spread}{slow}")


def run_loop(graph: Any, ticks: int | None = 1, *, rate: float | None = None, dt: float | None = None,
             on_tick: Callable[[int], Any] | None = None,
             on_slow: Callable[[int, float, float], Any] | None = None,
             should_stop: Callable[[], bool] | None = None,
             clock: Callable[[], float] = time.perf_counter,
             sleep: Callable[[float], Any] = time.sleep) -> LoopStats:
    """Tick ``graph`` ``ticks`` times (None: until stopped), paced at ``rate`` Hz if given.

    ``on_tick(k)`` runs after each tick's solve (printing, watching files);
    ``on_slow(k, took, late)`` when tick ``k`` (which took ``took`` seconds)
    ended ``late`` seconds past its deadline; ``should_stop()``
    is polled after every tick.  Returns :class:`LoopStats`.
    """
    if rate is not None and rate <= 0:
        raise ValueError("rate must be > 0 Hz")
    if ticks is not None and ticks < 0:
        raise ValueError("ticks must be >= 0")
    stats = LoopStats(target_rate=rate)
    period = 1.0 / rate if rate else None
    step = dt if dt is not None else period
    start = clock()
    anchor, k_anchor = start, 0
    k = 0
    try:
        while ticks is None or k < ticks:
            t0 = clock()
            graph.tick(step)
            if on_tick is not None:
                on_tick(k)
            t1 = clock()
            took = t1 - t0
            stats.worst_tick = max(stats.worst_tick, took)
            stats.record(took)
            k += 1
            stats.ticks = k
            if period is not None:
                deadline = anchor + (k - k_anchor) * period
                stats.scheduled = deadline - start
            if should_stop is not None and should_stop():
                break
            if period is not None:
                now = clock()
                if now > deadline:
                    stats.slow_ticks += 1
                    if on_slow is not None:
                        on_slow(k - 1, took, now - deadline)
                    if now - deadline > period:
                        anchor, k_anchor = now, k   # restart the schedule: no catch-up burst
                elif ticks is None or k < ticks:
                    sleep(deadline - now)
    except KeyboardInterrupt:
        stats.interrupted = True
    stats.elapsed = clock() - start
    return stats
