"""The ``flowgraph`` command line.

::

    flowgraph run FILE [--set id.port=VALUE]... [--ticks N] [--rate HZ] [--json] [--watch] [--profile]
                       [--nodes PATH]
    flowgraph validate FILE... [--nodes PATH]     exit 0, or file:line:col: message lines and exit 1
    flowgraph nodes [PREFIX]                      every node type, its ports, one line of doc
    flowgraph describe TYPE [--json]              one node type in full
    flowgraph dot FILE [--mermaid]                the graph as Graphviz DOT or Mermaid
    flowgraph schema                              the JSON Schema of graph files
    flowgraph studio FILE [--device D] [--port N] [--host H] [--no-browser]
                                                  the graph on a browser canvas, running and editable
    flowgraph sweep FILE [--grid GRID.yaml] [--executor E] [--out DIR] [--resume]
                                                  the graph once per grid point, outputs in one table
                                                  (see flowgraph.sweep)
    flowgraph COMMAND ...                         a plugin's command (entry points "flowgraph.commands")

``run --param-all NAME=VALUE`` sets the param ``NAME`` of every node that has one.  Plugins
contribute shorthand flags for it (entry points ``flowgraph.run_options``, each a
:class:`ParamOption`): the node library's live plugin adds ``--device X`` for ``device``.

Exit codes: 0 success; 1 a node ended in error or its ``close()`` failed (run) or the
file is invalid (validate); 2 the command could not start (bad file, bad arguments).
A node tells the run that it did not end well (a device left in a bad state, data not
written) by raising from ``close()``: the graph reports that on the node, as a warning.
Values given with ``--set`` are read as YAML scalars (``3``, ``0.5``, ``true``,
``[1, 2]``, ``text``).  Node logs and the run summary go to stderr, outputs to
stdout, so ``--json`` output can be piped.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from dataclasses import dataclass
from typing import Any, Sequence

import yaml

from . import __version__
from .errors import FlowgraphError, GraphValidationError, NodeError
from .graph import Graph, to_jsonable
from .interrupts import stop_signals
from .loop import run_loop
from .show import show
from .registry import Registry
from .spec import read_graph, resolve

__all__ = ["main", "ParamOption"]

OPTION_GROUP = "flowgraph.run_options"


@dataclass(frozen=True)
class ParamOption:
    """A flag a plugin contributes to ``flowgraph run``: ``FLAG VALUE`` is ``--param-all PARAM=VALUE``.

    Declared as an entry point in the group ``flowgraph.run_options`` whose value is an instance.
    """

    flag: str
    param: str
    metavar: str = "VALUE"
    help: str = ""
    #: the value is a file path as the user typed it: made absolute (from the working directory)
    path: bool = False


def plugin_options() -> list[ParamOption]:
    """The run flags installed plugins contribute (a broken one is skipped with a warning)."""
    from importlib import metadata

    found = []
    for ep in metadata.entry_points(group=OPTION_GROUP):
        try:
            opt = ep.load()
        except Exception as exc:  # a plugin's failure must not break the CLI
            print(f"warning: run option {ep.name} ({ep.value}): {type(exc).__name__}: {exc}", file=sys.stderr)
            continue
        if isinstance(opt, ParamOption):
            found.append(opt)
    return found


def _registry(args: argparse.Namespace) -> Registry:
    return Registry.default(args.nodes or ())


def _print_errors(exc: GraphValidationError) -> None:
    for e in exc.errors:
        print(str(e), file=sys.stderr)


def _parse_set(items: Sequence[str]) -> list[tuple[str, Any]]:
    out = []
    for item in items:
        target, sep, text = item.partition("=")
        if not sep or "." not in target:
            raise FlowgraphError(f"--set {item!r}: expected id.port=value")
        try:
            value = yaml.safe_load(text) if text.strip() else ""
        except yaml.YAMLError:
            value = text
        out.append((target.strip(), value))
    return out


def _show_value(value: Any) -> str:
    return show(value)


def _print_outputs(graph: Graph) -> None:
    """``name = value``, a multi-line value (a table, wrapped columns) indented under its name."""
    for name, value in graph.outputs.items():
        text = _show_value(value).replace("\n", "\n" + " " * (len(name) + 3))
        print(f"{name} = {text}")


def _log_problems(graph: Graph, seen: dict[str, tuple]) -> None:
    """Log node errors and warnings to stderr, each once until it changes."""
    for nid, st in graph.problems.items():
        key = (st.state, st.message, tuple(st.warnings))
        if seen.get(nid) == key:
            continue
        seen[nid] = key
        rn = graph.nodes[graph.scheduler.position[nid]]
        if st.state in ("error", "skipped"):
            print(f"{st.state}: node {nid!r} ({rn.spec.type}): {st.message}", file=sys.stderr)
        for w in st.warnings:
            print(f"warning: node {nid!r} ({rn.spec.type}): {w}", file=sys.stderr)


def _parse_param_all(args: argparse.Namespace) -> list[tuple[str, str, Any]]:
    """(flag as written, param, value) of every ``--param-all NAME=VALUE`` and plugin shorthand.

    In the order given on the command line, so a later flag wins.  ``--param-all`` values are
    read as YAML (text that is not YAML stays text, as with ``--set``); a plugin flag's value is
    passed as written.
    """
    out = []
    for opt, value in getattr(args, "param_all", None) or []:
        if opt is not None:
            out.append((f"{opt.flag} {value}", opt.param, os.path.abspath(value) if opt.path and value else value))
            continue
        name, sep, text = value.partition("=")
        if not sep or not name.isidentifier():
            raise FlowgraphError(f"--param-all {value!r}: expected NAME=VALUE")
        try:
            parsed = yaml.safe_load(text) if text else text
        except yaml.YAMLError:
            parsed = text
        out.append((f"--param-all {value}", name, parsed))
    return out


def _apply_param_all(spec: Any, registry: Registry, flag: str, param: str, value: Any) -> None:
    """Set ``param`` on every node whose type has it (before any node is built)."""
    hits = []
    for ns in spec.nodes.values():
        try:
            node_type = registry.get(ns.type)
        except FlowgraphError:
            continue    # reported by the graph's own checks
        if param in node_type.params:
            ns.params[param] = value
            hits.append(ns.id)
    if not hits:
        raise FlowgraphError(f"{flag}: no node in {spec.path or 'the graph'} has a {param!r} param")


def cmd_run(args: argparse.Namespace) -> int:
    graph, settings = _build_graph(args)
    ticks, rate = _schedule(args, graph.spec)
    seen: dict[str, tuple] = {}
    on_tick, on_slow = _tick_reporters(args, graph, settings, rate, seen)
    if args.profile:
        graph.start_profiling()
    try:
        with stop_signals():     # Ctrl-C and SIGTERM stop the run; a node's own SystemExit fails the node
            stats = run_loop(graph, ticks=ticks, rate=rate, on_tick=on_tick, on_slow=on_slow)
    finally:
        graph.close()
    _log_problems(graph, seen)
    _print_run_result(args, graph, stats, rate)
    return 1 if _failed(graph) else 0


#: how :meth:`Graph.close` words the warning of a node whose close() raised
CLOSE_FAILED = "close failed: "


def _failed(graph: Graph) -> bool:
    """A node ended in error, or raised from its close() (the run did not end well)."""
    return any(st.state == "error" or any(w.startswith(CLOSE_FAILED) for w in st.warnings)
               for st in graph.problems.values())


def _build_graph(args: argparse.Namespace) -> tuple[Graph, list[tuple[str, Any]]]:
    """The graph of ``args.file`` with ``--param-all`` (and plugin flags) and ``--set`` applied; the settings."""
    registry = _registry(args)
    settings = _parse_set(args.set or [])
    spec = read_graph(args.file)
    for flag, param, value in _parse_param_all(args):
        _apply_param_all(spec, registry, flag, param, value)
    graph = Graph(spec, registry)
    try:
        for target, value in settings:
            graph.set(target, value)
    except BaseException:
        graph.close()   # nodes may hold files or ports already
        raise
    return graph, settings


def _schedule(args: argparse.Namespace, spec: Any) -> tuple[int | None, float | None]:
    """(ticks, rate): the flags, else the file's ``run:`` section, else one tick.

    ``--watch`` runs until Ctrl-C (at 10 Hz unless a rate is given), whatever the file's ``run.ticks``:
    the file says how long a plain run lasts, not how long it is watched.
    """
    if args.watch:
        ticks = args.ticks
    else:
        ticks = args.ticks if args.ticks is not None else spec.run.ticks
        if ticks is None:
            ticks = 1
    if ticks == 0:
        ticks = None
    rate = args.rate if args.rate is not None else spec.run.rate
    if args.watch and rate is None:
        rate = 10.0
    return ticks, rate


def _tick_reporters(args: argparse.Namespace, graph: Graph, settings: Sequence[tuple[str, Any]],
                    rate: float | None, seen: dict[str, tuple]) -> tuple[Any, Any]:
    """run_loop's ``on_tick`` (reload, log problems, trace) and ``on_slow`` (report slow ticks, thinned out)."""
    last_outputs: dict[str, str] = {}
    watch_state = {"mtime": _mtime(args.file), "checked": time.monotonic()}
    slow_reports = {"n": 0}

    def on_tick(k: int) -> None:
        # the tick that just ran is the old graph's: print it, then swap in a changed file, whose
        # rebuilt nodes compute in the next tick (reloading first printed their None for a tick)
        _log_problems(graph, seen)
        _print_tick(k)
        if args.watch:
            _maybe_reload(args.file, graph, watch_state, settings)

    def _print_tick(k: int) -> None:
        if args.trace or args.watch:
            if args.json:
                print(json.dumps({"tick": k, **graph.report()}), flush=True)
            else:
                shown = {n: _show_value(v) for n, v in graph.outputs.items()}
                if shown != last_outputs:
                    print(f"[tick {k}] " + ", ".join(f"{n} = {v}" for n, v in shown.items()), flush=True)
                    last_outputs.clear()
                    last_outputs.update(shown)

    def on_slow(k: int, took: float, late: float) -> None:
        slow_reports["n"] += 1
        if slow_reports["n"] <= 5 or slow_reports["n"] % 100 == 0:
            print(f"slow tick {k}: took {took * 1e3:.2f} ms, ended {late * 1e3:.2f} ms past its deadline "
                  f"(period {1e3 / rate:.2f} ms; {slow_reports['n']} slow so far)", file=sys.stderr)

    return on_tick, on_slow


def _print_run_result(args: argparse.Namespace, graph: Graph, stats: Any, rate: float | None) -> None:
    """Outputs (or the JSON summary) on stdout; the run summary and the profile on stderr."""
    if args.json:
        # after per-tick JSON lines (--trace, --watch) the summary is one more line, not a block
        summary = {**graph.report(), "stats": stats.as_dict()}
        if args.profile:
            summary["profile"] = graph.profile()
        print(json.dumps(summary, indent=None if args.trace or args.watch else 2))
    elif not (args.trace or args.watch):
        _print_outputs(graph)
    if not args.quiet and (stats.ticks > 1 or rate or stats.interrupted):
        print(("stopped: " if stats.interrupted else "") + stats.summary(), file=sys.stderr)
    if args.profile and not args.json:
        _print_profile(graph.profile(), stats.elapsed)


def _print_profile(rows: list[dict[str, Any]], elapsed: float, limit: int = 20) -> None:
    """The slowest nodes as a table on stderr."""
    total = sum(r["total_s"] for r in rows)
    print(f"profile: {total * 1e3:.2f} ms in node computes over {elapsed:.3f} s "
          f"({len(rows)} nodes ran; slowest first)", file=sys.stderr)
    width = max([len(r["node"]) for r in rows[:limit]] + [4])
    tw = max([len(r["type"]) for r in rows[:limit]] + [4])
    print(f"  {'node':<{width}}  {'type':<{tw}}  {'runs':>7}  {'total ms':>9}  {'mean us':>9}  {'share':>6}",
          file=sys.stderr)
    for r in rows[:limit]:
        share = r["total_s"] / total * 100 if total else 0.0
        print(f"  {r['node']:<{width}}  {r['type']:<{tw}}  {r['runs']:>7}  {r['total_s'] * 1e3:>9.3f}  "
              f"{r['mean_us']:>9.1f}  {share:>5.1f}%", file=sys.stderr)
    if len(rows) > limit:
        print(f"  ... {len(rows) - limit} more nodes", file=sys.stderr)


def _positive_rate(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of ticks per second, got {text!r}") from None
    if not (value > 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0 (Hz), got {text!r}")
    return value


def _tick_count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0 (0: until Ctrl-C), got {text!r}")
    return value


def _mtime(path: str) -> float:
    try:
        return os.stat(path).st_mtime_ns
    except OSError:
        return 0.0


def _maybe_reload(path: str, graph: Graph, state: dict[str, Any],
                  settings: Sequence[tuple[str, Any]] = ()) -> None:
    """Swap in the file if it changed and is valid; --set values are applied again on top."""
    now = time.monotonic()
    if now - state["checked"] < 0.2:
        return
    state["checked"] = now
    m = _mtime(path)
    if m == state["mtime"] or m == 0.0:
        return
    state["mtime"] = m
    try:
        changes = graph.update(read_graph(path))
    except GraphValidationError as exc:
        print(f"{path} changed but is invalid; still running the previous graph:", file=sys.stderr)
        _print_errors(exc)
        return
    except (FlowgraphError, OSError) as exc:
        print(f"{path} changed but could not be loaded ({exc}); still running the previous graph", file=sys.stderr)
        return
    print(f"reloaded {path}: kept {len(changes['kept'])}, rebuilt {len(changes['added'])}, "
          f"removed {len(changes['removed'])} nodes", file=sys.stderr)
    for target, value in settings:
        try:
            graph.set(target, value)
        except FlowgraphError as exc:
            print(f"--set {target}: no longer applies after the reload ({exc})", file=sys.stderr)


def cmd_validate(args: argparse.Namespace) -> int:
    from .sweep import check_targets, load_grid, section_grid

    registry = _registry(args)
    bad = 0
    grid = None
    if getattr(args, "grid", None):
        try:
            grid = load_grid(args.grid)
        except GraphValidationError as exc:
            _print_errors(exc)
            return 1
        except OSError as exc:
            print(f"{args.grid}: {exc.strerror or exc}", file=sys.stderr)
            return 1
    for path in args.files:
        try:
            spec = read_graph(path)
            resolved = resolve(spec, registry)
            # a sweep's targets and values too, as `flowgraph sweep` checks them first
            for g in (section_grid(spec), grid):
                if g is not None:
                    check_targets(g, resolved)
        except GraphValidationError as exc:
            _print_errors(exc)
            bad += 1
        except OSError as exc:
            print(f"{path}: {exc.strerror or exc}", file=sys.stderr)
            bad += 1
        else:
            if not args.quiet:
                print(f"{path}: ok")
    return 1 if bad else 0


def _port_list(ports: dict) -> str:
    return ", ".join(ports) if ports else ""


def cmd_nodes(args: argparse.Namespace) -> int:
    registry = _registry(args)
    names = [n for n in registry.names() if not args.prefix or n.startswith(args.prefix)]
    if args.json:
        print(json.dumps({n: _describe(registry.get(n)) for n in names}, indent=2))
        return 0
    width = max((len(n) for n in names), default=10)
    for n in names:
        nt = registry.get(n)
        ins = "(dynamic)" if nt.dynamic_ports else f"({_port_list(nt.inputs)})"
        params = f" [{_port_list(nt.params)}]" if nt.params else ""
        print(f"{n:<{width}}  {ins}{params} -> {_port_list(nt.outputs)}  {nt.summary}".rstrip())
    return 0


def _port_info(p: Any, kind: str) -> dict[str, Any]:
    info: dict[str, Any] = {"type": p.port_type.name}
    if kind != "output":
        from .node import REQUIRED
        info["required"] = p.default is REQUIRED
        if p.default is not REQUIRED:
            info["default"] = to_jsonable(p.default)
    if kind == "input":
        info["access"] = "list" if p.takes_list else "item"
    if getattr(p, "unit", None):
        info["unit"] = p.unit
    if getattr(p, "choices", None):
        info["choices"] = list(p.choices)
    if p.doc:
        info["doc"] = p.doc
    return info


def _describe(nt: Any) -> dict[str, Any]:
    return {"type": nt.name, "doc": nt.doc, "module": nt.module, "stateful": nt.stateful,
            "time_driven": nt.time_driven, "dynamic_ports": nt.dynamic_ports is not None,
            "params": {k: _port_info(p, "param") for k, p in nt.params.items()},
            "inputs": {k: _port_info(p, "input") for k, p in nt.inputs.items()},
            "outputs": {k: _port_info(p, "output") for k, p in nt.outputs.items()}}


def cmd_describe(args: argparse.Namespace) -> int:
    registry = _registry(args)
    nt = registry.get(args.type)
    d = _describe(nt)
    if args.json:
        print(json.dumps(d, indent=2))
        return 0
    print(nt.name)
    print("=" * len(nt.name))
    if nt.doc:
        print(nt.doc.replace("``", ""))   # reST literals read better plain in a terminal
    kind = "class node (setup, compute, close)" if nt.stateful else "function node (pure)"
    origin = registry.origin(nt.name)
    where = nt.module if not origin or origin.startswith("entry point ") else origin   # a module, or a --nodes file
    print(f"\n{kind}" + (", time-driven (tick)" if nt.time_driven else "") + f"; defined in {where}")
    for section in ("params", "inputs", "outputs"):
        ports = d[section]
        if not ports and not (section == "inputs" and d["dynamic_ports"]):
            continue
        print(f"\n{section}:")
        if section == "inputs" and d["dynamic_ports"]:
            print("  (depend on the params; see the doc above)")
        for name, info in ports.items():
            bits = [info["type"]]
            if "unit" in info:
                bits.append(f"unit {info['unit']}")
            if section != "outputs":
                bits.append("required" if info["required"] else f"default {json.dumps(info.get('default'))}")
            if info.get("access") == "list":
                bits.append("list access")
            if "choices" in info:
                bits.append("one of " + ", ".join(map(str, info["choices"])))
            doc = f"  {info['doc']}" if info.get("doc") else ""
            print(f"  {name:<14} {', '.join(bits)}{doc}")
    return 0


def cmd_dot(args: argparse.Namespace) -> int:
    from .export import to_dot, to_mermaid
    spec = read_graph(args.file)
    sys.stdout.write(to_mermaid(spec) if args.mermaid else to_dot(spec))
    return 0


def cmd_studio(args: argparse.Namespace) -> int:
    from .studio import serve

    return serve(args.file, host=args.host, port=args.port, open_browser=not args.no_browser,
                 nodes=args.nodes or (), param_all=_parse_param_all(args))


def cmd_sweep(args: argparse.Namespace) -> int:
    from .sweep import cmd_sweep as run

    return run(args)


def _port_number(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"must be 0 (a free port) to 65535, got {text!r}")
    return value


def cmd_schema(args: argparse.Namespace) -> int:
    from .schema import GRAPH_SCHEMA
    print(json.dumps(GRAPH_SCHEMA, indent=2))
    return 0


class _ParamAllAction(argparse.Action):
    """Collects ``--param-all`` items and plugin flags in one list, in the order given.

    Each entry is (ParamOption, value) for a plugin flag, (None, "NAME=VALUE") for ``--param-all``.
    """

    def __init__(self, *args: Any, option: ParamOption | None = None, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.option = option

    def __call__(self, parser: Any, namespace: Any, values: Any, option_string: Any = None) -> None:
        items = list(getattr(namespace, self.dest, None) or [])
        items.append((self.option, values))
        setattr(namespace, self.dest, items)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="flowgraph", description="Run and inspect flowgraph graph files.")
    p.add_argument("--version", action="version", version=f"flowgraph {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def with_nodes(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--nodes", action="append", metavar="PATH",
                        help="load custom node types from a .py file or a folder (repeatable)")

    def with_param_all(sp: argparse.ArgumentParser) -> None:
        """--param-all NAME=VALUE, and the plugins' shorthands for it (--device D)."""
        sp.add_argument("--param-all", metavar="NAME=VALUE", dest="param_all", action=_ParamAllAction,
                        help="set the param NAME of every node that has one (repeatable; VALUE read as YAML)")
        for opt in plugin_options():
            sp.add_argument(opt.flag, metavar=opt.metavar, dest="param_all", action=_ParamAllAction, option=opt,
                            help=opt.help or f"set the '{opt.param}' param of every node that has one")

    r = sub.add_parser("run", help="run a graph file and print its outputs")
    r.add_argument("file")
    r.add_argument("--set", action="append", metavar="ID.PORT=VALUE", help="set an input or param (repeatable)")
    r.add_argument("--ticks", type=_tick_count, help="number of ticks (0: until Ctrl-C); default from the file, else 1")
    r.add_argument("--rate", type=_positive_rate, help="ticks per second; default from the file, else as fast as possible")
    r.add_argument("--json", action="store_true", help="print outputs, node states and stats as JSON")
    r.add_argument("--watch", action="store_true", help="reload the file when it changes, keeping node state")
    r.add_argument("--trace", action="store_true", help="print the outputs after every tick")
    r.add_argument("--profile", action="store_true",
                   help="time every node; print the slowest at the end (in --json: a 'profile' list)")
    r.add_argument("-q", "--quiet", action="store_true", help="no node logs or run summary on stderr")
    with_param_all(r)
    with_nodes(r)
    r.set_defaults(func=cmd_run)

    v = sub.add_parser("validate", help="check graph files; print file:line:col: message for each problem")
    v.add_argument("files", nargs="+")
    v.add_argument("-q", "--quiet", action="store_true", help="print nothing for valid files")
    v.add_argument("--grid", metavar="GRID.yaml",
                   help="also check a sweep's grid file against each graph (its targets and values)")
    with_nodes(v)
    v.set_defaults(func=cmd_validate)

    n = sub.add_parser("nodes", help="list every node type with its ports")
    n.add_argument("prefix", nargs="?", help="only types starting with this, e.g. core.")
    n.add_argument("--json", action="store_true")
    with_nodes(n)
    n.set_defaults(func=cmd_nodes)

    d = sub.add_parser("describe", help="one node type in full: ports, types, defaults, units, doc")
    d.add_argument("type")
    d.add_argument("--json", action="store_true")
    with_nodes(d)
    d.set_defaults(func=cmd_describe)

    g = sub.add_parser("dot", help="print the graph as Graphviz DOT (or Mermaid)")
    g.add_argument("file")
    g.add_argument("--mermaid", action="store_true", help="Mermaid flowchart instead of DOT")
    g.set_defaults(func=cmd_dot)

    s = sub.add_parser("schema", help="print the JSON Schema of graph files")
    s.set_defaults(func=cmd_schema)

    st = sub.add_parser("studio", help="open a graph file on a browser canvas: run it, see its values, edit it")
    st.add_argument("file")
    st.add_argument("--port", type=_port_number, default=0, help="port to listen on (default 0: a free one)")
    st.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    st.add_argument("--no-browser", action="store_true", help="print the URL only; do not open a browser")
    with_param_all(st)
    with_nodes(st)
    st.set_defaults(func=cmd_studio)

    sw = sub.add_parser("sweep", help="run a graph once per point of a grid; its outputs in one table (CSV)")
    sw.add_argument("file")
    sw.add_argument("--grid", metavar="GRID.yaml", help="the grid file (default: the graph file's 'sweep:' section)")
    sw.add_argument("--executor", metavar="E",
                    help="serial, processes[:N] (default: every core), dask[:N] (a LocalCluster) or tcp://HOST:PORT")
    sw.add_argument("--out", metavar="DIR", help="results folder (default: the sweep's 'out', else ./results)")
    sw.add_argument("--resume", action="store_true", help="continue the sweep in --out: skip the points done")
    sw.add_argument("--overwrite", action="store_true", help="start again, replacing the table in --out")
    sw.add_argument("--set", action="append", metavar="ID.PORT=VALUE", help="set an input or param at every point")
    sw.add_argument("-q", "--quiet", action="store_true", help="no progress bar or summary on stderr")
    with_param_all(sw)
    with_nodes(sw)
    sw.set_defaults(func=cmd_sweep)
    return p


COMMAND_GROUP = "flowgraph.commands"
BUILTIN_COMMANDS = ("run", "validate", "nodes", "describe", "dot", "schema", "studio", "sweep")


def plugin_commands() -> dict[str, Any]:
    """Extra subcommands from installed distributions: entry points ``name = "module:function"``.

    ``function(argv: list[str]) -> int`` gets the arguments after the command
    name (the node library's ``flowgraph mock-board`` is one).
    """
    from importlib import metadata

    return {ep.name: ep for ep in metadata.entry_points(group=COMMAND_GROUP)}


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if argv and not argv[0].startswith("-") and argv[0] not in BUILTIN_COMMANDS:
        extra = plugin_commands()
        if argv[0] in extra:
            return int(extra[argv[0]].load()(argv[1:]) or 0)
    extra_names = sorted(plugin_commands())
    if extra_names:
        parser.epilog = "more commands from plugins: " + ", ".join(extra_names)
    args = parser.parse_args(argv)
    quiet = getattr(args, "quiet", False)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    root = logging.getLogger("flowgraph")
    saved = root.handlers[:], root.level, root.propagate   # restored: main() may run in-process
    root.handlers[:] = [handler]
    root.setLevel(logging.WARNING if quiet else logging.INFO)
    root.propagate = False
    try:
        return args.func(args)
    except GraphValidationError as exc:
        _print_errors(exc)
        return 2
    except NodeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except FlowgraphError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except FileNotFoundError as exc:
        print(f"error: {exc.filename}: no such file", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # the reader went away (`flowgraph run ... --watch | head`): stop quietly;
        # stdout goes to devnull so the interpreter's final flush does not fail too
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 1
    except OSError as exc:
        print(f"error: {exc.filename or ''}{': ' if exc.filename else ''}{exc.strerror or exc}", file=sys.stderr)
        return 2
    finally:
        root.handlers[:] = saved[0]
        root.setLevel(saved[1])
        root.propagate = saved[2]


if __name__ == "__main__":  # pragma: no cover
    # `python -m flowgraph.cli`: this module runs as __main__, but plugins import flowgraph.cli (a
    # second copy), whose ParamOption is the class their flags (--device) are instances of
    from flowgraph.cli import main as _main
    sys.exit(_main())
