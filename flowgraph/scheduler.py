"""The reactive scheduler: expire, then solve in topological order.

It follows Grasshopper's two phases.  Setting an input, or a tick of a
time-driven node, *expires* a node; :meth:`Scheduler.solve` then runs the
expired nodes in topological order, each exactly once.  A node whose new
outputs equal its old ones (cheap equality: scalars by value, numpy arrays by
value) does not expire its consumers, so a change stops spreading as soon as
it stops mattering.

State lives in one object, documented field by field in :class:`Scheduler`.
The layout is chosen for the hot path:

* every value is a *slot* in one flat list ``values``: each output port has a
  slot, each unwired input a constant slot, each delayed wire a slot of its own;
  an input reads exactly one slot, so a node's inputs are a tuple of integers;
* "expired" is a ``bytearray`` indexed by topological position; solving scans
  it from the lowest expired position upward, so order costs nothing at solve
  time and no heap or recursion is needed (a 100,000-node chain is fine);
* each node has a *runner*, a closure made once per graph change that reads its
  input slots, calls ``compute``, compares and stores its outputs and expires
  their consumers;
* nodes of one output and one to three inputs (most of any graph) are run
  *inline* by :meth:`Scheduler.solve`, without a runner call: the loop reads
  their slots, calls ``compute`` and compares and stores right there.  Any
  shape gets this, chains, fan-outs, lattices or random DAGs alike; everything
  observable (order, status, warnings, errors, the equality cut-off) is the
  same as the runner's, which a node with a pending status change takes.
  When a node's output has one reader and it is the next node in the order (a
  chain, of any arity, or a run inside a lattice), that node runs straight
  away instead of being expired and found again;
* a chain of formula nodes whose compute says what it computes as text
  (``compute.fusable``: pure scalar arithmetic) is a *fused run*: one generated
  function computes, compares and stores them all, and says how far it got; a
  node whose inputs are not Python scalars, or whose formula raises, is left to
  its general path, so lists, skips and errors come out exactly as unfused
  (:mod:`flowgraph.fusion`).  A run is used only while none of its nodes is
  watched.

Errors stay on the node that raised them: its outputs become ``MISSING``,
consumers that would read a ``MISSING`` value are *skipped* (and say which
upstream node failed), the rest of the graph still runs, and the failed node
is expired again at the next tick so it retries.  Status bookkeeping never
touches the hot path: a node whose status must change on its next run has its
runner flagged (``_watching``): it then runs through :meth:`Scheduler._run_watched`.

Warnings stay on their node too: ``flowgraph.warn`` appends to this scheduler's own
collector, which a context variable binds for the length of each solve (and of the tick
calls), and the scheduler moves what it holds onto the status of the node that just ran
(:mod:`flowgraph.context`).  No state is shared between schedulers, so two graphs solving at
once never mix their warnings, and the per-node cost is one truth test of a list.

Delayed wires (``delay: k``) carry the value their source had ``k`` ticks ago;
they are updated at the start of each tick (:meth:`Scheduler.begin_tick`) and
are the only legal way to close a cycle.  Inside a cycle, when the source had
no value then (it failed or was skipped), the wire holds its last value, so a
node that fails once in a feedback loop recovers on its retry; outside one,
the consumer is skipped and names the producer, like any other consumer.
"""
from __future__ import annotations

import functools
import time
import traceback
from array import array
from collections import deque
from dataclasses import dataclass, field
from threading import get_ident
from typing import Any, Callable, Sequence

import numpy as np

from .context import _enter, _new_running, _running
from .errors import NodeError
from . import fusion
from .fusion import MAX_RUN, fusable, fused_run
from .interrupts import from_user
from .node import Input
from .spec import ResolvedNode

__all__ = ["MISSING", "NodeStatus", "Scheduler", "values_equal"]


class _Missing:
    """The value of an output whose node failed or was skipped."""

    __slots__ = ()

    def __repr__(self) -> str:
        return "MISSING"

    def __bool__(self) -> bool:
        return False


MISSING: Any = _Missing()


class UpstreamMissing(Exception):
    """Raised by a runner when one of its inputs is MISSING."""


def values_equal(a: Any, b: Any) -> bool:
    """Cheap value equality for change detection; unknown objects compare by identity or ``==``."""
    if a is b:
        return True
    ta = type(a)
    if ta is not type(b):
        return False
    if ta is float or ta is int or ta is str or ta is bool:
        return a == b
    if ta is np.ndarray:
        return a.shape == b.shape and a.dtype == b.dtype and bool(np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))
    if ta is list or ta is tuple:
        return len(a) == len(b) and all(values_equal(x, y) for x, y in zip(a, b))
    if ta is dict:
        return a.keys() == b.keys() and all(values_equal(a[k], b[k]) for k in a)
    try:
        result = a == b
    except Exception:
        return False
    return result is True or (isinstance(result, (bool, np.bool_)) and bool(result))


@dataclass
class NodeStatus:
    """What a node last did: ``pending`` (never ran), ``ok``, ``error`` or ``skipped``."""

    state: str = "pending"
    message: str = ""
    warnings: list[str] = field(default_factory=list)
    traceback: str = ""

    def as_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"state": self.state}
        if self.message:
            d["message"] = self.message
        if self.warnings:
            d["warnings"] = list(self.warnings)
        return d


@dataclass
class _Delay:
    source: int            # slot of the source output
    target: int            # slot read by the consumer
    consumer: int          # topological position of the consumer
    delay: int
    initial: Any
    history: deque
    in_cycle: bool = False  # the wire closes a feedback loop (its consumer feeds its source)


_PASS, _CHECK_LIST, _WRAP_LIST = 0, 1, 2


def _input_mode(inp: Input, source_type: Any | None) -> int:
    """How a runner must treat values arriving at this input."""
    declared = inp.port_type
    if declared.is_list:
        return _PASS if source_type is not None and source_type.is_list else _WRAP_LIST
    if inp.access == "list":
        return _PASS
    if declared.kind == "any" or source_type is None or source_type.kind == "any" or source_type.is_list:
        return _CHECK_LIST
    return _PASS


class Scheduler:
    """Runs one resolved graph.

    Fields (all private to the engine; :class:`flowgraph.Graph` is the public face):

    ``nodes``        resolved nodes in topological order; position = index here
    ``position``     node id -> position
    ``instances``    the object whose ``compute`` runs, per position
    ``values``       every slot's current value (see module docstring)
    ``out_slot``     per position: output port -> slot
    ``in_slot``      per position: input port -> slot it reads
    ``const_slot``   (node id, input port) -> slot, for unwired inputs (``set`` writes here)
    ``consumers``    per slot: positions of the nodes that read it
    ``delays``       delayed wires, updated at the start of each tick
    ``expired``      bytearray over positions: 1 = must run in the next solve
    ``low``          lowest position that may be expired (where solve starts scanning)
    ``runners``      per position: the closure that runs the node
    ``status``       per position: :class:`NodeStatus`
    ``time_driven``  positions of nodes with ``tick(dt)``
    ``failed``       positions that failed in this tick (retried at the next)
    ``inline``       per position: what solve() needs to run the node inline, or None
    ``_warnings``    the collector bound while this scheduler solves or ticks: where ``flowgraph.warn``
                     goes (:mod:`flowgraph.context`); emptied onto a node's status after its compute
    ``_kept_warnings`` warnings raised in ``tick()`` or ``setup()``, kept through the next compute
    ``profile``      None, or per position (seconds spent, runs) while timing nodes
    ``ticks``        ticks begun so far
    """

    def __init__(self, nodes: Sequence[ResolvedNode], instances: Sequence[Any]):
        self.nodes = list(nodes)
        n = len(self.nodes)
        self.position = {rn.id: i for i, rn in enumerate(self.nodes)}
        self.instances = list(instances)
        self.expired = bytearray(n)
        self.low = n
        self.status = [NodeStatus() for _ in range(n)]
        self.failed: set[int] = set()
        self._warnings: list[str] = []   # the running collector during solve() and begin_tick()
        self._kept_warnings: dict[int, list[str]] = {}   # from tick() or setup(), kept through compute
        self.profile: tuple[list[float], list[int]] | None = None  # per node: seconds, runs (when timing)
        self._slot_names: dict[int, str] | None = None   # slot -> 'node.port', for skip messages
        self.ticks = 0
        self.last_run_count = 0
        self.time_driven = [i for i, rn in enumerate(self.nodes) if rn.type.time_driven]
        self._lay_out_slots()
        self._mark_feedback_delays()
        self._build_runners()
        self.expire_all()

    def _lay_out_slots(self) -> None:
        """Give every output, unwired input and delayed wire its slot; note who reads each slot.

        Sets ``values``, ``out_slot``, ``in_slot``, ``const_slot``, ``delays``, ``consumers`` and
        ``_modes`` (per node, per input: how a runner treats an arriving list).
        """
        self.values: list[Any] = []
        self.out_slot: list[dict[str, int]] = []
        self.in_slot: list[dict[str, int]] = []
        self.const_slot: dict[tuple[str, str], int] = {}
        self.delays: list[_Delay] = []
        consumers: list[list[int]] = []

        def new_slot(value: Any = MISSING) -> int:
            self.values.append(value)
            consumers.append([])
            return len(self.values) - 1

        for rn in self.nodes:
            self.out_slot.append({port: new_slot() for port in rn.outputs})
        modes: list[list[int]] = []
        for i, rn in enumerate(self.nodes):
            slots: dict[str, int] = {}
            node_modes: list[int] = []
            for port, inp in rn.inputs.items():
                w = rn.wires.get(port)
                if w is None:
                    s = new_slot(rn.constants.get(port))
                    self.const_slot[(rn.id, port)] = s
                    declared = inp.port_type
                    node_modes.append(_input_mode(inp, None if declared.kind == "any" else declared))
                else:
                    src = self.nodes[self.position[w.node]]
                    source = self.out_slot[self.position[w.node]][w.port]
                    if w.delay:
                        s = new_slot(w.initial)
                        self.delays.append(_Delay(source, s, i, w.delay, w.initial, deque(maxlen=w.delay)))
                    else:
                        s = source
                    node_modes.append(_input_mode(inp, src.outputs[w.port].port_type))
                slots[port] = s
                consumers[s].append(i)
            self.in_slot.append(slots)
            modes.append(node_modes)
        self.consumers: list[tuple[int, ...]] = [tuple(sorted(set(c))) for c in consumers]
        self._modes = modes

    def _build_runners(self) -> None:
        """Per node: its inline entry, or its runner; every node starts watched.

        Memory is per node, so nothing is made that a node may never need: an inline node gets a
        runner (and any node a list matcher) only when a run takes that path, and watching is a
        flag, not a wrapper (a 100,000-node graph saved about 1.2 kB a node).
        """
        n = len(self.nodes)
        self._matchers: list[Callable[[tuple], Any] | None] = [None] * n
        # Nodes of one output and up to three inputs run inline in solve(); None = use runners[i].
        self._inline_plain: list[tuple | None] = [self._make_inline(i) for i in range(n)]
        self.runners: list[Callable[[], None] | None] = [
            None if self._inline_plain[i] is not None else self._make_runner(i) for i in range(n)]
        # every node starts watched (as _watch(i) for each i): its first run records its status
        self._watching = bytearray(b"\x01") * n
        self.inline: list[tuple | None] = [None] * n
        self._find_runs()

    # -- fused runs (flowgraph.fusion) -------------------------------------------------------
    def _find_runs(self) -> None:
        """Chains of fusable formula nodes, each run solved by one generated function.

        ``_runs[r]`` is ``[start, length, function (None until the run is first used), members
        watched, consumers of the last output]``; a run is used (``fused[start] = r``, and its
        first node leaves the inline path) only while none of its members is watched, and never
        while timing nodes (that solve runs every node through its runner).
        """
        self._runs: list[list] = []
        self._run_index: array | None = None     # per position: its run, or -1 (when there are runs)
        self.fused: dict[int, int] = {}
        plain = self._inline_plain
        n = len(plain) if fusion.ENABLED else 0
        i = 0
        while i < n:
            fast = plain[i]
            if fast is None or fast[5] != i + 1 or fusable(fast[0]) is None:
                i += 1
                continue
            j = i + 1
            while j < n and j - i < MAX_RUN:
                f = plain[j]
                if f is None or fusable(f[0]) is None:
                    break
                j += 1
                if f[5] != j:       # its result has other readers: the run ends with it
                    break
            if j - i >= 2:
                last = plain[j - 1][2]
                if self._run_index is None:
                    self._run_index = array("i", [-1]) * n
                self._run_index[i:j] = array("i", [len(self._runs)]) * (j - i)
                self._runs.append([i, j - i, None, j - i, self.consumers[last]])
            i = j

    def _count_watched(self, i: int, change: int) -> None:
        """Node i started (+1) or stopped (-1) being watched: its run is used only with none watched."""
        r = self._run_index[i]
        if r < 0:
            return
        run = self._runs[r]
        run[3] += change
        start = run[0]
        if change > 0 and run[3] == 1:
            self._stop_using(run)
        elif change < 0 and run[3] == 0:
            self.fused[start] = r
            self.inline[start] = None      # the solve loop reaches it through `fused`
            if run[2] is None:
                # made now, in the solve that ran its last watched member (which allocates anyway),
                # not in the first solve that uses it: that one may be a one-change re-solve
                self._fused_function(r)

    def _stop_using(self, run: list) -> None:
        """Its nodes run one by one again: its first node back on the inline path (unless watched)."""
        start = run[0]
        self.fused.pop(start, None)
        self.inline[start] = None if self._watching[start] else self._inline_plain[start]

    def _fused_function(self, r: int) -> Callable[[], int]:
        run = self._runs[r]
        fn = run[2]
        if fn is None:
            start, length = run[0], run[1]
            members = range(start, start + length)
            plain = self._inline_plain
            try:
                fn = fused_run(self.values, [plain[k][:3] for k in members])
            except Exception:       # the source check refused it (defence in depth): never fuse it
                fn = None
            if fn is None:          # not fusable after all: its nodes run one by one, for good
                run[3] = len(self.nodes) + 1
                self._stop_using(run)
                return lambda: 0
            run[2] = fn
        return fn

    def _runner(self, i: int) -> Callable[[], None]:
        """Node i's runner, made on first need."""
        run = self.runners[i]
        if run is None:
            run = self.runners[i] = self._make_runner(i)
        return run

    def _match(self, i: int, args: tuple) -> Any:
        """Longest-list matching of node i's compute over ``args`` (the matcher made on first need)."""
        m = self._matchers[i]
        if m is None:
            rn = self.nodes[i]
            m = self._matchers[i] = _matcher(self.instances[i].compute, self._modes[i],
                                             None if len(rn.outputs) == 1 else tuple(rn.outputs))
        return m(args)

    # -- runners ----------------------------------------------------------------------------------
    def _make_runner(self, i: int) -> Callable[[], None]:
        """The closure that runs node i through the general path (any arity, any outputs).

        solve() runs most nodes inline instead (:meth:`_make_inline`); runners serve the rest,
        a node whose status must change on its next run, and timed solves.
        """
        return self._make_general_runner(i)

    def _make_general_runner(self, i: int) -> Callable[[], None]:
        """Any arity, any number of outputs; list inputs wrapped, longest-list matching on request."""
        call = self.instances[i].compute
        values, expired, consumers = self.values, self.expired, self.consumers
        ins = tuple(self.in_slot[i].values())
        modes = tuple(self._modes[i])
        outs = tuple(self.out_slot[i].values())
        out_names = tuple(self.out_slot[i])
        single = len(outs) == 1
        missing = MISSING
        same = values_equal
        match = functools.partial(self._match, i)
        any_check = _CHECK_LIST in modes
        wraps = tuple(k for k, m in enumerate(modes) if m == _WRAP_LIST)
        node_id = self.nodes[i].id

        def run() -> None:
            args = [values[s] for s in ins]
            for a in args:
                if a is missing:
                    raise UpstreamMissing
            for k in wraps:
                if type(args[k]) is not list:
                    args[k] = [args[k]]
            if any_check and any(m == _CHECK_LIST and type(a) is list for m, a in zip(modes, args)):
                out = match(tuple(args))
            else:
                out = call(*args)
            if single:
                results: Sequence[Any] = (out,)
            else:
                results = _split(out, out_names, node_id)
            for o, new in zip(outs, results):
                old = values[o]
                if new is old or same(new, old):
                    continue
                values[o] = new
                for j in consumers[o]:
                    expired[j] = 1
        return run

    def _make_inline(self, i: int) -> tuple | None:
        """The data solve() needs to run node i without a runner call, or None.

        Nodes of one output and one to three inputs (none wrapped into a list) qualify:
        ``(call, ins, out_slot, consumers, check_lists, next)``, where ``ins`` is the
        input slot itself for one input (no tuple to unpack) and a tuple of slots otherwise, and
        a lone consumer is stored as an int (expiring it then needs no loop).  ``next`` is
        ``i + 1`` when that node is the output's only reader (whatever its other inputs), else
        -1: solve() then runs it straight away instead of expiring it and scanning for it.
        """
        ins, outs, modes = tuple(self.in_slot[i].values()), tuple(self.out_slot[i].values()), self._modes[i]
        if not 1 <= len(ins) <= 3 or len(outs) != 1 or _WRAP_LIST in modes:
            return None
        oc = self.consumers[outs[0]]
        nxt = i + 1 if oc == (i + 1,) else -1
        return (self.instances[i].compute, ins[0] if len(ins) == 1 else ins, outs[0],
                oc[0] if len(oc) == 1 else oc, _CHECK_LIST in modes, nxt)

    # -- status bookkeeping off the hot path ----------------------------------------------------
    def _watch(self, i: int) -> None:
        """Make node i's next run update its status (it then runs through :meth:`_run_watched`)."""
        if not self._watching[i]:
            self._watching[i] = 1
            if self._runs:
                self._count_watched(i, 1)
        self.inline[i] = None

    def _run_watched(self, i: int) -> None:
        """Run node i through its runner, then record that it ran well (an exception skips that)."""
        run = self._runner(i)
        run()
        status = self.status[i]
        status.state, status.message, status.traceback = "ok", "", ""
        kept = self._kept_warnings.pop(i, None)
        if kept:   # from this tick's tick() (or setup): they stay through this compute, not the next
            status.warnings = kept
            return
        status.warnings = []
        self._watching[i] = 0
        fast = self._inline_plain[i]
        if fast is not None:
            self.inline[i] = fast
            if self.profile is None:
                self.runners[i] = None     # an inline node's runner is only for watched runs
        if self._runs:
            self._count_watched(i, -1)

    def _fail(self, i: int, exc: BaseException) -> None:
        st = self.status[i]
        st.state = "error"
        st.message = f"{type(exc).__name__}: {exc}"
        st.traceback = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
        st.warnings = []
        self.failed.add(i)
        self._clear_outputs(i)
        self._watch(i)

    def _skip(self, i: int) -> None:
        st = self.status[i]
        culprits = []
        for port, s in self.in_slot[i].items():
            if self.values[s] is MISSING:
                culprits.append(self._producer_of(s) or port)
        st.state = "skipped"
        st.message = "upstream " + ", ".join(sorted(set(culprits))) + " has no value (failed or skipped)"
        st.warnings = []
        self._clear_outputs(i)
        self._watch(i)

    def _producer_of(self, slot: int) -> str | None:
        """``node.port`` whose value a slot holds (through a delay too), or None for a constant."""
        if self._slot_names is None:   # built on the first skip: a failing chain would rescan per node
            names = {s: f"{rn.id}.{port}" for rn, outs in zip(self.nodes, self.out_slot)
                     for port, s in outs.items()}
            for d in self.delays:
                names[d.target] = names[d.source]
            self._slot_names = names
        return self._slot_names.get(slot)

    def _clear_outputs(self, i: int) -> None:
        for s in self.out_slot[i].values():
            if self.values[s] is not MISSING:
                self.values[s] = MISSING
                for j in self.consumers[s]:
                    self.expire(j)   # also from begin_tick, outside a solve: keep `low` right

    def _take_warnings(self, i: int) -> None:
        """Move what the collector holds onto node i's status (it ran last)."""
        pending = self._warnings
        self.status[i].warnings = self.status[i].warnings + pending
        pending.clear()
        self._watch(i)

    def keep_warnings(self, i: int, messages: Sequence[str]) -> None:
        """Warnings node i raised outside a solve (its ``setup``): shown through its next compute."""
        if messages:
            self._kept_warnings.setdefault(i, []).extend(messages)
            self.status[i].warnings = self.status[i].warnings + list(messages)
            self._watch(i)

    # -- the two phases -----------------------------------------------------------------------
    def expire(self, i: int) -> None:
        self.expired[i] = 1
        if i < self.low:
            self.low = i

    def expire_all(self) -> None:
        n = len(self.nodes)
        self.expired[:] = b"\x01" * n
        self.low = 0

    def solve(self) -> int:
        """Run every expired node once, in topological order; return how many ran.

        ``flowgraph.warn`` inside a compute goes to this scheduler's collector, bound for the
        length of the solve and emptied onto each node's status right after that node ran.
        """
        n = len(self.expired)
        first = self.expired.find(1, self.low) if self.low < n else -1
        if first < 0:                   # nothing expired: nothing to bind either
            self.low = n
            self.last_run_count = 0
            return 0
        pending = self._warnings
        if pending:
            pending.clear()             # nothing left over from an interrupted solve
        # push this scheduler's collector (flowgraph.context._enter, inlined: solve() runs every tick)
        running = _running.get()
        if running is None or running.thread != get_ident():
            running = _new_running()
        stack = running.stack
        stack.append(pending)
        try:
            ran = self._solve_timed(first) if self.profile is not None else self._solve(first)
        finally:
            stack.pop()
        self.low = n
        self.last_run_count = ran
        return ran

    def _solve(self, i: int) -> int:
        """solve()'s loop.  One loop on purpose: it is the hot path, and a helper call per node would cost.

        Inline nodes (:meth:`_make_inline`) are read, computed, compared and stored right here;
        the others run their runner.  The compare-and-store lines repeat the general runner's.
        """
        expired, runners, inline, values = self.expired, self.runners, self.inline, self.values
        watching = self._watching
        fused, runs = self.fused, self._runs
        match = self._match
        pending = self._warnings
        missing = MISSING
        same = values_equal
        n = len(expired)
        ran = 0
        while i >= 0:
            expired[i] = 0
            ran += 1
            fast = inline[i]
            try:
                if fast is None:
                    if watching[i]:
                        self._run_watched(i)
                    elif i in fused:
                        # a fused run (flowgraph.fusion): its return says how far it got
                        r = fused[i]
                        k = (runs[r][2] or self._fused_function(r))()
                        m = runs[r][1]
                        if k == m:              # all ran, the last result changed
                            expired[i:i + m] = bytes(m)
                            ran += m - 1
                            for j in runs[r][4]:
                                expired[j] = 1
                            i += m - 1
                        elif k < 0:             # node -k-1 ran, unchanged: the change stops
                            expired[i:i - k] = bytes(-k)
                            ran -= k + 1
                            i -= k + 1
                        elif k:                 # node k must run its general way: the loop finds it
                            expired[i:i + k] = bytes(k)
                            ran += k - 1
                            expired[i + k] = 1
                            i += k - 1
                        else:
                            self._runner(i)()
                    else:
                        runners[i]()
                else:
                    while True:
                        call, ins, o, oc, chk, nxt = fast
                        if type(ins) is int:
                            x = values[ins]
                            if x is missing:
                                raise UpstreamMissing
                            out = match(i, (x,)) if chk and type(x) is list else call(x)
                        elif len(ins) == 2:
                            x = values[ins[0]]
                            y = values[ins[1]]
                            if x is missing or y is missing:
                                raise UpstreamMissing
                            if chk and (type(x) is list or type(y) is list):
                                out = match(i, (x, y))
                            else:
                                out = call(x, y)
                        else:
                            x = values[ins[0]]
                            y = values[ins[1]]
                            z = values[ins[2]]
                            if x is missing or y is missing or z is missing:
                                raise UpstreamMissing
                            if chk and (type(x) is list or type(y) is list or type(z) is list):
                                out = match(i, (x, y, z))
                            else:
                                out = call(x, y, z)
                        old = values[o]
                        t = type(out)
                        if t is float or t is int:
                            if type(old) is t and out == old:
                                break
                        elif out is old or same(out, old):
                            break
                        values[o] = out
                        if nxt < 0 or pending or inline[nxt] is None:
                            # the general way: expire the consumers, the outer loop reaches them
                            if type(oc) is int:
                                expired[oc] = 1
                            else:
                                for j in oc:
                                    expired[j] = 1
                            break
                        # the only reader is the next node in the order: run it straight away
                        i = nxt
                        expired[i] = 0
                        ran += 1
                        fast = inline[i]
            except UpstreamMissing:
                self._skip(i)
            except Exception as exc:  # the node's own failure stays on the node
                pending.clear()
                self._fail(i, exc)
            except (SystemExit, KeyboardInterrupt) as exc:   # a node's own sys.exit() too; not Ctrl-C
                if from_user(exc):
                    raise
                pending.clear()
                self._fail(i, exc)
            if pending:
                self._take_warnings(i)
            i += 1
            if i >= n:
                break
            if not expired[i]:
                i = expired.find(1, i)
        return ran

    def _solve_timed(self, i: int) -> int:
        """solve()'s loop when timing every node (``profile``); each node runs through its runner."""
        seconds, runs = self.profile
        expired, pending, watching = self.expired, self._warnings, self._watching
        clock = time.perf_counter
        ran = 0
        while i >= 0:
            expired[i] = 0
            ran += 1
            t0 = clock()
            try:
                if watching[i]:
                    self._run_watched(i)
                else:
                    self._runner(i)()
            except UpstreamMissing:
                self._skip(i)
            except Exception as exc:
                pending.clear()
                self._fail(i, exc)
            except (SystemExit, KeyboardInterrupt) as exc:
                if from_user(exc):
                    raise
                pending.clear()
                self._fail(i, exc)
            seconds[i] += clock() - t0
            runs[i] += 1
            if pending:
                self._take_warnings(i)
            i = expired.find(1, i + 1)
        return ran

    def _mark_feedback_delays(self) -> None:
        """Flag the delayed wires that close a loop: their consumer reaches their source node."""
        if not self.delays:
            return
        slot_owner = {slot: i for i, outs in enumerate(self.out_slot) for slot in outs.values()}
        delayed_from: dict[int, list[int]] = {}
        for d in self.delays:
            delayed_from.setdefault(d.source, []).append(d.consumer)
        for d in self.delays:
            goal, seen, todo = slot_owner.get(d.source), {d.consumer}, [d.consumer]
            while todo and goal not in seen:
                i = todo.pop()
                for slot in self.out_slot[i].values():
                    for j in (*self.consumers[slot], *delayed_from.get(slot, ())):
                        if j not in seen:
                            seen.add(j)
                            todo.append(j)
            d.in_cycle = goal in seen

    def begin_tick(self, dt: float) -> None:
        """Start a tick: shift delayed wires, retry failed nodes, tick time-driven nodes."""
        if self.ticks > 0:
            for d in self.delays:
                d.history.append(self.values[d.source])
                new = d.history[0] if len(d.history) == d.delay else d.initial
                if new is MISSING and d.in_cycle:
                    # inside a feedback loop, a tick on which the source had no value (it failed
                    # or was skipped) would starve the loop for good: hold the last value instead
                    continue
                if not values_equal(new, self.values[d.target]):
                    self.values[d.target] = new
                    self.expire(d.consumer)
        self.ticks += 1
        for i in self.failed:
            self.expire(i)
        self.failed.clear()
        if self.time_driven:
            self._warnings.clear()
            running = _enter(self._warnings)
            try:
                self._tick_nodes(dt)
            finally:
                running.pop()

    def _tick_nodes(self, dt: float) -> None:
        """Call ``tick(dt)`` on the time-driven nodes (the collector is bound); expire those that ask."""
        pending = self._warnings
        for i in self.time_driven:
            try:
                keep = self.instances[i].tick(dt)
            except (Exception, SystemExit, KeyboardInterrupt) as exc:
                if from_user(exc):
                    raise
                pending.clear()
                self._fail(i, exc)
                continue
            if pending:
                self._kept_warnings[i] = list(pending)
                self.status[i].warnings = []
                self._take_warnings(i)
            if keep is not False:
                self.expire(i)

    # -- values in and out --------------------------------------------------------------------
    def set_constant(self, node_id: str, port: str, value: Any) -> None:
        slot = self.const_slot[(node_id, port)]
        if not values_equal(value, self.values[slot]):
            self.values[slot] = value
            self.expire(self.position[node_id])

    def output(self, node_id: str, port: str) -> Any:
        try:
            slot = self.out_slot[self.position[node_id]][port]
        except KeyError:
            raise NodeError(node_id, "no such node or output", port) from None
        return self.values[slot]

    def adopt(self, old: "Scheduler", keep: dict[str, str]) -> None:
        """Take over output values, delay histories and status of kept nodes (``--watch``).

        ``keep`` maps node ids of this scheduler to ids in ``old`` whose
        instance was reused.  Kept nodes whose inputs read the same values as
        before are not expired, so stateful nodes are not re-run needlessly.
        """
        for nid, oid in keep.items():
            i, j = self.position[nid], old.position[oid]
            for port, s in self.out_slot[i].items():
                if port in old.out_slot[j]:
                    self.values[s] = old.values[old.out_slot[j][port]]
            # copy into the existing object (anyone holding the status sees the adopted one)
            vars(self.status[i]).update(vars(old.status[j]))
        old_delays = {(old.nodes[d.consumer].id, _slot_port(old, d)): d for d in old.delays}
        for d in self.delays:
            od = old_delays.get((self.nodes[d.consumer].id, _slot_port(self, d)))
            if od is not None and od.delay == d.delay:
                d.history = deque(od.history, maxlen=d.delay)
                self.values[d.target] = old.values[od.target]
        self.ticks = old.ticks
        self.expired[:] = bytes(len(self.nodes))
        self.low = len(self.nodes)
        for nid in self.position:
            i = self.position[nid]
            if nid not in keep:
                self.expire(i)
                continue
            j = old.position[keep[nid]]
            if old.expired[j] or old.status[j].state in ("pending", "error"):
                self.expire(i)     # was due to run, or failed and must retry
                continue
            old_inputs = old.in_slot[j]
            for port, s in self.in_slot[i].items():
                if port not in old_inputs or not values_equal(self.values[s], old.values[old_inputs[port]]):
                    self.expire(i)
                    break
            else:
                if len(old_inputs) != len(self.in_slot[i]):
                    self.expire(i)


def _slot_port(sched: Scheduler, d: _Delay) -> str:
    for port, s in sched.in_slot[d.consumer].items():
        if s == d.target:
            return port
    return ""


def _split(out: Any, names: tuple[str, ...], node_id: str) -> Sequence[Any]:
    if isinstance(out, dict):
        try:
            return [out[n] for n in names]
        except KeyError as exc:
            raise NodeError(node_id, f"compute returned no value for output {exc.args[0]!r} "
                                     f"(outputs: {', '.join(names)})") from None
    if isinstance(out, (tuple, list)) and len(out) == len(names):
        return out
    raise NodeError(node_id, f"compute must return a dict or a {len(names)}-tuple for outputs "
                             f"{', '.join(names)}, got {type(out).__name__}")


def _matcher(call: Callable[..., Any], modes: Sequence[int], out_names: tuple[str, ...] | None
             ) -> Callable[[tuple], Any]:
    """Grasshopper's longest-list matching: run ``call`` once per element.

    Inputs in ``_CHECK_LIST`` mode that hold a list are iterated; the shorter
    lists repeat their last item; single values repeat.  An empty list means
    no iterations and empty outputs.  Single-output nodes give a list; several
    outputs give one list per output.
    """
    flags = tuple(m == _CHECK_LIST for m in modes)

    def match(args: tuple) -> Any:
        lists = [k for k, a in enumerate(args) if flags[k] and type(a) is list]
        length = min(len(args[k]) for k in lists) and max(len(args[k]) for k in lists)
        results = []
        for e in range(length):
            item = [a[min(e, len(a) - 1)] if k in lists else a for k, a in enumerate(args)]
            results.append(call(*item))
        if out_names is None:
            return results
        split = [_split(r, out_names, "") for r in results]
        return {name: [r[k] for r in split] for k, name in enumerate(out_names)}
    return match
