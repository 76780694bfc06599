"""Studio benchmark: what an open studio page costs the tick loop, what it sends, how fast it opens.

Run:  python bench/studio.py            (about 3.5 minutes on a quiet machine, 4.5 on a busy one)
      python bench/studio.py --quick    (about 1 minute: one repeat per case, 4 s windows: no spread)

Needs Playwright (the Python package) and Debian's Chromium at /usr/bin/chromium (headless).

1. **Tick loop, with and without the studio.**  ``graphs/live_track.yaml`` (copied to a temporary
   folder, run there) against the in-process mock board, each case a fresh process running the
   real CLI, with ``run_loop`` wrapped only to note each tick's end (one ``append`` after the
   loop's own ``on_tick``; the same wrapper in every case):

   * **flowgraph run** (the baseline, "without"): ``flowgraph run FILE --device mock --ticks 0``;
   * **studio, no page**: ``flowgraph studio FILE --device mock --no-browser``, nobody connected
     (the server listens to the session from its start, so the per-tick deltas are built anyway);
   * **studio + page** ("with"): the same process with a headless Chromium page open on it.

   Two schedules: **paced** at the file's 50 Hz (achieved rate, p50 / p99 tick time: the tick
   plus ``on_tick``, as :class:`~flowgraph.loop.LoopStats` times it), and **unpaced**: a copy of
   the file with ``run.rate`` 100 kHz (without a rate the studio ticks at 30 Hz), so every tick
   starts when the last ends and is counted slow: ticks per second, where a cost per tick shows.

   A window is the same length in every case and starts 3 s after the first tick ends (robot
   equilibrium and IK table from the disk cache in that tick, then the physics worker's start);
   "studio, no page" and "studio + page" are two windows of one studio process, in alternating
   order, the later one 1 s after the page was opened or closed.  Repeats alternate run first /
   studio first.  One untimed run first builds and caches the IK table.  The browser is started
   once and stays up (idle, no page) in every case.  To keep the run short, each case's process
   imports its modules (every plugin's) while the previous case warms up, and is then told to go;
   its start-up is the graph's load and first tick only, and a case's shutdown overlaps the next
   one's start-up: neither ever overlaps a window.

   Figure per case: the best repeat; spread: 1 - 3rd best / best (rate) or 3rd best / best - 1
   (tick times).  CPU (median window, share of one core of the two): the measured process with
   its physics worker, the browser (Chromium and the Playwright driver), and the rest of the
   machine ("other": nothing of this bench; the bench warns when other programs were busy).
   Target: with the studio page open, at most 5 % slower (rate) than ``flowgraph run``.

2. **Websocket traffic per tick** (over the "studio + page" windows): a ``WebSocket`` subclass put
   in by ``page.add_init_script`` before the page's scripts counts every message's ``event.data``
   (UTF-8 bytes) and the tick messages; each carries ``tick``, the index of the tick it was made
   at, so the ticks run over a window are the difference of the last ``tick`` seen at its ends.
   Beside them, the TCP payload the server sent on the page's connection over the same window
   (``ss -ti``: the websocket frames as sent, compressed if permessage-deflate is on).  Tick
   messages per second are also given per window (lowest - highest): the server sends at most 30.

3. **Opening a 500-node graph**: 500 ``core.expression`` nodes in a 20 x 25 lattice fed by a
   ``core.timer`` (written as a user's generator would, no ``ui`` positions), a fresh
   ``flowgraph studio`` process per repeat: process start -> URL line (the studio prints no load
   time of its own), then ``page.goto`` -> ``window.studio.ready`` resolved (the graph drawn), for
   the process's first page (which waits for the node catalogue) and a second one, with the page's
   own ``studio.timings`` split (navigation start -> graph message, graph message -> drawn).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
GRAPH = ROOT / "graphs" / "live_track.yaml"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-background-networking", "--disable-component-update", "--no-first-run"]
WARMUP = 3.0          # s after the first tick before a window starts
SETTLE = 1.0          # s after opening or closing the page before a window starts
UNPACED_RATE = 100_000.0
TARGET_SLOWER = 0.05  # with the studio connected, at most 5 % slower than flowgraph run
LATTICE = (20, 25)    # width x layers: 500 core.expression nodes

# Both cases run the real CLI; run_loop is wrapped (where cli and the studio's session look it
# up) only to note when each tick ended, after the loop's own on_tick.  The modules (every
# plugin's too) are imported first, while the previous case is still warming up; "go" on stdin
# then starts the command, so a case's start-up is the graph's load and first tick only.
# "stop" on stdin ends it: for run a SIGTERM to itself (its handler runs in the tick loop's own
# thread); for the studio a cancel of its server coroutine, polled at 10 Hz on a timer, because
# the studio's SIGTERM can be lost when its tick thread floods the asyncio self-pipe (which is
# also the signal wakeup fd) faster than the loop drains it, as happens at unpaced rates.
CHILD = r"""
import asyncio, json, os, signal, sys, threading, time
import flowgraph.cli as cli
from flowgraph.registry import Registry
command, path, dump = sys.argv[1], sys.argv[2], sys.argv[3]
registry = Registry.default(())
for name in registry.names():
    registry.get(name)
stop = threading.Event()
if command == "studio":
    import flowgraph.studio as studio
    import flowgraph.studio.server
    import flowgraph.studio.session as session
    serve_coroutine = studio._serve
    async def _serve(*args, **kw):
        inner = asyncio.ensure_future(serve_coroutine(*args, **kw))
        while not inner.done() and not stop.is_set():
            await asyncio.wait({inner}, timeout=0.1)
        if not inner.done():
            inner.cancel()
        try:
            await inner
        except asyncio.CancelledError:
            pass
    studio._serve = _serve
real = cli.run_loop
ends, stats = [], []
def run_loop(graph, *args, on_tick=None, **kw):
    def tick(k):
        if on_tick is not None:
            on_tick(k)
        ends.append(time.monotonic())
        if k == 0:
            print("BENCH first tick", flush=True)
    s = real(graph, *args, on_tick=tick, **kw)
    stats.append(s)
    return s
cli.run_loop = run_loop
if command == "studio":
    session.run_loop = run_loop
    argv = ["studio", path, "--device", "mock", "--no-browser"]
else:
    argv = ["run", path, "--device", "mock", "--ticks", "0"]
print("BENCH imported", flush=True)
if sys.stdin.readline().strip() != "go":      # the bench went away before starting this case
    sys.exit(0)
def stopper():
    sys.stdin.readline()                       # "stop", or the bench went away
    stop.set()
    if command == "run":
        os.kill(os.getpid(), signal.SIGTERM)
threading.Thread(target=stopper, daemon=True).start()
code = cli.main(argv)
with open(dump, "w") as fh:
    json.dump({"ends": ends, "times": list(stats[0].tick_times) if stats else [], "code": code}, fh)
"""

# Counts what the page receives, before the page's own scripts run.
COUNTER = r"""
(() => {
  const Native = window.WebSocket;
  const enc = new TextEncoder();
  const c = { bytes: 0, messages: 0, tickMessages: 0, tickBytes: 0, firstTick: null, lastTick: null, other: [] };
  window.__bench = c;
  const TICK = /^\{"type":"tick","tick":(\d+)/, TYPE = /"type":"(\w+)"/;
  class CountingWebSocket extends Native {
    constructor(...args) {
      super(...args);
      this.addEventListener("message", (e) => {
        const d = e.data;
        const text = typeof d === "string";
        const n = text ? enc.encode(d).length : (d.byteLength ?? d.size ?? 0);
        c.bytes += n;
        c.messages++;
        const m = text ? TICK.exec(d.slice(0, 48)) : null;
        if (m) {
          const k = Number(m[1]);
          c.tickMessages++;
          c.tickBytes += n;
          if (c.firstTick === null) c.firstTick = k;
          c.lastTick = k;
        } else {
          c.other.push([text ? ((TYPE.exec(d.slice(0, 64)) ?? [])[1] ?? "?") : "binary", n]);
        }
      });
    }
  }
  window.WebSocket = CountingWebSocket;
})();
"""
COUNTS = "() => { const c = window.__bench; const t = window.studio?.lastTick; return {bytes: c.bytes, " \
         "messages: c.messages, tickMessages: c.tickMessages, tickBytes: c.tickBytes, lastTick: c.lastTick, " \
         "other: c.other, status: t ? {rate: t.rate, p50_ms: t.p50_ms, p99_ms: t.p99_ms} : null}; }"


T_START = time.monotonic()


def progress(text: str) -> None:
    print(f"  [{time.monotonic() - T_START:5.0f} s] {text}", file=sys.stderr, flush=True)


# -- processes ---------------------------------------------------------------------------------

class Child:
    """A child process whose output lines are read by a thread (so a full pipe never blocks it)."""

    alive: list["Child"] = []

    def __init__(self, argv: list[str], cwd: Path, stdin: bool = False):
        Child.alive.append(self)
        self.started = time.monotonic()
        self.proc = subprocess.Popen(argv, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     stdin=subprocess.PIPE if stdin else subprocess.DEVNULL, text=True, bufsize=1)
        self.lines: list[tuple[float, str]] = []      # (when read, line), every line so far
        self.tail: list[str] = []
        self._cond = threading.Condition()
        self.closed = False
        self.signalled = False
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append((time.monotonic(), line))
                self.tail = (self.tail + [line])[-40:]
                self._cond.notify_all()
        with self._cond:
            self.closed = True
            self._cond.notify_all()

    def wait_for(self, pattern: str, timeout: float = 120.0) -> tuple[float, re.Match]:
        """(when, match) of the first line so far (or to come) matching ``pattern``."""
        end = time.monotonic() + timeout
        seen = 0
        with self._cond:
            while True:
                for when, line in self.lines[seen:]:
                    m = re.search(pattern, line)
                    if m:
                        return when, m
                seen = len(self.lines)
                left = end - time.monotonic()
                if left <= 0 or self.closed:
                    raise RuntimeError(f"no line {pattern!r} (exit {self.proc.poll()}):\n" + "".join(self.tail))
                self._cond.wait(min(left, 0.5))

    def terminate(self) -> None:
        """Ask once: "stop" on stdin when it is ours (see CHILD), else SIGTERM (a second SIGTERM
        could land after the studio's handler is gone and kill it mid-close)."""
        if self.proc.poll() is not None or self.signalled:
            return
        self.signalled = True
        if self.proc.stdin is not None:
            try:
                self.proc.stdin.write("stop\n")
                self.proc.stdin.flush()
                return
            except (BrokenPipeError, OSError):
                pass
        self.proc.send_signal(signal.SIGTERM)

    def stop(self, timeout: float = 60.0) -> int:
        self.terminate()
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise RuntimeError("the child did not stop on SIGTERM:\n" + "".join(self.tail))
        finally:
            if self.proc.poll() is not None and self in Child.alive:
                Child.alive.remove(self)

    @classmethod
    def stop_all(cls) -> None:
        """Stop the children still running (after an error)."""
        for child in list(cls.alive):
            try:
                child.stop(30.0)
            except RuntimeError:
                pass


CLK_TCK = os.sysconf("SC_CLK_TCK")


def _proc_table() -> dict[int, tuple[int, float]]:
    """pid -> (ppid, CPU seconds) of every process."""
    table = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                rest = fh.read().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        table[int(entry)] = (int(rest[1]), (int(rest[11]) + int(rest[12])) / CLK_TCK)
    return table


def _tree(table: dict[int, tuple[int, float]], root: int) -> set[int]:
    kids: dict[int, list[int]] = {}
    for pid, (ppid, _) in table.items():
        kids.setdefault(ppid, []).append(pid)
    out, todo = set(), [root]
    while todo:
        pid = todo.pop()
        if pid in out:
            continue
        out.add(pid)
        todo.extend(kids.get(pid, []))
    return out


def cpu_sample(child: Child) -> dict[str, dict[int, float]]:
    """CPU seconds so far of the child's process tree and of the browser (the bench's other descendants)."""
    table = _proc_table()
    measured = _tree(table, child.proc.pid)
    browser = _tree(table, os.getpid()) - measured - {os.getpid()}
    return {"run": {p: table[p][1] for p in measured if p in table},
            "browser": {p: table[p][1] for p in browser if p in table}}


def machine_busy() -> float:
    """CPU seconds the whole machine has been busy (all cores, /proc/stat)."""
    with open("/proc/stat") as fh:
        v = [int(x) for x in fh.readline().split()[1:]]
    return (sum(v[:8]) - v[3] - v[4]) / CLK_TCK


def cpu_share(a: dict[int, float], b: dict[int, float], seconds: float) -> float:
    """Share of one core used between two samples (processes that appeared count from zero)."""
    return sum(t - a.get(p, 0.0) for p, t in b.items() if t >= a.get(p, 0.0)) / seconds


def wire_sample(port: int) -> dict[str, int]:
    """TCP payload bytes the server has sent, per connection from ``port`` (``ss -ti``); {} if unknown."""
    try:
        out = subprocess.run(["ss", "-tinH", "state", "established", f"( sport = :{port} )"],
                             capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return {}
    found, peer = {}, None
    for line in out.splitlines():
        addrs = re.findall(r"\S+:\d+", line)
        if len(addrs) >= 2 and "bytes" not in line:
            peer = addrs[1]
            continue
        m = re.search(r"bytes_sent:(\d+)", line) or re.search(r"bytes_acked:(\d+)", line)
        if m and peer is not None:
            found[peer] = int(m.group(1))
            peer = None
    return found


# -- part 1 and 2: the tick loop ---------------------------------------------------------------

def variant(folder: Path, rate: float | None) -> Path:
    """The live graph copied into ``folder``; with ``rate``, its ``run.rate`` replaced."""
    text = GRAPH.read_text(encoding="utf-8")
    name = GRAPH.name
    if rate is not None:
        text, n = re.subn(r"^run: \{ticks: (\d+), rate: 50\}$", lambda m: f"run: {{ticks: {m.group(1)}, rate: {rate:g}}}",
                          text, flags=re.M)
        assert n == 1, "live_track.yaml: expected a line 'run: {ticks: N, rate: 50}'"
        name = f"{GRAPH.stem}_unpaced.yaml"
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


def steady(data: dict, t0: float, t1: float, rate: float | None) -> dict:
    """Rate and tick times of the ticks that ended in [t0, t1]."""
    ends, times = data["ends"], data["times"]
    idx = [i for i, e in enumerate(ends) if t0 <= e <= t1]
    if len(idx) < 2:
        raise RuntimeError(f"only {len(idx)} ticks in a {t1 - t0:.1f} s window")
    span = ends[idx[-1]] - ends[idx[0]]
    took = sorted(times[i] for i in idx)
    pick = lambda q: took[min(len(took) - 1, round(q * (len(took) - 1)))] * 1e3  # noqa: E731
    late = sum(1 for a, b in zip(idx, idx[1:]) if rate and ends[b] - ends[a] > 1.5 / rate)
    return {"rate": (len(idx) - 1) / span, "p50_ms": pick(0.5), "p99_ms": pick(0.99), "max_ms": took[-1] * 1e3,
            "ticks": len(idx), "late": late}


class Browser:
    def __init__(self) -> None:
        from playwright.sync_api import sync_playwright

        self._pw = sync_playwright().start()
        self.browser = self._pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)

    def open(self, url: str, count: bool = False):
        """A new context and page on ``url``; returns (context, page, goto -> ready seconds)."""
        context = self.browser.new_context(viewport={"width": 1280, "height": 800})
        if count:
            context.add_init_script(COUNTER)
        page = context.new_page()
        t0 = time.monotonic()
        page.goto(url)
        page.wait_for_function("() => window.studio !== undefined")
        page.evaluate("() => window.studio.ready")
        return context, page, time.monotonic() - t0

    def close(self) -> None:
        self.browser.close()
        self._pw.stop()


def measure_window(child: Child, seconds: float, page=None, port: int | None = None) -> dict:
    c0 = page.evaluate(COUNTS) if page is not None else None
    w0 = wire_sample(port) if page is not None and port else {}
    cpu0, busy0 = cpu_sample(child), machine_busy()
    t0 = time.monotonic()
    time.sleep(seconds)
    t1 = time.monotonic()
    cpu1, busy1 = cpu_sample(child), machine_busy()
    c1 = page.evaluate(COUNTS) if page is not None else None
    w1 = wire_sample(port) if page is not None and port else {}
    out = {"t0": t0, "t1": t1, "cpu_run": cpu_share(cpu0["run"], cpu1["run"], t1 - t0),
           "cpu_browser": cpu_share(cpu0["browser"], cpu1["browser"], t1 - t0)}
    out["cpu_other"] = max(0.0, (busy1 - busy0) / (t1 - t0) - out["cpu_run"] - out["cpu_browser"])
    if page is not None:
        out["counts"] = (c0, c1)
        out["wire"] = sum(b - w0.get(peer, 0) for peer, b in w1.items()) if w1 else None
    return out


class Case:
    """One fresh process of ``command`` (run or studio) on ``path``, measured over windows.

    Spawned ahead (it imports, then waits), started with :meth:`go`; stopped without waiting, so
    that its shutdown overlaps the next case's load and first tick (never a window).
    """

    def __init__(self, command: str, path: Path, dump: Path):
        self.command, self.path, self.dump = command, path, dump
        self.child = Child([sys.executable, "-c", CHILD, command, str(path), str(dump)], cwd=path.parent, stdin=True)
        self.done: dict[str, dict] = {}
        self.imported = False
        self.first_tick = self.page_open = float("nan")

    def wait_imported(self) -> None:
        if not self.imported:
            self.child.wait_for(r"^BENCH imported")
            self.imported = True

    def go(self) -> None:
        self.wait_imported()
        self.started = time.monotonic()
        assert self.child.proc.stdin is not None
        self.child.proc.stdin.write("go\n")
        self.child.proc.stdin.flush()

    def measure(self, windows: list[str], seconds: float, browser: Browser, previous: "Case | None",
                upcoming: "Case | None") -> None:
        """A window per entry of ``windows`` ("warm", "run", "nopage" or "page"), once ``previous``
        has exited and ``upcoming`` has done its imports."""
        child = self.child
        context = page = url = port = None
        try:
            if self.command == "studio":
                _, m = child.wait_for(r"flowgraph studio: (http://\S+:(\d+)/\S*)")
                url, port = m.group(1), int(m.group(2))
            first, _ = child.wait_for(r"^BENCH first tick")
            self.first_tick = first - self.started
            if previous is not None:
                previous.finish()
            if upcoming is not None:
                upcoming.wait_imported()
            for i, name in enumerate(windows):
                if name == "page":
                    context, page, self.page_open = browser.open(url, count=True)
                    start = max(first + WARMUP, time.monotonic() + SETTLE)
                elif i > 0 and windows[i - 1] == "page":
                    context.close()
                    context = page = None
                    start = time.monotonic() + SETTLE
                else:
                    start = first + (WARMUP if name != "warm" else 0.0)
                time.sleep(max(0.0, start - time.monotonic()))
                self.done[name] = measure_window(child, seconds, page, port)
        finally:
            if context is not None:
                context.close()
            child.terminate()

    def finish(self) -> dict[str, dict]:
        """Wait for the process to exit; the windows' statistics by name."""
        if "data" not in self.__dict__:
            code = self.child.stop()
            self.data = json.loads(self.dump.read_text()) if self.dump.exists() else {"ends": []}
            if not self.data["ends"]:
                raise RuntimeError(f"{self.command}: exit {code}, no ticks\n" + "".join(self.child.tail))
            rate = None if "unpaced" in self.path.name else 50.0
            for w in self.done.values():
                w.update(steady(self.data, w["t0"], w["t1"], rate))
                # the mock board's watchdog (1 s without a byte from the host) tripping in the window
                w["watchdog"] = sum(1 for when, line in self.child.lines
                                    if "watchdog stopped" in line and w["t0"] <= when <= w["t1"] + 0.5)
        return self.done


def pct(spread: float, n: int) -> str:
    """A spread for the table ("-" from a single repeat)."""
    return f"{spread:6.1%}" if n > 1 else f"{'-':>6s}"


def best(values: list[float], higher: bool) -> tuple[float, float]:
    """The best value and the spread (1 - 3rd best / best when higher is better, else 3rd best / best - 1)."""
    runs = sorted(values, reverse=higher)
    third = runs[min(2, len(runs) - 1)]
    return runs[0], (1 - third / runs[0] if higher else third / runs[0] - 1) if runs[0] else 0.0


CASES = (("run", "flowgraph run (without)"), ("nopage", "studio, no page"), ("page", "studio + page (with)"))


def part_tick_loop(folder: Path, browser: Browser, repeats: int, seconds: dict[str, float]
                   ) -> tuple[int, dict, list[float]]:
    files = {"paced": variant(folder, None), "unpaced": variant(folder, UNPACED_RATE)}
    # the plan: one untimed run first (builds and caches the IK table, warms the disk cache), then
    # per schedule the repeats, run first and studio first in turn, the studio's two windows in turn
    plan: list[tuple[str, str, Path, list[str]]] = [("warm", "run", files["paced"], ["warm"])]
    for mode, path in files.items():
        for r in range(repeats):
            order = [("run", ["run"]), ("studio", ["nopage", "page"] if r % 2 == 0 else ["page", "nopage"])]
            plan += [(mode, command, path, windows) for command, windows in (order[::-1] if r % 2 else order)]
    cases: dict[str, list[Case]] = {mode: [] for mode in ("warm", *files)}
    previous = None
    current = Case(plan[0][1], plan[0][2], folder / "case0.json")
    for i, (mode, command, path, windows) in enumerate(plan):
        current.go()
        upcoming = Case(plan[i + 1][1], plan[i + 1][2], folder / f"case{i + 1}.json") if i + 1 < len(plan) else None
        current.measure(windows, 1.0 if mode == "warm" else seconds[mode], browser, previous, upcoming)
        cases[mode].append(current)
        progress(f"{mode} {command}: first tick {current.first_tick:.1f} s after go"
                 + (f", page open in {current.page_open:.1f} s" if command == "studio" else ""))
        previous, current = current, upcoming
    previous.finish()
    del cases["warm"]
    results: dict[str, dict[str, list[dict]]] = {}
    for mode, done in cases.items():
        results[mode] = {name: [c.finish()[name] for c in done if name in c.finish()] for name, _ in CASES}

    how = f"best of {repeats} interleaved repeats" if repeats > 1 else "one repeat per case"
    print(f"1. tick loop of {GRAPH.relative_to(ROOT)} on the mock board: {how}, "
          f"windows of {seconds['paced']:g} s (paced) / {seconds['unpaced']:g} s (unpaced) from {WARMUP:g} s after "
          f"the first tick; spread: 3rd best vs best; target: with the page at most {TARGET_SLOWER:.0%} slower than "
          f"flowgraph run\n")
    print(f"{'schedule':9s} {'case':25s} {'rate':>10s} {'spread':>7s} {'p50 ms':>7s} {'spread':>7s} "
          f"{'p99 ms':>7s} {'spread':>7s} {'late':>5s} {'wdog':>5s} {'cpu run':>8s} {'cpu page':>8s} {'other':>6s} {'vs run':>7s} {'vs no page':>10s}  verdict")
    misses = 0
    for mode, by_case in results.items():
        figures = {}
        for name, label in CASES:
            ws = by_case[name]
            rate, rs = best([w["rate"] for w in ws], True)
            p50, s50 = best([w["p50_ms"] for w in ws], False)
            p99, s99 = best([w["p99_ms"] for w in ws], False)
            figures[name] = rate
            late = max(w["late"] for w in ws)
            watchdog = sum(w["watchdog"] for w in ws)
            cpu_run = statistics.median(w["cpu_run"] for w in ws)
            cpu_page = statistics.median(w["cpu_browser"] for w in ws)
            cpu_other = statistics.median(w["cpu_other"] for w in ws)
            vs_run = "" if name == "run" else f"{rate / figures['run'] - 1:+6.1%}"
            vs_nopage = f"{rate / figures['nopage'] - 1:+6.1%}" if name == "page" else ""
            verdict = ""
            if name == "page":
                good = rate >= (1 - TARGET_SLOWER) * figures["run"]
                misses += not good
                verdict = "PASS" if good else "MISS"
            n = len(ws)
            print(f"{mode + (' 50 Hz' if mode == 'paced' else ''):9s} {label:25s} {rate:7.1f} Hz {pct(rs, n)} "
                  f"{p50:7.3f} {pct(s50, n)} {p99:7.2f} {pct(s99, n)} {late if mode == 'paced' else '':>5} {watchdog:5d} "
                  f"{cpu_run:7.0%} {cpu_page:8.0%} {cpu_other:6.0%} {vs_run:>7s} {vs_nopage:>10s}  {verdict}", flush=True)
    print("   late: the most tick-to-tick gaps over 1.5 periods in a window; wdog: the mock board's watchdog "
          "stopping the axes (no byte from the host for 1 s), all windows; cpu: share of one core (2 cores: 200 %), "
          "median window; run = the measured process with its physics worker, page = Chromium + the Playwright "
          "driver, other = the rest of the machine (not this bench: another program's load makes the figures noisy)")
    reference = [c.page_open for c in cases["paced"] if c.command == "studio"]
    return misses, results, reference


def part_traffic(results: dict) -> None:
    print("\n2. websocket traffic to the page (the 'studio + page' windows above, summed per schedule)\n")
    print(f"{'schedule':9s} {'ticks/s':>8s} {'tick msgs/s':>11s} {'(windows)':>11s} {'msgs/tick':>9s} {'bytes/tick':>10s} "
          f"{'bytes/s':>9s} {'bytes/msg':>9s} {'wire bytes/s':>12s}   studio status line (median): rate, p50, p99")
    first_other = None
    for mode, by_case in results.items():
        ws = by_case["page"]
        secs = sum(w["t1"] - w["t0"] for w in ws)
        b = sum(w["counts"][1]["bytes"] - w["counts"][0]["bytes"] for w in ws)
        msgs = sum(w["counts"][1]["messages"] - w["counts"][0]["messages"] for w in ws)
        tmsgs = sum(w["counts"][1]["tickMessages"] - w["counts"][0]["tickMessages"] for w in ws)
        tbytes = sum(w["counts"][1]["tickBytes"] - w["counts"][0]["tickBytes"] for w in ws)
        ticks = sum(w["counts"][1]["lastTick"] - w["counts"][0]["lastTick"] for w in ws)
        wires = [w["wire"] for w in ws]
        wire = f"{sum(wires) / secs:12,.0f}" if all(x is not None for x in wires) else f"{'n/a':>12s}"
        status = [w["counts"][1]["status"] for w in ws if w["counts"][1]["status"]]
        med = lambda k: statistics.median(s[k] for s in status) if status else float("nan")  # noqa: E731
        per = [(w["counts"][1]["tickMessages"] - w["counts"][0]["tickMessages"]) / (w["t1"] - w["t0"]) for w in ws]
        print(f"{mode:9s} {ticks / secs:8.1f} {tmsgs / secs:11.1f} {f'{min(per):.0f} - {max(per):.0f}':>11s} {msgs / ticks:9.3f} {b / ticks:10.1f} "
              f"{b / secs:9,.0f} {tbytes / max(tmsgs, 1):9.0f} {wire}   {med('rate'):.1f} Hz, "
              f"{med('p50_ms'):.3f} ms, {med('p99_ms'):.2f} ms")
        first_other = first_other or ws[0]["counts"][1]["other"]
    if first_other:
        print("   at connect: " + ", ".join(f"{kind} {n / 1024:,.1f} kB" for kind, n in first_other)
              + "; bytes: event.data (UTF-8); wire: TCP payload sent on the connection")


# -- part 3: opening a big graph ---------------------------------------------------------------

def lattice(width: int, layers: int) -> str:
    """A core.timer feeding ``layers`` rows of ``width`` core.expression nodes, each reading two above."""
    lines = ["flowgraph: 1", "name: lattice", "nodes:", "  clock: {type: core.timer}"]
    above = ["clock.elapsed"] * width
    for k in range(layers):
        row = []
        for j in range(width):
            nid = f"n{k}_{j}"
            if k == 0:
                lines.append(f"  {nid}: {{type: core.expression, params: {{expr: \"t * c\", c: {j + 1}}}, in: {{t: clock.elapsed}}}}")
            else:
                lines.append(f"  {nid}: {{type: core.expression, params: {{expr: \"(a + b) * 0.5\"}}, "
                             f"in: {{a: {above[j]}, b: {above[(j + 1) % width]}}}}}")
            row.append(f"{nid}.result")
        above = row
    return "\n".join(lines) + "\n"


def part_open(folder: Path, browser: Browser, repeats: int, reference: list[float]) -> None:
    width, layers = LATTICE
    path = folder / "lattice.yaml"
    path.write_text(lattice(width, layers), encoding="utf-8")
    rows: dict[str, list[float]] = {}
    nodes = sizes = None
    for r in range(repeats):
        progress(f"{width * layers}-node graph: repeat {r + 1}/{repeats}")
        child = Child([sys.executable, "-m", "flowgraph.cli", "studio", path.name, "--no-browser"], cwd=folder)
        try:
            when, m = child.wait_for(r"flowgraph studio: (http://\S+)")
            rows.setdefault("startup", []).append(when - child.started)
            for which in ("first", "second"):
                context, page, took = browser.open(m.group(1), count=True)
                t = page.evaluate("() => window.studio.timings")
                rows.setdefault(f"{which} ready", []).append(took)
                rows.setdefault(f"{which} graph", []).append(t["firstGraphAt"] / 1e3)
                rows.setdefault(f"{which} drawn", []).append(t["firstGraphMs"] / 1e3)
                if nodes is None:
                    nodes = page.evaluate("() => window.studio.graph._nodes.length")
                    sizes = page.evaluate("() => window.__bench.other")
                context.close()
        finally:
            child.stop()
    print(f"\n3. opening a {width * layers}-node graph ({width} x {layers} core.expression lattice fed by a "
          f"core.timer, no ui positions; {nodes} nodes on the canvas): best of {repeats} fresh studio processes\n")
    print(f"{'':50s} {'best':>8s} {'spread':>7s}   all")
    labels = {"startup": "studio process start -> URL line",
              "first ready": "page.goto -> studio.ready, the process's 1st page",
              "first graph": "  in page: navigation start -> graph message",
              "first drawn": "  in page: graph message -> drawn",
              "second ready": "page.goto -> studio.ready, 2nd page",
              "second graph": "  in page: navigation start -> graph message",
              "second drawn": "  in page: graph message -> drawn"}
    for key, label in labels.items():
        b, s = best(rows[key], False)
        print(f"{label:50s} {b:6.3f} s {pct(s, len(rows[key]))}   " + " ".join(f"{v:.2f}" for v in rows[key]))
    if reference:
        b, s = best(reference, False)
        print(f"{'reference: live_track (19 nodes), 1st page, part 1':50s} {b:6.3f} s {pct(s, len(reference))}   "
              + " ".join(f"{v:.2f}" for v in reference))
    if sizes:
        print("   messages at connect: " + ", ".join(f"{kind} {n / 1024:,.1f} kB" for kind, n in sizes)
              + "; the 1st page of a process waits for the node catalogue (every plugin loaded), later ones do not")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="one repeat per case, 4 s windows; 2 openings")
    args = ap.parse_args(argv)
    repeats = 1 if args.quick else 3
    seconds = {"paced": 4.0, "unpaced": 4.0} if args.quick else {"paced": 6.0, "unpaced": 6.0}
    open_repeats = 2 if args.quick else 3
    browser = Browser()
    try:
        with tempfile.TemporaryDirectory(prefix="flowgraph-bench-studio-") as tmp:
            folder = Path(tmp)
            (folder / "out").mkdir()
            misses, results, reference = part_tick_loop(folder, browser, repeats, seconds)
            part_traffic(results)
            part_open(folder, browser, open_repeats, reference)
    finally:
        Child.stop_all()
        browser.close()
    other = [w["cpu_other"] for by_case in results.values() for ws in by_case.values() for w in ws]
    if statistics.median(other) > 0.25:
        print(f"\nWARNING: other programs kept {statistics.median(other):.0%} of a core busy during the median "
              f"window (max {max(other):.0%}): the figures above are disturbed by them; run again on a quiet machine")
    print(f"\ntarget (with the page at most {TARGET_SLOWER:.0%} slower than flowgraph run): "
          f"{'met on both schedules' if not misses else f'{misses} of 2 missed'}; "
          f"the bench took {time.monotonic() - T_START:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
