"""What a link shows the world: one immutable :class:`LinkSnapshot`, taken under the link's lock.

Design: the link's thread and its callers' threads share mutable state (counters, the latest
report, the target in flight).  Rather than let readers take the link's lock and pick at its
attributes, :meth:`flowgraph_nodes.live.link.Link.snapshot` copies everything a reader may
want into a frozen dataclass in one critical section: the values in one snapshot are
consistent with each other, and a reader can hold one as long as it likes.  The nodes
(``serial.out``, ``sensor.in``) read only snapshots and call only the link's public methods.
"""
from __future__ import annotations

import math
import statistics
import time
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping, Sequence

from . import protocol as sp

__all__ = ["LinkSnapshot", "LatencyStats", "latency_stats", "STATES", "COUNTERS", "ERROR_COUNTERS"]

#: the link's states, in the order a healthy link goes through them
STATES = ("connecting", "connected", "disconnected", "error", "closed")

#: the link's counters (all start at 0)
COUNTERS = ("sent", "acked", "errors", "retries", "timeouts", "failed", "checksum_errors", "malformed",
            "reconnects", "reports", "events", "watchdog", "estop", "clamped", "board_checksum_errors")

#: the counters that add up to a link's error count
ERROR_COUNTERS = ("retries", "timeouts", "checksum_errors", "malformed", "failed", "board_checksum_errors")


def latency_stats(samples: Sequence[float]) -> dict[str, float]:
    """Last, median and 99th percentile of round trips (seconds; nan without samples).

    >>> latency_stats([0.001, 0.002, 0.003])["median"]
    0.002
    """
    if not samples:
        nan = float("nan")
        return {"last": nan, "median": nan, "p99": nan}
    s = sorted(samples)
    return {"last": samples[-1], "median": statistics.median(s), "p99": s[min(len(s) - 1, int(0.99 * len(s)))]}


@dataclass(frozen=True)
class LatencyStats:
    """Acknowledgement round trips (seconds): the last one, the median and the 99th percentile."""

    last: float = math.nan
    median: float = math.nan
    p99: float = math.nan

    @classmethod
    def of(cls, samples: Sequence[float]) -> "LatencyStats":
        """The statistics of round-trip samples (nan without samples).

        >>> LatencyStats.of([0.001, 0.003]).median
        0.002
        """
        return cls(**latency_stats(samples))


def _frozen(mapping: Mapping[str, Any]) -> Mapping[str, Any]:
    return MappingProxyType(dict(mapping))


@dataclass(frozen=True)
class LinkSnapshot:
    """The state of one link at one moment (see the module docstring); never changes.

    Examples
    --------
    >>> s = LinkSnapshot(name="mock", state="connected", target=(1, 2, 3), acked_target=(1, 2, 3))
    >>> s.connected, s.target_acked, s.counters["sent"], s.errors
    (True, True, 0, 0)
    """

    name: str
    state: str = "connecting"
    #: why the link is down (the last open, read or write failure), "" when healthy
    last_error: str = ""
    #: the error that ended the link for good (a :class:`~flowgraph_nodes.live.errors.VersionMismatch`)
    fatal: BaseException | None = None
    #: the handshake's answer: firmware, version, protocol, axes (empty before the first handshake)
    board_info: Mapping[str, Any] = field(default_factory=lambda: _frozen({}))
    banner: sp.Banner | None = None
    counters: Mapping[str, int] = field(default_factory=lambda: _frozen(dict.fromkeys(COUNTERS, 0)))
    latency: LatencyStats = field(default_factory=LatencyStats)
    #: commands sent and not yet answered, and the most bytes ever unacknowledged
    in_flight: int = 0
    peak_budget: int = 0
    latest_report: sp.Report | None = None
    #: when the latest report arrived: host Unix time and ``time.monotonic()``
    report_time: float | None = None
    report_monotonic: float | None = None
    latest_status: sp.Status | None = None
    #: the latest target asked for, and the last one the board accepted
    target: tuple[int, ...] | None = None
    acked_target: tuple[int, ...] | None = None
    #: per axis (bit k), the board clamped the last accepted target to its travel limits
    clamp_mask: int = 0
    #: why the board refused the latest target ("" when it did not)
    target_refused: str = ""
    report_ms: int = 0
    watchdog_ms: int = 0
    #: ``time.monotonic()`` when the snapshot was taken
    taken_at: float = field(default_factory=time.monotonic)

    @property
    def connected(self) -> bool:
        return self.state == "connected"

    @property
    def target_acked(self) -> bool:
        """The board has accepted the latest target."""
        return self.target is not None and self.acked_target == self.target

    @property
    def errors(self) -> int:
        """Retries, timeouts, checksum errors (both ways), malformed lines and failed commands."""
        return sum(self.counters[k] for k in ERROR_COUNTERS)

    @property
    def clamped(self) -> list[bool]:
        """Per axis: the board clamped the last accepted target."""
        return [bool(self.clamp_mask >> k & 1) for k in range(sp.AXES)]

    def report_age(self, now: float | None = None) -> float:
        """Seconds since the latest report arrived (inf before the first)."""
        if self.report_monotonic is None:
            return math.inf
        return max(0.0, (time.monotonic() if now is None else now) - self.report_monotonic)

    def as_dict(self) -> dict[str, Any]:
        """Counters, state, commands in flight and latency (ms) as one JSON-ready dict.

        >>> d = LinkSnapshot(name="mock").as_dict()
        >>> d["state"], d["sent"], sorted(k for k in d if k.startswith("latency"))
        ('connecting', 0, ['latency_last_ms', 'latency_median_ms', 'latency_p99_ms'])
        """
        d: dict[str, Any] = dict(self.counters)
        d["state"] = self.state
        d["in_flight"] = self.in_flight
        d.update({f"latency_{k}_ms": getattr(self.latency, k) * 1e3 for k in ("last", "median", "p99")})
        return d
