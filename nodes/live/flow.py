"""Flow control: which command may go out now, and what is still waiting for an answer.

Design: grbl's character counting.  The board's receive buffer holds 64 bytes; the host keeps
the bytes of the commands it sent and the board has not yet answered within that budget, so the
board never drops a byte for lack of room, and the host never waits a round trip per command
(``flow="count"``).  ``flow="single"`` keeps one command in flight instead (simplest, slowest).
A :class:`SendWindow` holds the commands waiting to be sent (a queue) and the ones in flight (by
sequence number); it knows nothing of ports or threads: the :class:`~flowgraph_nodes.live.link.Link`
that owns it writes the bytes and calls it under its lock.

Examples
--------
>>> w = SendWindow(capacity=20)
>>> seq, data = w.frame("T", (1, 2, 3))
>>> w.mark_sent(Pending("T", (1, 2, 3)), seq, data)
>>> seq, data, w.used
(1, b'1 T 1 2 3*BD\\n', 13)
>>> w.frame("T", (4, 5, 6)) is None        # 13 + 13 bytes would not fit in 20
True
>>> w.answered(1).letter, w.used
('T', 0)
"""
from __future__ import annotations

import collections
import threading
from dataclasses import dataclass, field
from typing import Sequence

from . import protocol as sp
from .errors import LinkError

__all__ = ["Pending", "SendWindow", "FLOWS"]

#: the flow-control modes
FLOWS = ("count", "single")


@dataclass
class Pending:
    """A command sent (or to be sent) and its fate: ``wait()`` returns the :class:`~flowgraph_nodes.live.protocol.Reply`.

    ``internal`` commands are the link's own (handshake, watchdog, keep-alive, targets); a
    disconnect fails only the others, whose callers are waiting.  ``note`` says why the link
    sent one, where its answer means more than "done" (``"resubscribe"``: reports again after a
    reconnect).
    """

    letter: str
    args: tuple[int, ...]
    seq: int = -1
    data: bytes = b""
    sent_at: float = 0.0
    attempts: int = 0
    reply: sp.Reply | None = None
    error: BaseException | None = None
    rtt: float | None = None
    internal: bool = False
    note: str = ""
    done: threading.Event = field(default_factory=threading.Event)

    def wait(self, timeout: float | None = None) -> sp.Reply:
        """Block until answered (or failed); raises :class:`LinkError` on failure or timeout."""
        if not self.done.wait(timeout):
            raise LinkError(f"no answer to {self.letter} within {timeout} s")
        if self.error is not None:
            raise self.error
        assert self.reply is not None
        return self.reply

    def finish(self, reply: sp.Reply | None = None, error: BaseException | None = None) -> None:
        """Settle the command's fate and wake whoever waits on it."""
        self.reply, self.error = reply, error
        self.done.set()


def check_flow(flow: str) -> str:
    """``flow`` if it is a flow-control mode, else ValueError."""
    if flow not in FLOWS:
        raise ValueError(f"flow must be 'count' or 'single', not {flow!r}")
    return flow


class SendWindow:
    """The queue of commands to send and the commands in flight, under a flow-control mode.

    Parameters
    ----------
    flow
        ``"count"``: the unanswered bytes stay within ``capacity``; ``"single"``: one command in flight.
    capacity
        The board's receive buffer in bytes (the protocol's 64).
    """

    def __init__(self, flow: str = "count", capacity: int = sp.RX_BUFFER):
        self.flow = check_flow(flow)
        self.capacity = capacity
        self.queue: collections.deque[Pending] = collections.deque()
        self.in_flight: dict[int, Pending] = {}
        self.used = 0           # bytes sent and not yet answered
        self.peak = 0           # the most bytes ever unanswered
        self._seq = 0

    def fits(self, n: int) -> bool:
        """Whether ``n`` more bytes may go out now."""
        if self.flow == "single":
            return not self.in_flight
        return self.used + n <= self.capacity

    def frame(self, letter: str, args: Sequence[int]) -> tuple[int, bytes] | None:
        """The next sequence number and the framed command, or None when it does not fit now.

        Sequence numbers count up from 1, wrap after 9999 and skip those still in flight; one
        is used up only when the command fits.
        """
        seq = self._seq
        while True:
            seq = (seq + 1) % sp.SEQ_MOD
            if seq not in self.in_flight:
                break
        data = sp.command(seq, letter, *args)
        if not self.fits(len(data)):
            return None
        self._seq = seq
        return seq, data

    def mark_sent(self, p: Pending, seq: int, data: bytes, now: float = 0.0) -> None:
        """``p`` went out as ``data`` with ``seq`` (another attempt if it went out before)."""
        p.seq, p.data, p.attempts, p.sent_at = seq, data, p.attempts + 1, now
        self.in_flight[seq] = p
        self.used += len(data)
        self.peak = max(self.peak, self.used)

    def answered(self, seq: int) -> Pending | None:
        """The command in flight with ``seq``, no longer in flight (None: unknown or already timed out)."""
        p = self.in_flight.pop(seq, None)
        if p is not None:
            self.used -= len(p.data)
        return p

    def overdue(self, now: float, timeout: float) -> list[Pending]:
        """The commands in flight for longer than ``timeout``, taken out of flight."""
        late = [p for p in self.in_flight.values() if now - p.sent_at > timeout]
        for p in late:
            self.answered(p.seq)
        return late

    def drain(self) -> list[Pending]:
        """Every command in flight or queued, all forgotten (the port is gone)."""
        everything = list(self.in_flight.values()) + list(self.queue)
        self.in_flight.clear()
        self.queue.clear()
        self.used = 0
        return everything
