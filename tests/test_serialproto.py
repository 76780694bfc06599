"""The serial protocol's framing and parsing (flowgraph_nodes.live.protocol), both directions."""
from __future__ import annotations

import pytest

from flowgraph_nodes.live import protocol as sp


def test_frame_and_checksum_round_trip():
    line = sp.command(42, "T", 1, -2, 3)
    body, _, tail = line.partition(b"*")
    assert line.endswith(b"\n") and int(tail[:2], 16) == sp.checksum(body) == sp.crc8(body)
    assert sp.parse_command(line) == (42, "T", (1, -2, 3))


def test_crc8_is_the_catalogue_one():
    """CRC-8/SMBUS: poly 0x07, init 0x00, not reflected, no final XOR; check value of "123456789" is F4."""
    assert sp.crc8(b"123456789") == 0xF4 and sp.crc8(b"") == 0
    assert sp.xor8(b"123456789") == 0x31 and sp.checksum(b"ab", 1) == sp.xor8(b"ab")


def test_command_rejects_bad_seq_long_lines_and_numbers_beyond_int32():
    with pytest.raises(ValueError, match="0..9999"):
        sp.command(10000, "P")
    with pytest.raises(ValueError, match="int32"):
        sp.command(1, "T", 10**20, 10**20, 10**20)
    with pytest.raises(ValueError, match="int32"):
        sp.command(1, "T", 2**31, 0, 0)
    assert sp.command(1, "T", 2**31 - 1, -2**31, 0)        # the extremes fit a line
    with pytest.raises(ValueError, match="longer than 63"):
        sp.command(1, "L", -2**31, -2**31, -2**31, -2**31, -2**31)


@pytest.mark.parametrize("line, expected", [
    (sp.ok_line(3, 0), sp.Reply(3, True, None, ("0",))),
    (sp.ok_line(1, "flowgraph-fw", "2.0.0", 2, 3, 417, 0),
     sp.Reply(1, True, None, ("flowgraph-fw", "2.0.0", "2", "3", "417", "0"))),
    (sp.err_line(5, 1), sp.Reply(5, False, 1)),
    (sp.err_line(None, 1), sp.Reply(None, False, 1)),
    (sp.frame("r 1234 12 -6 240 305 2150 1"), sp.Report(1234, (12, -6, 240), 305, 2150, 1)),
    (sp.frame("s 1240 15 -8 300 100 -50 2000 1"), sp.Status(1240, (15, -8, 300), (100, -50, 2000), 1)),
    (sp.frame("e watchdog"), sp.Event("watchdog")),
    (sp.frame("# flowgraph-fw 2.0.0 2 3 417"), sp.Banner("flowgraph-fw", "2.0.0", 2, 3, 417)),
    (sp.frame("ok 7").rstrip(b"\n") + b"\r\n", sp.Reply(7, True)),
])
def test_parse_line(line, expected):
    assert sp.parse_line(line) == expected


@pytest.mark.parametrize("line, error", [
    (b"ok 3 0", sp.ChecksumError),                 # no checksum
    (b"ok 3 0*00", sp.ChecksumError),              # wrong checksum
    (b"ok 3 0*G1", sp.ChecksumError),              # not hex
    (sp.frame("r 1 2 3"), sp.MalformedLine),       # too few fields
    (sp.frame("r 1 2 3 4 5 x 7"), sp.MalformedLine),
    (sp.frame("zz top"), sp.MalformedLine),
    (sp.frame("ok x"), sp.MalformedLine),
    (sp.frame("e"), sp.MalformedLine),
    (b"\xff\xfe*00", sp.ChecksumError),
    (sp.frame("r 1 2 3 4 5 99999999999 7"), sp.MalformedLine),     # beyond int32
    (sp.frame("r 1 2 3 4 5 +6 7"), sp.MalformedLine),              # the firmware writes no '+'
    (sp.frame("# flowgraph-fw 1.0.0 1 3"), sp.MalformedLine),      # a version 1 banner has no boot id
    (sp.frame("# flowgraph-fw 1.0.0 1 3", version=1), sp.ChecksumError),
    (sp.frame(b"ok 3 \x000"), sp.ChecksumError),                  # a NUL the CRC missed: still refused
])
def test_malformed_lines_raise_protocol_errors(line, error):
    with pytest.raises(error):
        sp.parse_line(line)
    assert issubclass(error, sp.ProtocolError)


@pytest.mark.parametrize("line, code, seq", [
    (b"4 T 1 2 3*00\n", sp.ERR_CHECKSUM, 4),
    (b"garbage\n", sp.ERR_CHECKSUM, None),
    (sp.frame("5 Q"), sp.ERR_UNKNOWN, 5),
    (sp.frame("6 T 1 2"), sp.ERR_ARGS, 6),
    (sp.frame("6 T 1 2 x"), sp.ERR_ARGS, 6),
    (sp.frame("T 1 2 3"), sp.ERR_ARGS, None),
    (b"9 T " + b"1" * 70 + b"*00\n", sp.ERR_TOO_LONG, 9),
    (sp.frame("6 T 2147483648 0 0"), sp.ERR_ARGS, 6),              # beyond int32: as the firmware
    (sp.frame("6 T 1 2 +3"), sp.ERR_ARGS, 6),
    (sp.frame("6 TT 1 2 3"), sp.ERR_ARGS, 6),
    (sp.frame("12345 P"), sp.ERR_ARGS, None),                      # a seq has at most 4 digits
    (sp.frame("4 T 1 2 3", version=1), sp.ERR_CHECKSUM, 4),        # version 1 framing
])
def test_board_side_errors(line, code, seq):
    with pytest.raises(sp.CommandError) as info:
        sp.parse_command(line)
    assert (info.value.code, info.value.seq) == (code, seq)


def test_a_version_1_handshake_is_answered_as_a_version_mismatch_in_its_framing():
    with pytest.raises(sp.CommandError) as info:
        sp.parse_command(sp.frame("3 H 1", version=1))
    assert (info.value.code, info.value.seq, info.value.legacy) == (sp.ERR_VERSION, 3, True)
    # a board of version 1 (mock) reads version 1 framing
    assert sp.parse_command(sp.frame("3 H 1", version=1), version=1) == (3, "H", (1,))


def test_error_table_matches_the_protocol():
    assert sorted(sp.ERROR_CODES) == list(range(1, 10))
    assert sp.PROTOCOL_VERSION == 2 and sp.MAX_LINE == 63 and sp.RX_BUFFER == 64
    assert (sp.ERR_MOVING, sp.ERR_POSITIONS_UNKNOWN, sp.FLAG_POSITIONS_KNOWN) == (8, 9, 16)


# -- what the checksum catches (issue 13: XOR is blind to a 0x00 byte) ------------------------------
def _corpus(n=150, seed=13):
    """Lines both ways, as a session sends them: targets, restores, limits, replies, reports, status lines."""
    import random
    rng = random.Random(seed)

    def num():
        return rng.choice([rng.randint(-9, 9), rng.randint(-999, 999), rng.randint(-20000, 20000)])
    lines = []
    for _ in range(n):
        seq = rng.randint(0, 9999)
        lines += [sp.command(seq, "T", num(), num(), num()), sp.command(seq, "A", num(), num(), num()),
                  sp.command(seq, "L", rng.randint(0, 2), -rng.randint(0, 20000), rng.randint(0, 20000), 4000, 20000),
                  sp.command(seq, "W", rng.choice([0, 100, 1000])), sp.command(seq, "P"),
                  sp.ok_line(seq, rng.randint(0, 7), num(), num(), num()), sp.err_line(seq, rng.randint(1, 9)),
                  sp.frame(f"r {rng.randint(0, 2**31 - 1)} {num()} {num()} {num()} {rng.randint(0, 800)} "
                           f"{rng.randint(0, 5000)} {rng.randint(0, 31)}"),
                  sp.frame(f"s {rng.randint(0, 2**31 - 1)} {num()} {num()} {num()} {num()} {num()} {num()} 17")]
    return lines


def _body(line):
    return line.rstrip(b"\n").rsplit(b"*", 1)[0]


def test_xor_cannot_see_an_inserted_nul_and_the_crc_almost_always_does():
    total = xor_blind = crc_blind = 0
    for line in _corpus():
        body = _body(line)
        for i in range(1, len(body) + 1):      # at 0 it is noise before a line: every receiver drops it
            faulted = body[:i] + b"\x00" + body[i:]
            total += 1
            xor_blind += sp.xor8(faulted) == sp.xor8(body)
            crc_blind += sp.crc8(faulted) == sp.crc8(body)
    assert xor_blind == total                  # the version 1 checksum: blind, always
    assert crc_blind / total < 0.03            # CRC-8: about 1 in 60 here (1 in 128 for random prefixes)


def test_a_lost_nul_changes_the_crc_not_the_xor():
    import random
    rng = random.Random(7)
    total = xor_blind = crc_blind = 0
    for _ in range(3000):
        # (a NUL first is noise before a line, dropped by every receiver: with init 0 a CRC cannot see it)
        data = bytearray(rng.randbytes(rng.randint(4, 40)).replace(b"\x00", b"\x01"))
        i = rng.randrange(1, len(data))
        data[i] = 0
        lost = bytes(data[:i] + data[i + 1:])
        total += 1
        xor_blind += sp.xor8(lost) == sp.xor8(bytes(data))
        crc_blind += sp.crc8(lost) == sp.crc8(bytes(data))
    assert xor_blind == total and crc_blind / total < 0.03


def test_no_line_with_an_inserted_nul_is_taken_for_another_message():
    """The CRC catches most; a NUL in a body is refused anyway (no sender puts one there)."""
    faults = 0
    for line in _corpus():
        board_line = not line[:1].isdigit()
        for i in range(1, len(line)):
            faulted = line[:i] + b"\x00" + line[i:]
            faults += 1
            with pytest.raises(sp.ProtocolError):
                sp.parse_line(faulted) if board_line else sp.parse_command(faulted)
    assert faults > 5000


def test_a_lost_byte_rarely_passes_the_crc():
    """The CRC-8's limit (PROTOCOL.md): a lost byte shifts the line, caught but about 1 in 256 times; the
    board's echo of every command's arguments (and two agreeing status lines for a restore) cover those."""
    passed = total = 0
    for line in _corpus():
        parse = sp.parse_command if line[:1].isdigit() else sp.parse_line
        original = parse(line)
        for i in range(len(line) - 1):
            total += 1
            try:
                passed += parse(line[:i] + line[i + 1:]) != original
            except sp.ProtocolError:
                pass
    assert passed / total < 0.006, (passed, total)
