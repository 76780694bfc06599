"""flowgraph.worker: a function in a fresh interpreter over a pipe, gone when its host is."""
from __future__ import annotations

import pytest

import subprocess
import sys
import textwrap

import numpy as np

from flowgraph.worker import start_worker, stop_worker


def test_values_go_both_ways_and_stop_ends_the_worker():
    conn, proc = start_worker("flowgraph.worker:echo")
    conn.send({"a": np.arange(3.0)})
    back = conn.recv()
    assert np.array_equal(back["a"], np.arange(3.0))
    stop_worker(conn, proc)
    assert proc.returncode == 0


def test_the_worker_ends_when_its_pipe_closes():
    conn, proc = start_worker("flowgraph.worker:echo")
    conn.close()                                   # as if the host had died
    assert proc.wait(20) == 0


@pytest.mark.slow
def test_a_script_without_a_main_guard_is_not_run_again_in_the_worker(tmp_path):
    script = tmp_path / "script.py"
    script.write_text(textwrap.dedent("""\
        from flowgraph.worker import start_worker, stop_worker
        print("script ran", flush=True)
        conn, proc = start_worker("flowgraph.worker:echo")
        conn.send(1); assert conn.recv() == 1
        stop_worker(conn, proc)
    """))
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.count("script ran") == 1
