"""The flowgraph serial protocol, version 2 (``firmware/PROTOCOL.md``): framing and parsing.

Pure functions and small dataclasses, shared by the host link (:mod:`flowgraph_nodes.live.link`)
and the mock board (:mod:`flowgraph_nodes.live.mockboard`).  Every line is ``<body>*<XX>\\n`` where
``XX`` is the CRC-8 of the body's bytes (polynomial 0x07, initial value 0x00, no reflection, no final
XOR: CRC-8/SMBUS) as two uppercase hex digits, and a body holds printable ASCII only (0x20..0x7E).

Why a CRC: version 1 framed lines with the XOR of their bytes, which cannot see a 0x00 byte (XOR
with zero changes nothing), so a NUL inserted into a line on the wire (a UART break reads as one)
went through.  The CRC sees it in all but about 1 in 128 positions, and the printable-only rule
refuses the rest; the CRC also catches every burst of up to 8 wrong bits and any odd number of
flipped bits, which XOR did not (two flips of one bit position in two bytes cancel in XOR).  The
price: a *lost* byte shifts the rest of the line, and a CRC-8 misses about 1 in 256 of those (XOR
missed none, as no body byte is 0).  The protocol covers that where it matters: the board echoes
every target it accepts (the host compares) and the host takes the positions it may restore after
a reset only from two status lines that agree (``firmware/PROTOCOL.md``, "Framing").

Version 1 framing stays readable (``version=1``) for one purpose: recognising a board that still
runs version 1 firmware, so that the host can refuse it by name instead of retrying forever.

Host side: :func:`command` frames a command, :class:`LineSplitter` cuts the bytes read into
lines, :func:`parse_line` turns a board line into a
:class:`Reply`, :class:`Report`, :class:`Status`, :class:`Event` or :class:`Banner`, and raises
:class:`ChecksumError` or :class:`MalformedLine` (both :class:`ProtocolError`) for lines that
must be counted and dropped.  Board side: :func:`parse_command` (raises :class:`CommandError`
with the protocol's error code).

Examples
--------
>>> command(3, "T", 100, -50, 2000)
b'3 T 100 -50 2000*4A\\n'
>>> parse_line(b"ok 3 0 100 -50 2000*CC\\n")
Reply(seq=3, ok=True, code=None, values=('0', '100', '-50', '2000'))
>>> parse_line(b"r 1234 12 -6 240 305 2150 17*D7").distance_mm
305
>>> parse_line(b"ok 3 0*00")
Traceback (most recent call last):
...
flowgraph_nodes.live.protocol.ChecksumError: checksum mismatch: line says 00, body gives 62: 'ok 3 0*00'
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Union

__all__ = [
    "PROTOCOL_VERSION", "LEGACY_VERSION", "FIRMWARE_NAME", "FIRMWARE_DIR", "BAUDRATE", "MAX_LINE", "RX_BUFFER",
    "AXES", "SEQ_MOD", "INT32_MIN", "INT32_MAX",
    "ERR_CHECKSUM", "ERR_UNKNOWN", "ERR_ARGS", "ERR_TOO_LONG", "ERR_NO_HANDSHAKE", "ERR_ESTOP",
    "ERR_VERSION", "ERR_MOVING", "ERR_POSITIONS_UNKNOWN", "ERROR_CODES",
    "FLAG_MOVING", "FLAG_WATCHDOG", "FLAG_ESTOP", "FLAG_CLAMPED", "FLAG_POSITIONS_KNOWN", "FLAG_THERMOMETER_FAULT",
    "ProtocolError", "ChecksumError", "MalformedLine", "CommandError",
    "Reply", "Report", "Status", "Event", "Banner", "Message",
    "crc8", "xor8", "checksum", "frame", "command", "parse_line", "parse_command", "ok_line", "err_line",
    "LineSplitter",
]

PROTOCOL_VERSION = 2
LEGACY_VERSION = 1     # XOR framing: recognised only to be refused
FIRMWARE_NAME = "flowgraph-fw"
#: where the firmware that speaks this version lives (named when a board speaks another one)
FIRMWARE_DIR = "firmware/flowgraph_fw"
BAUDRATE = 115200
MAX_LINE = 63          # bytes, including the "\n"
RX_BUFFER = 64         # the board's receive buffer: the host's character-counting budget
AXES = 3
SEQ_MOD = 10000        # sequence numbers are 0..9999
INT32_MIN, INT32_MAX = -2**31, 2**31 - 1   # every number on the wire (the firmware's int32_t)

(ERR_CHECKSUM, ERR_UNKNOWN, ERR_ARGS, ERR_TOO_LONG, ERR_NO_HANDSHAKE, ERR_ESTOP, ERR_VERSION, ERR_MOVING,
 ERR_POSITIONS_UNKNOWN) = range(1, 10)
ERROR_CODES = {
    ERR_CHECKSUM: "checksum missing or wrong (or a byte no line may carry)",
    ERR_UNKNOWN: "unknown command letter",
    ERR_ARGS: "wrong number of arguments or a malformed number (numbers are int32)",
    ERR_TOO_LONG: "line too long (more than 63 bytes)",
    ERR_NO_HANDSHAKE: "no handshake yet (send H first)",
    ERR_ESTOP: "emergency stop is latched (send X to clear)",
    ERR_VERSION: "protocol version mismatch",
    ERR_MOVING: "the axes are moving (allowed only at rest)",
    ERR_POSITIONS_UNKNOWN: "positions unknown since the board started (send A or Z first)",
}

FLAG_MOVING, FLAG_WATCHDOG, FLAG_ESTOP, FLAG_CLAMPED, FLAG_POSITIONS_KNOWN = 1, 2, 4, 8, 16
#: the thermometer's last read failed (or none yet): the temperature reported is the last good one
FLAG_THERMOMETER_FAULT = 32

# letter -> allowed argument counts
ARGUMENTS = {"H": (1,), "T": (AXES,), "S": (0,), "R": (1,), "W": (1,), "L": (5,), "Z": (0,), "A": (AXES,),
             "P": (0,), "X": (0,)}

_INT = re.compile(rb"-?[0-9]+")     # what the firmware's parse_long takes (no "+", no "_", ASCII digits)
_SEQ = re.compile(rb"[0-9]{1,4}")


class ProtocolError(ValueError):
    """A line that does not follow the protocol (callers count it and drop the line)."""


class ChecksumError(ProtocolError):
    """The checksum of a line is missing or wrong, or the line carries a byte no line may carry."""


class MalformedLine(ProtocolError):
    """The checksum is right but the line's content is not a known message."""


class CommandError(ProtocolError):
    """Board side: a command to be answered with ``err <seq> <code>`` (``seq`` None: ``err -``).

    ``legacy`` is true for a version 1 handshake (answered in version 1 framing, so that an old
    host reports a version mismatch rather than retrying checksum errors).
    """

    def __init__(self, code: int, seq: int | None = None, message: str = "", legacy: bool = False):
        super().__init__(message or ERROR_CODES.get(code, f"error {code}"))
        self.code, self.seq, self.legacy = code, seq, legacy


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
    """``# flowgraph-fw <fw version> <protocol version> <axes> <boot id>``, printed once after reset.

    ``boot_id`` is None in a version 1 banner (which had none).
    """

    firmware: str
    version: str
    protocol: int
    axes: int
    boot_id: int | None = None


Message = Union[Reply, Report, Status, Event, Banner]


def _crc8_table(poly: int = 0x07) -> bytes:
    table = bytearray(256)
    for i in range(256):
        c = i
        for _ in range(8):
            c = ((c << 1) ^ poly) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table[i] = c
    return bytes(table)


_CRC8 = _crc8_table()


def crc8(data: bytes) -> int:
    """CRC-8 of ``data``: polynomial 0x07, initial 0x00, MSB first, no final XOR (CRC-8/SMBUS).

    >>> f"{crc8(b'123456789'):02X}"      # the catalogue's check value
    'F4'
    >>> crc8(b"ok 2") != crc8(b"ok\\x00 2")    # XOR cannot tell these apart
    True
    """
    c = 0
    table = _CRC8
    for b in data:
        c = table[c ^ b]
    return c


def xor8(data: bytes) -> int:
    """XOR of all bytes of ``data``: the version 1 checksum.

    >>> f"{xor8(b'ok 2'):02X}", xor8(b"ok 2") == xor8(b"ok\\x00 2")
    ('16', True)
    """
    c = 0
    for b in data:
        c ^= b
    return c


def checksum(body: bytes, version: int = PROTOCOL_VERSION) -> int:
    """The check value of a body: CRC-8 (version 2), XOR (version 1)."""
    return xor8(body) if version == LEGACY_VERSION else crc8(body)


def frame(body: str | bytes, version: int = PROTOCOL_VERSION) -> bytes:
    """``body`` as a framed line: ``body*XX\\n``.

    >>> frame("e watchdog")
    b'e watchdog*92\\n'
    >>> frame("e watchdog", version=1)
    b'e watchdog*40\\n'
    """
    raw = body.encode("ascii") if isinstance(body, str) else bytes(body)
    return raw + b"*%02X\n" % checksum(raw, version)


def command(seq: int, letter: str, *args: int, version: int = PROTOCOL_VERSION) -> bytes:
    """A framed host command ``<seq> <letter> [args]``.

    Raises
    ------
    ValueError
        If ``seq`` is outside 0..9999, an argument is not an integer in the int32 range, or the
        line is too long.  Nothing that cannot be sent is ever built.
    """
    if not 0 <= seq < SEQ_MOD:
        raise ValueError(f"sequence number {seq} outside 0..{SEQ_MOD - 1}")
    values = []
    for a in args:
        v = int(a)
        if v != a:
            raise ValueError(f"command {letter}: argument {a!r} is not an integer")
        if not INT32_MIN <= v <= INT32_MAX:
            raise ValueError(f"command {letter}: argument {v} outside the protocol's int32 range "
                             f"{INT32_MIN}..{INT32_MAX}")
        values.append(str(v))
    line = frame(" ".join([str(seq), letter] + values), version)
    if len(line) > MAX_LINE:
        raise ValueError(f"command line of {len(line)} bytes is longer than {MAX_LINE}: {line!r}")
    return line


def _printable(body: bytes) -> bool:
    return all(0x20 <= b <= 0x7E for b in body)


def _split_checked(line: bytes | str, version: int = PROTOCOL_VERSION) -> str:
    """The body of a line after checking its checksum (``\\r`` and ``\\n`` at the end ignored)."""
    raw = line.encode("latin-1") if isinstance(line, str) else bytes(line)
    raw = raw.rstrip(b"\r\n")
    star = raw.rfind(b"*")
    text = raw.decode("latin-1")
    if star < 0 or len(raw) - star != 3:
        raise ChecksumError(f"no checksum (expected '<body>*XX'): {text!r}")
    body, given = raw[:star], raw[star + 1:]
    if not re.fullmatch(rb"[0-9A-Fa-f]{2}", given):
        raise ChecksumError(f"checksum {given.decode('latin-1')!r} is not two hex digits: {text!r}")
    want = int(given, 16)
    got = checksum(body, version)
    if got != want:
        raise ChecksumError(f"checksum mismatch: line says {want:02X}, body gives {got:02X}: {text!r}")
    if not _printable(body):
        # the CRC misses about 1 in 128 inserted NULs; no sender ever puts one in a line
        raise ChecksumError(f"a byte outside printable ASCII in {text!r} (a transmission fault)")
    return body.decode("ascii")


def _int(field: str) -> int:
    """One wire number: an optional '-', ASCII digits, within int32 (else ValueError)."""
    raw = field.encode("ascii")
    if not _INT.fullmatch(raw):
        raise ValueError(field)
    v = int(raw)
    if not INT32_MIN <= v <= INT32_MAX:
        raise ValueError(field)
    return v


def _ints(fields: list[str], n: int, what: str, text: str) -> tuple[int, ...]:
    if len(fields) != n:
        raise MalformedLine(f"{what} needs {n} numbers, got {len(fields)}: {text!r}")
    try:
        return tuple(_int(f) for f in fields)
    except ValueError:
        raise MalformedLine(f"{what} has a malformed number: {text!r}") from None


def parse_line(line: bytes | str, version: int = PROTOCOL_VERSION) -> Message:
    """Parse one board line (host side); ``version=1`` reads version 1 framing (to recognise old boards).

    Raises
    ------
    ChecksumError
        The checksum is missing or wrong.
    MalformedLine
        The checksum is right but the content is not a protocol message.
    """
    body = _split_checked(line, version)
    fields = body.split(" ")
    head = fields[0]
    if head in ("ok", "err"):
        if len(fields) < 2:
            raise MalformedLine(f"reply without a sequence number: {body!r}")
        if fields[1] == "-" and head == "err":
            seq = None
        elif _SEQ.fullmatch(fields[1].encode("ascii")):
            seq = int(fields[1])
        else:
            raise MalformedLine(f"bad sequence number in {body!r}")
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
        if version == LEGACY_VERSION:
            if len(fields) != 5:
                raise MalformedLine(f"banner needs '# <name> <version> <protocol> <axes>': {body!r}")
            proto, axes = _ints(fields[3:], 2, "banner", body)
            return Banner(fields[1], fields[2], proto, axes)
        if len(fields) != 6:
            raise MalformedLine(f"banner needs '# <name> <version> <protocol> <axes> <boot id>': {body!r}")
        proto, axes, boot = _ints(fields[3:], 3, "banner", body)
        return Banner(fields[1], fields[2], proto, axes, boot)
    raise MalformedLine(f"unknown line type {head!r}: {body!r}")


def _seq_of(text: str) -> int | None:
    first = text.split(" ", 1)[0].split("*", 1)[0]
    if _SEQ.fullmatch(first.encode("latin-1")):
        return int(first)
    return None


def _legacy_handshake(raw: bytes) -> CommandError | None:
    """A version 1 host's ``<seq> H <n>`` (XOR-framed), as the error to answer it with; else None."""
    try:
        body = _split_checked(raw, LEGACY_VERSION)
    except ProtocolError:
        return None
    fields = body.split(" ")
    if len(fields) == 3 and fields[1] == "H" and _seq_of(body) is not None:
        return CommandError(ERR_VERSION, _seq_of(body), "a version 1 host: protocol version mismatch", legacy=True)
    return None


def parse_command(line: bytes, version: int = PROTOCOL_VERSION) -> tuple[int, str, tuple[int, ...]]:
    """Parse one host command line (board side) into ``(seq, letter, args)``.

    ``version`` is the framing the board speaks (1: XOR, for a mock of an old board).

    Numbers are int32 as on the firmware (a larger one is ``err <seq> 3``); a byte outside
    printable ASCII in the line is a checksum error (``err <seq> 1``).

    Raises
    ------
    CommandError
        With the protocol error code: 1 checksum, 2 unknown letter, 3 arguments, 4 too long, and
        7 for a version 1 handshake (``legacy``: to be answered in version 1 framing).

    >>> parse_command(b"7 T 1 2 3*AC\\n")
    (7, 'T', (1, 2, 3))
    >>> parse_command(b"7 Q*E9\\n")
    Traceback (most recent call last):
    ...
    flowgraph_nodes.live.protocol.CommandError: unknown command letter
    """
    raw = bytes(line).rstrip(b"\n").rstrip(b"\r")
    text = raw.decode("latin-1")
    if len(raw) + 1 > MAX_LINE:
        raise CommandError(ERR_TOO_LONG, _seq_of(text))
    try:
        body = _split_checked(raw, version)
    except ProtocolError:
        legacy = _legacy_handshake(raw) if version != LEGACY_VERSION and _printable(raw) else None
        if legacy is not None:
            raise legacy from None
        raise CommandError(ERR_CHECKSUM, _seq_of(text)) from None
    fields = body.split(" ")
    seq = _seq_of(body)
    if seq is None or len(fields) < 2:
        raise CommandError(ERR_ARGS, seq, f"no sequence number and letter in {body!r}")
    letter, rest = fields[1], fields[2:]
    if len(letter) != 1:
        raise CommandError(ERR_ARGS, seq)
    if letter not in ARGUMENTS:
        raise CommandError(ERR_UNKNOWN, seq)
    if len(rest) not in ARGUMENTS[letter]:
        raise CommandError(ERR_ARGS, seq)
    try:
        args = tuple(_int(f) for f in rest)
    except ValueError:
        raise CommandError(ERR_ARGS, seq) from None
    return seq, letter, args


def ok_line(seq: int, *values: object, version: int = PROTOCOL_VERSION) -> bytes:
    """Board side: a framed ``ok <seq> [values]`` line."""
    return frame(" ".join(["ok", str(seq)] + [str(v) for v in values]), version)


def err_line(seq: int | None, code: int, version: int = PROTOCOL_VERSION) -> bytes:
    """Board side: a framed ``err <seq> <code>`` line (``err - <code>`` without a seq)."""
    return frame(f"err {'-' if seq is None else seq} {code}", version)


class LineSplitter:
    """Host side: the bytes read from the port, as they come, cut into lines.

    A line loses its ``\\r\\n`` and any noise before its first printable byte (a bootloader's
    bytes, garbage on the wire); empty lines are dropped.  Bytes without a newline for longer
    than ``limit`` are noise too: they are discarded and counted in :attr:`overflows`.

    >>> lines = LineSplitter()
    >>> lines.feed(b"\\x00\\xffok 1*97\\r\\nok")
    [b'ok 1*97']
    >>> lines.feed(b" 2*9E\\n")
    [b'ok 2*9E']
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
