"""Parameter sweeps: a graph run once per point of a grid, its named outputs collected in one table.

::

    flowgraph sweep FILE.yaml [--grid GRID.yaml] [--executor serial|processes[:N]|dask[:N]|tcp://HOST:PORT]
                              [--out FOLDER] [--resume] [--overwrite] [--set ID.PORT=VALUE]... [--nodes PATH]

The grid (a ``--grid`` file, else the graph file's ``sweep:`` section; both have the same fields, checked by
the schema's ``$defs/sweep`` and then here, every error with file, line and field)::

    grid: product                # every combination; the last param varies fastest
    params:
      robot.pretension: [0.005, 0.02, 0.045]
      robot.travel: [[-0.04, 0.04], [-0.06, 0.06]]

    grid: list                   # the points as given
    points: [{a.value: 1, b.gain: 2}, {a.value: 3}]    # a target a point leaves out keeps the file's value

    grid: lhs                    # Latin hypercube: each range cut in `samples` strata, one point in each
    samples: 20
    seed: 1
    params: {a.value: {min: 0, max: 1}}

    executor: processes          # optional: the default executor (--executor wins)
    out: results/study           # optional: the results folder, relative to the graph file (--out wins)
    files: out                   # optional: the folder the graph writes its files into (default out)

Targets are ``node.port``, as for ``flowgraph run --set``: a param or an unwired input.

Results (``--out``, default ``results``)::

    results/table.csv       point, one column per target, one per named output, error, seconds, folder
    results/table.parquet   the same, typed (when pyarrow is installed)
    results/sweep.json      the graph, the grid and its points (a resumed sweep must match it)
    results/points/0007/    the files point 7 wrote

**Files per point.**  Every string param or constant input of the graph that is a relative path into the
graph's files folder (``out/`` beside the graph file, or the sweep's ``files``) is redirected into the point's
own folder: ``out/fig.png`` becomes ``results/points/0007/fig.png``.  Nothing else moves, so input files
(``data/...``) are read where they are, and two points never write the same file.

**How it runs.**  Each worker (see :mod:`flowgraph.executors`) loads the graph once; for each point it sets
the targets that differ from the previous point's (``Graph.set``; params of several nodes in one rebuild)
and solves, so only what the point changes is computed again.  A node that keeps state between solves
(a warm start) therefore starts from the worker's previous point; results agree between executors to the
solver's tolerance, not bit for bit, for such graphs.

**Writing and resuming.**  Each point's row is appended to ``table.csv`` as soon as it is done, as one
write followed by fsync, so a killed sweep keeps every finished row (a torn last line is dropped when read
back).  ``--resume`` skips the points whose row has no error and runs the others (failed points are tried
again); at the end the table is rewritten in point order (temp file + rename).  A point whose nodes fail
records the errors in its ``error`` column and the sweep goes on; the command then exits 1 with the count.
A worker process that dies is retried once, then its point is recorded as failed (``WorkerDied``).
"""
from __future__ import annotations

import csv
import io
import itertools
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Mapping, Sequence

from .atomic import atomic_path, write_atomic
from .errors import FlowgraphError, GraphError, GraphValidationError, Location, NodeError
from .executors import Executor, ItemError, get_executor
from .schema import GRAPH_SCHEMA, schema_errors
from .yamlsource import SourceMap, format_path, parse_yaml

__all__ = ["Grid", "load_grid", "grid_from_data", "lhs_unit", "run_sweep", "SweepResult", "FIXED_COLUMNS"]

#: the sweep's schema: the graph file's ``$defs/sweep`` (a --grid file is a sweep section on its own)
SWEEP_SCHEMA: dict[str, Any] = {"$defs": GRAPH_SCHEMA["$defs"], "$ref": "#/$defs/sweep", "x-name": "the grid file"}

#: columns of every table besides the targets and outputs
FIXED_COLUMNS = ("point", "error", "seconds", "folder")


# --- the grid ---------------------------------------------------------------------------------------

@dataclass
class Grid:
    """A sweep's points (each a dict ``"node.port" -> value``) and its settings."""

    kind: str
    targets: list[str]
    points: list[dict[str, Any]]
    executor: str | None = None
    out: str | None = None          # as written (relative to ``base_dir``)
    files: str | None = None        # as written (relative to the graph file)
    base_dir: str = "."
    filename: str = "<grid>"
    source: SourceMap | None = field(default=None, repr=False, compare=False)
    prefix: tuple = ()              # where the sweep data sits in its file: () or ("sweep",)
    axes: dict[str, list] = field(default_factory=dict, repr=False, compare=False)   # product: each target's list

    def where(self, *path: Any, key: bool = False) -> Location:
        if self.source is None:
            return Location(self.filename, 0, 0)
        full = tuple(self.prefix) + tuple(path)
        return self.source.key(full) if key else self.source.value(full)

    def field_name(self, *path: Any) -> str:
        return format_path(tuple(self.prefix) + tuple(path))


def lhs_unit(samples: int, dims: int, seed: int | None = 0) -> list[list[float]]:
    """A Latin hypercube in [0, 1)^dims: in every dimension, exactly one point in each of ``samples`` strata.

    >>> pts = lhs_unit(4, 2, seed=3)
    >>> sorted(int(p[0] * 4) for p in pts), sorted(int(p[1] * 4) for p in pts)
    ([0, 1, 2, 3], [0, 1, 2, 3])
    >>> lhs_unit(4, 2, seed=3) == pts
    True
    """
    import numpy as np

    rng = np.random.default_rng(seed)
    cols = [(rng.permutation(samples) + rng.random(samples)) / samples for _ in range(dims)]
    return [[float(c[i]) for c in cols] for i in range(samples)]


def _err(grid: Grid, message: str, *path: Any, key: bool = False) -> GraphError:
    return GraphError(message, grid.where(*path, key=key), grid.field_name(*path))


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def grid_from_data(data: Any, source: SourceMap | None = None, *, filename: str = "<grid>",
                   prefix: tuple = (), base_dir: str = ".") -> Grid:
    """A :class:`Grid` from a parsed grid file (or a graph's ``sweep:`` section, ``prefix=("sweep",)``).

    Raises
    ------
    GraphValidationError
        With every problem found, each located (file, line, column, field).
    """
    source = source or SourceMap(filename)
    if prefix:
        errors = []   # the graph's own schema check placed the section's shape errors already
    else:
        if data is None:
            raise GraphValidationError([GraphError("the grid file is empty", Location(filename, 1, 1))])
        errors = schema_errors(data, source, schema=SWEEP_SCHEMA)
        if errors:
            raise GraphValidationError(errors)
    data = data or {}
    params = data.get("params") or {}
    points_data = data.get("points")
    kind = data.get("grid") or ("list" if points_data is not None else "product")
    grid = Grid(kind, list(params), [], data.get("executor"), data.get("out"), data.get("files"),
                base_dir, filename, source, tuple(prefix))
    if kind != "list" and points_data is not None:
        errors.append(_err(grid, f"'points' belongs to a list grid; this is a {kind} grid (use 'params')",
                           "points", key=True))
    if kind != "lhs":
        for name in ("samples", "seed"):
            if name in data:
                errors.append(_err(grid, f"'{name}' belongs to an lhs grid; this is a {kind} grid", name, key=True))
    if kind == "product":
        if not params:
            errors.append(_err(grid, "a product grid needs 'params': node.port: [values...]",
                               *(("params",) if "params" in data else ()), key="params" not in data))
        for target, values in params.items():
            if not isinstance(values, list) or not values:
                errors.append(_err(grid, f"the values of {target!r} must be a non-empty list, "
                                         f"e.g. [0.01, 0.02]", "params", target))
        if not errors:
            grid.axes = {t: list(v) for t, v in params.items()}
            grid.points = [dict(zip(grid.targets, combo)) for combo in itertools.product(*params.values())]
    elif kind == "list":
        if params:
            errors.append(_err(grid, "a list grid gives its 'points', not 'params'", "params", key=True))
        if not points_data:
            errors.append(_err(grid, "a list grid needs 'points': [{node.port: value, ...}, ...]",
                               *(("points",) if "points" in data else ()), key="points" not in data))
        else:
            seen: dict[str, None] = {}
            for i, p in enumerate(points_data):
                if not p:
                    errors.append(_err(grid, "a point sets at least one 'node.port'", "points", i))
                for t in p:
                    seen.setdefault(t)
            grid.targets = list(seen)
            grid.points = [dict(p) for p in points_data]
    else:  # lhs
        if "samples" not in data:
            errors.append(_err(grid, "an lhs grid needs 'samples' (the number of points)", key=True))
        if not params:
            errors.append(_err(grid, "an lhs grid needs 'params': node.port: {min: .., max: ..}",
                               *(("params",) if "params" in data else ()), key="params" not in data))
        for target, rng in params.items():
            if not isinstance(rng, dict):
                errors.append(_err(grid, f"the range of {target!r} must be {{min: number, max: number}}",
                                   "params", target))
                continue
            for k in rng:
                if k not in ("min", "max"):
                    errors.append(_err(grid, f"unknown field {k!r} in the range of {target!r} (allowed: min, max)",
                                       "params", target, k, key=True))
            for k in ("min", "max"):
                if k not in rng:
                    errors.append(_err(grid, f"missing '{k}' in the range of {target!r}", "params", target))
                elif not _is_number(rng[k]):
                    errors.append(_err(grid, f"'{k}' of {target!r} must be a finite number, got {rng[k]!r}",
                                       "params", target, k))
            if _is_number(rng.get("min")) and _is_number(rng.get("max")) and not rng["min"] < rng["max"]:
                errors.append(_err(grid, f"the range of {target!r} is empty: min {rng['min']} >= max {rng['max']}",
                                   "params", target, "max"))
        if not errors:
            unit = lhs_unit(int(data["samples"]), len(params), data.get("seed", 0))
            grid.points = [{t: float(r["min"] + u * (r["max"] - r["min"]))
                            for (t, r), u in zip(params.items(), row)} for row in unit]
    if errors:
        errors.sort(key=lambda e: (e.location.line, e.location.col))
        raise GraphValidationError(errors)
    return grid


def section_grid(spec: Any) -> Grid | None:
    """The grid of a graph's own ``sweep:`` section (None without one), located in the graph file."""
    if not spec.sweep:
        return None
    return grid_from_data(spec.sweep, spec.source, filename=spec.filename, prefix=("sweep",), base_dir=spec.base_dir)


def load_grid(path: str | os.PathLike[str], text: str | None = None) -> Grid:
    """Read a grid file (see the module doc); its ``out`` is relative to the working folder."""
    path = os.fspath(path)
    if text is None:
        with open(path, "rb") as fh:
            from .spec import decode_source
            text = decode_source(fh.read(), path)
    data, smap = parse_yaml(text, path)
    return grid_from_data(data, smap, filename=path, base_dir=os.getcwd())


def check_targets(grid: Grid, resolved: Sequence[Any]) -> None:
    """Every target is a param or an unwired input of the graph, and every point's value fits its type
    (and a param's choices); else located errors in the grid (file, line, field)."""
    from .spec import check_param

    by_id = {rn.id: rn for rn in resolved}
    errors = []
    paths: list[tuple] = []
    if grid.kind == "list":
        for i, p in enumerate(grid.points):
            paths.extend((t, ("points", i, t)) for t in p)
    else:
        paths = [(t, ("params", t)) for t in grid.targets]
    settable: dict[str, Callable[[Any], Any]] = {}
    for target, path in paths:
        nid, _, port = target.partition(".")
        rn = by_id.get(nid)
        if rn is None:
            import difflib
            close = difflib.get_close_matches(nid, list(by_id), 1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            errors.append(_err(grid, f"no node {nid!r} in the graph{hint}", *path, key=True))
        elif port in rn.wires:
            errors.append(_err(grid, f"{target} is wired from {rn.wires[port]}; a sweep sets params and unwired "
                                     f"inputs only", *path, key=True))
        elif port in rn.type.params:
            settable[target] = lambda v, p=rn.type.params[port]: check_param(p, v)
        elif port in rn.inputs:
            settable[target] = rn.inputs[port].port_type.coerce
        else:
            known = ", ".join(sorted(set(rn.inputs) - set(rn.wires) | set(rn.type.params))) or "none"
            errors.append(_err(grid, f"node {nid!r} has no input or param {port!r} (settable: {known})",
                               *path, key=True))
    if grid.kind == "list":
        values = [(t, v, ("points", i, t)) for i, p in enumerate(grid.points) for t, v in p.items()]
    elif grid.kind == "product":     # each value of each list, located at its place in the list
        values = [(t, v, ("params", t, i)) for t, vs in grid.axes.items() for i, v in enumerate(vs)]
    else:   # lhs: every value is a float within its range; one point shows whether the port takes floats
        values = [(t, v, ("params", t)) for p in grid.points[:1] for t, v in p.items()]
    for target, value, path in values:
        check = settable.get(target)
        if check is None:
            continue
        try:
            check(value)
        except ValueError as exc:
            errors.append(_err(grid, f"{target}: {exc}", *path))
    if errors:
        errors.sort(key=lambda e: (e.location.line, e.location.col))
        raise GraphValidationError(errors)


# --- the worker side: one graph per worker process, one point per call --------------------------------

_STATE: dict[str, Any] = {}


def _same(a: Any, b: Any) -> bool:
    if type(a) is not type(b):
        return False
    try:
        return bool(a == b)
    except Exception:  # noqa: BLE001 - arrays: not worth comparing
        return False


def _redirects(graph: Any, files_dir: str) -> list[tuple[str, str, str]]:
    """(node, port, path inside files_dir) of every relative path param/constant into the files folder."""
    base = graph.spec.base_dir
    found = []
    for ns in graph.spec.nodes.values():
        for port, value in ns.params.items():
            if not isinstance(value, str) or not value or os.path.isabs(value) or value.startswith("~"):
                continue
            if any(c in value for c in "\n*?"):
                continue
            full = os.path.abspath(os.path.join(base, value))
            try:
                inside = os.path.commonpath([full, files_dir]) == files_dir
            except ValueError:
                continue
            if inside:
                found.append((ns.id, port, os.path.relpath(full, files_dir)))
    return found


def _read_spec(path: str, registry: Any, param_all: Sequence[tuple[str, str, Any]]) -> Any:
    """The graph file with the run's ``--param-all`` (``--device`` ...) overrides applied, as the sweep and each
    of its workers read it."""
    from .spec import read_graph

    spec = read_graph(path)
    if param_all:
        from .cli import _apply_param_all
        for flag, param, value in param_all:
            _apply_param_all(spec, registry, flag, param, value)
    return spec


def _worker_init(config: dict[str, Any]) -> None:
    """Load the graph once in this worker (see :func:`_build`)."""
    _STATE.clear()
    _STATE["config"] = config
    _build()


def _build() -> None:
    from .graph import Graph
    from .registry import Registry

    config = _STATE["config"]
    old = _STATE.pop("graph", None)
    if old is not None:
        try:
            old.close()
        except Exception:  # noqa: BLE001
            pass
    registry = Registry.default(config["nodes"])
    spec = _read_spec(config["graph"], registry, config["param_all"])
    graph = Graph(spec, registry)
    for target, value in config["settings"]:
        graph.set(target, value)
    originals = {}
    for target in config["targets"]:
        nid, _, port = target.partition(".")
        rn = graph.nodes[graph.scheduler.position[nid]]
        if port in spec.nodes[nid].params:
            originals[target] = spec.nodes[nid].params[port]
        elif port in rn.type.params:
            originals[target] = rn.params.get(port)
        else:
            originals[target] = rn.constants.get(port)
    _STATE["graph"] = graph
    _STATE["originals"] = originals
    _STATE["current"] = dict(originals)
    _STATE["redirects"] = _redirects(graph, config["files_dir"])
    if "finalizer" not in _STATE:
        from multiprocessing import util
        _STATE["finalizer"] = util.Finalize(None, _close_graph, exitpriority=10)


def _close_graph() -> None:
    graph = _STATE.pop("graph", None)
    if graph is not None:
        try:
            graph.close()
        except Exception:  # noqa: BLE001
            pass


def _apply(graph: Any, changes: Mapping[str, Any]) -> None:
    """Set targets: every param change in one rebuild, then the inputs (each expires its downstream)."""
    param_changes: dict[str, dict[str, Any]] = {}
    for target, value in changes.items():
        nid, _, port = target.partition(".")
        if nid not in graph.scheduler.position:
            raise NodeError(nid, "no such node in the graph")
        rn = graph.nodes[graph.scheduler.position[nid]]
        if port in rn.type.params:
            try:
                param_changes.setdefault(nid, {})[port] = rn.type.params[port].port_type.coerce(value)
            except ValueError as exc:
                raise NodeError(nid, str(exc), port) from None
    if param_changes:
        nodes = dict(graph.spec.nodes)
        for nid, ps in param_changes.items():
            nodes[nid] = replace(nodes[nid], params={**nodes[nid].params, **ps})
        try:
            graph.update(replace(graph.spec, nodes=nodes))
        except GraphValidationError as exc:
            raise FlowgraphError("; ".join(e.message for e in exc.errors)) from None
    for target, value in changes.items():
        nid, _, port = target.partition(".")
        if nid not in param_changes or port not in param_changes[nid]:
            graph.set(target, value)


def _cell_value(value: Any) -> Any:
    """An output as a table value: a number, text, bool, None, or JSON-able lists and dicts."""
    from .graph import to_jsonable
    from .show import show

    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    try:
        out = to_jsonable(value)
        json.dumps(out)
        return out
    except Exception:  # noqa: BLE001
        return show(value)


def _worker_point(item: tuple[int, dict[str, Any]]) -> dict[str, Any]:
    """Run one point: set what differs from the worker's previous point, solve, collect the outputs."""
    index, point = item
    config = _STATE["config"]
    if _STATE.get("dirty") or "graph" not in _STATE:
        _build()
        _STATE["dirty"] = False
    graph = _STATE["graph"]
    start = time.perf_counter()
    name = point_name(index, config["n_points"])
    folder = os.path.join(config["out_root"], "points", name)
    wanted = {t: point.get(t, _STATE["originals"][t]) for t in config["targets"]}
    if _STATE["redirects"]:
        os.makedirs(folder, exist_ok=True)
        for nid, port, rel in _STATE["redirects"]:
            wanted[f"{nid}.{port}"] = os.path.join(folder, rel)
    changes = {t: v for t, v in wanted.items() if not _same(_STATE["current"].get(t, _MISSING), v)}
    errors: list[str] = []
    outputs: dict[str, Any] = {}
    try:
        _apply(graph, changes)      # on failure the graph is rebuilt for the next point (dirty)
        _STATE["current"].update(changes)
        sink = io.StringIO()
        from contextlib import redirect_stdout
        with redirect_stdout(sink):     # core.print and friends: not interleaved with the progress bar
            graph.solve()
        for nid, st in graph.problems.items():
            if st.state == "error":
                errors.append(f"{nid}: {st.message}")
        outputs = {k: _cell_value(v) for k, v in graph.outputs.items()}
    except Exception as exc:  # noqa: BLE001 - the point fails, the next one starts from a fresh graph
        errors.append(f"{type(exc).__name__}: {exc}")
        _STATE["dirty"] = True
    return {"index": index, "outputs": outputs, "error": "; ".join(errors),
            "seconds": round(time.perf_counter() - start, 6),
            "folder": os.path.relpath(folder, config["out_root"]) if _STATE["redirects"] else ""}


_MISSING = object()


def point_name(index: int, n_points: int) -> str:
    """The point's folder name: ``0007`` (at least four digits, more for large grids)."""
    return f"{index:0{max(4, len(str(max(n_points - 1, 0))))}d}"


# --- the parent side: the table ---------------------------------------------------------------------

def _text(value: Any) -> str:
    """A table cell: text as it is, None empty, the rest as JSON (floats exactly, lists as [..])."""
    if value is None:
        return ""
    if isinstance(value, str):
        return value
    try:
        return json.dumps(value, allow_nan=True)
    except (TypeError, ValueError):
        return str(value)


def _parse(text: str) -> Any:
    if text == "":
        return None
    try:
        return json.loads(text)
    except ValueError:
        return text


def _csv_line(cells: Sequence[str]) -> bytes:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(cells)
    return buf.getvalue().encode("utf-8")


class _TableWriter:
    """Appends complete rows to table.csv: one write per row, then fsync (a kill loses no finished row)."""

    def __init__(self, path: str, columns: list[str]):
        self.path = path
        self.columns = columns
        self.fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        if os.fstat(self.fd).st_size == 0:
            self._write(_csv_line(columns))

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = os.write(self.fd, view)
            view = view[n:]
        os.fsync(self.fd)

    def row(self, cells: Sequence[str]) -> None:
        self._write(_csv_line(cells))

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def read_table(path: str) -> tuple[list[str], list[dict[str, str]]]:
    """The header and rows of a table.csv; a torn last line (a killed write) is cut off the file."""
    with open(path, "rb") as fh:
        data = fh.read()
    if data and not data.endswith(b"\n"):
        cut = data.rfind(b"\n") + 1
        data = data[:cut]
        with open(path, "r+b") as fh:
            fh.truncate(cut)
    if not data:
        return [], []
    reader = csv.reader(io.StringIO(data.decode("utf-8")))
    rows = list(reader)
    header, body = rows[0], rows[1:]
    return header, [dict(zip(header, r)) for r in body if len(r) == len(header)]


def _write_parquet(path: str, columns: list[str], rows: list[dict[str, str]]) -> bool:
    """table.parquet from the final rows, typed where a column is all one JSON type (needs pyarrow)."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return False
    arrays = {}
    for c in columns:
        values = [_parse(r.get(c, "")) if c not in ("error", "folder") else r.get(c, "") for r in rows]
        try:
            arrays[c] = pa.array(values)
        except (pa.ArrowInvalid, pa.ArrowTypeError):
            arrays[c] = pa.array([r.get(c, "") for r in rows], type=pa.string())
    with atomic_path(path) as tmp:
        pq.write_table(pa.table(arrays), tmp)
    return True


@dataclass
class SweepResult:
    """What :func:`run_sweep` did: the table, and how many points ran, were skipped, failed."""

    out: str
    table: str
    columns: list[str]
    rows: list[dict[str, str]]
    computed: int
    skipped: int
    failed: int
    seconds: float
    executor: str
    parquet: bool = False

    @property
    def total(self) -> int:
        return len(self.rows)


def _output_names(spec: Any, resolved: Sequence[Any]) -> list[str]:
    if spec.outputs:
        return list(spec.outputs)
    read = {w.node for rn in resolved for w in rn.wires.values() if w.node != rn.id}
    return [f"{rn.id}.{p}" for rn in resolved if rn.id not in read for p in rn.outputs]


def _executor_spec(spec: str | None, todo: int) -> str:
    """The default (``processes``) with no more workers than points."""
    from .executors import default_workers
    if spec in (None, "", "processes", "process"):
        return f"processes:{max(1, min(default_workers(), todo))}"
    return spec


def run_sweep(graph_path: str, grid: Grid | str | None = None, *, executor: str | Executor | None = None,
              out: str | None = None, resume: bool = False, overwrite: bool = False, nodes: Sequence[str] = (),
              settings: Sequence[tuple[str, Any]] = (), param_all: Sequence[tuple[str, str, Any]] = (),
              progress: bool | None = None, on_point: Callable[[int, dict[str, Any]], None] | None = None
              ) -> SweepResult:
    """Run ``graph_path`` at every point of ``grid`` (a :class:`Grid`, a grid file, or None: the graph's
    ``sweep:`` section); write the table under ``out``.  See the module doc.

    Raises
    ------
    GraphValidationError
        The graph or the grid is invalid (located errors).
    FlowgraphError
        No grid; the results folder holds another sweep (or any table without ``resume``/``overwrite``).
    """
    from .progress import Progress
    from .registry import Registry
    from .spec import resolve

    t0 = time.perf_counter()
    graph_path = os.path.abspath(graph_path)
    nodes = [os.path.abspath(p) for p in nodes]
    registry = Registry.default(nodes)
    spec = _read_spec(graph_path, registry, param_all)
    resolved = resolve(spec, registry)
    if grid is None:
        grid = section_grid(spec)
        if grid is None:
            raise FlowgraphError(f"{spec.filename}: no grid: give --grid GRID.yaml or a 'sweep:' section in the file")
    elif isinstance(grid, (str, os.PathLike)):
        grid = load_grid(grid)
    check_targets(grid, resolved)
    if out is None:
        out = os.path.join(grid.base_dir, grid.out) if grid.out else "results"
    out_root = os.path.abspath(out)
    files_dir = os.path.abspath(os.path.join(spec.base_dir, grid.files or "out"))
    outputs = _output_names(spec, resolved)
    clash = set(outputs) & (set(FIXED_COLUMNS) | set(grid.targets))
    if clash:
        raise FlowgraphError(f"output names {sorted(clash)} clash with the table's own columns; rename them")
    columns = ["point", *grid.targets, *outputs, "error", "seconds", "folder"]
    n = len(grid.points)
    os.makedirs(out_root, exist_ok=True)
    table_path = os.path.join(out_root, "table.csv")
    manifest_path = os.path.join(out_root, "sweep.json")
    manifest = {"graph": graph_path, "grid": grid.kind, "targets": grid.targets,
                "points": [{t: p[t] for t in p} for p in grid.points], "outputs": outputs,
                "settings": [[t, v] for t, v in settings]}
    manifest_json = json.loads(json.dumps(manifest, default=str))

    done: dict[int, dict[str, str]] = {}
    if os.path.exists(table_path) and os.path.getsize(table_path) > 0:
        if overwrite:
            os.unlink(table_path)
        elif not resume:
            raise FlowgraphError(f"{table_path} exists: --resume to continue that sweep, --overwrite to start "
                                 f"again, or another --out")
        else:
            header, rows = read_table(table_path)
            if header and header != columns:
                raise FlowgraphError(f"{table_path} was written by another sweep (its columns differ): "
                                     f"use another --out, or --overwrite")
            if os.path.exists(manifest_path):
                with open(manifest_path, encoding="utf-8") as fh:
                    old = json.load(fh)
                if old.get("points") != manifest_json["points"] or old.get("targets") != manifest_json["targets"]:
                    raise FlowgraphError(f"{out_root} holds a sweep over another grid: use another --out, "
                                         f"or --overwrite")
            for r in rows:
                try:
                    i = int(r["point"])
                except (KeyError, ValueError):
                    continue
                if 0 <= i < n:
                    done[i] = r     # a later row (a retried point) wins
    write_atomic(manifest_path, json.dumps(manifest_json, indent=1) + "\n", fsync=True)

    finished = {i: r for i, r in done.items() if not r.get("error")}
    todo = [i for i in range(n) if i not in finished]
    rows_by_point: dict[int, dict[str, str]] = dict(done)
    computed = 0
    exec_name = "none"
    if todo:
        owned = executor is None or isinstance(executor, str)     # a spec: opened here, closed here
        ex = get_executor(_executor_spec(executor, len(todo))) if owned else executor
        exec_name = repr(ex)
        config = {"graph": graph_path, "nodes": nodes, "settings": list(settings), "param_all": list(param_all),
                  "targets": grid.targets, "out_root": out_root, "files_dir": files_dir, "n_points": n}
        writer = _TableWriter(table_path, columns)
        bar = Progress(n, "sweep", done=len(finished), enabled=progress)
        counts = {"computed": 0}

        def on_result(k: int, result: Any) -> None:
            i = todo[k]
            if isinstance(result, ItemError):
                result = {"index": i, "outputs": {}, "error": str(result), "seconds": "", "folder": ""}
            row = {"point": str(i), **{t: _text(grid.points[i].get(t)) if t in grid.points[i] else ""
                                       for t in grid.targets},
                   **{o: _text(result["outputs"].get(o)) for o in outputs},
                   "error": result["error"], "seconds": _text(result["seconds"]), "folder": result["folder"]}
            writer.row([row[c] for c in columns])
            rows_by_point[i] = row
            counts["computed"] += 1
            bar.update(failed=int(bool(result["error"])))
            if on_point is not None:
                on_point(i, row)

        try:
            ex.map(_worker_point, [(i, grid.points[i]) for i in todo], initializer=_worker_init,
                   initargs=(config,), on_result=on_result)
        finally:
            bar.close()
            writer.close()
            if owned:
                ex.close()
        computed = counts["computed"]
    rows = [rows_by_point[i] for i in sorted(rows_by_point)]
    data = _csv_line(columns) + b"".join(_csv_line([r.get(c, "") for c in columns]) for r in rows)
    write_atomic(table_path, data, fsync=True)
    parquet = _write_parquet(os.path.join(out_root, "table.parquet"), columns, rows)
    all_failed = sum(1 for r in rows if r.get("error"))
    return SweepResult(out_root, table_path, columns, rows, computed, len(finished), all_failed,
                       time.perf_counter() - t0, exec_name, parquet)


def cmd_sweep(args: Any) -> int:
    """``flowgraph sweep`` (see the module doc)."""
    from .cli import _parse_param_all, _parse_set

    settings = _parse_set(args.set or [])
    result = run_sweep(args.file, args.grid, executor=args.executor, out=args.out, resume=args.resume,
                       overwrite=args.overwrite, nodes=args.nodes or (), settings=settings,
                       param_all=_parse_param_all(args), progress=False if args.quiet else None)
    if not args.quiet:
        print(f"sweep: {result.total} points ({result.computed} run, {result.skipped} already done) in "
              f"{result.seconds:.1f} s with {result.executor}; table {result.table}"
              + (" and table.parquet" if result.parquet else ""), file=sys.stderr)
    if result.failed:
        print(f"sweep: {result.failed} of {result.total} points failed (see the 'error' column of {result.table})",
              file=sys.stderr)
        for r in result.rows:
            if r.get("error"):
                print(f"  point {r['point']}: {r['error'][:300]}", file=sys.stderr)
        return 1
    return 0
