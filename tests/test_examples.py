"""Every example graph in graphs/ validates and runs as it is (in a scratch copy of the folder)."""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest

import flowgraph
from flowgraph.cli import main

GRAPHS = sorted((Path(__file__).resolve().parent.parent / "graphs").glob("*.yaml"))


def test_there_are_examples():
    assert {p.name for p in GRAPHS} >= {"hello.yaml", "wave_log.yaml"}


@pytest.fixture
def scratch(tmp_path):
    """A copy of graphs/ so that examples writing files do not touch the checkout."""
    dest = tmp_path / "graphs"
    shutil.copytree(GRAPHS[0].parent, dest, ignore=shutil.ignore_patterns("out"))
    return dest


@pytest.mark.parametrize("path", GRAPHS, ids=lambda p: p.name)
def test_example_validates(path, capsys):
    assert main(["validate", str(path)]) == 0
    assert capsys.readouterr().out == f"{path}: ok\n"


SLOW_EXAMPLES = {"stiffness_states.yaml", "strain_sweep.yaml", "live_strain.yaml",   # 5 to 30 s each
                 "calibrate.yaml", "explore.yaml", "thermal_track.yaml", "track_trajectory.yaml", "contact_adapt.yaml"}


#: live graphs whose whole run (a minute of real time) tests/test_behaviours_live.py makes: here, their first ticks
SHORTENED = {"explore.yaml": 300, "thermal_track.yaml": 300, "track_trajectory.yaml": 300, "contact_adapt.yaml": 150}


@pytest.mark.parametrize("path", [pytest.param(p, marks=pytest.mark.slow) if p.name in SLOW_EXAMPLES else p
                                  for p in GRAPHS], ids=lambda p: p.name)
def test_example_runs_without_node_errors(path, scratch):
    g = flowgraph.load(scratch / path.name)
    ticks = min(g.spec.run.ticks or 1, SHORTENED.get(path.name, 1 << 62))
    g.run(ticks=ticks, dt=1.0 / g.spec.run.rate if g.spec.run.rate else None)   # unpaced: fast
    g.close()
    assert {nid: st.state for nid, st in g.problems.items()} == {}
    assert all(v is not None for v in g.outputs.values())


def test_hello_gives_the_documented_numbers(scratch):
    g = flowgraph.load(scratch / "hello.yaml")
    g.run(ticks=1)
    assert g.outputs == {"result": 5.0, "total": 5.0}
    g.set("a.value", 3)
    g.run(ticks=9)
    assert g.outputs == {"result": 10.0, "total": 5.0 + 9 * 10.0}


def test_wave_log_writes_its_csv(scratch):
    g = flowgraph.load(scratch / "wave_log.yaml")
    g.run(ticks=50, dt=0.02)
    g.close()
    rows = (scratch / "out" / "wave_log.csv").read_text().splitlines()
    assert rows[0] == "t,wave,mean" and len(rows) == 51
    t, wave, mean = map(float, rows[-1].split(","))
    assert t == pytest.approx(1.0) and abs(wave) < 1e-9
    assert abs(mean) < 1e-9     # the mean of a whole period of a sine wave is zero


def test_the_example_scene_the_readme_names_loads():
    """README: flowgraph mock-board --obstacle graphs/scenes/wall.stl@35."""
    from flowgraph_nodes.live.world import load_obstacle

    readme = (GRAPHS[0].parent.parent / "README.md").read_text()
    assert "--obstacle graphs/scenes/wall.stl@35" in readme
    mesh, temp = load_obstacle(str(GRAPHS[0].parent / "scenes" / "wall.stl") + "@35")
    assert temp == 35.0 and mesh.is_watertight and abs(mesh.bounds[0][2] - 0.39) < 1e-9
