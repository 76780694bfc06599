"""The emulated board: the real firmware on a simavr ATmega328P, its UART on a pseudo-terminal.

Starts ``firmware/sim/fgsim`` (the C harness) on ``firmware/build/flowgraph_fw.ino.elf``, building
both first when they are missing or older than their sources, and talks to the harness's control
channel (its stdin/stdout) to set analog inputs and the I2C thermometer (an emulated MLX90614, with
fault injection) and read STEP pulse counts.  The board itself is reached like any serial port:
``serial.serial_for_url(sim.pty, baudrate=115200)``.

Installed as ``flowgraph_firmware.sim.fgsim`` (``firmware/`` is the package ``flowgraph_firmware``;
the sources it builds from must be beside it, as in an editable install)::

    from flowgraph_firmware.sim.fgsim import EmulatedBoard

No flowgraph import here: the harness's handle stands alone (:mod:`.feeder` adds the world,
:mod:`.backend` the ``sim://`` device).

Examples
--------
>>> missing()  # doctest: +SKIP
>>> with EmulatedBoard() as board:  # doctest: +SKIP
...     board.set_adc(0, 1250)      # A0 at 1.25 V
...     board.set_thermometer(31.5, 22.0)   # the MLX90614 sees 31.5 degC, its own case is at 22 degC
...     port = serial.serial_for_url(board.pty, baudrate=115200, timeout=1)
...     board.steps()
(0, 0, 0)

The MLX90614's PEC, as the firmware and the emulated part compute it: the data sheet's read of Tobj1
at address 0x5A (0x3AD2, 28.01 degC) ends with the PEC 0x30:

>>> hex(smbus_pec(bytes([0x5A << 1, 0x07, 0x5A << 1 | 1, 0xD2, 0x3A])))
'0x30'
>>> round(mlx90614_celsius(0x3AD2), 2)
28.01
"""
from __future__ import annotations

import os
import select
import shutil
import subprocess
import threading
import time
from pathlib import Path
from typing import NamedTuple

__all__ = ["FIRMWARE_DIR", "ELF", "HARNESS", "HarnessError", "missing", "build", "EmulatedBoard",
           "Thermometer", "THERMOMETER_FAULTS", "smbus_pec", "mlx90614_celsius"]

FIRMWARE_DIR = Path(__file__).resolve().parents[1]
SKETCH_DIR = FIRMWARE_DIR / "flowgraph_fw"
ELF = FIRMWARE_DIR / "build" / "flowgraph_fw.ino.elf"
HARNESS = FIRMWARE_DIR / "sim" / "fgsim"


class HarnessError(RuntimeError):
    """The harness could not be built or started, or its control channel misbehaved."""


#: what :meth:`EmulatedBoard.set_thermometer_fault` injects (``off`` clears it); see ``fgsim.c``
THERMOMETER_FAULTS = ("pec", "nack", "error", "hang", "off")


def smbus_pec(data: bytes) -> int:
    """SMBus PEC: CRC-8, polynomial x^8 + x^2 + x + 1 (0x07), initial 0, MSB first, no final XOR.

    For an MLX90614 read word it covers addr+W, command, addr+R, LSB and MSB (the address bytes as sent).
    """
    c = 0
    for b in data:
        c ^= b
        for _ in range(8):
            c = ((c << 1) ^ 0x07) & 0xFF if c & 0x80 else (c << 1) & 0xFF
    return c


def mlx90614_celsius(word: int) -> float:
    """An MLX90614 temperature word (0.02 K per unit, bit 15 the error flag) in degC."""
    return (word & 0x7FFF) * 0.02 - 273.15


class Thermometer(NamedTuple):
    """The emulated MLX90614's state (``thermo?``)."""

    object_c: float      #: Tobj1 (RAM 0x07) as the part holds it (0.02 K steps)
    ambient_c: float     #: Ta (RAM 0x06)
    fault: str           #: the injected fault, ``off`` when none
    reads: int           #: read-word transactions completed (PEC read, STOP)
    last_read_us: int    #: the last one's bus time in emulated microseconds, START request to STOP


def missing() -> str | None:
    """Why the emulated board cannot be built here, or None when it can.

    Needs ``arduino-builder`` and ``avr-gcc`` (Debian ``arduino-builder``, ``arduino-core-avr``) unless
    the firmware is already built, and simavr's headers and library (``simavr``, ``libsimavr-dev``)
    unless the harness is already built.
    """
    if not (SKETCH_DIR.is_dir() and (FIRMWARE_DIR / "sim" / "fgsim.c").exists()):
        return (f"the firmware sources are not beside {Path(__file__).name} ({FIRMWARE_DIR}); "
                f"install flowgraph from a checkout (pip install -e .)")
    if not ELF.exists():
        for tool in ("arduino-builder", "avr-gcc"):
            if shutil.which(tool) is None:
                return f"{tool} not found (apt-get install arduino-core-avr arduino-builder)"
    if not HARNESS.exists():
        if not Path("/usr/include/simavr/sim_avr.h").exists():
            return "simavr headers not found (apt-get install simavr libsimavr-dev)"
        if shutil.which("make") is None or shutil.which("cc") is None:
            return "make or cc not found"
    return None


def _newest(paths) -> float:
    return max((p.stat().st_mtime for p in paths), default=0.0)


def build(force: bool = False) -> None:
    """Build the firmware and the harness when missing or older than their sources.

    Raises
    ------
    HarnessError
        When a build fails; the message carries the tool's output.
    """
    sources = list(SKETCH_DIR.iterdir()) + [FIRMWARE_DIR / "build.sh"]
    steps = []
    if force or not ELF.exists() or ELF.stat().st_mtime < _newest(sources):
        steps.append(["bash", str(FIRMWARE_DIR / "build.sh")])
    sim_sources = [FIRMWARE_DIR / "sim" / "fgsim.c", FIRMWARE_DIR / "sim" / "Makefile"]
    if force or not HARNESS.exists() or HARNESS.stat().st_mtime < _newest(sim_sources):
        steps.append(["make", "-s", "-C", str(FIRMWARE_DIR / "sim")])
    for cmd in steps:
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise HarnessError(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stdout[-2000:]}{done.stderr[-4000:]}")


class EmulatedBoard:
    """The firmware running in the harness; a context manager.

    Parameters
    ----------
    elf : path, optional
        Firmware to run (default: the built ``flowgraph_fw.ino.elf``).
    build_first : bool
        Build the firmware and harness if needed (default True).
    timeout : float
        Seconds to wait for the harness to start and for each control reply.

    Attributes
    ----------
    pty : str
        Path of the pseudo-terminal that is the board's serial port.
    feeder : SensorFeeder or None
        The :class:`~.feeder.SensorFeeder` playing the board's sensors, when one was started for it
        (the ``sim://`` back-end does).
    """

    def __init__(self, elf: str | os.PathLike | None = None, build_first: bool = True, timeout: float = 10.0):
        if build_first:
            build()
        self.timeout = timeout
        self.feeder = None
        self._lock = threading.Lock()
        self._buf = b""
        self._proc = subprocess.Popen(
            [str(HARNESS), str(elf or ELF)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=None, bufsize=0,
        )
        first = self._readline()
        if not first.startswith("pty "):
            self.close()
            raise HarnessError(f"harness did not report its pty: {first!r}")
        self.pty = first.split(" ", 1)[1]

    # -- control channel -------------------------------------------------------------------------
    def _readline(self) -> str:
        deadline = time.monotonic() + self.timeout
        fd = self._proc.stdout.fileno()
        while b"\n" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise HarnessError("harness control channel timed out")
            ready, _, _ = select.select([fd], [], [], left)
            if ready:
                chunk = os.read(fd, 4096)
                if not chunk:
                    raise HarnessError(f"harness exited (rc={self._proc.poll()})")
                self._buf += chunk
        line, self._buf = self._buf.split(b"\n", 1)
        return line.decode()

    def command(self, text: str) -> str:
        """Send one control command and return the harness's one-line answer."""
        with self._lock:
            if self._proc.poll() is not None:
                raise HarnessError(f"harness exited (rc={self._proc.returncode})")
            self._proc.stdin.write(text.encode() + b"\n")
            reply = self._readline()
        if reply.startswith("err"):
            raise HarnessError(f"{text!r}: {reply}")
        return reply

    def set_adc(self, channel: int, millivolts: int) -> None:
        """Set analog input A<channel> to ``millivolts`` (0..5500)."""
        self.command(f"adc {int(channel)} {int(round(millivolts))}")

    def set_thermometer(self, object_c: float, ambient_c: float) -> None:
        """Set what the emulated MLX90614 measures: the object (RAM 0x07, Tobj1) and its own ambient
        (RAM 0x06, Ta) temperature in degC, held to the nearest 0.02 K (within -273.15..382.19 degC)."""
        self.command(f"thermo {int(round(object_c * 100))} {int(round(ambient_c * 100))}")

    def set_thermometer_fault(self, fault: str | None) -> None:
        """Inject a fault on the thermometer, or clear it (``None`` or ``"off"``).

        ``pec``: a bit of every word arrives flipped, its PEC does not match; ``nack``: the part
        acknowledges nothing (absent); ``error``: the temperatures come with bit 15, the part's error
        flag, set; ``hang``: the bus is held, the TWI step under way never completes.
        """
        fault = "off" if fault is None else fault
        if fault not in THERMOMETER_FAULTS:
            raise ValueError(f"thermometer fault {fault!r}: one of {', '.join(THERMOMETER_FAULTS)}")
        self.command(f"thermo-fault {fault}")

    def thermometer(self) -> Thermometer:
        """The emulated MLX90614's state: temperatures, fault, reads answered, the last read's bus time."""
        f = self.command("thermo?").split()
        return Thermometer(int(f[1]) / 100.0, int(f[2]) / 100.0, f[3], int(f[4]), int(f[5]))

    def thermometer_frame(self) -> bytes | None:
        """The last read word's six bytes as they went over the bus (addr+W, command, addr+R, LSB, MSB,
        PEC), None before the first."""
        f = self.command("thermo-frame?").split()[1:]
        return None if f == ["-"] else bytes(int(b, 16) for b in f)

    def steps(self) -> tuple[int, int, int]:
        """STEP pulses counted per axis since start, signed by the DIR pin (high = +1)."""
        fields = self.command("steps?").split()
        return tuple(int(v) for v in fields[1:4])

    def clock_us(self) -> int:
        """Emulated time since start, microseconds."""
        return int(self.command("clock?").split()[2])

    def speed(self) -> float:
        """Emulated time over wall time since start (1.0 = real time)."""
        return float(self.command("speed?").split()[1])

    def unplug(self) -> None:
        """Close the board's port, as pulling the USB cable does (its path disappears)."""
        self.command("unplug")

    def replug(self) -> str:
        """Plug the board back in: a new pty (new path, now ``self.pty``); the MCU resets when opened."""
        self.pty = self.command("replug").split(" ", 1)[1]
        return self.pty

    def reset(self) -> None:
        """Reset the MCU, as opening the port does on a real Uno (step counts are kept)."""
        self.command("reset")

    def close(self) -> None:
        """Stop the harness (idempotent)."""
        proc = getattr(self, "_proc", None)
        if proc is None or proc.poll() is not None:
            return
        try:
            proc.stdin.write(b"quit\n")
            proc.stdin.close()
            proc.wait(timeout=5)
        except (OSError, subprocess.TimeoutExpired):
            proc.kill()
            proc.wait()

    def __enter__(self) -> "EmulatedBoard":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        self.close()
