"""Inner sweeps on an executor: a grid split into contiguous chunks, each solved by a worker, in order.

Design
------
A sweep (``analysis.strain_sweep``, ``analysis.workspace``) is a path of points solved one after the
other, each equilibrium warm-started from its neighbour. On an executor
(:func:`flowgraph.executors.get_executor`) the path is cut into contiguous chunks (:func:`plan`); each
chunk is solved by a module-level function on a worker with a fresh
:class:`~flowgraph_nodes.robot.equilibrium.RobotSolver` of the robot it receives (the robot is a small
picklable value, a few kB, and goes with every chunk: no state is kept between chunks, so the result of
a chunk depends only on the chunk), from its own warm start and in the path's order inside the chunk;
the results come back in the original order (:func:`run`). Worker setup (the imports, which load the
compiled kernels) happens once per worker in :func:`init_worker`. A chunk that fails becomes a
:class:`ChunkError` naming the chunk.

How the path is cut (:func:`guided`): the points' costs are not known beforehand (a point near a limit
takes more IK iterations), so equal chunks, one or two per worker, leave a worker idle while another
finishes a dear chunk: with four equal chunks on two workers, the 200-point sweep of ``bench/sweep.py``
could reach at most 1.74x by its equilibrium solves.  Chunks of decreasing size instead (guided
self-scheduling, as OpenMP's ``schedule(guided)``: each chunk a share of what remains, down to a
floor) keep the workers busy to the end, and a chunk's cold start costs about one point's work
(measured: 7.4 solves against 4.1 for a warm point), so the nine chunks cost 1 % more work: at most
1.93x by the same count.  An explicit ``chunks`` count cuts equal chunks instead.

The executor that runs the chunks changes nothing in the numbers: ``serial``, ``processes`` and
``dask`` give the same results for the same chunks.  Against one uncut serial sweep, only the warm
starts at the chunks' first points differ, so the results agree to the solver's tolerance (the IK's
angle tolerance, the equilibrium's residual).
"""
from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np

__all__ = ["ChunkError", "split", "guided", "plan", "init_worker", "run", "resolve_executor"]

# guided chunks: each takes 1 / (SHARE * workers) of the points that remain, and none is smaller than
# 1 / (FLOOR * workers) of all of them (a floor, so that cold starts stay few: nine chunks of 200 points on
# two workers)
GUIDED_SHARE = 2
GUIDED_FLOOR = 8


class ChunkError(RuntimeError):
    """A chunk of a sweep failed on its worker: which chunk, and the worker's error and traceback."""

    def __init__(self, message: str, *, chunk: int, type_name: str = "", traceback: str = ""):
        super().__init__(message)
        self.chunk = chunk
        self.type_name = type_name
        self.traceback = traceback


def split(n: int, parts: int) -> list[slice]:
    """``parts`` contiguous slices of ``range(n)`` whose sizes differ by at most one (none empty).

    >>> [(s.start, s.stop) for s in split(10, 3)]
    [(0, 3), (3, 6), (6, 10)]
    """
    parts = max(1, min(int(parts), int(n)))
    if n <= 0:
        return []
    edges = [(n * i) // parts for i in range(parts + 1)]
    return [slice(edges[i], edges[i + 1]) for i in range(parts)]


def guided(n: int, workers: int) -> list[slice]:
    """Contiguous slices of ``range(n)`` of decreasing size, for ``workers`` workers taking them in order:
    each ``ceil(remaining / (GUIDED_SHARE * workers))`` points, at least ``ceil(n / (GUIDED_FLOOR *
    workers))`` (the last one may be smaller).

    >>> [s.stop - s.start for s in guided(200, 2)]
    [50, 38, 28, 21, 16, 13, 13, 13, 8]
    """
    n, workers = int(n), max(1, int(workers))
    floor = max(1, -(-n // (GUIDED_FLOOR * workers)))
    out: list[slice] = []
    start = 0
    while start < n:
        size = min(n - start, max(floor, -(-(n - start) // (GUIDED_SHARE * workers))))
        out.append(slice(start, start + size))
        start += size
    return out


def plan(executor: Any, n: int, chunks: int | None = None) -> list[slice]:
    """The chunks of an ``n``-point path on ``executor``: ``chunks`` equal ones if given, else
    :func:`guided` chunks for the executor's workers."""
    if chunks is None:
        return guided(n, int(getattr(executor, "workers", 1) or 1))
    if int(chunks) < 1:
        raise ValueError(f"chunks: expected at least 1, got {chunks!r}")
    return split(n, int(chunks))


def init_worker(robot: Any = None) -> None:
    """Once per worker: import the solver and the robot's modules (and, given a ``robot``, warm its
    compiled kernels with one solve).  :func:`run` passes no robot, so that the executor keeps its
    initialised workers from one robot value to the next (it reuses them for equal initargs)."""
    from ..solver import single_threaded_blas
    from .equilibrium import RobotSolver
    from . import analysis, ik  # noqa: F401  (imported once here, not in the first chunk)

    if robot is not None:
        with single_threaded_blas():
            RobotSolver(robot).solve(robot.neutral)


def resolve_executor(executor: Any) -> tuple[Any, bool]:
    """(executor, owned): a spec string opens one (the caller closes it), an executor is used as it is."""
    if executor is None or isinstance(executor, str):
        from flowgraph.executors import get_executor

        return get_executor(executor), True
    return executor, False


def run(executor: Any, fn: Callable[[Any], Any], items: Sequence[Any], *,
        sizes: Sequence[int] | None = None, progress: Any = None, what: str = "sweep",
        describe: Callable[[int], str] | None = None) -> list[Any]:
    """``fn`` over ``items`` on ``executor`` (results in order); the progress bar advances by
    ``sizes[i]`` as chunk i finishes; a failed chunk raises :class:`ChunkError` naming it."""
    from flowgraph.executors import ItemError

    n = len(items)
    sizes = list(sizes) if sizes is not None else [1] * n

    def on_result(index: int, result: Any) -> None:
        if progress is not None:
            progress.update(sizes[index])

    results = executor.map(fn, list(items), initializer=init_worker, initargs=(), on_result=on_result)
    for i, r in enumerate(results):
        if isinstance(r, ItemError):
            where = f" ({describe(i)})" if describe is not None else ""
            tb = getattr(r, "traceback_text", "") or ""
            raise ChunkError(f"{what}: chunk {i + 1} of {n}{where} failed: {r.type_name}: {r.message}",
                             chunk=i, type_name=r.type_name, traceback=tb)
    return results


def concat(parts: Sequence[np.ndarray], empty_shape: tuple[int, ...]) -> np.ndarray:
    """The chunks' arrays end to end (an empty array of ``empty_shape`` if there are none)."""
    return np.concatenate(parts) if len(parts) else np.zeros(empty_shape)
