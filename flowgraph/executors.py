"""Executors: run one function over many items, serially, in worker processes or on a dask cluster.

``flowgraph sweep`` runs a graph once per point of a grid through one of these; anything else that
maps a picklable function over items (a benchmark, an analysis) may use them too::

    ex = get_executor("processes:4")        # "serial", "processes[:N]", "dask[:N]", "tcp://HOST:PORT"
    try:
        results = ex.map(fn, items, initializer=load, initargs=(path,), on_result=lambda i, r: ...)
    finally:
        ex.close()

The contract of :meth:`Executor.map`:

- ``fn(item)`` for every item; the results come back in input order.  ``fn`` and ``initializer`` must be
  picklable (module-level functions) for the process and dask executors.
- ``initializer(*initargs)`` runs once per worker process before its first item (serial: once in this
  process).  A later ``map`` with the same initializer and initargs reuses the initialised workers.
- ``on_result(index, result)`` is called in the calling process as each item finishes (in any order),
  for progress bars and for writing results as soon as they exist.
- An exception raised by ``fn`` (or by the initializer) is returned in place of the result as an
  :class:`ItemError` -- never raised -- so one bad item never stops the others.
- A worker process that dies while running an item (``os._exit``, a segfault, the OOM killer) is
  retried once; if it dies again the item's result is ``ItemError(index, "WorkerDied", ...)``.

>>> ex = get_executor("serial")
>>> ex.map(abs, [-1, 2, -3])
[1, 2, 3]
>>> err = ex.map(int, ["4", "x"])[1]
>>> err.index, err.type_name
(1, 'ValueError')
>>> ex.close()

The process executor uses :class:`concurrent.futures.ProcessPoolExecutor` with the ``spawn`` start method
(a fresh interpreter per worker: never a fork of a process that may run threads).  A worker ends by
itself within half a second when the process that started it dies (SIGKILL included).  It keeps at most one
item in flight per worker, so when a worker dies the items that may have killed it are the few in flight;
each of those is retried alone in a one-worker pool of its own (so a second death is that item's, and no
innocent item shares its fate), and the rest go on in a rebuilt pool.

The dask executor needs ``dask[distributed]`` (``pip install 'flowgraph[dask]'``), imported only when asked
for: ``"dask"`` / ``"dask:N"`` starts a ``LocalCluster`` of N single-threaded worker processes (whose
scheduler retries a task once after a worker death), ``"tcp://HOST:PORT"`` (or any ``SCHEME://`` address)
connects to a running scheduler (its own ``allowed-failures`` setting then decides the retries).  The
initializer runs lazily in each dask worker, on its first item, cached by a token of (initializer, initargs).
"""
from __future__ import annotations

import hashlib
import os
import pickle
import sys
import traceback
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, Callable, Protocol, Sequence, runtime_checkable

__all__ = ["Executor", "ItemError", "SerialExecutor", "ProcessExecutor", "DaskExecutor", "get_executor",
           "default_workers"]


@dataclass(frozen=True)
class ItemError:
    """What :meth:`Executor.map` returns for an item whose ``fn`` raised (or whose worker died).

    ``type_name`` is the exception's class name (``"WorkerDied"`` for a worker that died twice,
    ``"InitializerError: ..."``-style names are not used: an initializer failure is the initializer's
    exception type with the message prefixed by ``initializer failed:``).
    """

    index: int
    type_name: str
    message: str
    traceback_text: str = ""

    def __str__(self) -> str:
        return f"{self.type_name}: {self.message}" if self.message else self.type_name


@runtime_checkable
class Executor(Protocol):
    """Runs ``fn`` over items; see the module doc for the contract."""

    workers: int

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any], *, initializer: Callable[..., None] | None = None,
            initargs: tuple = (), on_result: Callable[[int, Any], None] | None = None) -> list[Any]: ...

    def close(self) -> None: ...


def default_workers() -> int:
    """The cores this process may use (its CPU affinity where the OS tells it), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _error(index: int, exc: BaseException, prefix: str = "") -> ItemError:
    tb = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    return ItemError(index, type(exc).__name__, prefix + str(exc), tb)


# --- the worker side (module-level: pickled by reference into every worker) --------------------------

#: in a process worker: the initializer's failure (an ItemError template), or None
_INIT_FAILURE: ItemError | None = None


#: how often a process worker looks whether the process that started it is still there (s)
PARENT_WATCH_PERIOD = 0.5


def _watch_parent(parent: int, period: float = PARENT_WATCH_PERIOD) -> None:
    """End this worker when ``parent`` is gone (it is then reparented): a sweep killed with SIGKILL leaves
    no orphan computing an item nobody will read.  A thread polling ``getppid`` rather than Linux's
    ``PR_SET_PDEATHSIG``, which fires when the *thread* that spawned the worker ends, not its process."""
    import threading
    import time

    def watch() -> None:
        while True:
            time.sleep(period)
            if os.getppid() != parent:
                os._exit(3)

    threading.Thread(target=watch, name="flowgraph-parent-watch", daemon=True).start()


def _init_worker(parent: int, initializer: Callable[..., None] | None, initargs: tuple) -> None:
    """A process worker's initializer: watch the parent, then the user's initializer, with its failure kept
    (not raised: that breaks the pool)."""
    global _INIT_FAILURE
    _watch_parent(parent)
    _INIT_FAILURE = None
    if initializer is None:
        return
    try:
        initializer(*initargs)
    except BaseException as exc:  # noqa: BLE001 - reported on every item of this worker
        _INIT_FAILURE = _error(-1, exc, "initializer failed: ")


def _call(fn: Callable[[Any], Any], index: int, item: Any) -> Any:
    """``fn(item)`` in a worker, its exception as an ItemError."""
    if _INIT_FAILURE is not None:
        f = _INIT_FAILURE
        return ItemError(index, f.type_name, f.message, f.traceback_text)
    try:
        return fn(item)
    except BaseException as exc:  # noqa: BLE001 - SystemExit from a node is the item's failure too
        return _error(index, exc)


#: in a dask worker: token -> the initializer's failure (or None once it ran)
_DASK_INIT: dict[str, ItemError | None] = {}


def _dask_call(fn: Callable[[Any], Any], initializer: Callable[..., None] | None, initargs: tuple,
               token: str, index: int, item: Any) -> Any:
    """``fn(item)`` in a dask worker, after the initializer (once per worker process and token)."""
    if initializer is not None and token not in _DASK_INIT:
        try:
            initializer(*initargs)
            _DASK_INIT[token] = None
        except BaseException as exc:  # noqa: BLE001
            _DASK_INIT[token] = _error(-1, exc, "initializer failed: ")
    failure = _DASK_INIT.get(token)
    if failure is not None:
        return ItemError(index, failure.type_name, failure.message, failure.traceback_text)
    try:
        return fn(item)
    except BaseException as exc:  # noqa: BLE001
        return _error(index, exc)


def _same_init(a: tuple, b: tuple) -> bool:
    """Whether two (initializer, initargs) pairs are the same (so the workers' state can be reused)."""
    if a[0] is not b[0]:
        return False
    try:
        return bool(a[1] == b[1])
    except Exception:  # noqa: BLE001 - arrays and such: compare their pickles
        try:
            return pickle.dumps(a[1]) == pickle.dumps(b[1])
        except Exception:  # noqa: BLE001
            return False


def _deliver(results: list[Any], on_result: Callable[[int, Any], None] | None, index: int, result: Any) -> None:
    results[index] = result
    if on_result is not None:
        on_result(index, result)


# --- serial ------------------------------------------------------------------------------------------

class SerialExecutor:
    """Every item in this process, one after the other (for debugging, and as the reference)."""

    workers = 1

    def __init__(self) -> None:
        self._init: tuple | None = None
        self._init_failure: ItemError | None = None

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any], *, initializer: Callable[..., None] | None = None,
            initargs: tuple = (), on_result: Callable[[int, Any], None] | None = None) -> list[Any]:
        items = list(items)
        key = (initializer, tuple(initargs))
        if initializer is not None and (self._init is None or not _same_init(self._init, key)):
            self._init, self._init_failure = key, None
            try:
                initializer(*initargs)
            except Exception as exc:  # noqa: BLE001
                self._init_failure = _error(-1, exc, "initializer failed: ")
        results: list[Any] = [None] * len(items)
        for i, item in enumerate(items):
            if initializer is not None and self._init_failure is not None:
                f = self._init_failure
                r: Any = ItemError(i, f.type_name, f.message, f.traceback_text)
            else:
                try:
                    r = fn(item)
                except Exception as exc:  # noqa: BLE001 - KeyboardInterrupt still stops the serial run
                    r = _error(i, exc)
            _deliver(results, on_result, i, r)
        return results

    def close(self) -> None:
        self._init = None

    def __enter__(self) -> "SerialExecutor":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        return "SerialExecutor()"


# --- processes ---------------------------------------------------------------------------------------

class ProcessExecutor:
    """Items in ``workers`` worker processes (``spawn``), each initialised once; dead workers retried once."""

    def __init__(self, workers: int | None = None, start_method: str = "spawn") -> None:
        import multiprocessing

        self.workers = max(1, int(workers or default_workers()))
        self._ctx = multiprocessing.get_context(start_method)
        self._pool: ProcessPoolExecutor | None = None
        self._init: tuple | None = None

    def _new_pool(self, n: int, init: tuple) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=n, mp_context=self._ctx, initializer=_init_worker,
                                   initargs=(os.getpid(), *init))

    def _pool_for(self, init: tuple) -> ProcessPoolExecutor:
        if self._pool is not None and self._init is not None and _same_init(self._init, init):
            return self._pool
        self._drop_pool()
        self._pool, self._init = self._new_pool(self.workers, init), init
        return self._pool

    def _drop_pool(self, wait_for: bool = True) -> None:
        pool, self._pool, self._init = self._pool, None, None
        if pool is not None:
            pool.shutdown(wait=wait_for, cancel_futures=True)

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any], *, initializer: Callable[..., None] | None = None,
            initargs: tuple = (), on_result: Callable[[int, Any], None] | None = None) -> list[Any]:
        items = list(items)
        init = (initializer, tuple(initargs))
        results: list[Any] = [None] * len(items)
        queue = list(range(len(items)))[::-1]      # popped from the end: input order
        try:
            while queue:
                suspects = self._run_pool(fn, items, queue, init, results, on_result)
                if suspects:
                    self._drop_pool()
                    self._retry_alone(fn, items, suspects, init, results, on_result)
        except BaseException:
            self._drop_pool(wait_for=False)     # Ctrl-C: do not wait for the running items
            raise
        return results

    def _run_pool(self, fn: Callable[[Any], Any], items: list[Any], queue: list[int], init: tuple,
                  results: list[Any], on_result: Callable[[int, Any], None] | None) -> list[int]:
        """Run queued items in the shared pool until done or a worker dies; the in-flight items then."""
        pool = self._pool_for(init)
        inflight: dict[Future, int] = {}
        broken = False
        suspects: list[int] = []
        while (queue or inflight) and not broken:
            while queue and len(inflight) < self.workers and not broken:
                i = queue.pop()
                try:
                    inflight[pool.submit(_call, fn, i, items[i])] = i
                except BrokenProcessPool:
                    queue.append(i)
                    broken = True
            if not inflight:
                break
            done, _ = wait(inflight, return_when=FIRST_COMPLETED)
            for f in done:
                i = inflight.pop(f)
                try:
                    r = f.result()
                except BrokenProcessPool:
                    suspects.append(i)
                    broken = True
                    continue
                except Exception as exc:  # noqa: BLE001 - e.g. a result that does not pickle
                    r = _error(i, exc)
                _deliver(results, on_result, i, r)
        if broken:
            # the pool is gone: what was in flight either finished first or is a suspect
            for f, i in inflight.items():
                try:
                    r = f.result()
                except BrokenProcessPool:
                    suspects.append(i)
                    continue
                except Exception as exc:  # noqa: BLE001
                    r = _error(i, exc)
                _deliver(results, on_result, i, r)
        return sorted(suspects)

    def _retry_alone(self, fn: Callable[[Any], Any], items: list[Any], suspects: list[int], init: tuple,
                     results: list[Any], on_result: Callable[[int, Any], None] | None) -> None:
        """Each suspect once more in a one-worker pool of its own (``workers`` at a time)."""
        pending = list(suspects)[::-1]
        running: dict[Future, tuple[int, ProcessPoolExecutor]] = {}
        try:
            while pending or running:
                while pending and len(running) < self.workers:
                    i = pending.pop()
                    pool = self._new_pool(1, init)
                    running[pool.submit(_call, fn, i, items[i])] = (i, pool)
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for f in done:
                    i, pool = running.pop(f)
                    try:
                        r = f.result()
                    except BrokenProcessPool as exc:
                        r = ItemError(i, "WorkerDied", f"the worker process died running this item, twice ({exc})")
                    except Exception as exc:  # noqa: BLE001
                        r = _error(i, exc)
                    pool.shutdown(wait=True)
                    _deliver(results, on_result, i, r)
        finally:
            for _, pool in running.values():
                pool.shutdown(wait=False, cancel_futures=True)

    def close(self) -> None:
        self._drop_pool()

    def __enter__(self) -> "ProcessExecutor":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"ProcessExecutor(workers={self.workers})"


# --- dask --------------------------------------------------------------------------------------------

#: seconds to reach a running scheduler (``tcp://...``), and then for it to have a worker
CONNECT_TIMEOUT = 10.0
WORKERS_TIMEOUT = 30.0

class DaskExecutor:
    """Items as tasks of a dask.distributed cluster: a LocalCluster of ``workers`` processes, or ``address``."""

    def __init__(self, workers: int | None = None, address: str | None = None) -> None:
        try:
            import dask
            from dask.distributed import Client, LocalCluster
        except ImportError as exc:  # pragma: no cover - depends on the install
            from .errors import FlowgraphError
            raise FlowgraphError("the dask executor needs dask.distributed: pip install 'flowgraph[dask]' "
                                 f"({exc})") from None
        self._cluster = None
        self._client = None
        if address:
            from .errors import FlowgraphError

            try:
                self._client = Client(address, timeout=f"{CONNECT_TIMEOUT}s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise FlowgraphError(f"executor {address!r}: no dask scheduler answered there within "
                                     f"{CONNECT_TIMEOUT:g} s ({type(exc).__name__}: {exc})") from None
            try:        # a scheduler with no workers would queue the items for ever
                self._client.wait_for_workers(1, timeout=WORKERS_TIMEOUT)
            except (TimeoutError, OSError) as exc:
                self.close()
                raise FlowgraphError(f"executor {address!r}: the scheduler has no workers (waited "
                                     f"{WORKERS_TIMEOUT:g} s); start some with: dask worker {address}") from None
            info = self._client.scheduler_info()
            self.workers = max(1, sum(w.get("nthreads", 1) for w in info.get("workers", {}).values()))
        else:
            import logging

            self.workers = max(1, int(workers or default_workers()))
            # a task whose worker dies is retried once, then fails with KilledWorker
            with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
                self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                             dashboard_address=":0", silence_logs=logging.ERROR)
                self._client = Client(self._cluster)

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any], *, initializer: Callable[..., None] | None = None,
            initargs: tuple = (), on_result: Callable[[int, Any], None] | None = None) -> list[Any]:
        from dask.distributed import as_completed

        items = list(items)
        initargs = tuple(initargs)
        token = ""
        if initializer is not None:
            try:
                blob = pickle.dumps((initializer, initargs))
            except Exception:  # noqa: BLE001
                blob = repr((initializer, initargs)).encode()
            token = hashlib.sha1(blob).hexdigest()
        results: list[Any] = [None] * len(items)

        def submit(i: int) -> Any:
            return self._client.submit(_dask_call, fn, initializer, initargs, token, i, items[i], pure=False,
                                       key=f"flowgraph-item-{token[:8] or 'x'}-{i}-{os.urandom(4).hex()}")

        def outcome(i: int, fut: Any) -> Any:
            try:
                return fut.result()
            except Exception as exc:  # noqa: BLE001
                if type(exc).__name__ == "KilledWorker":
                    return ItemError(i, "WorkerDied", f"the worker process died running this item ({exc})")
                return _error(i, exc)

        futures = {submit(i): i for i in range(len(items))}
        suspects: list[int] = []
        try:
            for fut in as_completed(list(futures)):
                i = futures[fut]
                r = outcome(i, fut)
                if isinstance(r, ItemError) and r.type_name == "WorkerDied":
                    suspects.append(i)      # maybe only queued on the worker another item killed: alone again
                else:
                    _deliver(results, on_result, i, r)
            # each suspect runs again by itself, so an item that shared a dying worker is not blamed for it
            for i in sorted(suspects):
                fut = submit(i)
                futures[fut] = i
                _deliver(results, on_result, i, outcome(i, fut))
        except BaseException:
            self._client.cancel(list(futures))
            raise
        return results

    def close(self) -> None:
        client, self._client = getattr(self, "_client", None), None
        cluster, self._cluster = getattr(self, "_cluster", None), None
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()

    def __enter__(self) -> "DaskExecutor":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"DaskExecutor(workers={self.workers})"


def _count(text: str, spec: str) -> int:
    from .errors import FlowgraphError
    try:
        n = int(text)
    except ValueError:
        raise FlowgraphError(f"executor {spec!r}: expected a number of workers after ':', got {text!r}") from None
    if n < 1:
        raise FlowgraphError(f"executor {spec!r}: the number of workers must be >= 1")
    return n


def get_executor(spec: str | None = None) -> Executor:
    """An executor by name: ``serial``, ``processes`` (the default: every core), ``processes:N``,
    ``dask`` (a LocalCluster, every core), ``dask:N``, or a scheduler address ``tcp://HOST:PORT``.

    >>> get_executor("processes:3").workers
    3
    """
    from .errors import FlowgraphError

    spec = (spec or "processes").strip()
    if "://" in spec:
        return DaskExecutor(address=spec)
    name, _, n = spec.partition(":")
    name = name.strip().lower()
    workers = _count(n, spec) if n else None
    if name == "serial":
        if workers not in (None, 1):
            raise FlowgraphError(f"executor {spec!r}: serial runs one item at a time")
        return SerialExecutor()
    if name in ("processes", "process"):
        return ProcessExecutor(workers)
    if name == "dask":
        return DaskExecutor(workers)
    raise FlowgraphError(f"unknown executor {spec!r}: expected serial, processes[:N], dask[:N] or tcp://HOST:PORT")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(0)
