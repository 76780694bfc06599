"""The paper's closed-loop behaviours as their example graphs run them, in real time, on the mock and emulated boards.

Each graph runs from a scratch copy of ``graphs/`` through ``flowgraph run`` (exit 0 means no node
error and a healthy link at the end); the numbers checked are the graphs' own outputs.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from flowgraph.cli import main
from flowgraph_nodes.live import backends

pytestmark = pytest.mark.slow

GRAPHS = Path(__file__).resolve().parent.parent / "graphs"
LIVE = ["explore.yaml", "thermal_track.yaml", "contact_adapt.yaml", "track_trajectory.yaml"]


@pytest.fixture
def scratch(tmp_path):
    dest = tmp_path / "graphs"
    shutil.copytree(GRAPHS, dest, ignore=shutil.ignore_patterns("out"))
    return dest


def run(path: Path, capsys, *args: str) -> dict:
    code = main(["run", str(path), "--json", *args])
    out = capsys.readouterr().out
    assert code == 0, out
    return json.loads(out)["outputs"]


def test_the_thermal_tracker_finds_and_centres_the_lamp(scratch, capsys):
    """From the scan to tracking within 25 s; the thermometer's axis ends within 10 deg of the lamp's centre
    (its dither circle is 4 deg)."""
    out = run(scratch / "thermal_track.yaml", capsys, "--ticks", "1250")
    assert out["mode"] == "track" and out["scans"] == 1
    assert out["off_axis"] < 10.0
    assert out["temperature"] > 27.0          # well above the 22 degC room: the lamp fills part of the view


def test_contact_switches_the_stiffness_and_free_restores_it(scratch, capsys):
    out = run(scratch / "contact_adapt.yaml", capsys, "--ticks", "300")
    assert out["switches"] >= 4                 # in and out of contact, twice in 12 s
    assert (scratch / "out" / "contact_adapt.png").stat().st_size > 10_000
    rows = (scratch / "out" / "contact_adapt.csv").read_text().splitlines()[1:]
    pretensions = {round(float(r.split(",")[1]), 4) for r in rows}
    assert {0.012, 0.003} <= pretensions        # both stiffness states were commanded


def test_exploration_maps_the_wall_and_resumes(scratch, capsys):
    first = run(scratch / "explore.yaml", capsys, "--ticks", "400")
    assert first["occupied"] > 100
    again = run(scratch / "explore.yaml", capsys, "--ticks", "200", "--set", "map.resume=true")
    assert again["occupied"] >= first["occupied"]
    assert again["summary"].startswith("600 rows")


@pytest.mark.emulator
@pytest.mark.parametrize("name", LIVE)
def test_each_behaviour_runs_on_the_emulated_board(name, scratch, capsys):
    why = backends.missing("sim")
    if why:
        pytest.skip(f"emulated board unavailable: {why}")
    run(scratch / name, capsys, "--device", "sim", "--ticks", "150")
