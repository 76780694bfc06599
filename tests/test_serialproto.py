"""The serial protocol's framing and parsing (flowgraph_nodes.live.protocol), both directions."""
from __future__ import annotations

import pytest

from flowgraph_nodes.live import protocol as sp


def test_frame_and_checksum_round_trip():
    line = sp.command(42, "T", 1, -2, 3)
    body, _, tail = line.partition(b"*")
    assert line.endswith(b"\n") and int(tail[:2], 16) == sp.checksum(body)
    assert sp.parse_command(line) == (42, "T", (1, -2, 3))


def test_command_rejects_bad_seq_and_long_lines():
    with pytest.raises(ValueError, match="0..9999"):
        sp.command(10000, "P")
    with pytest.raises(ValueError, match="longer than 63"):
        sp.command(1, "T", 10**20, 10**20, 10**20)


@pytest.mark.parametrize("line, expected", [
    (sp.ok_line(3, 0), sp.Reply(3, True, None, ("0",))),
    (sp.ok_line(1, "flowgraph-fw", "1.0.0", 1, 3), sp.Reply(1, True, None, ("flowgraph-fw", "1.0.0", "1", "3"))),
    (sp.err_line(5, 1), sp.Reply(5, False, 1)),
    (sp.err_line(None, 1), sp.Reply(None, False, 1)),
    (sp.frame("r 1234 12 -6 240 305 2150 1"), sp.Report(1234, (12, -6, 240), 305, 2150, 1)),
    (sp.frame("s 1240 15 -8 300 100 -50 2000 1"), sp.Status(1240, (15, -8, 300), (100, -50, 2000), 1)),
    (sp.frame("e watchdog"), sp.Event("watchdog")),
    (sp.frame("# flowgraph-fw 1.0.0 1 3"), sp.Banner("flowgraph-fw", "1.0.0", 1, 3)),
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
])
def test_board_side_errors(line, code, seq):
    with pytest.raises(sp.CommandError) as info:
        sp.parse_command(line)
    assert (info.value.code, info.value.seq) == (code, seq)


def test_error_table_matches_the_protocol():
    assert sorted(sp.ERROR_CODES) == list(range(1, 8))
    assert sp.PROTOCOL_VERSION == 1 and sp.MAX_LINE == 63 and sp.RX_BUFFER == 64
