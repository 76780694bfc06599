"""Serial link benchmark: round-trip latency of pings and sustained command rate of targets.

Run:  python bench/serial.py [--device sim|mock|PORT|URL] [--pings N] [--seconds S]

Default device: ``sim`` (the real firmware in the AVR emulator) when it can be built here, else
``mock`` (the pure-Python board, with a note); any device the nodes take works (``socket://host:port``, ...).
Measured through the same ``Link`` the nodes use, opened by the same back-ends:

* latency: ``P`` pings one at a time (one in flight); median and p99 of the ack round trip.
  Target: median at most 5 ms.
* command rate: ``T`` commands pipelined under character-counting flow control (at most 64
  unacknowledged bytes) for a few seconds; acknowledged commands per second.  Target: >= 200/s.

Beside each, the physical limit of 115200 baud 8N1 (11520 bytes/s) for the line lengths used:
a ping round trip cannot be shorter than (command + reply bytes) / 11520 s, and the command rate
cannot exceed 11520 / (the longer of command and reply) per second (full duplex: each direction
carries one of them; since protocol version 2 the reply to a ``T`` echoes the targets and is the longer).
The emulator's UART paces bytes at the baud rate, and so does the mock board's pty; but the mock
runs no firmware, so on the mock the figures are printed without a PASS or MISS.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

# this file is named serial.py: keep its folder off the path so that "import serial" finds pyserial
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_HERE.parent))

from flowgraph_nodes.live import backends  # noqa: E402
from flowgraph_nodes.live import protocol as sp  # noqa: E402

BYTES_PER_S = sp.BAUDRATE / 10   # 8N1: 10 bits per byte
TARGET_MEDIAN_MS = 5.0
TARGET_RATE = 200.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default=None,
                    help="sim, mock, a port or a URL (default: sim if it can be built, else mock)")
    ap.add_argument("--pings", type=int, default=500)
    ap.add_argument("--seconds", type=float, default=2.0, help="duration of the command-rate run")
    args = ap.parse_args(argv)
    device = args.device
    if device is None:
        why = backends.missing("sim")
        device = "sim" if why is None else "mock"
        if why:
            print(f"note: the emulated board is not available ({why}); using the mock board")
    # The mock paces its pty at the baud rate but runs no firmware (no parsing, no stepping, no
    # UART interrupts): it shows what the host and the line allow, not what a board does.
    measures_board = not device.startswith("mock")
    if not measures_board:
        print("the mock board models the line, not the board: figures without a verdict")

    def verdict(ok: bool) -> str:
        return ("PASS" if ok else "MISS") if measures_board else "no verdict (mock)"
    link = backends.open_link(device, watchdog_ms=1000)
    try:
        if not link.wait_connected(15.0):
            snap = link.snapshot()
            print(f"could not connect to {device}: {snap.state} {snap.last_error}")
            return 2
        print(f"device {device}: {dict(link.snapshot().board_info)}")
        for _ in range(20):                       # warm up
            link.ping()
        rtts = []
        for _ in range(args.pings):
            rtts.append(link.ping(timeout=2.0))
        rtts.sort()
        median, p99 = rtts[len(rtts) // 2], rtts[min(len(rtts) - 1, int(0.99 * len(rtts)))]
        ping_bytes = len(sp.command(1234, "P")) + len(sp.ok_line(1234))
        ping_floor = ping_bytes / BYTES_PER_S
        print(f"ping round trip ({args.pings} pings, {ping_bytes} bytes per round trip): "
              f"median {median * 1e3:.2f} ms, p99 {p99 * 1e3:.2f} ms; 115200-baud floor {ping_floor * 1e3:.2f} ms "
              f"-> {verdict(median * 1e3 <= TARGET_MEDIAN_MS)} (target median <= {TARGET_MEDIAN_MS:g} ms)")

        # sustained T commands, pipelined under the 64-byte character-counting budget
        before = link.snapshot().counters["acked"]
        window: list = []
        k = 0
        t0 = time.perf_counter()
        end = t0 + args.seconds
        while time.perf_counter() < end:
            window = [p for p in window if not p.done.is_set()]
            if len(window) < 4:
                k += 1
                window.append(link.request("T", k % 1000, -(k % 1000), (k * 3) % 1000))
            else:
                window[0].done.wait(0.5)
        for p in window:
            p.done.wait(2.0)
        took = time.perf_counter() - t0
        acked = link.snapshot().counters["acked"] - before
        rate = acked / took
        cmd_bytes = len(sp.command(1234, "T", 999, -999, 999))
        reply_bytes = len(sp.ok_line(1234, 0, 999, -999, 999))
        limit = BYTES_PER_S / max(cmd_bytes, reply_bytes)
        print(f"T command rate ({acked} acked in {took:.2f} s, {cmd_bytes}-byte commands, {reply_bytes}-byte replies): "
              f"{rate:.0f} commands/s; "
              f"115200-baud limit {limit:.0f} commands/s "
              f"-> {verdict(rate >= TARGET_RATE)} (target >= {TARGET_RATE:g}/s)")
        snap = link.snapshot()
        c = snap.counters
        print(f"counters: retries {c['retries']}, timeouts {c['timeouts']}, checksum errors {c['checksum_errors']}, "
              f"malformed {c['malformed']}, peak unacknowledged bytes {snap.peak_budget}")
    finally:
        link.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
