"""The studio's model: one graph file, its running :class:`~flowgraph.Graph`, edits, undo, and updates.

Deviations from the contract (``studio_protocol.md``)
-----------------------------------------------------
* Edits are *spliced* into the file text at the spans ruamel.yaml's round-trip parser reports,
  rather than loaded and dumped whole: ruamel's emitter is not byte-identical on the repository's
  own files (see :mod:`flowgraph.studio.roundtrip`).  The effect the contract asks for (only the
  edited text changes; comments, key order and flow style kept) is what this gives.
* Each edit's text work (ruamel parse, splice, check, ``read_graph``) runs in a worker thread of
  the asyncio loop, not on the tick thread, so a 50 Hz loop does not stall for it; only
  ``graph.update`` (which resolves: the semantic checks of ``flowgraph validate``), the file write
  and the undo push run on the tick thread, between ticks.
* A change that touches only ``ui``, ``name``, ``description`` or ``run`` (moving a node, a preview
  toggle, a pin) is validated by the schema and swaps in the new spec without ``graph.update``:
  the nodes are identical, so the semantic checks cannot change, and nothing is rebuilt.
* Numbers are summarised with 4 significant digits, trailing zeros dropped (``0.01``, not the
  contract's example ``0.0100``).
* Values given with ``set`` (live, unsaved) are applied again after an edit, undo or reload (as
  ``flowgraph run --watch`` re-applies ``--set``), so moving a node does not reset a slider;
  ``save`` of the same target forgets it.
* Extra fields: ``estop`` replies also carry ``"failed": {id: message}`` (a stop that could not
  be sent); registry ports carry ``"required"`` (and ``"choices"`` for params); ``graph`` messages
  carry ``"rate"`` (the tick rate in Hz); a refused edit's ``error`` carries ``"kind"``.
* A value that names image files (a str path or a list of them: the plot nodes' ``files``) has
  ``"images": [{"index", "name", "mtime_ns"}]`` in its SUMMARY; those files are stat'ed every
  tick, so a rewrite in place (the same value object) is a change.  The page shows them in pinned
  panels through the server's ``GET /image?node=&port=&index=`` (not in the contract), which reads
  the output's current value with :meth:`Session.output_images`.
* ``add_node``, ``disconnect`` and ``remove_node`` give each required input they leave with
  neither a wire nor a value (of the new node, the disconnected node, the removed node's readers)
  a constant: the zero of its type (``0.0``, ``0``, ``false``, ``""``, ``[]``, ``{}``), written
  under ``params`` like any constant, so that a node can be added before it is wired and the file
  stays valid.  Anything else that does not validate is refused with the loader's message.

Design
------
Threads.  The tick loop runs in one thread, :func:`flowgraph.loop.run_loop` at the file's
``run.rate`` (else 30 Hz), the loop ``flowgraph run`` uses.  Everything that changes the graph
(``set``, ``graph.update``, ``emergency_stop()``) is a command: a callable put on a
``queue.SimpleQueue`` and run by ``on_tick`` between two ticks; its result goes back through a
``concurrent.futures.Future`` that the asyncio side awaits.  After the commands, ``on_tick``
polls the file's mtime (every 0.2 s, as ``--watch`` does) and builds the tick's *delta*.

Deltas.  Per output port the session keeps the value object it last saw and that value's
summary: a port whose value is the same object is skipped without any other work, a new object is
summarised (:func:`~flowgraph.studio.values.summarize`, bounded) and sent only if the summary
differs.  Statuses are compared by identity of their fields first; geometry is computed only for
nodes whose preview is on, and only when one of their output objects changed; ``studio_info()``
of the live nodes is compared as a dict.  The first delta after a graph change is complete.
A delta is built only while a listener is there (the server listens while a page is connected)
and at most ``max_rate`` times a second (no page is sent more), so with no page open the tick
costs what ``flowgraph run``'s does, and a fast loop pays for the deltas at the page's rate, not
its own.  Deltas go to the listeners (the server) in order with the ``graph`` messages, so a
client never gets a tick of a graph before that graph; the server hands them to its loop one
batch at a time (:class:`~flowgraph.studio.server.Hub`).

Edits.  ``edit``/``save``/``undo``/``redo`` run one at a time (an asyncio lock): the new text is
made from the current one by :mod:`.roundtrip`, read with ``read_graph`` (schema), given the
``--device`` (``--param-all``) override again, then applied on the tick thread: ``graph.update``
(semantic checks; on error nothing changes), an atomic write (:mod:`flowgraph.atomic`),
the old text pushed on the undo stack, the version bumped, the ``graph`` message rebuilt and
broadcast.  Refused edits answer the requesting client with the loader's ``file:line:col:
message [field]`` lines, exactly as ``flowgraph validate`` prints them.  A change of the file by
another program is reloaded the same way (``graph.update(read_graph(path))``); if invalid, the old
graph keeps running and every client gets an ``error``.  The session's own writes are recognised
by their text, so they never reload twice.
"""
from __future__ import annotations

import asyncio
import concurrent.futures
import math
import os
import queue
import threading
import time
from array import array
from dataclasses import replace
from typing import Any, Callable, Iterable, Mapping, Sequence

from ..atomic import write_atomic
from ..errors import FlowgraphError, GraphValidationError, NodeError
from ..graph import Graph, _SetupFailed
from ..loop import run_loop
from ..node import REQUIRED
from ..registry import Registry
from ..scheduler import MISSING
from ..spec import GraphSpec, decode_source, read_graph
from . import roundtrip as rt
from .layout import layout
from .values import NO_VALUE, image_entries, image_paths, jsonable, preview_geometry, slider_for, summarize

__all__ = ["Session", "catalogue", "DEFAULT_RATE", "DEFAULT_MAX_RATE"]

#: ticks per second when the file's ``run.rate`` is null
DEFAULT_RATE = 30.0
#: tick messages per second and client, at most
DEFAULT_MAX_RATE = 30.0
#: how often the file's mtime is looked at (seconds), as ``flowgraph run --watch``
POLL_INTERVAL = 0.2
UNDO_DEPTH = 200
#: the most elements of a constant sent in the graph message (a longer one is summarised only)
MAX_CONSTANT_ITEMS = 64

Listener = Callable[[str, dict[str, Any]], None]


# --------------------------------------------------------------------------- #
# The node-type catalogue (the "registry" message)
# --------------------------------------------------------------------------- #

_CATALOGUES: dict[tuple[str, ...], dict[str, Any]] = {}
_CATALOGUE_LOCK = threading.Lock()


def _port(name: str, p: Any, kind: str) -> dict[str, Any]:
    d: dict[str, Any] = {"name": name, "type": p.port_type.name, "doc": getattr(p, "doc", "") or "",
                         "unit": getattr(p, "unit", None)}
    if kind != "output":
        d["default"] = None if p.default is REQUIRED else _small(p.default)
        d["required"] = p.default is REQUIRED
    if getattr(p, "choices", None):
        d["choices"] = jsonable(list(p.choices))
    return d


def catalogue(paths: Sequence[str] = ()) -> dict[str, Any]:
    """The ``registry`` message: every node type with its ports (cached per set of ``--nodes`` paths).

    Built from a registry of its own, so loading every plugin (seconds) never touches the
    registry the running graph uses from the tick thread.
    """
    key = tuple(str(p) for p in paths)
    with _CATALOGUE_LOCK:
        found = _CATALOGUES.get(key)
        if found is None:
            reg = Registry.default(key)
            types = []
            for name in reg.names():
                nt = reg.get(name)
                types.append({"type": name, "doc": nt.doc, "summary": nt.summary,
                              "dynamic_ports": nt.dynamic_ports is not None,
                              "inputs": [_port(k, p, "input") for k, p in nt.inputs.items()],
                              "outputs": [_port(k, p, "output") for k, p in nt.outputs.items()],
                              "params": [_port(k, p, "param") for k, p in nt.params.items()]})
            found = _CATALOGUES[key] = {"type": "registry", "types": types}
        return found


def _small(value: Any) -> Any:
    """A value for the page when it is small (a scalar, short text or list), else None."""
    size = getattr(value, "size", None)
    if size is not None and size > MAX_CONSTANT_ITEMS:
        return None
    if isinstance(value, (list, tuple, dict)) and len(value) > MAX_CONSTANT_ITEMS:
        return None
    return jsonable(value)


def _is_bool_port(port: Any, value: Any) -> bool:
    return port.port_type.kind == "bool" or isinstance(value, bool)


def _error_node(exc: GraphValidationError) -> str | None:
    for e in exc.errors:
        parts = e.field.split(".")
        if len(parts) >= 2 and parts[0] == "nodes":
            return parts[1]
    return None


def _validation_text(exc: GraphValidationError) -> str:
    """The errors as ``flowgraph validate`` prints them: one ``file:line:col: message [field]`` per line."""
    return "\n".join(str(e) for e in exc.errors)


class _Conflict(Exception):
    """The file changed (an external edit) between preparing an edit and applying it."""


class _TimedGraph:
    """What run_loop ticks: the graph, with each tick's duration recorded (for rate and percentiles)."""

    def __init__(self, session: "Session"):
        self.session = session

    def tick(self, dt: float | None = None) -> int:
        t0 = time.perf_counter()
        try:
            return self.session.graph.tick(dt)
        finally:
            self.session._record_tick(t0, time.perf_counter())


# --------------------------------------------------------------------------- #
# The session
# --------------------------------------------------------------------------- #

class Session:
    """One graph file open in the studio (see the module docstring).

    ``param_all`` is ``[(flag as written, param, value), ...]`` (``--device X`` is
    ``("--device X", "device", "X")``), applied to every spec read from the file, as
    ``flowgraph run`` applies them once.
    """

    def __init__(self, path: str | os.PathLike[str], *, param_all: Iterable[tuple[str, str, Any]] = (),
                 nodes: Sequence[str] = (), rate: float | None = None, max_rate: float = DEFAULT_MAX_RATE,
                 registry: Registry | None = None):
        self.file = os.fspath(path)
        self._base_dir = os.path.dirname(os.path.abspath(self.file))   # relative image paths: from the file
        self.param_all = list(param_all)
        self.node_paths = [str(p) for p in nodes]
        self.registry = registry or Registry.default(self.node_paths)
        self.max_rate = float(max_rate)
        self._snapshot_period = 1.0 / self.max_rate if self.max_rate > 0 else 0.0
        self._snapshot_at = -1e9
        self._rate_override = rate
        self.version = 0
        self.text = ""
        self.graph: Graph | None = None
        self.graph_message: dict[str, Any] = {}
        self.ticks = 0
        self.stats_error: BaseException | None = None
        self._undo: list[str] = []
        self._redo: list[str] = []
        self._live_sets: dict[str, Any] = {}
        self._commands: queue.SimpleQueue = queue.SimpleQueue()
        self._listeners: list[Listener] = []
        self._listeners_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._edit_lock: asyncio.Lock | None = None
        # the registry loads plugins lazily: the edit worker (filling required inputs) and the tick
        # thread (graph.update, a param's set) never use it at once
        self._registry_lock = threading.RLock()
        self._mtime = 0
        self._checked = 0.0
        self._bad_mtime = None
        # tick timing (the last 256 ticks)
        self._tick_times = array("d")
        self._tick_ends = array("d")
        self._stats = {"rate": 0.0, "p50_ms": 0.0, "p99_ms": 0.0}
        self._stats_at = 0.0
        self._cache_sched: Any = None

    # -- life -----------------------------------------------------------------------------------
    @property
    def rate(self) -> float:
        if self._rate_override is not None:
            return float(self._rate_override)
        spec = self.graph.spec if self.graph is not None else None
        return float(spec.run.rate) if spec is not None and spec.run.rate else DEFAULT_RATE

    def load(self) -> None:
        """Read the file and build the graph (node setups run here, in the caller's thread).

        Raises
        ------
        GraphValidationError, FlowgraphError, OSError
            What ``flowgraph run`` would refuse the file for (the CLI prints them and exits 2).
        """
        text = self._read_text()
        spec = self._spec(text, strict=True)
        self.graph = Graph(spec, self.registry)
        self.text = text
        self._mtime = _mtime(self.file)
        self.version = 1
        self.graph_message = self._build_graph_message()

    def start(self) -> "Session":
        """Load (if not yet) and start the tick thread."""
        if self.graph is None:
            self.load()
        self._thread = threading.Thread(target=self._run, name="flowgraph-studio-ticks", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 10.0) -> None:
        """Stop the tick loop and close the graph (every node's close(), on the tick thread)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        elif self.graph is not None:
            self.graph.close()

    def _run(self) -> None:
        try:
            run_loop(_TimedGraph(self), ticks=None, rate=self.rate, on_tick=self._on_tick,
                     should_stop=self._stop.is_set)
        except BaseException as exc:   # the loop must not die silently: the page is told
            self.stats_error = exc
            self._publish("error", {"type": "error", "op": None, "node": None,
                                    "message": f"the tick loop stopped: {type(exc).__name__}: {exc}"})
        finally:
            self._drain(fail=True)
            assert self.graph is not None
            self.graph.close()

    # -- listeners ------------------------------------------------------------------------------
    def add_listener(self, fn: Listener) -> None:
        """``fn(kind, message)`` is called on the tick thread for every ``tick`` delta, ``graph``,
        ``saved`` and unsolicited ``error``; it must only hand the message over (call_soon_threadsafe)."""
        with self._listeners_lock:
            self._listeners.append(fn)
            self._cache_sched = None          # the next delta is complete

    def remove_listener(self, fn: Listener) -> None:
        with self._listeners_lock:
            if fn in self._listeners:
                self._listeners.remove(fn)

    def _publish(self, kind: str, message: dict[str, Any]) -> None:
        with self._listeners_lock:
            listeners = list(self._listeners)
        for fn in listeners:
            try:
                fn(kind, message)
            except Exception:     # a closed loop or a broken listener must not stop the ticks
                pass

    # -- the tick thread ------------------------------------------------------------------------
    def call(self, fn: Callable[[], Any]) -> concurrent.futures.Future:
        """Run ``fn()`` on the tick thread between two ticks; its result or exception in the future."""
        fut: concurrent.futures.Future = concurrent.futures.Future()
        if self._thread is None or not self._thread.is_alive():
            fut.set_exception(FlowgraphError("the studio's tick loop is not running"))
            return fut
        self._commands.put((fn, fut))
        return fut

    def _drain(self, fail: bool = False) -> None:
        while True:
            try:
                fn, fut = self._commands.get_nowait()
            except queue.Empty:
                return
            if fail:
                fut.set_exception(FlowgraphError("the studio's tick loop stopped"))
                continue
            try:
                fut.set_result(fn())
            except BaseException as exc:     # goes back to the caller
                fut.set_exception(exc)

    def _on_tick(self, k: int) -> None:
        self.ticks = k + 1
        self._drain()
        now = time.monotonic()
        if now - self._checked >= POLL_INTERVAL:
            self._checked = now
            self._poll_file()
        # a delta at most max_rate times a second (no client is sent more): at a fast tick the
        # ticks in between cost nothing, and the next delta still has every change since the last
        if self._listeners and now - self._snapshot_at >= self._snapshot_period:
            self._snapshot_at = now
            self._snapshot(k)
        elif not self._listeners:
            self._cache_sched = None

    def _record_tick(self, t0: float, t1: float) -> None:
        times, ends = self._tick_times, self._tick_ends
        if len(times) >= 512:
            del times[:256]
            del ends[:256]
        times.append(t1 - t0)
        ends.append(t1)

    def _tick_stats(self) -> dict[str, float]:
        now = time.perf_counter()
        if now - self._stats_at < 0.25 and self._stats_at:
            return self._stats
        self._stats_at = now
        times = sorted(self._tick_times[-256:])
        ends = self._tick_ends[-256:]
        if len(ends) >= 2 and ends[-1] > ends[0]:
            rate = (len(ends) - 1) / (ends[-1] - ends[0])
        else:
            rate = 0.0
        pick = lambda q: times[min(len(times) - 1, round(q * (len(times) - 1)))] * 1e3 if times else 0.0  # noqa: E731
        self._stats = {"rate": round(rate, 2), "p50_ms": round(pick(0.5), 3), "p99_ms": round(pick(0.99), 3)}
        return self._stats

    # -- deltas ---------------------------------------------------------------------------------
    def _reset_cache(self) -> None:
        g = self.graph
        sched = g.scheduler
        self._cache_sched = sched
        self._ports: list[tuple[str, int]] = [(f"{rn.id}.{port}", slot) for rn, slots in zip(sched.nodes, sched.out_slot)
                                              for port, slot in slots.items()]
        self._last_obj: list[Any] = [_UNSEEN] * len(self._ports)
        self._last_sum: list[Any] = [None] * len(self._ports)
        self._last_status: list[Any] = [None] * len(sched.nodes)
        self._last_status_msg: list[Any] = [None] * len(sched.nodes)
        previews = _preview_ids(g.spec)
        self._previews = [(rn.id, [sched.out_slot[i][p] for p in rn.outputs])
                          for i, rn in enumerate(sched.nodes) if rn.id in previews]
        self._last_preview: dict[str, tuple] = {}
        self._live = []
        for rn in sched.nodes:
            inst = g._instances[rn.id]
            inst = inst.instance if isinstance(inst, _SetupFailed) else inst
            if callable(getattr(inst, "studio_info", None)):
                self._live.append((rn.id, inst))
        self._last_live: dict[str, Any] = {}
        self._image_ports: dict[int, dict[int, str]] = {}   # port index -> image paths of its value

    def _summary(self, idx: int, v: Any) -> dict[str, Any]:
        """A new value's summary; one that names image files gets ``images`` (their mtimes), and
        its port is remembered so that :meth:`_image_changes` stats those files every tick."""
        if v is MISSING:
            self._image_ports.pop(idx, None)
            return NO_VALUE
        s = summarize(v)
        paths = image_paths(v, self._base_dir)
        if paths:
            self._image_ports[idx] = paths
            s = {**s, "images": image_entries(paths)}
        else:
            self._image_ports.pop(idx, None)
        return s

    def _image_changes(self, fresh: set[int], changed: dict[str, Any]) -> None:
        """Image files rewritten in place (same value, new mtime): their new summaries into ``changed``."""
        for idx, paths in self._image_ports.items():
            if idx in fresh:
                continue
            entries = image_entries(paths)
            old = self._last_sum[idx]
            if old is not None and entries != old.get("images"):
                self._last_sum[idx] = s = {**old, "images": entries}
                changed[self._ports[idx][0]] = s

    def output_value(self, node: str, port: str) -> Any:
        """The current value of output ``node.port`` (MISSING if none; KeyError for no such output).

        Safe from any thread: a read of the scheduler's value slot (one list item), never a call
        into the graph; the value may be a tick old or new, never a half-made one.
        """
        sched = self.graph.scheduler
        i = sched.position[node]
        return sched.values[sched.out_slot[i][port]]

    def output_images(self, node: str, port: str) -> dict[int, str] | None:
        """The image paths (by index) that output ``node.port``'s current value names, as its summary's
        ``images`` lists them (:func:`~flowgraph.studio.values.image_paths`); KeyError for no such output."""
        v = self.output_value(node, port)
        return None if v is MISSING else image_paths(v, self._base_dir)

    def _snapshot(self, k: int) -> None:
        if not self._listeners:
            self._cache_sched = None
            return
        g = self.graph
        if g.scheduler is not self._cache_sched:
            self._reset_cache()
        sched = g.scheduler
        values = sched.values
        last_obj, last_sum = self._last_obj, self._last_sum
        changed: dict[str, Any] = {}
        fresh: set[int] = set()
        for idx, (key, slot) in enumerate(self._ports):
            v = values[slot]
            if v is last_obj[idx]:
                continue
            last_obj[idx] = v
            fresh.add(idx)
            s = self._summary(idx, v)
            if s != last_sum[idx]:
                last_sum[idx] = s
                changed[key] = s
        if self._image_ports:
            self._image_changes(fresh, changed)
        status: dict[str, Any] = {}
        for i, st in enumerate(sched.status):
            seen = self._last_status[i]
            if seen is not None and seen[0] is st.state and seen[1] is st.message and seen[2] is st.warnings:
                continue
            self._last_status[i] = (st.state, st.message, st.warnings)
            d = {"state": st.state, "message": st.message, "warnings": list(st.warnings)}
            if d != self._last_status_msg[i]:
                self._last_status_msg[i] = d
                status[sched.nodes[i].id] = d
        previews: dict[str, Any] = {}
        for nid, slots in self._previews:
            objs = tuple(values[s] for s in slots)
            seen = self._last_preview.get(nid)
            if seen is not None and len(seen) == len(objs) and all(a is b for a, b in zip(seen, objs)):
                continue
            self._last_preview[nid] = objs
            geometry = None
            # an output that draws itself (flowgraph_preview: a pose, a structure) first, so that a
            # plain 3-vector before it (realtime_ik's dL) is not previewed as one point instead
            for v in sorted(objs, key=lambda v: not callable(getattr(v, "flowgraph_preview", None))):
                if v is not MISSING:
                    try:
                        geometry = preview_geometry(v)
                    except Exception as exc:   # a value's own preview failing is shown, not raised
                        geometry = {"error": f"{type(exc).__name__}: {exc}"}
                    if geometry is not None:
                        break
            previews[nid] = geometry
        live: dict[str, Any] = {}
        for nid, inst in self._live:
            try:
                info = jsonable(inst.studio_info())
            except Exception as exc:
                info = {"error": f"{type(exc).__name__}: {exc}"}
            if info != self._last_live.get(nid):
                self._last_live[nid] = info
                live[nid] = info
        msg = {"type": "tick", "tick": k, **self._tick_stats(), "version": self.version,
               "status": status, "values": changed, "previews": previews, "live": live}
        self._publish("tick", msg)

    # -- the graph message ----------------------------------------------------------------------
    def _build_graph_message(self) -> dict[str, Any]:
        g = self.graph
        spec = g.spec
        ui = spec.ui if isinstance(spec.ui, dict) else {}
        ui_nodes = ui.get("nodes") or {}
        hints = ui.get("sliders") or {}
        positions = layout(spec)
        by_id = {rn.id: rn for rn in g.nodes}
        nodes = []
        for nid, ns in spec.nodes.items():
            rn = by_id.get(nid)
            entry: dict[str, Any] = {"id": nid, "type": ns.type, "pos": positions.get(nid, [0, 0]),
                                     "preview": bool((ui_nodes.get(nid) or {}).get("preview", False))}
            if rn is None:            # cannot happen for a valid graph; kept total for safety
                nodes.append({**entry, "doc": ns.doc, "inputs": [], "params": [], "outputs": [],
                              "state": "error", "message": "not resolved"})
                continue
            entry["doc"] = ns.doc or rn.type.summary
            inputs = []
            for port, inp in rn.inputs.items():
                wired = port in rn.wires
                value = None if wired else ns.params.get(port, rn.constants.get(port))
                inputs.append({"name": port, "type": inp.port_type.name, "wired": wired,
                               "value": None if wired else _small(value),
                               "slider": None if wired or _is_bool_port(inp, value)
                               else slider_for(value, hints.get(f"{nid}.{port}"), inp),
                               "toggle": (not wired) and _is_bool_port(inp, value), "unit": inp.unit})
            params = []
            for pname, p in rn.type.params.items():
                value = rn.params.get(pname)
                params.append({"name": pname, "type": p.port_type.name, "value": _small(value),
                               "slider": None if _is_bool_port(p, value) or p.choices
                               else slider_for(value, hints.get(f"{nid}.{pname}"), p),
                               "toggle": _is_bool_port(p, value), "unit": p.unit,
                               "choices": jsonable(list(p.choices)) if p.choices else None})
            st = g.status(nid)
            entry.update(inputs=inputs, params=params,
                         outputs=[{"name": o, "type": out.port_type.name, "unit": out.unit}
                                  for o, out in rn.outputs.items()],
                         state=st.state, message=st.message)
            nodes.append(entry)
        wires = [{"from": f"{w.node}.{w.port}", "to": f"{nid}.{port}", "delay": w.delay}
                 for nid, ns in spec.nodes.items() for port, w in ns.inputs.items()]
        return {"type": "graph", "version": self.version, "file": self.file, "name": spec.name,
                "description": spec.description, "rate": self.rate, "nodes": nodes, "wires": wires,
                "groups": jsonable(ui.get("groups") or []), "panels": jsonable(ui.get("panels") or []),
                "sliders": jsonable(hints), "outputs": {k: f"{w.node}.{w.port}" for k, w in spec.outputs.items()}}

    # -- reading and writing the file -----------------------------------------------------------
    def _read_text(self) -> str:
        with open(self.file, "rb") as fh:
            return decode_source(fh.read(), self.file)

    def _spec(self, text: str, strict: bool = False) -> GraphSpec:
        """The text read as ``read_graph`` reads the file, with the ``--param-all`` overrides."""
        from ..cli import _apply_param_all

        spec = read_graph(self.file, text=text)
        for flag, param, value in self.param_all:
            try:
                _apply_param_all(spec, self.registry, flag, param, value)
            except FlowgraphError:
                if strict:
                    raise
        return spec

    def _write(self, text: str) -> None:
        """Write the file atomically (a temporary file beside it, renamed over it; fsynced), keeping its mode."""
        write_atomic(self.file, text, fsync=True)
        self._mtime = _mtime(self.file)

    # -- applying a new text (tick thread) ------------------------------------------------------
    def _apply(self, base: str, text: str, spec: GraphSpec, kind: str, write: bool = True,
               forget: str | None = None) -> None:
        """Swap in ``spec`` (from ``text``), write the file, keep undo; raises GraphValidationError.

        The live (unsaved) ``set`` values are put into the new spec first, so an edit elsewhere
        neither resets them nor recomputes what depends on them; if the spec is valid only
        without them, they are dropped.  ``forget`` is a target whose live value the edit saves.
        """
        if self.text != base:
            raise _Conflict()
        g = self.graph
        old = g.spec
        live = {t: v for t, v in self._live_sets.items() if t != forget}
        patched = _with_live_sets(spec, live)
        try:
            self._swap(old, patched)
        except GraphValidationError:
            if patched is spec:
                raise
            self._swap(old, spec)              # valid without the live values: they go
            live = {}
        spec = patched if live else spec
        self._live_sets = {t: v for t, v in live.items() if _settable(spec, t)}
        if write:
            try:
                self._write(text)
            except OSError:
                self._swap(spec, old)
                raise
        if kind == "edit" or kind == "reload":
            self._undo.append(base)
            del self._undo[:-UNDO_DEPTH]
            self._redo.clear()
        elif kind == "undo":
            self._undo.pop()
            self._redo.append(base)
        elif kind == "redo":
            self._redo.pop()
            self._undo.append(base)
        self.text = text
        self.version += 1
        self.graph_message = self._build_graph_message()
        self._cache_sched = None
        self._publish("graph", self.graph_message)
        if write:
            self._publish("saved", {"type": "saved", "file": self.file, "version": self.version})

    def _swap(self, old: GraphSpec, spec: GraphSpec) -> None:
        if _same_nodes(old, spec):
            self.graph.spec = spec             # ui, name, description or run only: nothing to rebuild
        else:
            with self._registry_lock:
                self.graph.update(spec)        # resolves first: an invalid spec changes nothing

    def fill_required(self, text: str, node_ids: Iterable[str]) -> str:
        """``text`` with a zero constant for each required input of ``node_ids`` that has neither a
        wire nor a value (see the deviations above); nodes whose type or params are bad are left
        for the validation to report."""
        data = rt.load(text)
        nodes = data.get("nodes") if isinstance(data, dict) else None
        if not isinstance(nodes, dict):
            return text
        for nid in dict.fromkeys(node_ids):
            entry = nodes.get(nid)
            if not isinstance(entry, dict):
                continue
            params = entry.get("params") if isinstance(entry.get("params"), dict) else {}
            wires = entry.get("in") if isinstance(entry.get("in"), dict) else {}
            try:
                with self._registry_lock:
                    nt = self.registry.get(str(entry.get("type")))
                    values = {k: (params[k] if k in params else p.default) for k, p in nt.params.items()}
                    inputs, _ = nt.ports(values)
            except Exception:      # an unknown type or bad params: the validation words it
                continue
            for port, inp in inputs.items():
                if inp.required and port not in wires and port not in params:
                    zero = _ZEROS.get(inp.port_type.kind)
                    if zero is not None:
                        text = rt.set_param(text, nid, port, zero)
        return text

    def _poll_file(self) -> None:
        m = _mtime(self.file)
        if m == self._mtime or m == 0 or m == self._bad_mtime:
            return
        try:
            text = self._read_text()
        except (OSError, GraphValidationError) as exc:
            self._bad_mtime = m
            self._publish("error", {"type": "error", "op": "reload", "node": None,
                                    "message": exc.args[0] if isinstance(exc, GraphValidationError) else
                                    f"{self.file}: {getattr(exc, 'strerror', None) or exc}"})
            return
        if text == self.text:                  # our own write (or a save of the same text)
            self._mtime = m
            return
        try:
            spec = self._spec(text)
            self._apply(self.text, text, spec, "reload", write=False)
        except GraphValidationError as exc:
            self._bad_mtime = m
            self._publish("error", {"type": "error", "op": "reload", "node": _error_node(exc),
                                    "message": _validation_text(exc)})
            return
        self._mtime = m
        self._bad_mtime = None

    # -- commands from the page (asyncio side) --------------------------------------------------
    async def handle(self, msg: Mapping[str, Any]) -> dict[str, Any] | None:
        """One message from the page; returns the reply for that client only (or None).

        Accepted edits answer every client with the new ``graph`` (through the listeners).
        """
        op = msg.get("op") if isinstance(msg, Mapping) else None
        try:
            if op == "set":
                return await self._set(msg)
            if op == "save":
                return await self._save(msg)
            if op == "edit":
                return await self._edit_op(msg)
            if op in ("undo", "redo"):
                return await self._undo_redo(op)
            if op == "estop":
                return await asyncio.wrap_future(self.call(self._estop))
        except (FlowgraphError, OSError) as exc:
            return {"type": "error", "op": op, "node": getattr(exc, "node", None), "message": str(exc)}
        return {"type": "error", "op": op, "node": None,
                "message": f"unknown op {op!r} (expected set, save, edit, undo, redo or estop)"}

    async def _set(self, msg: Mapping[str, Any]) -> dict[str, Any] | None:
        target = msg.get("target")
        if not isinstance(target, str):
            return {"type": "error", "op": "set", "node": None, "message": f"bad target {target!r}: expected 'node.port'"}
        value = msg.get("value")

        def apply() -> None:
            with self._registry_lock:
                self.graph.set(target, value)
            self._live_sets[target] = value

        try:
            await asyncio.wrap_future(self.call(apply))
        except NodeError as exc:
            return {"type": "error", "op": "set", "node": exc.node, "message": str(exc)}
        return None

    async def _save(self, msg: Mapping[str, Any]) -> dict[str, Any] | None:
        target = msg.get("target")
        try:
            node_id, port = rt._split(target, "target")
        except rt.RoundTripError as exc:
            return {"type": "error", "op": "save", "node": None, "message": str(exc)}
        value = msg.get("value")
        return await self._change("save", node_id, lambda text: rt.set_scalar(text, node_id, port, value),
                                  forget=target)

    async def _edit_op(self, msg: Mapping[str, Any]) -> dict[str, Any] | None:
        edit = msg.get("edit")
        if not isinstance(edit, Mapping):
            return {"type": "error", "op": "edit", "node": None, "message": "'edit' must be an object"}
        kind = edit.get("kind")
        node = edit.get("id") or _node_of(edit.get("to")) or _node_of(edit.get("port"))
        make = _EDITS.get(kind)
        if make is None:
            return {"type": "error", "op": "edit", "kind": kind, "node": node,
                    "message": f"unknown edit kind {kind!r} (expected {', '.join(_EDITS)})"}
        def change(text: str) -> str:
            new = make(text, edit)
            touched = _touched(text, edit)
            return self.fill_required(new, touched) if touched else new

        reply = await self._change("edit", node, change)
        if reply is not None:
            reply["kind"] = kind
        return reply

    async def _undo_redo(self, op: str) -> dict[str, Any] | None:
        stack = self._undo if op == "undo" else self._redo
        if not stack:
            return {"type": "error", "op": op, "node": None, "message": f"nothing to {op}"}
        target = stack[-1]
        return await self._change(op, None, lambda text: target, kind=op)

    async def _change(self, op: str, node: str | None, make: Callable[[str], str],
                      kind: str = "edit", forget: str | None = None) -> dict[str, Any] | None:
        """Make a new text from the current one, check it, and apply it on the tick thread."""
        if self._edit_lock is None:
            self._edit_lock = asyncio.Lock()
        loop = asyncio.get_running_loop()
        async with self._edit_lock:
            for _ in range(3):                 # an external edit in between: start again from it
                base = self.text
                try:
                    text = await loop.run_in_executor(None, make, base)
                    spec = await loop.run_in_executor(None, self._spec, text)
                    await asyncio.wrap_future(self.call(lambda: self._apply(base, text, spec, kind, forget=forget)))
                except _Conflict:
                    continue
                except rt.RoundTripError as exc:
                    return {"type": "error", "op": op, "node": node, "message": str(exc)}
                except GraphValidationError as exc:
                    return {"type": "error", "op": op, "node": _error_node(exc) or node,
                            "message": _validation_text(exc)}
                return None
            return {"type": "error", "op": op, "node": node, "message": "the file keeps changing; try again"}

    def _estop(self) -> dict[str, Any]:
        """On the tick thread: ``emergency_stop()`` on every node instance that has one."""
        stopped: list[str] = []
        failed: dict[str, str] = {}
        for rn in self.graph.nodes:
            inst = self.graph._instances[rn.id]
            inst = inst.instance if isinstance(inst, _SetupFailed) else inst
            method = getattr(inst, "emergency_stop", None)
            if not callable(method):
                continue
            try:
                method()
                stopped.append(rn.id)
            except Exception as exc:        # a stop that could not be sent is reported, the others still go
                failed[rn.id] = f"{type(exc).__name__}: {exc}"
        return {"type": "estop", "stopped": stopped, "failed": failed}


_UNSEEN = object()


def _mtime(path: str) -> int:
    try:
        return os.stat(path).st_mtime_ns
    except OSError:
        return 0


def _node_of(target: Any) -> str | None:
    return target.partition(".")[0] if isinstance(target, str) and "." in target else None


def _preview_ids(spec: GraphSpec) -> set[str]:
    ui_nodes = (spec.ui or {}).get("nodes") or {}
    return {nid for nid, e in ui_nodes.items() if isinstance(e, Mapping) and e.get("preview")}


def _same_nodes(a: GraphSpec, b: GraphSpec) -> bool:
    """Whether two specs have the same nodes and outputs (so only ui, name, description or run differ)."""
    try:
        return bool(a.nodes == b.nodes and a.outputs == b.outputs)
    except (ValueError, TypeError):       # numpy arrays among the params: compare the long way
        return False


def _with_live_sets(spec: GraphSpec, live: Mapping[str, Any]) -> GraphSpec:
    """``spec`` with the live values written into the params of their nodes (a copy; ``spec`` if none apply)."""
    nodes = None
    for target, value in live.items():
        nid, _, port = target.partition(".")
        ns = spec.nodes.get(nid)
        if ns is None or port in ns.inputs:
            continue
        if nodes is None:
            nodes = dict(spec.nodes)
        nodes[nid] = replace(nodes[nid], params={**nodes[nid].params, port: value})
    return spec if nodes is None else replace(spec, nodes=nodes)


def _settable(spec: GraphSpec, target: str) -> bool:
    nid, _, port = target.partition(".")
    ns = spec.nodes.get(nid)
    return ns is not None and port not in ns.inputs


#: the constant a required input gets when an edit leaves it unwired, by port type kind
_ZEROS: dict[str, Any] = {"float": 0.0, "int": 0, "bool": False, "str": "", "array": [], "list": [],
                          "dict": {}, "any": 0.0}


def _touched(text: str, edit: Mapping[str, Any]) -> list[str]:
    """The nodes whose required inputs an edit may leave without a wire or a value."""
    kind = edit.get("kind")
    if kind == "add_node":
        return [str(edit.get("id"))]
    if kind == "disconnect":
        return [_node_of(edit.get("to")) or ""]
    if kind == "remove_node":
        gone = f"{edit.get('id')}."
        data = rt.load(text)
        readers = []
        for nid, entry in ((data.get("nodes") or {}) if isinstance(data, dict) else {}).items():
            wires = entry.get("in") if isinstance(entry, dict) and isinstance(entry.get("in"), dict) else {}
            for w in wires.values():
                source = w.get("from") if isinstance(w, dict) else w
                if isinstance(source, str) and source.startswith(gone):
                    readers.append(nid)
        return readers
    return []


def _edit_add_node(text: str, e: Mapping[str, Any]) -> str:
    return rt.add_node(text, e.get("id"), e.get("type"), e.get("params") or None, e.get("pos"))


_EDITS: dict[str, Callable[[str, Mapping[str, Any]], str]] = {
    "add_node": _edit_add_node,
    "remove_node": lambda t, e: rt.remove_node(t, e.get("id")),
    "connect": lambda t, e: rt.connect(t, e.get("from"), e.get("to")),
    "disconnect": lambda t, e: rt.disconnect(t, e.get("to")),
    "move": lambda t, e: rt.set_ui_pos(t, e.get("id"), e.get("pos")),
    "set_param": lambda t, e: rt.set_param(t, e.get("id"), e.get("name"), e.get("value")),
    "preview": lambda t, e: rt.set_preview(t, e.get("id"), bool(e.get("on"))),
    "pin": lambda t, e: rt.pin(t, e.get("port"), e.get("pos")),
    "unpin": lambda t, e: rt.unpin(t, e.get("port")),
}
