"""The real firmware (firmware/flowgraph_fw) in the simavr harness (firmware/sim), over its pty.

Needs the AVR toolchain and simavr (Debian: arduino-core-avr arduino-builder simavr libsimavr-dev);
skipped with the reason when they are missing. CI installs them, so these run there.  No fixed
sleeps: every wait polls for a condition with a generous deadline.
"""
from __future__ import annotations

import time

import pytest

from flowgraph_firmware.sim import fgsim

serial = pytest.importorskip("serial", reason="pyserial is not installed")

pytestmark = [pytest.mark.slow, pytest.mark.emulator]

DEADLINE = 20.0  # seconds: generous, a loaded CI machine may run the emulator behind real time


# ---- a minimal host for the protocol (independent of flowgraph_nodes.live.protocol on purpose) ------
def checksum(body: str | bytes) -> int:
    """CRC-8: polynomial 0x07, initial 0, MSB first (PROTOCOL.md, version 2), bit by bit as the firmware."""
    c = 0
    for b in body.encode() if isinstance(body, str) else body:
        c ^= b
        for _ in range(8):
            c = ((c << 1) ^ 0x07) & 0xFF if c & 0x80 else (c << 1) & 0xFF
    return c


def xor(body: str) -> int:
    """The version 1 checksum."""
    x = 0
    for b in body.encode():
        x ^= b
    return x


def frame(body: str) -> bytes:
    return f"{body}*{checksum(body):02X}\n".encode()


def frame_v1(body: str) -> bytes:
    return f"{body}*{xor(body):02X}\n".encode()


def unframe(line: bytes) -> str:
    text = line.decode().rstrip("\n")
    body, star, xx = text.rpartition("*")
    if star and int(xx, 16) != checksum(body) and int(xx, 16) == xor(body):
        return "v1 " + body                  # version 1 framing (the answer to a version 1 host)
    assert star and int(xx, 16) == checksum(body), f"bad checksum from the board: {line!r}"
    return body


def sharp_mm(mv: float) -> int:
    v = mv / 1000.0
    return 0 if not 0.4 <= v <= 3.1 else round(10 * 27.86 * v ** -1.15)


from polling import wait_until as _wait_until  # noqa: E402


def wait_until(predicate, timeout=DEADLINE, what="condition"):
    return _wait_until(predicate, timeout, what, interval=0.01)

class Host:
    """Send commands, collect every line the board prints."""

    def __init__(self, port):
        self.port = port
        self.seq = 0
        self.lines: list[str] = []  # bodies (checksums verified) not yet consumed

    def _pump(self, timeout=0.05):
        self.port.timeout = timeout
        raw = self.port.readline()
        if raw:
            assert raw.endswith(b"\n"), f"partial line {raw!r}"
            self.lines.append(unframe(raw))
        return raw

    def expect(self, predicate, timeout=DEADLINE, what="line"):
        """Consume and return the first collected line for which predicate(fields) holds."""
        deadline = time.monotonic() + timeout
        while True:
            for i, body in enumerate(self.lines):
                if predicate(body.split()):
                    del self.lines[i]
                    return body.split()
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out waiting for {what}; saw {self.lines[-10:]}")
            self._pump()

    def send_raw(self, data: bytes):
        self.port.write(data)

    def command(self, letter: str, *args: int, seq=None) -> list[str]:
        """Send one command and return its reply's fields (``ok``/``err``, seq, values...)."""
        if seq is None:
            self.seq = (self.seq + 1) % 10000
            seq = self.seq
        self.send_raw(frame(" ".join([str(seq), letter, *map(str, args)])))
        return self.reply(seq)

    def reply(self, seq):
        return self.expect(lambda f: f[0] in ("ok", "err") and f[1] == str(seq), what=f"reply to {seq}")

    def status(self) -> dict:
        self.send_raw(b"?")
        f = self.expect(lambda f: f[0] == "s", what="status")
        v = list(map(int, f[1:]))
        return {"ms": v[0], "pos": tuple(v[1:4]), "target": tuple(v[4:7]), "flags": v[7]}

    def wait_at_rest(self):
        return wait_until(lambda: (lambda s: s if not s["flags"] & 1 else None)(self.status()),
                          what="axes at rest")


@pytest.fixture
def board():
    reason = fgsim.missing()
    if reason:
        pytest.skip(f"emulated board unavailable: {reason}")
    with fgsim.EmulatedBoard() as sim:
        yield sim


@pytest.fixture
def host(board):
    port = serial.serial_for_url(board.pty, baudrate=115200, timeout=1)
    h = Host(port)
    banner = h.expect(lambda f: f[0] == "#", timeout=5, what="banner")
    assert banner[:5] == ["#", "flowgraph-fw", "2.0.0", "2", "3"] and banner[5].isdigit()
    h.boot_id = int(banner[5])
    try:
        yield h
    finally:
        port.close()


@pytest.fixture
def ready(host):
    """Handshaken, and the positions declared zero (Z): targets are accepted."""
    assert host.command("H", 2) == ["ok", "1", "flowgraph-fw", "2.0.0", "2", "3", str(host.boot_id), "0"]
    assert host.command("Z") == ["ok", "2"]
    return host


# ---- tests -------------------------------------------------------------------------------------------
def test_handshake_required(host):
    assert host.command("P") == ["err", "1", "5"]
    assert host.command("H", 2)[0] == "ok"
    assert host.command("P") == ["ok", "3"]


def test_version_mismatch_refused(host):
    assert host.command("H", 3) == ["err", "1", "7"]
    assert host.command("T", 1, 2, 3) == ["err", "2", "5"]  # still no handshake
    # a version 1 host (XOR checksums) gets its err 7 in its own framing, so that it reports the mismatch
    host.send_raw(frame_v1("3 H 1"))
    assert host.expect(lambda f: f[:3] == ["v1", "err", "3"]) == ["v1", "err", "3", "7"]
    host.send_raw(frame_v1("4 P"))                          # any other version 1 line: a checksum error
    assert host.reply(4) == ["err", "4", "1"]


def test_targets_refused_until_the_positions_are_known(host, board):
    """After a start the step counters say 0 but nobody knows where the axes are: no T until A or Z."""
    assert host.command("H", 2)[-1] == "0"                  # positions unknown
    assert host.command("T", 100, 0, 0) == ["err", "2", "9"]
    assert not host.status()["flags"] & 16
    assert host.command("A", 500, -300, 7) == ["ok", "3", "500", "-300", "7"]   # set (at rest), echoed
    s = host.status()
    assert s["flags"] & 16 and s["pos"] == s["target"] == (500, -300, 7)
    assert board.steps() == (0, 0, 0)                        # declaring positions moves nothing
    assert host.command("T", 600, -300, 7) == ["ok", "4", "0", "600", "-300", "7"]
    host.wait_at_rest()
    assert board.steps() == (100, 0, 0)


def test_set_positions_only_at_rest(ready, board):
    ready.command("T", 5000, 0, 0)
    assert ready.command("A", 1, 2, 3)[2] == "8"             # moving: refused
    ready.wait_at_rest()
    assert ready.command("A", 1, 2, 3)[0] == "ok"
    assert ready.status()["pos"] == (1, 2, 3)
    assert ready.command("A", 1, 2)[2] == "3"


def test_a_reset_forgets_the_positions_and_changes_the_boot_id(ready, board):
    ready.command("T", 800, -400, 200)
    ready.wait_at_rest()
    board.reset()                                            # as the DTR line of a re-opened Uno does
    banner = ready.expect(lambda f: f[0] == "#", what="the banner after the reset")
    assert int(banner[5]) == ready.boot_id + 1               # a counter in EEPROM
    assert ready.command("T", 800, -400, 200)[2] == "5"      # a new session: no handshake yet
    assert ready.command("H", 2)[-2:] == [banner[5], "0"]    # ... and positions unknown
    s = ready.status()
    assert s["pos"] == (0, 0, 0) and not s["flags"] & 16
    assert ready.command("T", 800, -400, 200)[2] == "9"      # the re-sent absolute target is refused
    assert board.steps() == (800, -400, 200)                 # the axes never moved again
    assert ready.command("A", 800, -400, 200)[0] == "ok"     # restored by the host
    assert ready.command("T", 800, -400, 200)[3:] == ["800", "-400", "200"]
    time.sleep(0.1)
    assert board.steps() == (800, -400, 200)


def test_numbers_beyond_int32_are_refused_and_within_it_clamped(ready, board):
    assert ready.command("T", 2**31, 0, 0)[2] == "3"
    assert ready.command("T", 0, -2**31 - 1, 0)[2] == "3"
    ok = ready.command("T", 2**31 - 1, -2**31, 0)            # the extremes parse, and are clamped to travel
    assert ok[0] == "ok" and ok[2:] == ["3", "20000", "-20000", "0"]
    ready.command("S")


def test_nul_and_other_bytes_no_line_carries_are_refused(ready):
    body = "30 P"
    good = frame(body)
    for i in range(1, len(body) + 4):                        # a NUL anywhere after the first byte
        ready.send_raw(good[:i] + b"\x00" + good[i:])
        assert ready.reply(30) == ["err", "30", "1"], i
    ready.send_raw(b"31 P\x7f" + frame("31 P")[4:])          # DEL inside a line
    assert ready.reply(31) == ["err", "31", "1"]
    ready.send_raw(b"\x00\x00" + frame("32 P"))              # before a line: noise, dropped
    assert ready.reply(32) == ["ok", "32"]


def test_a_lost_nul_is_caught_by_the_crc_where_xor_was_blind(ready):
    """A sender's line checked with a NUL in it arrives without it: the same XOR, another CRC."""
    body = "33 W 1000"
    for i in range(1, len(body)):
        sent = body[:i] + "\x00" + body[i:]
        assert xor(sent) == xor(body) and checksum(sent) != checksum(body)
        ready.send_raw(f"{body}*{checksum(sent):02X}\n".encode())
        assert ready.reply(33) == ["err", "33", "1"], i
    assert ready.command("P")[0] == "ok"


def test_target_reached_and_steps_counted(ready, board):
    assert ready.command("T", 1000, -500, 300) == ["ok", "3", "0", "1000", "-500", "300"]
    s = ready.wait_at_rest()
    assert s["pos"] == s["target"] == (1000, -500, 300)
    assert board.steps() == (1000, -500, 300)


def test_retarget_mid_move(ready, board):
    ready.command("T", 4000, 4000, 0)
    wait_until(lambda: ready.status()["pos"][0] > 500, what="axis 0 under way")
    ready.command("T", -700, 1200, 50)  # latest target wins, axis 0 reverses through zero velocity
    s = ready.wait_at_rest()
    assert s["pos"] == (-700, 1200, 50)
    assert board.steps() == (-700, 1200, 50)


def test_clamping(ready, board):
    for axis in range(3):
        assert ready.command("L", axis, -300, 300, 8000, 50000)[0] == "ok"
    ok = ready.command("T", 2000, 50, -5000)
    assert ok[0] == "ok" and int(ok[2]) == 0b101 and ok[3:] == ["300", "50", "-300"]
    s = ready.wait_at_rest()
    assert s["target"] == (300, 50, -300)
    assert board.steps() == (300, 50, -300)
    assert ready.command("T", 10, 20, 30)[2] == "0"


def test_bad_lines_survived(ready):
    ready.send_raw(b"5 P*00\n")
    assert ready.reply(5) == ["err", "5", "1"]
    ready.send_raw(b"6 P\n")  # checksum missing
    assert ready.reply(6) == ["err", "6", "1"]
    ready.send_raw(b"\x00\xff\x13\x80junk\n")  # garbage, then an unframed line
    assert ready.expect(lambda f: f[:2] == ["err", "-"]) == ["err", "-", "1"]
    ready.send_raw(frame("7 " + "P" * 70))  # too long
    assert ready.reply(7) == ["err", "7", "4"]
    ready.send_raw(frame("8 Q"))
    assert ready.reply(8) == ["err", "8", "2"]
    ready.send_raw(frame("9 T 1 2"))
    assert ready.reply(9) == ["err", "9", "3"]
    ready.send_raw(frame("10 T 1 2 x"))
    assert ready.reply(10) == ["err", "10", "3"]
    assert ready.command("P")[0] == "ok"
    assert ready.command("T", 5, 6, 7)[0] == "ok"
    assert ready.wait_at_rest()["pos"] == (5, 6, 7)


def test_status_char_inside_a_line(ready):
    body = "40 P"
    ready.send_raw(body[:2].encode() + b"?" + body[2:].encode() + f"*{checksum(body):02X}\n".encode())
    assert ready.expect(lambda f: f[0] == "s")[0] == "s"
    assert ready.reply(40) == ["ok", "40"]


def test_emergency_stop(ready, board):
    ready.command("T", 20000, 0, 0)
    wait_until(lambda: ready.status()["pos"][0] > 200, what="axis 0 under way")
    ready.send_raw(b"!")
    ready.expect(lambda f: f == ["e", "estop"], what="e estop")
    s = ready.status()
    assert s["flags"] & 4 and not s["flags"] & 1
    assert s["pos"] == s["target"]
    assert board.steps() == s["pos"]
    assert ready.command("T", 0, 0, 0)[2] == "6"
    assert ready.command("X")[0] == "ok"
    assert ready.command("T", 0, 0, 0)[0] == "ok"
    assert ready.wait_at_rest()["pos"] == (0, 0, 0)
    assert board.steps() == (0, 0, 0)


def test_stop_decelerates_and_holds(ready, board):
    ready.command("T", 20000, -20000, 0)
    wait_until(lambda: ready.status()["pos"][0] > 1000, what="under way")
    assert ready.command("S")[0] == "ok"
    s = ready.wait_at_rest()
    assert s["pos"] == s["target"] and 1000 < s["pos"][0] < 20000
    assert board.steps() == s["pos"]


def test_zero_only_at_rest(ready, board):
    ready.command("T", 5000, 0, 0)
    assert ready.command("Z")[2] == "8"
    ready.wait_at_rest()
    assert ready.command("Z")[0] == "ok"
    assert ready.status()["pos"] == (0, 0, 0)
    assert board.steps() == (5000, 0, 0)  # the harness counts pulses, not the board's idea of zero


def test_watchdog_fires_after_silence_and_holds(ready, board):
    assert ready.command("W", 200)[0] == "ok"
    ready.command("T", 20000, 0, 0)  # five seconds away: the watchdog stops it long before
    ready.expect(lambda f: f == ["e", "watchdog"], what="e watchdog")  # host silent meanwhile
    s = ready.wait_at_rest()
    assert s["flags"] & 2
    assert 0 < s["pos"][0] < 20000 and s["pos"] == s["target"]
    held = board.steps()
    assert held == s["pos"]
    time.sleep(0.2)  # holding: nothing may move while we look again
    assert board.steps() == held
    assert ready.command("T", 0, 0, 0)[0] == "ok"
    assert not ready.status()["flags"] & 2  # cleared by the next T


@pytest.mark.parametrize("mv", [450, 800, 1250, 2000, 3000])
def test_report_distance_and_temperature(ready, board, mv):
    board.set_adc(0, mv)
    board.set_thermometer(25.3, 21.0)  # the MLX90614 on the I2C bus: object 25.3 degC, ambient 21 degC
    assert ready.command("R", 20)[0] == "ok"
    expected = sharp_mm(mv)
    # the 10-bit ADC quantises to ~4.9 mV: a step of 1.2 % of the distance at worst in this range;
    # the thermometer's word to 0.02 K: the object temperature within 0.01 degC (it is read every 50 ms)
    r = ready.expect(lambda f: f[0] == "r" and abs(int(f[5]) - expected) <= max(2, 0.02 * expected)
                     and abs(int(f[6]) - 2530) <= 1, what=f"report with distance ~{expected} mm and 25.30 degC")
    assert not int(r[7]) & 32                  # no thermometer fault
    assert ready.command("R", 0)[0] == "ok"


@pytest.mark.parametrize("mv", [200, 3300])
def test_report_out_of_range(ready, board, mv):
    board.set_adc(0, mv)
    ready.command("R", 10)
    ready.expect(lambda f: f[0] == "r" and f[5] == "0", what="out-of-range report")


def test_commands_with_arguments_echo_them(ready):
    """A line that lost a byte passes a CRC-8 about once in 256: the host compares the echo with what it sent."""
    assert ready.command("W", 800) == ["ok", "3", "800"]
    assert ready.command("R", 0) == ["ok", "4", "0"]
    assert ready.command("L", 2, -5000, 5000, 3000, 20000) == ["ok", "5", "2", "-5000", "5000", "3000", "20000"]
    assert ready.command("A", 0, 0, 0) == ["ok", "6", "0", "0", "0"]
    assert ready.command("P") == ["ok", "7"] and ready.command("S") == ["ok", "8"]


def test_reports_are_periodic(ready):
    ready.command("R", 20)
    first = ready.expect(lambda f: f[0] == "r")
    ms = [int(first[1])]
    for _ in range(5):
        ms.append(int(ready.expect(lambda f: f[0] == "r")[1]))
    gaps = [b - a for a, b in zip(ms, ms[1:])]
    assert all(19 <= g <= 21 for g in gaps), gaps  # the board's own clock: no wall-time flakiness


def test_runs_at_real_time(board):
    wait_until(lambda: board.clock_us() > 300_000, what="300 ms of emulated time")
    assert board.speed() < 1.2  # throttled: never faster than the wall clock
