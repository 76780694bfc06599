"""A pure-Python mock of the flowgraph board, speaking ``firmware/PROTOCOL.md`` over a pseudo-terminal.

Design: the board runs in a thread (:class:`MockBoard`, ``start()`` / ``stop()``) or as a command
(``flowgraph mock-board``, :func:`main`).  The host opens :attr:`MockBoard.path` (the pty's slave,
in raw mode) with pyserial exactly as it opens a real board, so one code path serves all.  This
module is the board: its pty, its protocol session and its command table; what it drives and
senses is elsewhere: the motors' motion profile in :mod:`.motion`, the arm, the obstacles and the
IR ray in :mod:`.world` (shared with the emulator's sensor feeder).

Model
-----
- **Resets, as an Uno's**: the MCU resets when a host opens the port (an Uno's DTR line pulses
  RESET), when it is re-plugged (power) and at :meth:`MockBoard.reset`.  A reset loses everything
  the MCU knew: the session (handshake, reports, watchdog), the travel limits, and the step
  counters, which restart at 0 with the positions *unknown* (``T`` is refused until ``A`` or
  ``Z``); the boot id (in the banner and the handshake) changes.  The motors themselves do not
  move: :attr:`MockBoard.physical_positions` (where the arm is, what the IR sensor sees from)
  stays, so a test sees a double move as the arm would.  While unplugged the board has no power:
  nothing moves.
- **Motors**: three :class:`~flowgraph_nodes.live.motion.Axis`, trapezoidal profiles clamped to
  the travel limits; defaults as in the protocol (-20000..20000 steps, 4000 steps/s, 20000
  steps/s^2).  ``S`` and the watchdog decelerate to rest and hold; ``!`` stops at once and
  latches until ``X``.  Numbers beyond int32 are refused (``err <seq> 3``), as the firmware does.
- **Sensors**: a :class:`~flowgraph_nodes.live.world.World` (the arm with contact, a scene, the
  data-sheet sensor models of :mod:`.sensors`) answers what the board senses from where the arm
  physically is: the Sharp sensor's voltage read back as the firmware reads it (mm, 0 out of
  range; an object nearer than 10 cm reads farther, as on the real part) and the thermometer's
  object temperature over its field of view.
- **The line**: a pty moves bytes at memory speed, a UART at ``baudrate / 10`` bytes a second
  (8N1) each way.  Both directions are paced at the rate the mock claims (default 115200 baud:
  86.8 us a byte; ``baudrate=0``: unpaced): bytes are received when their last one would have
  arrived and a line leaves when its last byte would have gone, so a benchmark on the mock sees
  the link's physical limit, not the pty's.
- ``protocol_version=1`` plays a board with version 1 firmware (XOR framing, no boot id), for the
  host's refusal of it.

Fault injection (for tests): ``drop_rate`` / ``corrupt_rate`` (random, per byte received, at most
one fault per line; the CRC catches every corrupted byte and all but about 1 in 256 lost ones,
and the host's check of each target's echo catches what slips through; a corruption never forges
the real-time bytes ``!`` and ``?``, whose effect is tested on its own),
:meth:`MockBoard.corrupt_next_commands`, :meth:`MockBoard.corrupt_next_replies`,
:meth:`MockBoard.send_garbage`, :meth:`MockBoard.unplug` / :meth:`MockBoard.replug` (the pty
vanishes; a replug creates a new pty at a *new* path, so hosts resolve the path again through
:attr:`MockBoard.path`; ``None`` while unplugged), :meth:`MockBoard.reset`.
"""
from __future__ import annotations

import argparse
import math
import os
import random
import select
import signal
import termios
import threading
import time
import tty
from collections import deque
from typing import Any

from . import protocol as sp
from .motion import Axis
from .scene import Scene, load_scene, scene_from_obstacles
from .world import Kinematics, Obstacle, World, default_obstacles, load_obstacle, raycast

# Axis, Kinematics and raycast are the board's parts, importable from here as before
__all__ = ["MockBoard", "Axis", "Kinematics", "raycast", "main", "FW_VERSION", "FW_VERSION_V1"]

FW_VERSION = "2.0.0-mock"
FW_VERSION_V1 = "1.0.0-mock"     # what a mock of a version 1 board calls itself


class MockBoard:
    """The mock board: a pty and a thread that runs the protocol, the motors and the sensors.

    Parameters
    ----------
    obstacles
        ``[(trimesh.Trimesh, temperature degC or None), ...]``; default :func:`~flowgraph_nodes.live.world.default_obstacles`.
    scene
        A :class:`~flowgraph_nodes.live.scene.Scene` instead of ``obstacles`` (its ambient wins).
    world
        A ready :class:`~flowgraph_nodes.live.world.World` (scene, arm and sensor models) instead of both.
    noise
        The sensors' data-sheet noise (False: exact readings, for tests).
    rate
        Motion updates per second (the thread also wakes on every received byte).
    protocol_version
        What the board speaks (tests set another value to check the host refuses; 1 also frames
        its lines as version 1 did).
    temperature
        Ambient temperature in degC of ``obstacles`` (what the thermometer reads with no warm object in view).
    drop_rate, corrupt_rate, seed
        Random fault injection per received byte (the seed also picks the first boot id).

    Examples
    --------
    >>> board = MockBoard().start()
    >>> board.path.startswith("/dev/"), board.positions_known
    (True, False)
    >>> board.stop()
    """

    def __init__(self, obstacles: list[Obstacle] | None = None, *, rate: float = 1000.0,
                 protocol_version: int = sp.PROTOCOL_VERSION, temperature: float = 22.5,
                 drop_rate: float = 0.0, corrupt_rate: float = 0.0, seed: int | None = None,
                 kinematics: Kinematics | None = None, baudrate: int = sp.BAUDRATE,
                 scene: Scene | None = None, world: World | None = None, noise: bool = True):
        if world is None:
            if scene is None:
                scene = scene_from_obstacles(default_obstacles() if obstacles is None else obstacles, temperature)
            world = World(scene, kinematics, noise=noise, thermometer_period=0.05)
        self.world = world
        self.rate = float(rate)
        # A pty moves bytes at memory speed; a UART at baud / 10 bytes a second (8N1) each way.  The
        # mock paces both directions at the rate it claims (0: unpaced): a line is received when
        # its last byte would have arrived, and a reply leaves when its last byte would have gone.
        self.byte_time = 10.0 / baudrate if baudrate else 0.0
        self._rx_clock = self._tx_clock = 0.0
        self._rx_due: deque[tuple[float, bytes]] = deque()
        self._tx_due: deque[tuple[float, bytes]] = deque()
        self.protocol_version = int(protocol_version)
        # a version 1 board frames with XOR; any other (2, or a future one) with the CRC
        self.framing = sp.LEGACY_VERSION if self.protocol_version == sp.LEGACY_VERSION else sp.PROTOCOL_VERSION
        self.temperature = world.scene.ambient
        self.drop_rate, self.corrupt_rate = float(drop_rate), float(corrupt_rate)
        self.rng = random.Random(seed)
        self.kin = world.kin
        self.axes = [Axis() for _ in range(sp.AXES)]
        # where the motors physically are, minus the MCU's step counters: a reset zeroes the counters, not the arm
        self.origin = [0.0] * sp.AXES
        self.lock = threading.RLock()
        self.path: str | None = None
        self._master: int | None = None
        self._slave: int | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._t0 = time.monotonic()
        self._corrupt_rx = 0
        self._corrupt_tx = 0
        self._rx_faulted = False
        self._rx_bad = False
        self.powered = True
        self.boot_id = self.rng.randrange(1 << 16)
        self.resets = 0
        self.received: list[tuple[int, str, tuple[int, ...]]] = []   # every executed command
        self.events: list[str] = []
        self.counters = {"lines": 0, "checksum_errors": 0, "errors": 0, "dropped_bytes": 0}
        self._mcu_reset(count=False)

    # -- life cycle -------------------------------------------------------------------------------
    def start(self) -> "MockBoard":
        """Create the pty, print the banner into it and start the thread; returns self."""
        with self.lock:
            self._open_pty()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="mock-board", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread and close the pty."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        with self.lock:
            self._close_pty()

    def unplug(self) -> None:
        """The port vanishes and the board loses power (a USB unplug): :attr:`path` becomes None, nothing moves."""
        with self.lock:
            self._close_pty()
            self.powered = False

    def replug(self) -> str:
        """Power and port come back at a new pty path (returned); the MCU starts afresh (a reset)."""
        with self.lock:
            self._close_pty()
            self.powered = True
            self._mcu_reset()
            self._open_pty()
            return self.path or ""

    def reset(self) -> None:
        """Reset the MCU now (as its reset button does): positions unknown, a new boot id, a banner."""
        with self.lock:
            self._mcu_reset()
            self._banner()

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self.path = os.ttyname(slave)
        self._rx = bytearray()
        self._overflow = False
        self._rx_bad = False
        self._mark_speed()
        self._banner_due = math.inf
        self._banner()

    # A host opening the port reconfigures the tty (pyserial sets the speed, then flushes its input):
    # the mock watches for that and resets then, as a real Uno does when the port opens, and prints
    # its banner shortly after (after the flush).
    _MARK = termios.B9600

    def _mark_speed(self) -> None:
        attrs = termios.tcgetattr(self._slave)
        attrs[4] = attrs[5] = self._MARK
        termios.tcsetattr(self._slave, termios.TCSANOW, attrs)

    def _host_opened(self) -> bool:
        try:
            attrs = termios.tcgetattr(self._slave)
        except (termios.error, TypeError):
            return False
        if attrs[4] != self._MARK:
            self._mark_speed()
            return True
        return False

    def _banner(self) -> None:
        if self.framing == sp.LEGACY_VERSION:
            self._write(sp.frame(f"# {sp.FIRMWARE_NAME} {FW_VERSION_V1} {self.protocol_version} {sp.AXES}",
                                 sp.LEGACY_VERSION))
        else:
            self._write(self._frame(f"# {sp.FIRMWARE_NAME} {FW_VERSION} {self.protocol_version} {sp.AXES} "
                                    f"{self.boot_id}"))

    def _close_pty(self) -> None:
        self._rx_due.clear()                 # bytes on the wire when it is cut are lost
        self._tx_due.clear()
        for fd in (self._master, self._slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = None
        self.path = None

    def _mcu_reset(self, count: bool = True) -> None:
        """What an Uno's reset does: fresh firmware state, counters at 0, positions unknown; the arm stays."""
        self._rx_due.clear()                 # what was on the wire is lost with the MCU's state
        self._tx_due.clear()
        for k, a in enumerate(self.axes):
            self.origin[k] += a.pos
        self.axes = [Axis() for _ in range(sp.AXES)]
        self.positions_known = False
        self.boot_id = (self.boot_id + 1) & 0xFFFF
        if count:
            self.resets += 1
        self.handshaken = False
        self.report_period = 0.0
        self.watchdog_timeout = 1.0
        self.watchdog_tripped = False
        self.estop = False
        self.clamped_since_report = False
        self._last_rx = time.monotonic()
        self._next_report = math.inf

    def __enter__(self) -> "MockBoard":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # -- fault injection --------------------------------------------------------------------------
    def corrupt_next_commands(self, n: int = 1) -> None:
        """Flip a bit in the next ``n`` received command lines (the board answers ``err <seq> 1``)."""
        with self.lock:
            self._corrupt_rx += n

    def corrupt_next_replies(self, n: int = 1) -> None:
        """Corrupt the checksum of the next ``n`` lines the board sends (the host must drop them)."""
        with self.lock:
            self._corrupt_tx += n

    def send_garbage(self, data: bytes) -> None:
        """Write raw bytes to the host (noise on the line)."""
        with self.lock:
            self._write(data, raw=True)

    # -- state ------------------------------------------------------------------------------------
    @property
    def positions(self) -> list[int]:
        """The MCU's step counters (what it reports; 0 after a reset)."""
        with self.lock:
            return [a.steps for a in self.axes]

    @property
    def physical_positions(self) -> list[int]:
        """Where the motors are, in steps from where they were when the board was made (kept across resets)."""
        with self.lock:
            return [int(round(o + a.pos)) for o, a in zip(self.origin, self.axes)]

    @property
    def targets(self) -> list[int]:
        with self.lock:
            return [a.target for a in self.axes]

    def ms(self) -> int:
        return int((time.monotonic() - self._t0) * 1000) & 0xFFFFFFFF

    def flags(self) -> int:
        f = sp.FLAG_MOVING if any(a.moving for a in self.axes) else 0
        f |= sp.FLAG_WATCHDOG if self.watchdog_tripped else 0
        f |= sp.FLAG_ESTOP if self.estop else 0
        f |= sp.FLAG_CLAMPED if self.clamped_since_report else 0
        if self.framing != sp.LEGACY_VERSION and self.positions_known:
            f |= sp.FLAG_POSITIONS_KNOWN
        return f

    @property
    def obstacles(self) -> list[Obstacle]:
        """The world's obstacles, ``[(mesh, temperature or None)]``."""
        return self.world.obstacles

    def sense(self) -> tuple[float, float]:
        """Distance (m, 0 out of range, as the firmware reads the Sharp sensor) and object temperature (degC)
        seen from the current (physical) pose."""
        r = self.world.sense([o + a.pos for o, a in zip(self.origin, self.axes)])
        return r.reported, r.temperature

    # -- the thread -------------------------------------------------------------------------------
    def _run(self) -> None:
        last = time.monotonic()
        period = 1.0 / self.rate
        while not self._stop.is_set():
            fd = self._master
            data = b""
            wait = period
            if self._rx_due or self._tx_due:     # wake for the next paced byte run
                nxt = min(q[0][0] for q in (self._rx_due, self._tx_due) if q)
                wait = max(0.0, min(period, nxt - time.monotonic()))
            if fd is None:
                time.sleep(wait)
            else:
                try:
                    r, _, _ = select.select([fd], [], [], wait)
                    if r:
                        data = os.read(fd, 4096)
                except (OSError, ValueError):    # closed under us by unplug()
                    data = b""
            with self.lock:
                now = time.monotonic()
                dt, last = now - last, now
                if not self.powered:
                    continue
                if self._slave is not None and self._host_opened():
                    self._mcu_reset()            # the port opened: an Uno resets (DTR)
                    self._banner_due = now + 0.02
                self._flush_tx(now)
                if data and self.byte_time:      # received when its last byte would have arrived
                    self._rx_clock = max(self._rx_clock, now) + len(data) * self.byte_time
                    self._rx_due.append((self._rx_clock, data))
                    data = b""
                while self._rx_due and self._rx_due[0][0] <= now:
                    data += self._rx_due.popleft()[1]
                if now >= self._banner_due:
                    self._banner_due = math.inf
                    self._banner()
                if data and self._master is not None:
                    self._last_rx = now
                    self._receive(data)
                if self.handshaken and self.watchdog_timeout > 0 and not self.watchdog_tripped \
                        and now - self._last_rx > self.watchdog_timeout:
                    self.watchdog_tripped = True
                    for a in self.axes:
                        a.target = a.stop_target()
                    self._emit_event("watchdog")
                for a in self.axes:
                    if not self.estop:
                        a.update(dt)
                if now >= self._next_report:
                    self._next_report = max(self._next_report + self.report_period, now)
                    self._report()

    def _frame(self, body: str) -> bytes:
        return sp.frame(body, self.framing)

    def _report(self) -> None:
        dist, temp = self.sense()
        p = [a.steps for a in self.axes]
        self._write(self._frame(f"r {self.ms()} {p[0]} {p[1]} {p[2]} {int(round(dist * 1000))} "
                                f"{int(round(temp * 100))} {self.flags()}"))
        self.clamped_since_report = False

    def _emit_event(self, name: str) -> None:
        self.events.append(name)
        self._write(self._frame(f"e {name}"))

    def _write(self, data: bytes, raw: bool = False) -> None:
        if self._master is None:
            return
        if not raw and self._corrupt_tx > 0:
            self._corrupt_tx -= 1
            data = data[:-3] + (b"00" if data[-3:-1] != b"00" else b"11") + b"\n"
        if self.byte_time:                   # leaves when its last byte would have been sent
            now = time.monotonic()
            self._tx_clock = max(self._tx_clock, now) + len(data) * self.byte_time
            self._tx_due.append((self._tx_clock, data))
            return
        self._send(data)

    def _flush_tx(self, now: float) -> None:
        while self._tx_due and self._tx_due[0][0] <= now:
            self._send(self._tx_due.popleft()[1])

    def _send(self, data: bytes) -> None:
        if self._master is None:
            return
        try:
            os.write(self._master, data)
        except (BlockingIOError, OSError):   # nobody reading (or the pty is gone): bytes are lost, as on a UART
            pass

    def _receive(self, data: bytes) -> None:
        for b in data:
            # at most one random fault per line: the CRC catches any corrupted byte and all but
            # about 1 in 256 dropped ones (firmware/PROTOCOL.md, "Framing")
            if b == 0x0A:
                self._rx_faulted = False
            elif self._rx_faulted:
                pass
            elif self.drop_rate and self.rng.random() < self.drop_rate:
                self.counters["dropped_bytes"] += 1
                self._rx_faulted = True
                continue
            elif self.corrupt_rate and self.rng.random() < self.corrupt_rate:
                self._rx_faulted = True
                b ^= 0x01
                if b in (0x21, 0x3F):
                    # a flipped space would forge '!' (an estop, latched by design, as grbl's
                    # real-time bytes): random faults model survivable noise, so flip another bit
                    b ^= 0x03
            if b == 0x3F:                       # '?': immediate status
                p = [a.steps for a in self.axes]
                t = [a.target for a in self.axes]
                self._write(self._frame(f"s {self.ms()} {p[0]} {p[1]} {p[2]} {t[0]} {t[1]} {t[2]} {self.flags()}"))
                continue
            if b == 0x21:                       # '!': emergency stop, no deceleration, latched
                self.estop = True
                for a in self.axes:
                    a.vel = 0.0
                    a.pos = float(a.steps)
                    a.target = a.steps
                self._emit_event("estop")
                continue
            if b == 0x0A:
                line, overflow, bad = bytes(self._rx), self._overflow, self._rx_bad
                self._rx.clear()
                self._overflow = self._rx_bad = False
                if line or overflow or bad:
                    self._line(line, overflow, bad)
                continue
            if b == 0x0D:
                continue
            if not self._rx and not self._overflow and not (0x20 < b < 0x7F):
                continue                        # noise outside a line
            if not 0x20 <= b <= 0x7E:
                self._rx_bad = True             # a NUL (a break) or other byte no line carries: err 1
                continue
            if len(self._rx) >= sp.MAX_LINE - 1:
                self._overflow = True
                if len(self._rx) < 80:          # keep the start, for the seq
                    self._rx.append(b)
                continue
            self._rx.append(b)

    def _line(self, line: bytes, overflow: bool, bad: bool = False) -> None:
        self.counters["lines"] += 1
        if self._corrupt_rx > 0 and line:
            self._corrupt_rx -= 1
            line = line[:-4] + bytes([line[-4] ^ 0x02]) + line[-3:] if len(line) >= 4 else b"?"
        try:
            if overflow:
                raise sp.CommandError(sp.ERR_TOO_LONG, sp._seq_of(line.decode("latin-1")))
            if bad:
                raise sp.CommandError(sp.ERR_CHECKSUM, sp._seq_of(line.decode("latin-1")))
            seq, letter, args = sp.parse_command(line, self.framing)
            values = self._execute(seq, letter, args)
        except sp.CommandError as exc:
            self.counters["errors"] += 1
            if exc.code == sp.ERR_CHECKSUM:
                self.counters["checksum_errors"] += 1
            # a version 1 host's handshake is answered in its own framing: it then reports the mismatch
            self._write(sp.err_line(exc.seq, exc.code, sp.LEGACY_VERSION if exc.legacy else self.framing))
            return
        self.received.append((seq, letter, args))
        self._write(sp.ok_line(seq, *values, version=self.framing))

    def _echo(self, args: tuple[int, ...]) -> tuple[int, ...]:
        """What an ``ok`` repeats of its command (version 2: the arguments, so the host can check them)."""
        return () if self.framing == sp.LEGACY_VERSION else args

    def _execute(self, seq: int, letter: str, args: tuple[int, ...]) -> tuple[Any, ...]:
        legacy = self.framing == sp.LEGACY_VERSION
        if letter == "H":
            if args[0] != self.protocol_version:
                raise sp.CommandError(sp.ERR_VERSION, seq)
            self.handshaken = True
            self._last_rx = time.monotonic()
            if legacy:
                return (sp.FIRMWARE_NAME, FW_VERSION_V1, self.protocol_version, sp.AXES)
            return (sp.FIRMWARE_NAME, FW_VERSION, self.protocol_version, sp.AXES, self.boot_id,
                    int(self.positions_known))
        if legacy and letter == "A":
            raise sp.CommandError(sp.ERR_UNKNOWN, seq)
        if not self.handshaken:
            raise sp.CommandError(sp.ERR_NO_HANDSHAKE, seq)
        if letter == "T":
            if self.estop:
                raise sp.CommandError(sp.ERR_ESTOP, seq)
            if not legacy and not self.positions_known:
                raise sp.CommandError(sp.ERR_POSITIONS_UNKNOWN, seq)
            mask = 0
            for k, (a, v) in enumerate(zip(self.axes, args)):
                a.target, clamped = a.clamp(v)
                mask |= (1 << k) if clamped else 0
            if mask:
                self.clamped_since_report = True
            self.watchdog_tripped = False
            return (mask,) if legacy else (mask, *(a.target for a in self.axes))
        if letter == "S":
            for a in self.axes:
                a.target = a.stop_target()
            return ()
        if letter == "R":
            ms = args[0]
            if ms != 0 and not 10 <= ms <= 10000:
                raise sp.CommandError(sp.ERR_ARGS, seq)
            self.report_period = ms / 1000.0
            self._next_report = time.monotonic() + self.report_period if ms else math.inf
            return self._echo(args)
        if letter == "W":
            ms = args[0]
            if ms != 0 and not 50 <= ms <= 60000:
                raise sp.CommandError(sp.ERR_ARGS, seq)
            self.watchdog_timeout = ms / 1000.0
            return self._echo(args)
        if letter == "L":
            k, lo, hi, speed, accel = args
            if not 0 <= k < sp.AXES or lo > hi or not 1 <= speed <= 10000 or not 1 <= accel <= 1000000:
                raise sp.CommandError(sp.ERR_ARGS, seq)
            a = self.axes[k]
            a.lo, a.hi, a.max_speed, a.accel = lo, hi, float(speed), float(accel)
            a.target, clamped = a.clamp(a.target)
            if clamped:
                self.clamped_since_report = True
            return self._echo(args)
        if letter in ("Z", "A"):
            # declaring positions is allowed only at rest, where it moves nothing (as the firmware)
            if any(a.moving for a in self.axes):
                raise sp.CommandError(sp.ERR_ARGS if legacy else sp.ERR_MOVING, seq)
            new = args if letter == "A" else (0,) * sp.AXES
            for k, (a, p) in enumerate(zip(self.axes, new)):
                self.origin[k] += a.pos - p
                a.pos, a.target, a.vel = float(p), int(p), 0.0
            self.positions_known = True
            return self._echo(args)
        if letter == "P":
            return ()
        if letter == "X":
            self.estop = False
            return ()
        raise sp.CommandError(sp.ERR_UNKNOWN, seq)  # pragma: no cover - parse_command checks letters


def main(argv: list[str] | None = None) -> int:
    """``flowgraph mock-board``: run a mock board on a pty, print its path, until Ctrl-C."""
    ap = argparse.ArgumentParser(prog="flowgraph mock-board",
                                 description="A pure-Python mock of the flowgraph board on a pseudo-terminal.")
    ap.add_argument("--rate", type=float, default=1000.0, help="motion updates per second (default 1000)")
    ap.add_argument("--obstacle", action="append", default=[], metavar="MESH[@TEMP]",
                    help="obstacle mesh file (repeatable; @TEMP degC makes it a warm target); "
                         "default: a plate 0.45 m above the base")
    ap.add_argument("--scene", metavar="FILE", help="a scene file (YAML: obstacles and warm targets); "
                                                    "instead of --obstacle")
    ap.add_argument("--temperature", type=float, default=22.5, help="ambient temperature, degC")
    ap.add_argument("--drop-rate", type=float, default=0.0, help="probability of dropping each received byte")
    ap.add_argument("--corrupt-rate", type=float, default=0.0, help="probability of corrupting each received byte")
    ap.add_argument("--seed", type=int, default=None, help="seed of the fault injection")
    ap.add_argument("--protocol", type=int, default=sp.PROTOCOL_VERSION, help="protocol version to speak")
    ap.add_argument("--link", metavar="PATH", help="also make a symlink PATH to the pty")
    args = ap.parse_args(argv)
    try:
        obstacles = [load_obstacle(s) for s in args.obstacle] or None
    except Exception as exc:  # unreadable mesh: say which
        print(f"flowgraph mock-board: cannot read obstacle: {type(exc).__name__}: {exc}", file=os.sys.stderr)
        return 2
    try:
        scene = load_scene(args.scene) if args.scene else None
    except Exception as exc:  # the scene's errors name the file, line and field
        print(f"flowgraph mock-board: {exc}", file=os.sys.stderr)
        return 2
    board = MockBoard(obstacles, scene=scene, rate=args.rate, protocol_version=args.protocol, temperature=args.temperature,
                      drop_rate=args.drop_rate, corrupt_rate=args.corrupt_rate, seed=args.seed).start()
    if args.link:
        if os.path.islink(args.link):
            os.unlink(args.link)
        os.symlink(board.path, args.link)
    print(board.path, flush=True)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    try:
        while not stop.wait(0.2):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        board.stop()
        if args.link and os.path.islink(args.link):
            os.unlink(args.link)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
