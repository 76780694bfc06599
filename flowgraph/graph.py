"""The public runtime object: a loaded, running graph.

:class:`Graph` joins the pieces: a :class:`~flowgraph.spec.GraphSpec` (plain
data), the :class:`~flowgraph.registry.Registry` that gives its node types, one
instance per node and the :class:`~flowgraph.scheduler.Scheduler` that runs
them.  Its methods are the Python API used by tests, notebooks and the CLI::

    g = flowgraph.load("graphs/hello.yaml")   # a path, YAML text, or a dict
    g.set("a.value", 3)                        # expires a and its downstream
    g.solve()                                  # runs what is expired, once
    g.get("b.result"), g.outputs               # values
    g.run(ticks=10)                            # ten ticks: delays shift, timers tick
    g.close()                                  # every node's close(), once

:meth:`Graph.update` swaps in a new spec while keeping the instances (and so
the state) of nodes whose type and params did not change; this is what
``flowgraph run --watch`` does on every save.  If the new spec is invalid,
nothing changes.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, is_dataclass, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ._util import gc_paused
from .context import capture_warnings
from .errors import GraphValidationError, NodeError
from .interrupts import from_user
from .registry import Registry
from .scheduler import MISSING, NodeStatus, Scheduler
from .spec import GraphSpec, ResolvedNode, parse_graph, read_graph, resolve
from .yamlsource import SourceMap

__all__ = ["Graph", "load", "to_jsonable"]


class _SetupFailed:
    """Stands in for a node whose ``setup`` raised: retries it when next computed."""

    def __init__(self, instance: Any, error: BaseException):
        self.instance = instance
        self.error = error
        self.ready = False

    def compute(self, *args: Any) -> Any:
        if not self.ready:
            if self.error is not None:
                err, self.error = self.error, None
                raise err
            self.instance.setup()
            self.ready = True
        return self.instance.compute(*args)

    def tick(self, dt: float) -> Any:
        if self.ready and hasattr(self.instance, "tick"):
            return self.instance.tick(dt)
        return True

    def close(self) -> None:
        if self.ready:
            self.instance.close()


class Graph:
    """A graph ready to run.  Build it with :func:`load`."""

    def __init__(self, spec: GraphSpec, registry: Registry | None = None):
        self.registry = registry or Registry.default()
        self.spec = spec
        self._setup_warnings: dict[str, list[str]] = {}   # from setup(), until the scheduler takes them
        with gc_paused():
            self.nodes: list[ResolvedNode] = resolve(spec, self.registry)
            self._instances = {rn.id: self._make_instance(rn) for rn in self.nodes}
            self.scheduler = Scheduler(self.nodes, [self._instances[rn.id] for rn in self.nodes])
            self._hand_over_setup_warnings()
        self._closed = False
        self._last_tick: float | None = None

    # -- construction ---------------------------------------------------------------------------
    def _make_instance(self, rn: ResolvedNode) -> Any:
        inst = rn.type.factory(rn.id, rn.params, self.spec.base_dir)
        if rn.type.stateful:
            with capture_warnings() as caught:   # setup's warnings belong to this node
                try:
                    inst.setup()
                except (Exception, SystemExit, KeyboardInterrupt) as exc:  # stays on the node, retried later
                    if from_user(exc):
                        raise
                    inst = _SetupFailed(inst, exc)
            if caught:
                self._setup_warnings[rn.id] = caught
        return inst

    def _hand_over_setup_warnings(self) -> None:
        """Put the warnings of the setups just run on their nodes, shown through their next compute."""
        for nid, messages in self._setup_warnings.items():
            if nid in self.scheduler.position:
                self.scheduler.keep_warnings(self.scheduler.position[nid], messages)
        self._setup_warnings.clear()

    # -- values ----------------------------------------------------------------------------------
    def _target(self, target: str, port: str | None) -> tuple[str, str]:
        if port is None:
            node_id, _, port = target.partition(".")
            if not port:
                raise NodeError(target, "expected 'node.port'")
        else:
            node_id = target
        if node_id not in self.scheduler.position:
            raise NodeError(node_id, "no such node in the graph")
        return node_id, port

    def set(self, target: str, value: Any, port: str | None = None) -> None:
        """Set an unwired input or a param: ``g.set("a.value", 3)``.

        The value is checked and converted as a constant in the file would be.
        Setting an input expires the node; setting a param rebuilds that node
        (other nodes keep their state).

        Raises
        ------
        NodeError
            If there is no such node, port or param, the input is wired, or the
            value has the wrong type.  The graph is unchanged then.
        """
        node_id, port = self._target(target, port)
        rn = self.nodes[self.scheduler.position[node_id]]
        if port in rn.type.params:
            try:
                value = rn.type.params[port].port_type.coerce(value)
            except ValueError as exc:
                raise NodeError(node_id, str(exc), port) from None
            ns = self.spec.nodes[node_id]
            nodes = dict(self.spec.nodes)
            nodes[node_id] = replace(ns, params={**ns.params, port: value})
            try:
                self.update(replace(self.spec, nodes=nodes))
            except GraphValidationError as exc:
                raise NodeError(node_id, "; ".join(e.message for e in exc.errors), port) from None
            return
        if port not in rn.inputs:
            known = sorted(list(rn.inputs) + list(rn.type.params))
            raise NodeError(node_id, f"no input or param {port!r} (has: {', '.join(known) or 'none'})", port)
        if port in rn.wires:
            raise NodeError(node_id, f"input is wired from {rn.wires[port]}; it cannot be set", port)
        try:
            value = rn.inputs[port].port_type.coerce(value)
        except ValueError as exc:
            raise NodeError(node_id, str(exc), port) from None
        self.scheduler.set_constant(node_id, port, value)
        self.spec.nodes[node_id].params[port] = value

    def get(self, target: str, port: str | None = None) -> Any:
        """The current value of output ``node.port``.

        Raises
        ------
        NodeError
            If there is no such output, or the node failed or was skipped (the
            message says why).
        """
        node_id, port = self._target(target, port)
        rn = self.nodes[self.scheduler.position[node_id]]
        if port not in rn.outputs:
            raise NodeError(node_id, f"no output {port!r} (has: {', '.join(rn.outputs) or 'none'})", port)
        value = self.scheduler.output(node_id, port)
        if value is MISSING:
            st = self.status(node_id)
            why = st.message if st.state != "pending" else "the graph has not been solved yet"
            raise NodeError(node_id, f"has no value ({st.state}: {why})", port)
        return value

    def output_names(self) -> dict[str, tuple[str, str]]:
        """The graph's named outputs; by default every output of every node nobody reads."""
        if self.spec.outputs:
            return {k: (w.node, w.port) for k, w in self.spec.outputs.items()}
        # read by another node (a node feeding back into itself is still a result)
        read = {w.node for rn in self.nodes for w in rn.wires.values() if w.node != rn.id}
        return {f"{rn.id}.{p}": (rn.id, p) for rn in self.nodes if rn.id not in read for p in rn.outputs}

    @property
    def outputs(self) -> dict[str, Any]:
        """Named outputs and their values (None where the node has no value)."""
        result = {}
        for name, (nid, port) in self.output_names().items():
            v = self.scheduler.output(nid, port)
            result[name] = None if v is MISSING else v
        return result

    # -- running ---------------------------------------------------------------------------------
    def solve(self) -> int:
        """Evaluate what is expired, once, in topological order; return the number of nodes run."""
        self._check_open()
        return self.scheduler.solve()

    def tick(self, dt: float | None = None) -> int:
        """One tick: shift delayed wires, tick time-driven nodes, retry failures, solve.

        ``dt`` (seconds) defaults to the wall time since the previous tick (0 for the first).
        """
        self._check_open()
        now = time.perf_counter()
        if dt is None:
            dt = 0.0 if self._last_tick is None else now - self._last_tick
        self._last_tick = now
        self.scheduler.begin_tick(dt)
        return self.scheduler.solve()

    def run(self, ticks: int = 1, *, dt: float | None = None, rate: float | None = None) -> "Any":
        """Run ``ticks`` ticks (paced at ``rate`` Hz if given); return the loop's statistics."""
        from .loop import run_loop
        return run_loop(self, ticks=ticks, rate=rate, dt=dt)

    def _check_open(self) -> None:
        if self._closed:
            raise NodeError(self.spec.name or "graph", "the graph is closed")

    # -- profiling -----------------------------------------------------------------------------
    def start_profiling(self) -> None:
        """Time every node's compute from now on (a little slower: no inlined fast path)."""
        n = len(self.nodes)
        self.scheduler.profile = ([0.0] * n, [0] * n)

    def profile(self) -> list[dict[str, Any]]:
        """Per node, slowest first: id, type, runs, total seconds and mean microseconds per run."""
        if self.scheduler.profile is None:
            return []
        seconds, runs = self.scheduler.profile
        rows = [{"node": rn.id, "type": rn.spec.type, "runs": r, "total_s": t,
                 "mean_us": t / r * 1e6 if r else 0.0}
                for rn, t, r in zip(self.nodes, seconds, runs) if r]
        return sorted(rows, key=lambda row: -row["total_s"])

    # -- status ----------------------------------------------------------------------------------
    def status(self, node_id: str) -> NodeStatus:
        if node_id not in self.scheduler.position:
            raise NodeError(node_id, "no such node in the graph")
        return self.scheduler.status[self.scheduler.position[node_id]]

    @property
    def problems(self) -> dict[str, NodeStatus]:
        """Nodes in error, skipped, or with warnings, by id."""
        return {rn.id: st for rn, st in zip(self.nodes, self.scheduler.status)
                if st.state in ("error", "skipped") or st.warnings}

    def report(self) -> dict[str, Any]:
        """Outputs and node problems as JSON-ready data (what ``run --json`` prints)."""
        return {
            "graph": self.spec.name or (Path(self.spec.path).stem if self.spec.path else ""),
            "ticks": self.scheduler.ticks,
            "outputs": {k: to_jsonable(v) for k, v in self.outputs.items()},
            "nodes": {nid: st.as_dict() for nid, st in self.problems.items()},
        }

    # -- changing the graph ------------------------------------------------------------------------
    def update(self, spec: GraphSpec) -> dict[str, list[str]]:
        """Swap in a new spec, keeping the state of nodes whose type and params are unchanged.

        Returns the ids ``kept``, ``added``/rebuilt and ``removed``.

        Raises
        ------
        GraphValidationError
            If the new spec is invalid; the running graph is left untouched.
        """
        self._check_open()
        with gc_paused():
            return self._update(spec)

    def _update(self, spec: GraphSpec) -> dict[str, list[str]]:
        nodes = resolve(spec, self.registry)      # raises before anything changes
        old_ids = {rn.id: rn for rn in self.nodes}
        keep: dict[str, str] = {}
        for rn in nodes:
            old = old_ids.get(rn.id)
            if old is not None and old.identity() == rn.identity():
                keep[rn.id] = rn.id
        for nid, inst in self._instances.items():
            if nid not in keep:
                _close_quietly(inst)
        instances = {}
        for rn in nodes:
            instances[rn.id] = self._instances[rn.id] if rn.id in keep else self._make_instance(rn)
        scheduler = Scheduler(nodes, [instances[rn.id] for rn in nodes])
        scheduler.adopt(self.scheduler, keep)
        if self.scheduler.profile is not None:     # keep timing, with the kept nodes' figures
            old_seconds, old_runs = self.scheduler.profile
            seconds, runs = [0.0] * len(nodes), [0] * len(nodes)
            for nid, oid in keep.items():
                i, j = scheduler.position[nid], self.scheduler.position[oid]
                seconds[i], runs[i] = old_seconds[j], old_runs[j]
            scheduler.profile = (seconds, runs)
        self.spec, self.nodes, self._instances, self.scheduler = spec, nodes, instances, scheduler
        self._hand_over_setup_warnings()
        return {"kept": sorted(keep), "added": sorted(set(instances) - set(keep)),
                "removed": sorted(set(old_ids) - set(instances))}

    def close(self) -> None:
        """Call every node's ``close`` once (errors are reported on the node, not raised)."""
        if self._closed:
            return
        self._closed = True
        for rn in self.nodes:
            inst = self._instances[rn.id]
            with capture_warnings() as caught:   # close's warnings belong to this node
                try:
                    if hasattr(inst, "close"):
                        inst.close()
                except (Exception, SystemExit, KeyboardInterrupt) as exc:   # every node gets closed
                    if from_user(exc):
                        raise
                    caught.append(f"close failed: {type(exc).__name__}: {exc}")
            if caught:
                st = self.status(rn.id)
                st.warnings = st.warnings + caught

    def __enter__(self) -> "Graph":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<Graph {self.spec.name or self.spec.filename!r}: {len(self.nodes)} nodes>"


def _close_quietly(inst: Any) -> None:
    try:
        if hasattr(inst, "close"):
            inst.close()
    except Exception:  # the node is being replaced; its close failing must not stop the swap
        pass


def load(source: Any, registry: Registry | None = None, *, nodes: Any = ()) -> Graph:
    """Load a graph from a file path, YAML text, a plain dict or a :class:`GraphSpec`.

    ``nodes`` are extra plugin paths (files or folders) for custom node types.

    Raises
    ------
    GraphValidationError
        Every problem in the file, each with file, line and column.
    FileNotFoundError
        If a path was given that does not exist.
    """
    paths = [nodes] if isinstance(nodes, (str, os.PathLike)) else list(nodes)
    if registry is None:
        registry = Registry.default(paths)
    else:
        for path in paths:
            registry.load_path(path)
    if isinstance(source, GraphSpec):
        spec = source
    elif isinstance(source, Mapping):
        spec = parse_graph(dict(source), SourceMap("<dict>"))
    elif isinstance(source, os.PathLike) or (isinstance(source, str) and "\n" not in source
                                              and (source.endswith((".yaml", ".yml")) or os.path.exists(source))):
        spec = read_graph(source)
    elif isinstance(source, str):
        spec = read_graph("<text>", text=source)
    else:
        raise TypeError(f"cannot load a graph from {type(source).__name__}")
    return Graph(spec, registry)


def to_jsonable(value: Any) -> Any:
    """A value as JSON-ready data: arrays to lists, non-finite floats to strings, objects to dicts."""
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else str(value)
    if isinstance(value, np.generic):
        return to_jsonable(value.item())
    if isinstance(value, np.ndarray):
        return [to_jsonable(v) for v in value.tolist()] if value.dtype.kind == "f" else value.tolist()
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if hasattr(value, "to_json") and callable(value.to_json):
        return to_jsonable(value.to_json())
    if is_dataclass(value) and not isinstance(value, type):
        return to_jsonable(asdict(value))
    return repr(value)
