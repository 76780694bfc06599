"""The flowgraph serial protocol, version 1 (``firmware/PROTOCOL.md``): framing and parsing.

Pure functions and small dataclasses, shared by the host link (:mod:`flowgraph_nodes.live.link`)
and the mock board (:mod:`flowgraph_nodes.live.mockboard`).  Every line is ``<body>*<XX>\\n`` where ``XX`` is the XOR
of the body's bytes as two uppercase hex digits (as NMEA).

Host side: :func:`command` frames a command, :class:`LineSplitter` cuts the bytes read into
lines, :func:`parse_line` turns a board line into a
:class:`Reply`, :class:`Report`, :class:`Status`, :class:`Event` or :class:`Banner`, and raises
:class:`ChecksumError` or :class:`MalformedLine` (both :class:`ProtocolError`) for lines that
must be counted and dropped.  Board side: :func:`parse_command` (raises :class:`CommandError`
with the protocol's error code).

Examples
--------
>>> command(3, "T", 100, -50, 2000)
b'3 T 100 -50 2000*7C\\n'
>>> parse_line(b"ok 3 0*07\\n")
Reply(seq=3, ok=True, code=None, values=('0',))
>>> parse_line(b"r 1234 12 -6 240 305 2150 1*79").distance_mm
305
>>> parse_line(b"ok 3 0*00")
Traceback (most recent call last):
...
flowgraph_nodes.live.protocol.ChecksumError: checksum mismatch: line says 00, body gives 07: 'ok 3 0*00'
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Union

__all__ = [
    "PROTOCOL_VERSION", "FIRMWARE_NAME", "BAUDRATE", "MAX_LINE", "RX_BUFFER", "AXES", "SEQ_MOD",
    "ERR_CHECKSUM", "ERR_UNKNOWN", "ERR_ARGS", "ERR_TOO_LONG", "ERR_NO_HANDSHAKE", "ERR_ESTOP",
    "ERR_VERSION", "ERROR_CODES", "FLAG_MOVING", "FLAG_WATCHDOG", "FLAG_ESTOP", "FLAG_CLAMPED",
    "ProtocolError", "ChecksumError", "MalformedLine", "CommandError",
    "Reply", "Report", "Status", "Event", "Banner", "Message",
    "checksum", "frame", "command", "parse_line", "parse_command", "ok_line", "err_line", "LineSplitter",
]

PROTOCOL_VERSION = 1
FIRMWARE_NAME = "flowgraph-fw"
BAUDRATE = 115200
MAX_LINE = 63          # bytes, including the "\n"
RX_BUFFER = 64         # the board's receive buffer: the host's character-counting budget
AXES = 3
SEQ_MOD = 10000        # sequence numbers are 0..9999

ERR_CHECKSUM, ERR_UNKNOWN, ERR_ARGS, ERR_TOO_LONG, ERR_NO_HANDSHAKE, ERR_ESTOP, ERR_VERSION = range(1, 8)
ERROR_CODES = {
    ERR_CHECKSUM: "checksum missing or wrong",
    ERR_UNKNOWN: "unknown command letter",
    ERR_ARGS: "wrong number of arguments or a malformed number",
    ERR_TOO_LONG: "line too long (more than 63 bytes)",
    ERR_NO_HANDSHAKE: "no handshake yet (send H first)",
    ERR_ESTOP: "emergency stop is latched (send X to clear)",
    ERR_VERSION: "protocol version mismatch",
}

FLAG_MOVING, FLAG_WATCHDOG, FLAG_ESTOP, FLAG_CLAMPED = 1, 2, 4, 8

# letter -> allowed argument counts
ARGUMENTS = {"H": (1,), "T": (AXES,), "S": (0,), "R": (1,), "W": (1,), "L": (5,), "Z": (0,), "P": (0,), "X": (0,)}


class ProtocolError(ValueError):
    """A line that does not follow the protocol (callers count it and drop the line)."""


class ChecksumError(ProtocolError):
    """The checksum of a line is missing or wrong."""


class MalformedLine(ProtocolError):
    """The checksum is right but the line's content is not a known message."""


class CommandError(ProtocolError):
    """Board side: a command to be answered with ``err <seq> <code>`` (``seq`` None: ``err -``)."""

    def __init__(self, code: int, seq: int | None = None, message: str = ""):
        super().__init__(message or ERROR_CODES.get(code, f"error {code}"))
        self.code, self.seq = code, seq


@dataclass(frozen=True)
class Reply:
    """``ok <seq> [values]`` (``ok`` True) or ``err <seq> <code>``; seq None for ``err -``."""

    seq: int | None
    ok: bool
    code: int | None = None
    values: tuple[str, ...] = ()

    @property
    def message(self) -> str:
        return "ok" if self.ok else ERROR_CODES.get(self.code or 0, f"error {self.code}")


@dataclass(frozen=True)
class Report:
    """A periodic report ``r``: board ms, positions (steps), distance (mm, 0 out of range), centi-degC, flags."""

    ms: int
    positions: tuple[int, ...]
    distance_mm: int
    temperature_centi: int
    flags: int


@dataclass(frozen=True)
class Status:
    """A status line ``s`` (answer to ``?``): board ms, positions, targets, flags."""

    ms: int
    positions: tuple[int, ...]
    targets: tuple[int, ...]
    flags: int


@dataclass(frozen=True)
class Event:
    """A board event ``e <name>``: ``watchdog`` or ``estop``."""

    name: str


@dataclass(frozen=True)
class Banner:
    """``# flowgraph-fw <fw version> <protocol version> <axes>``, printed once after reset."""

    firmware: str
    version: str
    protocol: int
    axes: int


Message = Union[Reply, Report, Status, Event, Banner]


def checksum(body: bytes) -> int:
    """XOR of all bytes of ``body``.

    >>> f"{checksum(b'ok 2'):02X}"
    '16'
    """
    c = 0
    for b in body:
        c ^= b
    return c


def frame(body: str | bytes) -> bytes:
    """``body`` as a framed line: ``body*XX\\n``.

    >>> frame("e watchdog")
    b'e watchdog*40\\n'
    """
    raw = body.encode("ascii") if isinstance(body, str) else bytes(body)
    return raw + b"*%02X\n" % checksum(raw)


def command(seq: int, letter: str, *args: int) -> bytes:
    """A framed host command ``<seq> <letter> [args]``.

    Raises
    ------
    ValueError
        If ``seq`` is outside 0..9999, an argument is not an integer or the line is too long.
    """
    if not 0 <= seq < SEQ_MOD:
        raise ValueError(f"sequence number {seq} outside 0..{SEQ_MOD - 1}")
    parts = [str(seq), letter] + [str(int(a)) for a in args]
    line = frame(" ".join(parts))
    if len(line) > MAX_LINE:
        raise ValueError(f"command line of {len(line)} bytes is longer than {MAX_LINE}: {line!r}")
    return line


def _split_checked(line: bytes | str) -> str:
    """The body of a line after checking its checksum (``\\r`` and ``\\n`` at the end ignored)."""
    raw = line.encode("latin-1") if isinstance(line, str) else bytes(line)
    raw = raw.rstrip(b"\r\n")
    star = raw.rfind(b"*")
    text = raw.decode("latin-1")
    if star < 0 or len(raw) - star != 3:
        raise ChecksumError(f"no checksum (expected '<body>*XX'): {text!r}")
    body, given = raw[:star], raw[star + 1:]
    try:
        want = int(given, 16)
    except ValueError:
        raise ChecksumError(f"checksum {given.decode('latin-1')!r} is not two hex digits: {text!r}") from None
    got = checksum(body)
    if got != want:
        raise ChecksumError(f"checksum mismatch: line says {want:02X}, body gives {got:02X}: {text!r}")
    try:
        return body.decode("ascii")
    except UnicodeDecodeError:
        raise MalformedLine(f"non-ASCII bytes in {text!r}") from None


def _ints(fields: list[str], n: int, what: str, text: str) -> tuple[int, ...]:
    if len(fields) != n:
        raise MalformedLine(f"{what} needs {n} numbers, got {len(fields)}: {text!r}")
    try:
        return tuple(int(f) for f in fields)
    except ValueError:
        raise MalformedLine(f"{what} has a malformed number: {text!r}") from None


def parse_line(line: bytes | str) -> Message:
    """Parse one board line (host side).

    Raises
    ------
    ChecksumError
        The checksum is missing or wrong.
    MalformedLine
        The checksum is right but the content is not a protocol message.
    """
    body = _split_checked(line)
    fields = body.split(" ")
    head = fields[0]
    if head in ("ok", "err"):
        if len(fields) < 2:
            raise MalformedLine(f"reply without a sequence number: {body!r}")
        if fields[1] == "-" and head == "err":
            seq = None
        else:
            try:
                seq = int(fields[1])
            except ValueError:
                raise MalformedLine(f"bad sequence number in {body!r}") from None
        if head == "ok":
            return Reply(seq, True, None, tuple(fields[2:]))
        (code,) = _ints(fields[2:], 1, "err", body)
        return Reply(seq, False, code)
    if head == "r":
        v = _ints(fields[1:], 4 + AXES, "report", body)
        return Report(v[0], v[1:1 + AXES], v[1 + AXES], v[2 + AXES], v[3 + AXES])
    if head == "s":
        v = _ints(fields[1:], 2 + 2 * AXES, "status", body)
        return Status(v[0], v[1:1 + AXES], v[1 + AXES:1 + 2 * AXES], v[1 + 2 * AXES])
    if head == "e":
        if len(fields) != 2 or not fields[1]:
            raise MalformedLine(f"event needs one name: {body!r}")
        return Event(fields[1])
    if head == "#":
        if len(fields) != 5:
            raise MalformedLine(f"banner needs '# <name> <version> <protocol> <axes>': {body!r}")
        proto, axes = _ints(fields[3:], 2, "banner", body)
        return Banner(fields[1], fields[2], proto, axes)
    raise MalformedLine(f"unknown line type {head!r}: {body!r}")


def _seq_of(text: str) -> int | None:
    first = text.split(" ", 1)[0]
    if first.isdigit() and int(first) < SEQ_MOD:
        return int(first)
    return None


def parse_command(line: bytes) -> tuple[int, str, tuple[int, ...]]:
    """Parse one host command line (board side) into ``(seq, letter, args)``.

    Raises
    ------
    CommandError
        With the protocol error code: 1 checksum, 2 unknown letter, 3 arguments, 4 too long.

    >>> parse_command(b"7 T 1 2 3*53\\n")
    (7, 'T', (1, 2, 3))
    >>> parse_command(b"7 Q*46\\n")
    Traceback (most recent call last):
    ...
    flowgraph_nodes.live.protocol.CommandError: unknown command letter
    """
    raw = bytes(line).rstrip(b"\n").rstrip(b"\r")
    text = raw.decode("latin-1")
    if len(raw) + 1 > MAX_LINE:
        raise CommandError(ERR_TOO_LONG, _seq_of(text))
    try:
        body = _split_checked(raw)
    except ProtocolError:
        raise CommandError(ERR_CHECKSUM, _seq_of(text)) from None
    fields = body.split(" ")
    seq = _seq_of(body)
    if seq is None or len(fields) < 2:
        raise CommandError(ERR_ARGS, seq, f"no sequence number and letter in {body!r}")
    letter, rest = fields[1], fields[2:]
    if letter not in ARGUMENTS:
        raise CommandError(ERR_UNKNOWN, seq)
    if len(rest) not in ARGUMENTS[letter]:
        raise CommandError(ERR_ARGS, seq)
    try:
        args = tuple(int(f) for f in rest)
    except ValueError:
        raise CommandError(ERR_ARGS, seq) from None
    return seq, letter, args


def ok_line(seq: int, *values: object) -> bytes:
    """Board side: a framed ``ok <seq> [values]`` line."""
    return frame(" ".join(["ok", str(seq)] + [str(v) for v in values]))


def err_line(seq: int | None, code: int) -> bytes:
    """Board side: a framed ``err <seq> <code>`` line (``err - <code>`` without a seq)."""
    return frame(f"err {'-' if seq is None else seq} {code}")


class LineSplitter:
    """Host side: the bytes read from the port, as they come, cut into lines.

    A line loses its ``\\r\\n`` and any noise before its first printable byte (a bootloader's
    bytes, garbage on the wire); empty lines are dropped.  Bytes without a newline for longer
    than ``limit`` are noise too: they are discarded and counted in :attr:`overflows`.

    >>> lines = LineSplitter()
    >>> lines.feed(b"\\x00\\xffok 1*17\\r\\nok")
    [b'ok 1*17']
    >>> lines.feed(b" 2*16\\n")
    [b'ok 2*16']
    """

    def __init__(self, limit: int = 256):
        self.limit = limit
        self.overflows = 0
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[bytes]:
        """The complete lines that ``data`` ends (the rest waits for the next call)."""
        self._buf += data
        lines = []
        while True:
            i = self._buf.find(b"\n")
            if i < 0:
                break
            line = _printable_tail(bytes(self._buf[:i]).rstrip(b"\r"))
            del self._buf[:i + 1]
            if line:
                lines.append(line)
        if len(self._buf) > self.limit:            # no newline in a long time: noise
            self._buf.clear()
            self.overflows += 1
        return lines

    def clear(self) -> None:
        """Forget a partial line (a new port, a new stream)."""
        self._buf.clear()


def _printable_tail(line: bytes) -> bytes:
    start = 0
    while start < len(line) and not (0x20 < line[start] < 0x7F):
        start += 1
    return line[start:]
