"""flowgraph.executors: results in order, ItemError for exceptions, initializer once per worker, dead workers."""
from __future__ import annotations

import os

import pytest

from flowgraph.errors import FlowgraphError
from flowgraph.executors import DaskExecutor, ItemError, ProcessExecutor, SerialExecutor, get_executor

# --- module-level (picklable) functions the workers run -------------------------------------------

_INIT_COUNT = {"n": 0}


def init(folder: str) -> None:
    _INIT_COUNT["n"] += 1
    with open(os.path.join(folder, f"init-{os.getpid()}"), "a") as fh:
        fh.write("x\n")


def work(x: int) -> tuple[int, int, int]:
    """(x squared, this process's pid, how often its initializer ran)."""
    if x == 5:
        raise ZeroDivisionError("five")
    return x * x, os.getpid(), _INIT_COUNT["n"]


def die_on_three(x: int) -> int:
    if x == 3:
        os._exit(3)
    return -x


def _check_results(results, n):
    assert len(results) == n
    for i, r in enumerate(results):
        if i == 5:
            assert isinstance(r, ItemError) and r.index == 5 and r.type_name == "ZeroDivisionError"
            assert r.message == "five" and "ZeroDivisionError" in r.traceback_text
        else:
            assert r[0] == i * i
            assert r[2] == 1            # the initializer ran exactly once in that process, before the item


def test_get_executor_names():
    assert isinstance(get_executor("serial"), SerialExecutor)
    ex = get_executor("processes:3")
    assert isinstance(ex, ProcessExecutor) and ex.workers == 3
    ex.close()
    assert get_executor().workers >= 1
    for bad in ("threads", "processes:0", "processes:x", "serial:2"):
        with pytest.raises(FlowgraphError):
            get_executor(bad)


def test_serial_order_errors_initializer(tmp_path):
    _INIT_COUNT["n"] = 0
    seen = []
    ex = get_executor("serial")
    results = ex.map(work, range(8), initializer=init, initargs=(str(tmp_path),),
                     on_result=lambda i, r: seen.append(i))
    _check_results(results, 8)
    assert seen == list(range(8))
    assert len(list(tmp_path.glob("init-*"))) == 1
    # the same initializer and args again: the state is reused, not initialised twice
    assert ex.map(work, [2], initializer=init, initargs=(str(tmp_path),))[0][2] == 1
    ex.close()


def test_serial_initializer_failure_is_every_items_error():
    ex = SerialExecutor()
    out = ex.map(abs, [1, -2], initializer=int, initargs=("x",))
    assert all(isinstance(r, ItemError) and r.type_name == "ValueError" for r in out)
    assert "initializer failed" in out[0].message


@pytest.mark.slow
def test_processes_order_errors_initializer_once_per_worker(tmp_path):
    seen = []
    with ProcessExecutor(2) as ex:
        results = ex.map(work, range(12), initializer=init, initargs=(str(tmp_path),),
                         on_result=lambda i, r: seen.append(i))
        _check_results(results, 12)
        assert sorted(seen) == list(range(12))
        pids = {r[1] for r in results if not isinstance(r, ItemError)}
        assert pids and os.getpid() not in pids
        inits = list(tmp_path.glob("init-*"))
        assert 1 <= len(inits) <= 2 and all(p.read_text() == "x\n" for p in inits)
        assert {int(p.name.split("-")[1]) for p in inits} >= pids
        # a second map with the same initializer reuses the workers
        again = ex.map(work, [1, 2, 3], initializer=init, initargs=(str(tmp_path),))
        assert [r[2] for r in again] == [1, 1, 1]
        assert len(list(tmp_path.glob("init-*"))) == len(inits)


@pytest.mark.slow
def test_processes_worker_that_dies_is_retried_once_then_an_item_error():
    seen = []
    with ProcessExecutor(2) as ex:
        results = ex.map(die_on_three, range(8), on_result=lambda i, r: seen.append(i))
        assert sorted(seen) == list(range(8))
        for i, r in enumerate(results):
            if i == 3:
                assert isinstance(r, ItemError) and r.type_name == "WorkerDied" and r.index == 3
            else:
                assert r == -i
        # the executor is usable afterwards
        assert ex.map(die_on_three, [1, 2]) == [-1, -2]


_ORPHAN_SCRIPT = """
import os, sys, time
from flowgraph.executors import ProcessExecutor

def hold(folder):
    with open(os.path.join(folder, f"worker-{os.getpid()}"), "w") as fh:
        fh.write("started")
    time.sleep(120)
    return 0

if __name__ == "__main__":
    with ProcessExecutor(2) as ex:
        ex.map(hold, [sys.argv[1]] * 2)
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:        # a zombie (dead, not yet reaped by init) counts as gone
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.slow
@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads /proc")
def test_workers_end_when_the_sweep_that_started_them_is_killed(tmp_path):
    """SIGKILL the parent while its workers hold a long item: the workers end by themselves, in about the
    watch period, instead of computing on as orphans."""
    import signal
    import subprocess
    import sys
    import time

    script = tmp_path / "orphans.py"
    script.write_text(_ORPHAN_SCRIPT)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])}
    parent = subprocess.Popen([sys.executable, str(script), str(tmp_path)], env=env, cwd=tmp_path)
    try:
        deadline = time.monotonic() + 60
        while len(list(tmp_path.glob("worker-*"))) < 2:
            assert time.monotonic() < deadline, "the workers did not start"
            assert parent.poll() is None, "the parent ended early"
            time.sleep(0.05)
        workers = [int(p.name.split("-")[1]) for p in tmp_path.glob("worker-*")]
        assert all(_alive(w) for w in workers)
        parent.send_signal(signal.SIGKILL)
        parent.wait(10)
        deadline = time.monotonic() + 10          # the watch period is 0.5 s; the items would sleep 120 s
        while any(_alive(w) for w in workers):
            assert time.monotonic() < deadline, f"orphaned workers still running: {workers}"
            time.sleep(0.05)
    finally:
        if parent.poll() is None:
            parent.kill()
        for p in tmp_path.glob("worker-*"):
            try:
                os.kill(int(p.name.split("-")[1]), signal.SIGKILL)
            except ProcessLookupError:
                pass


@pytest.fixture(scope="module")
def dask_executor():
    pytest.importorskip("dask.distributed")
    ex = DaskExecutor(2)
    yield ex
    ex.close()


@pytest.mark.slow
def test_dask_order_errors_initializer(tmp_path, dask_executor):
    seen = []
    results = dask_executor.map(work, range(10), initializer=init, initargs=(str(tmp_path),),
                                on_result=lambda i, r: seen.append(i))
    _check_results(results, 10)
    assert sorted(seen) == list(range(10))
    assert 1 <= len(list(tmp_path.glob("init-*"))) <= 2


@pytest.mark.slow
def test_dask_worker_that_dies_is_an_item_error(dask_executor):
    results = dask_executor.map(die_on_three, range(6))
    assert isinstance(results[3], ItemError) and results[3].type_name == "WorkerDied"
    assert [r for i, r in enumerate(results) if i != 3] == [0, -1, -2, -4, -5]
