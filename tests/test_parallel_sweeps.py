"""The library's inner sweeps on an executor (flowgraph_nodes.robot.chunks): ``analysis.strain_sweep`` and
``analysis.workspace`` split into contiguous chunks, each solved on a worker from its own warm start.

Checked against the serial sweep run here: the same chunks give the same numbers on every executor (serial,
processes, dask when installed); one chunk is the serial sweep itself; cut into several, the sweep agrees with
the uncut one to the solver's tolerance (the equilibrium's for commands given outright, the IK's angle tolerance
for orientation targets); the progress bar advances as chunks finish, in chunk sizes; a failed chunk is named."""
from __future__ import annotations

import io
import math

import numpy as np
import pytest

import flowgraph
from flowgraph.executors import get_executor
from flowgraph.progress import Progress
from flowgraph_nodes.robot import chunks
from flowgraph_nodes.robot.analysis import sample_workspace, strain_sweep
from flowgraph_nodes.robot.equilibrium import RobotSolver, equilibrate
from flowgraph_nodes.robot.model import TendonRobot
from flowgraph_nodes.structure.formfinding import adaptive_force_density
from flowgraph_nodes.structure.tensegrity import spine

GRID = np.linspace(-20.0, 20.0, 5)          # 5 x 5 configurations (deg)
TOL = math.radians(0.1)                     # the node's default IK angle tolerance


def rel(a: np.ndarray, b: np.ndarray) -> float:
    """Largest difference relative to the largest magnitude (columns that are all zero count too)."""
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / max(np.abs(np.asarray(b)).max(), 1e-300))


@pytest.fixture(scope="module")
def robot():
    st = adaptive_force_density(spine(3, 3), prestress=1.0).structure
    return equilibrate(TendonRobot.build(st, pretension=0.005, travel=(-0.05, 0.05)))


@pytest.fixture(scope="module")
def processes():
    ex = get_executor("processes:2")
    yield ex
    ex.close()


@pytest.fixture(scope="module")
def serial_sweep(robot):
    return strain_sweep(RobotSolver(robot), GRID, GRID, angle_tolerance=TOL)


def executors():
    yield "serial"
    yield "processes"
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        return
    yield "dask"


@pytest.fixture(scope="module")
def dask_executor():
    pytest.importorskip("dask.distributed")
    ex = get_executor("dask:2")
    yield ex
    ex.close()


def test_split_is_contiguous_balanced_and_complete():
    for n in (1, 5, 25, 200):
        for parts in (1, 2, 3, 7, 400):
            s = chunks.split(n, parts)
            assert s[0].start == 0 and s[-1].stop == n and len(s) == min(parts, n)
            assert all(a.stop == b.start for a, b in zip(s, s[1:]))
            sizes = [x.stop - x.start for x in s]
            assert min(sizes) >= 1 and max(sizes) - min(sizes) <= 1
    assert chunks.split(0, 3) == []
    assert chunks.plan(get_executor("serial"), 10, 3) == chunks.split(10, 3)
    with pytest.raises(ValueError, match="chunks"):
        chunks.plan(get_executor("serial"), 10, 0)


def test_guided_chunks_shrink_to_a_floor_and_cover_the_path():
    """Decreasing sizes (so the workers finish together), none below the floor but the last, a bounded count."""
    for n in (1, 2, 7, 24, 200, 1000):
        for workers in (1, 2, 3, 8):
            s = chunks.guided(n, workers)
            assert s[0].start == 0 and s[-1].stop == n
            assert all(a.stop == b.start for a, b in zip(s, s[1:]))
            sizes = [x.stop - x.start for x in s]
            assert min(sizes) >= 1
            assert all(a >= b for a, b in zip(sizes[:-1], sizes[1:-1]))      # the last may be a remainder
            floor = math.ceil(n / (chunks.GUIDED_FLOOR * workers))
            assert all(x >= floor for x in sizes[:-1])
            assert len(s) <= chunks.GUIDED_FLOOR * workers + 1
            assert sizes[0] <= math.ceil(n / (chunks.GUIDED_SHARE * workers)) or sizes[0] == floor
    assert [x.stop - x.start for x in chunks.plan(get_executor("serial"), 200)] == [100, 50, 25, 25]


@pytest.mark.slow      # worker processes and dask clusters: seconds each; CI runs them
@pytest.mark.parametrize("which", list(executors()))
def test_the_same_chunks_give_the_same_numbers_on_every_executor(robot, processes, which, request):
    """A chunk's result depends on the chunk only: in this process, in worker processes or on dask."""
    here = strain_sweep(RobotSolver(robot), GRID, GRID, angle_tolerance=TOL, executor=get_executor("serial"),
                        chunks=4)
    ex = {"serial": get_executor("serial"), "processes": processes}.get(which)
    if which == "dask":
        ex = request.getfixturevalue("dask_executor")
    other = strain_sweep(RobotSolver(robot), GRID, GRID, angle_tolerance=TOL, executor=ex, chunks=4)
    np.testing.assert_array_equal(other.alpha, here.alpha)
    np.testing.assert_array_equal(other.beta, here.beta)
    assert rel(other.strains, here.strains) <= 1e-12 and rel(other.dL, here.dL) <= 1e-12
    np.testing.assert_array_equal(other.reachable, here.reachable)
    ws_here = sample_workspace(RobotSolver(robot), directions=8, steps=4, executor=get_executor("serial"), chunks=3)
    ws = sample_workspace(RobotSolver(robot), directions=8, steps=4, executor=ex, chunks=3)
    assert rel(ws.tips, ws_here.tips) <= 1e-12 and ws.rejected == ws_here.rejected


@pytest.mark.slow      # worker processes and dask clusters: seconds each; CI runs them
def test_one_chunk_on_workers_is_the_serial_sweep(robot, processes, serial_sweep):
    """One chunk: the whole serpentine path from the same start, on a worker: the serial result."""
    one = strain_sweep(RobotSolver(robot), GRID, GRID, angle_tolerance=TOL, executor=processes, chunks=1)
    assert rel(one.strains, serial_sweep.strains) <= 1e-6
    assert rel(one.dL, serial_sweep.dL) <= 1e-6


def test_chunked_strain_sweep_agrees_with_serial_to_the_ik_tolerance(robot, processes, serial_sweep):
    """Cut into chunks, only the chunks' first warm starts differ: every point still meets the IK's
    tolerance and holds the state's mean command, and the strains differ by what 0.1 deg allows."""
    par = strain_sweep(RobotSolver(robot), GRID, GRID, angle_tolerance=TOL, executor=processes)
    ser = serial_sweep
    assert par.strains.shape == ser.strains.shape == (25, 3 + 24) and par.labels == ser.labels
    np.testing.assert_array_equal(par.alpha, ser.alpha)          # the serpentine order of the serial sweep
    np.testing.assert_array_equal(par.beta, ser.beta)
    np.testing.assert_array_equal(par.reachable, ser.reachable)
    assert par.reachable.all()
    assert par.angle_error.max() <= math.degrees(TOL) + 1e-9
    np.testing.assert_allclose(par.dL.mean(1), -robot.pretension, atol=1e-7)
    # 0.1 deg of a 20 deg bend is 0.5 % of the strains' range (measured: 0.2 %)
    assert rel(par.strains, ser.strains) <= 1e-2
    assert rel(par.dL, ser.dL) <= 1e-2


@pytest.mark.slow      # worker processes and dask clusters: seconds each; CI runs them
def test_commands_given_outright_agree_to_the_equilibrium_tolerance(robot, processes):
    """Constant-curvature commands and the workspace's rays need no IK: chunked equals serial to 1e-6."""
    ser = strain_sweep(RobotSolver(robot), GRID, GRID, method="constant_curvature", members="all")
    par = strain_sweep(RobotSolver(robot), GRID, GRID, method="constant_curvature", members="all",
                       executor=processes)
    assert rel(par.strains, ser.strains) <= 1e-6
    np.testing.assert_array_equal(par.reachable, ser.reachable)
    w_ser = sample_workspace(RobotSolver(robot), directions=10, steps=5, name="x")
    w_par = sample_workspace(RobotSolver(robot), directions=10, steps=5, name="x", executor=processes)
    assert w_par.tips.shape == w_ser.tips.shape == (51, 3)
    assert rel(w_par.tips, w_ser.tips) <= 1e-6 and rel(w_par.dL, w_ser.dL) <= 1e-12
    assert rel(w_par.tilts, w_ser.tilts) <= 1e-6 and w_par.rejected == w_ser.rejected
    for k in ("reach", "radius", "angle"):
        assert getattr(w_par, k) == pytest.approx(getattr(w_ser, k), rel=1e-6)


def test_a_strain_limited_workspace_rejects_the_same_samples(robot, processes):
    limited = equilibrate(TendonRobot.build(robot.structure, pretension=0.005, travel=(-0.05, 0.05),
                                            strain_limit=RobotSolver(robot).solve(robot.neutral).max_cable_strain * 1.05))
    w_ser = sample_workspace(RobotSolver(limited), directions=6, steps=5)
    w_par = sample_workspace(RobotSolver(limited), directions=6, steps=5, executor=processes)
    assert w_ser.rejected > 0 and w_par.rejected == w_ser.rejected
    assert rel(w_par.tips, w_ser.tips) <= 1e-6


def test_progress_advances_by_chunks(robot, processes):
    out = io.StringIO()
    with Progress(25, "sweep", stream=out, interval=0.0, tty=True) as bar:
        strain_sweep(RobotSolver(robot), GRID, GRID, angle_tolerance=TOL, executor=processes, chunks=5,
                     progress=bar)
    assert bar.count == 25 and bar.draws == 5 + 1        # one draw per finished chunk of 5, one at close
    assert "25/25" in out.getvalue()


def test_a_failed_chunk_names_itself(robot, processes):
    alpha = np.array([0.0, 5.0, 10.0, math.nan])                 # the last configuration cannot be targeted
    with pytest.raises(chunks.ChunkError, match=r"chunk 2 of 2 \(configurations 2\.\.3.*ValueError.*angles") as e:
        strain_sweep(RobotSolver(robot), alpha, np.array([0.0]), executor=processes, chunks=2)
    assert e.value.chunk == 1 and e.value.type_name == "ValueError" and "Traceback" in e.value.traceback


HEAD = """
flowgraph: 1
nodes:
  spine: {type: tensegrity.spine, params: {n: 3, m: 3}}
  form: {type: formfinding.adaptive_force_density, params: {prestress: 1.0}, in: {structure: spine.structure}}
  robot:
    type: kinematics.robot
    params: {pretension: 0.005, travel: [-0.05, 0.05]}
    in: {structure: form.result}
"""


def graph(executor: str) -> str:
    return HEAD + f"""
  sweep:
    type: analysis.strain_sweep
    params: {{alpha_range: [-20, 20, 5], beta_range: [-20, 20, 5], members: groups, progress: "off",
              executor: "{executor}"}}
    in: {{robot: robot.robot}}
  ws:
    type: analysis.workspace
    params: {{directions: 8, steps: 4, progress: "off", executor: "{executor}"}}
    in: {{robot: robot.robot}}
outputs: {{strains: sweep.strains, reachable: sweep.reachable, tips: ws.tips, reach: ws.reach}}
"""


@pytest.mark.slow      # worker processes and dask clusters: seconds each; CI runs them
def test_the_nodes_take_an_executor():
    outs = {}
    for spec in ("serial", "processes:2"):
        g = flowgraph.load(graph(spec))
        try:
            g.run(ticks=1)
            assert g.problems == {}, g.problems
            outs[spec] = dict(g.outputs)
        finally:
            g.close()
    ser, par = outs["serial"], outs["processes:2"]
    assert rel(par["strains"], ser["strains"]) <= 1e-2
    assert np.all(par["reachable"]) and np.all(ser["reachable"])
    assert rel(par["tips"], ser["tips"]) <= 1e-6 and par["reach"] == pytest.approx(ser["reach"], rel=1e-9)


def test_the_node_reports_a_bad_executor():
    g = flowgraph.load(graph("threads:2"))
    try:
        g.run(ticks=1)
        st = g.problems["sweep"]
        assert st.state == "error" and "executor" in str(st.as_dict())
    finally:
        g.close()
