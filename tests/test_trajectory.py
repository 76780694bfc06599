"""Desired versus actual trajectories: ``trajectory.path``, ``trajectory.deviation``, ``control.correct``.

The correction is checked where its result is known: in a graph loop closed by a one-tick delay
(``{from: plant.result, delay: 1, initial: 0.0}``) around a plant with a known model error.  The
numbers (RMS deviation of the paired error's norm, deg; 40 ticks a lap, a circle of 10 deg):

* ``actual = 0.8 * command + (2, -1) deg``: learning (L = 0.8) 3.03 deg in lap 0 (uncorrected) to
  0.018 deg in lap 5, 167x smaller, each lap ``|1 - L g| = 0.36`` times the one before as the P-type
  law says (with the Q filter at harmonic 5: 0.055 deg, 55x); integral (gain 5/s, lap 0 left
  uncorrected) 3.03 deg to 1.28 deg, 2.4x (15/s: 0.52 deg, 5.9x): it takes the offset out, the gain
  error on a moving target only in part;
* a first-order lag on that plant (``y += 0.5 (0.8 u + 2 - y)`` a tick): learning 3.50 deg to
  0.067 deg (52x), integral 3.50 deg to 1.83 deg (1.9x);
* the real physics (slow): the IK on a robot with winder radius 10 mm while the plant converts the
  steps back with 8 mm, ``kinematics.forward`` giving the actual pose, an 8 deg circle: learning
  1.62 deg to 0.012 deg after 5 corrected laps (131x), integral 1.62 deg to 1.04 deg (1.6x).
"""
from __future__ import annotations

import csv
import math
import os
import struct
from pathlib import Path as FilePath

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flowgraph_nodes.control import trajectory as traj
from flowgraph_nodes.control.correction import Correct, LearningTable, q_filter
from flowgraph_nodes.control.trajectory import Path, read_waypoints, write_series_csv
from flowgraph_nodes.control.trajectory_plot import trajectory_figure


def png_size(path) -> tuple[int, int]:
    data = FilePath(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


# ------------------------------------------------------------------------------------------- paths
def circle_waypoints(n: int, amplitude: float = 10.0, period: float = 4.0):
    t = np.linspace(0.0, period, n + 1)
    w = 2 * np.pi * t / period
    return t, amplitude * np.cos(w), amplitude * np.sin(w)


def test_cubic_through_a_circles_samples_is_the_circle():
    """A periodic spline through 24 samples of a circle is within 1e-3 deg of the circle between them."""
    t, a, b = circle_waypoints(24)
    path = Path.from_waypoints(t, a, b, interpolation="cubic", repeat=True)
    between = (t[:-1] + t[1:]) / 2
    yaw, pitch, *_ = path.evaluate(between)
    w = 2 * np.pi * between / 4.0
    assert np.max(np.hypot(yaw - 10 * np.cos(w), pitch - 10 * np.sin(w))) < 1e-3
    # and it passes through every sample (the last one is the first again)
    yaw, pitch, *_ = path.evaluate(t[:-1])
    assert np.allclose(yaw, a[:-1], atol=1e-12) and np.allclose(pitch, b[:-1], atol=1e-12)


def test_linear_through_a_circles_samples_is_its_chords():
    """Midway between samples a chord lies A (1 - cos(pi / n)) inside the circle: the closed form."""
    n, A = 12, 10.0
    t, a, b = circle_waypoints(n, A)
    path = Path.from_waypoints(t, a, b, interpolation="linear")
    yaw, pitch, *_ = path.evaluate((t[:-1] + t[1:]) / 2)
    assert np.allclose(np.hypot(yaw, pitch), A * math.cos(math.pi / n), atol=1e-12)


def test_the_circle_shape_is_the_closed_form_lap_by_lap():
    path = Path.shape("circle", amplitude=10.0, period=4.0, center=[1.0, -2.0], repeat=True, laps=2)
    times = np.arange(80) / 10.0
    yaw, pitch, lap, phase, index, done = path.evaluate(times)
    w = 2 * np.pi * times / 4.0
    assert np.allclose(yaw, 1.0 + 10 * np.cos(w)) and np.allclose(pitch, -2.0 + 10 * np.sin(w))
    assert np.array_equal(lap, (times >= 4.0).astype(int))
    assert np.allclose(phase, (times % 4.0) / 4.0)
    assert not done.any() and not index.any()
    end = path.at(8.0)
    assert (end.lap, end.phase, end.done) == (1, 1.0, False)
    past = path.at(8.5)
    assert past.done and past.lap == 1 and past.phase == 1.0 and past.yaw == pytest.approx(11.0)


def test_a_lap_boundary_reached_by_summed_ticks_is_the_next_lap():
    t = sum([0.05] * 80)                         # 4.000000000000001 or 3.9999999999999996: a timer's sum
    s = Path.shape("sine", amplitude=5.0, period=4.0, repeat=True).at(t)
    assert s.lap == 1 and s.phase == pytest.approx(0.0, abs=1e-9)


def test_a_step_edge_reached_by_summed_ticks_falls_on_the_same_tick_every_lap():
    """20 laps of 40 ticks of 0.05 s, the time summed as core.timer sums it: the edge is always tick 20."""
    step = Path.shape("step", amplitude=1.0, period=2.0, repeat=True)
    hold = Path.from_waypoints([0.0, 1.0, 2.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0], interpolation="hold", repeat=True)
    t, times = 0.0, []
    for _ in range(800):
        t += 0.05
        times.append(t)
    for path in (step, hold):
        yaw, _, lap, *_ = path.evaluate(np.array(times))
        per_lap = yaw[39:-1].reshape(-1, 40)        # from the first lap boundary on: whole laps
        assert np.all(per_lap == per_lap[0]) and per_lap[0].tolist() == [1.0] * 20 + [0.0] * 20


@pytest.mark.parametrize("shape, time, expected", [
    ("figure8", 0.5, (10 * math.sin(math.pi / 4), 5 * math.sin(math.pi / 2))),
    ("sine", 1.0, (10.0 * math.cos(math.radians(30)), 10.0 * math.sin(math.radians(30)))),
    ("step", 1.0, (10.0 * math.cos(math.radians(30)), 10.0 * math.sin(math.radians(30)))),
    ("step", 3.0, (0.0, 0.0)),
])
def test_the_other_shapes(shape, time, expected):
    s = Path.shape(shape, amplitude=10.0, period=4.0, direction=30.0).at(time)
    assert (s.yaw, s.pitch) == pytest.approx(expected)


def test_hold_keeps_each_waypoint_and_index_counts_them():
    path = Path.from_waypoints([1.0, 2.0, 4.0], [0.0, 5.0, -5.0], [1.0, 2.0, 3.0], interpolation="hold")
    samples = [path.at(t) for t in (0.0, 1.5, 2.0, 3.9, 4.0, 5.0)]
    assert [s.yaw for s in samples] == [0.0, 0.0, 5.0, 5.0, -5.0, -5.0]
    assert [s.index for s in samples] == [0, 0, 1, 1, 2, 2]
    assert [s.done for s in samples] == [False] * 5 + [True]
    assert samples[0].phase == 0.0 and samples[2].phase == pytest.approx(1 / 3)


def test_one_waypoint_is_a_point():
    path = Path.from_waypoints([2.0], [3.0], [4.0])
    assert (path.at(0.0).yaw, path.at(9.0).pitch, path.at(1.0).done, path.at(3.0).done) == (3.0, 4.0, False, True)


@pytest.mark.parametrize("times, yaw, message", [
    ([0, 1, 1], [0, 0, 0], "waypoints[2]: time 1 is not after the previous row's 1"),
    ([0, 2, 1], [0, 0, 0], "waypoints[2]: time 1 is not after the previous row's 2"),
    ([0, 1, 2], [0, float("nan"), 0], "waypoints[1]: yaw is nan, not a finite number"),
    ([0, float("inf")], [0, 0], "waypoints[1]: time is inf"),
    ([], [], "at least one waypoint"),
])
def test_waypoint_errors_name_the_row(times, yaw, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        Path.from_waypoints(times, yaw, [0.0] * len(times))


@settings(max_examples=60)
@given(st.lists(st.tuples(st.floats(0.001, 100.0), st.floats(-90, 90), st.floats(-90, 90)), min_size=1, max_size=12),
       st.sampled_from(("linear", "cubic", "hold")), st.booleans(),
       st.lists(st.floats(-200.0, 1500.0), min_size=1, max_size=20))
def test_path_property_finite_through_its_waypoints_and_in_order(rows, interpolation, repeat, probes):
    """Any strictly increasing times and finite values: the path passes through its waypoints, is finite
    everywhere, its phase is in [0, 1] and its laps never go back; linear and hold stay within the values."""
    times = np.cumsum([r[0] for r in rows])
    yaw = np.array([r[1] for r in rows])
    pitch = np.array([r[2] for r in rows])
    if repeat and len(rows) < 2:
        with pytest.raises(ValueError, match="at least two waypoints"):
            Path.from_waypoints(times, yaw, pitch, interpolation=interpolation, repeat=repeat)
        return
    path = Path.from_waypoints(times, yaw, pitch, interpolation=interpolation, repeat=repeat)
    n = len(rows) - 1 if repeat else len(rows)      # repeating, the last waypoint's time starts lap 1
    y, p, *_ = path.evaluate(times[:n])
    assert np.allclose(y, yaw[:n], atol=1e-8, rtol=1e-9) and np.allclose(p, pitch[:n], atol=1e-8, rtol=1e-9)
    probes = np.sort(np.array(probes))
    y, p, lap, phase, index, done = path.evaluate(probes)
    assert np.all(np.isfinite(y)) and np.all(np.isfinite(p))
    assert np.all((phase >= 0) & (phase <= 1)) and np.all(np.diff(lap) >= 0)
    assert np.all((index >= 0) & (index < len(rows)))
    assert np.all(np.diff(done.astype(int)) >= 0)           # once done, done
    if interpolation != "cubic":
        assert np.all((y >= yaw.min() - 1e-9) & (y <= yaw.max() + 1e-9))


@settings(max_examples=40)
@given(st.lists(st.floats(-1e3, 1e3), min_size=2, max_size=10))
def test_path_property_unordered_times_are_refused_naming_the_first_bad_row(times):
    bad = [k for k in range(1, len(times)) if not times[k] > times[k - 1]]
    if not bad:
        Path.from_waypoints(times, [0.0] * len(times), [0.0] * len(times))
        return
    with pytest.raises(ValueError, match=rf"^waypoints\[{bad[0]}\]: time .* is not after"):
        Path.from_waypoints(times, [0.0] * len(times), [0.0] * len(times))


def test_path_node_follows_the_timer(load):
    g = load("""
        nodes:
          clock: {type: core.timer}
          path: {type: trajectory.path, params: {shape: circle, amplitude: 5, period: 1.0, repeat: true, laps: 2},
                 in: {time: clock.elapsed}}
        """)
    seen = []
    for _ in range(50):
        g.tick(0.05)
        seen.append((g.get("path.lap"), g.get("path.done")))
    assert g.get("path.duration") == 1.0
    assert seen[10][0] == 0 and seen[25][0] == 1 and seen[38] == (1, False) and seen[45] == (1, True)
    assert g.get("path.yaw") == pytest.approx(5.0) and g.get("path.phase") == 1.0


@pytest.mark.parametrize("params, message", [
    ({}, "give exactly one of the params 'waypoints', 'file' or 'shape' (got none)"),
    ({"shape": "circle", "waypoints": [[0, 0, 0]]}, "(got 'waypoints' and 'shape')"),
    ({"waypoints": [[0, 0, 0], [1, 2]]}, "param 'waypoints': waypoints[1] has 2 values, expected [time, yaw, pitch]"),
    ({"waypoints": [[0, 0, 0], [0, 1, 1]]}, "param 'waypoints': waypoints[1]: time 0 is not after"),
    ({"shape": "circle", "period": 0.0}, "period must be > 0"),
    ({"waypoints": [[0, 0, 0]], "repeat": True}, "needs at least two waypoints"),
])
def test_path_node_param_errors_stay_on_the_node(load, params, message):
    g = load({"flowgraph": 1, "nodes": {"path": {"type": "trajectory.path", "params": {**params, "time": 0.0}}}})
    g.solve()
    st_ = g.status("path")
    assert st_.state == "error" and message in st_.message


def test_a_repeating_path_that_does_not_close_warns(load):
    g = load({"flowgraph": 1, "nodes": {"path": {"type": "trajectory.path", "params": {
        "waypoints": [[0, 0, 0], [1, 5, 0]], "repeat": True, "time": 0.0}}}})
    g.solve()
    assert any("each lap jumps back" in w for w in g.status("path").warnings)


# ------------------------------------------------------------------------------------- CSV waypoints
def write(path, text: str) -> str:
    FilePath(path).write_text(text, encoding="utf-8")
    return str(path)


def test_csv_waypoints_with_units_aliases_a_bom_comments_and_extra_columns(tmp_path):
    name = write(tmp_path / "p.csv", "\ufeff# a square, yaw then pitch\nnote,beta [deg],Time (s),alpha\n"
                                     "a,0,0,0\n\nb,0,1,10\nc,10,2,10\n")
    times, yaw, pitch, _ = read_waypoints(name)
    assert (times, yaw, pitch) == ([0.0, 1.0, 2.0], [0.0, 10.0, 10.0], [0.0, 0.0, 10.0])
    assert Path.from_csv(name).at(1.5).pitch == 5.0


@pytest.mark.parametrize("text, message", [
    ("time,yaw,pitch\n0,0,0\n1,x,0\n", "p.csv:3:3: column 2 (yaw): 'x' is not a number"),
    ("time,yaw,pitch\n0,0,0\n1,  2,\n", "p.csv:3:7: column 3 (pitch): missing value"),
    ("time,yaw,pitch\n0,0,0\n1,2\n", "p.csv:3:4: column 3 (pitch): missing value (the row has 2 columns)"),
    ("time,yaw,pitch\n0,0,0\n# skipped\n0.5,1,1\n0.5,2,2\n", "p.csv:5:1: column 1 (time): time 0.5 is not after"),
    ("t,yaw,pitch\n0,0,0\n1,nan,0\n", "p.csv:3:3: column 2 (yaw): yaw is nan, not a finite number"),
    ('time,"yaw, deg",pitch\n0,0,0\n', "p.csv:1:1: the header [time, yaw, deg, pitch] has no yaw column"),
    ("time,yaw,pitch,yaw\n0,0,0,0\n", "p.csv:1:1: the header [time, yaw, pitch, yaw] has 2 yaw columns"),
    ("time,yaw,pitch\n", "p.csv: a header but no waypoints"),
    ("\n\n", "p.csv: empty"),
])
def test_csv_errors_name_file_line_and_column(tmp_path, text, message):
    name = write(tmp_path / "p.csv", text)
    with pytest.raises(ValueError) as info:
        Path.from_csv(name)
    assert str(info.value).replace(str(tmp_path) + os.sep, "").startswith(message)


def test_csv_file_is_relative_to_the_graph_file_and_its_errors_reach_the_node(tmp_path):
    import flowgraph

    (tmp_path / "paths").mkdir()
    write(tmp_path / "paths" / "p.csv", "time,yaw,pitch\n0,0,0\n2,4,-4\n")
    graph = tmp_path / "g.yaml"
    graph.write_text("flowgraph: 1\nnodes:\n  path: {type: trajectory.path, params: {file: paths/p.csv, "
                     "time: 1.0}}\n")
    with flowgraph.load(str(graph)) as g:
        g.solve()
        assert (g.get("path.yaw"), g.get("path.pitch")) == (2.0, -2.0)
    write(tmp_path / "paths" / "p.csv", "time,yaw,pitch\n0,0,0\n2,4,oops\n")
    with flowgraph.load(str(graph)) as g:
        g.solve()
        st_ = g.status("path")
        assert st_.state == "error" and f"{tmp_path / 'paths' / 'p.csv'}:3:5: column 3 (pitch)" in st_.message
    graph.write_text("flowgraph: 1\nnodes:\n  path: {type: trajectory.path, params: {file: none.csv, time: 1}}\n")
    with flowgraph.load(str(graph)) as g:
        g.solve()
        assert "trajectory file not found" in g.status("path").message and "none.csv" in g.status("path").message


# ------------------------------------------------------------------------------------------ deviation
DEVIATION = """
    nodes:
      dev: {type: trajectory.deviation, params: PARAMS}
    """


def deviation(load, **params):
    params = {"time": 0.0, "desired_yaw": 0.0, "desired_pitch": 0.0, "actual_yaw": 0.0, "actual_pitch": 0.0, **params}
    text = DEVIATION.replace("PARAMS", "{" + ", ".join(f"{k}: {v}" for k, v in params.items()) + "}")
    return load(text)


def feed(g, samples, node="dev"):
    """Samples (time, desired yaw, desired pitch, actual yaw, actual pitch[, lap]), one tick each."""
    for s in samples:
        for port, v in zip(("time", "desired_yaw", "desired_pitch", "actual_yaw", "actual_pitch", "lap"), s):
            g.set(f"{node}.{port}", v)
        g.tick(0.1)


def test_deviation_rms_and_max_are_the_hand_computation(load):
    g = deviation(load)
    feed(g, [(0.0, 1.0, 0.0, 0.0, 0.0, 0),     # errors (1, 0)
             (0.1, 2.0, 2.0, 2.0, 0.0, 0),     # (0, 2)
             (0.2, 0.0, 0.0, 3.0, 4.0, 1),     # (-3, -4): norm 5
             (0.3, 1.0, 1.0, float("nan"), 0.0, 1)])   # no measurement: a gap
    # by hand: yaw errors 1, 0, -3 -> sqrt(10 / 3); pitch 0, 2, -4 -> sqrt(20 / 3); norm^2 1, 4, 25 -> sqrt(30 / 3)
    assert g.get("dev.rms_yaw") == pytest.approx(math.sqrt(10 / 3))
    assert g.get("dev.rms_pitch") == pytest.approx(math.sqrt(20 / 3))
    assert g.get("dev.rms") == pytest.approx(math.sqrt(10.0))
    assert g.get("dev.max") == 5.0
    assert g.get("dev.lap_rms") == pytest.approx([math.sqrt(5 / 2), 5.0])
    assert (g.get("dev.samples"), g.get("dev.invalid")) == (4, 1)
    assert math.isnan(g.get("dev.error_yaw")) and any("not a finite number" in w for w in g.status("dev").warnings)
    s = g.get("dev.series")
    assert s["time"].tolist() == [0.0, 0.1, 0.2, 0.3] and s["error_pitch"][:3].tolist() == [0.0, 2.0, -4.0]
    assert not s["time"].flags.writeable


def test_deviation_same_time_replaces_the_sample_and_time_going_back_restarts(load):
    g = deviation(load)
    feed(g, [(0.0, 1.0, 0.0, 0.0, 0.0), (0.1, 5.0, 0.0, 0.0, 0.0)])
    first = g.get("dev.series")
    feed(g, [(0.1, 2.0, 0.0, 0.0, 0.0)])                     # recomputed within the same time: replaced
    assert g.get("dev.samples") == 2 and g.get("dev.max") == 2.0
    assert g.get("dev.rms") == pytest.approx(math.sqrt(5 / 2))
    assert first["desired_yaw"].tolist() == [1.0, 5.0]         # an earlier output is never changed
    feed(g, [(0.0, 3.0, 0.0, 0.0, 0.0)])
    assert g.get("dev.samples") == 1 and g.get("dev.rms") == 3.0
    assert any("time went back" in w for w in g.status("dev").warnings)


def test_deviation_delay_pairs_each_actual_with_an_earlier_desired(load):
    g = deviation(load, delay=1)
    feed(g, [(0.0, 1.0, 0.0, 9.0, 9.0), (0.1, 2.0, 0.0, 1.0, 0.0), (0.2, 3.0, 0.0, 2.5, 0.0)])
    s = g.get("dev.series")
    assert s["time"].tolist() == [0.0, 0.1] and s["error_yaw"].tolist() == [0.0, -0.5]


def test_deviation_delayed_recompute_replaces_only_the_newest(load):
    g = deviation(load, delay=1)
    feed(g, [(0.0, 1.0, 0.0, 9.0, 9.0), (0.1, 2.0, 0.0, 1.0, 0.0)])
    feed(g, [(0.1, 7.0, 0.0, 0.5, 0.0)])                     # the same time: pairs 0.0's desired again
    feed(g, [(0.2, 3.0, 0.0, 6.0, 0.0)])
    s = g.get("dev.series")
    assert s["time"].tolist() == [0.0, 0.1] and s["error_yaw"].tolist() == [0.5, 1.0]


@pytest.mark.slow
def test_deviation_in_the_background_writes_from_a_worker_process(load, tmp_path):
    g = deviation(load, path=str(tmp_path / "bg"), csv=str(tmp_path / "bg.csv"), background="true", every=0.2)
    feed(g, [(0.1 * k, 1.0, 0.0, 0.5, 0.0) for k in range(6)])
    g.close()
    assert png_size(tmp_path / "bg.png")[0] > 1000
    assert len((tmp_path / "bg.csv").read_text().splitlines()) == 7
    assert g.get("dev.files") == [str(tmp_path / "bg.png"), str(tmp_path / "bg.csv")]


@pytest.mark.slow      # renders a figure (matplotlib): a second; CI runs it
def test_deviation_writes_its_figure_and_csv_at_close_and_lap_ends(load, tmp_path, monkeypatch):
    real = traj._write_outputs
    writes = []                                 # the samples each write had; only the last one is drawn (time)
    monkeypatch.setattr(traj, "_write_outputs",
                        lambda job: writes.append(len(job[4]["time"])) or (real(job) if len(writes) == 3 else []))
    g = deviation(load, path=str(tmp_path / "fig"), csv=str(tmp_path / "run.csv"), at_laps="true")
    t = np.arange(12) * 0.5
    feed(g, [(tk, 10 * math.cos(tk), 10 * math.sin(tk), 8 * math.cos(tk), 8 * math.sin(tk) + 1, int(tk // 2))
             for tk in t])
    assert writes == [5, 9]                     # when laps 1 and 2 began
    g.close()
    assert writes == [5, 9, 12]
    width, height = png_size(tmp_path / "fig.png")
    assert width > 1000 and height > 600
    with open(tmp_path / "run.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["time", "lap", "desired_yaw", "desired_pitch", "actual_yaw", "actual_pitch", "error_yaw",
                       "error_pitch"]
    assert len(rows) == 13 and float(rows[3][6]) == pytest.approx(2 * math.cos(1.0))


def test_deviation_every_rewrites_by_the_series_time(load, tmp_path, monkeypatch):
    writes = []
    monkeypatch.setattr(traj, "_write_outputs", lambda job: writes.append(job[4]["time"][-1]) or [])
    g = deviation(load, csv=str(tmp_path / "run.csv"), every=1.0)
    feed(g, [(0.25 * k, 0.0, 0.0, 0.0, 0.0) for k in range(10)])
    assert writes == [1.0, 2.0]


def test_trajectory_figure_panels_lines_and_lap_labels():
    t = np.linspace(0.05, 5.95, 120)
    lap = (t // 2).astype(float)
    s = {"time": t, "lap": lap, "desired_yaw": np.cos(t), "desired_pitch": np.sin(t),
         "actual_yaw": 0.5 * np.cos(t), "actual_pitch": np.sin(t) + 0.1, "command_yaw": 1.5 * np.cos(t),
         "command_pitch": np.full(t.size, np.nan)}
    fig = trajectory_figure(s)
    yaw, pitch, dyaw, dpitch = fig.axes
    assert [ax.get_ylabel() for ax in fig.axes] == ["yaw alpha (deg)", "pitch beta (deg)", "deviation (deg)",
                                                    "deviation (deg)"]
    assert len(yaw.get_lines()) == 3 + 2 and len(pitch.get_lines()) == 2 + 2      # curves + the lap lines
    texts = [x.get_text() for x in dyaw.texts]
    assert texts[0].startswith("lap 0\nRMS") and len(texts) == 3
    assert "first lap" in fig.get_suptitle()
    with pytest.raises(ValueError, match="series\\['actual_yaw'\\]: 3 values for 120 times"):
        trajectory_figure({**s, "actual_yaw": [1, 2, 3]})


def test_series_csv_leaves_out_an_empty_command_and_writes_gaps(tmp_path):
    name = write_series_csv({"time": [0.0, 1.0], "lap": [0.0, 1.0], "desired_yaw": [1.0, 2.0], "actual_yaw":
                             [0.5, np.nan], "command_yaw": [np.nan, np.nan]}, tmp_path / "s.csv")
    assert FilePath(name).read_text() == "time,lap,desired_yaw,actual_yaw\n0,0,1,0.5\n1,1,2,\n"


# ------------------------------------------------------------------------------------------ correction
LOOP = """
    nodes:
      clock: {type: core.timer}
      path: {type: trajectory.path, params: {shape: circle, amplitude: 10, period: 2.0, repeat: true},
             in: {time: clock.elapsed}}
      fix:
        type: control.correct
        params: FIX
        in: {desired_yaw: path.yaw, desired_pitch: path.pitch, time: clock.elapsed, lap: path.lap, phase: path.phase,
             actual_yaw: {from: plant_yaw.result, delay: 1, initial: 0.0},
             actual_pitch: {from: plant_pitch.result, delay: 1, initial: 0.0}}
      PLANT
      dev:
        type: trajectory.deviation
        in: {time: clock.elapsed, desired_yaw: path.yaw, desired_pitch: path.pitch, actual_yaw: plant_yaw.result,
             actual_pitch: plant_pitch.result, lap: path.lap}
    """
#: the model error: the robot moves 0.8 of what it is told, offset by (2, -1) deg
LINEAR = """plant_yaw: {type: core.expression, params: {expr: "0.8 * u + 2"}, in: {u: fix.yaw}}
      plant_pitch: {type: core.expression, params: {expr: "0.8 * u - 1"}, in: {u: fix.pitch}}"""
#: the same, through a first-order lag: half the way to it each tick
LAG = """plant_yaw: {type: core.expression, params: {expr: "y + 0.5 * (0.8 * u + 2 - y)"},
                  in: {u: fix.yaw, y: {from: plant_yaw.result, delay: 1, initial: 0.0}}}
      plant_pitch: {type: core.expression, params: {expr: "y + 0.5 * (0.8 * u - 1 - y)"},
                    in: {u: fix.pitch, y: {from: plant_pitch.result, delay: 1, initial: 0.0}}}"""
TICKS_PER_LAP = 40


def run_loop(load, fix: str, plant: str = LINEAR, laps: int = 6):
    g = load(LOOP.replace("FIX", fix).replace("PLANT", plant))
    for _ in range(TICKS_PER_LAP * laps):
        g.tick(0.05)
    return g


def test_learning_takes_a_linear_model_error_out_lap_by_lap(load):
    g = run_loop(load, "{method: learning, learning_gain: 0.8, bins: 40}")
    laps = g.get("fix.lap_rms")
    before, after = g.get("fix.rms_before"), g.get("fix.rms_after")
    assert before == pytest.approx(3.03, abs=0.01) and before == laps[0]
    assert after == laps[5] and before / after >= 50         # 167x after 5 corrected laps
    ratios = [b / a for a, b in zip(laps[1:5], laps[2:6])]
    assert all(0.3 < r < 0.42 for r in ratios), ratios       # |1 - L g| = 1 - 0.8 * 0.8 = 0.36 a lap
    # the deviation node, measuring the undelayed plant against the path, agrees lap by lap
    assert g.get("dev.lap_rms")[:6] == pytest.approx(laps[:6], rel=1e-9)
    assert "lap 0 (uncorrected)" in g.get("fix.report") and "x smaller" in g.get("fix.report")
    assert g.get("fix.laps") == 6 and not g.get("fix.saturated") and g.problems == {}
    # what it learned is the inverse of the model error: command = (desired - offset) / 0.8
    learned = g.get("fix.learned")
    phase = np.arange(40) / 40
    yaw = 10 * np.cos(2 * np.pi * phase)
    assert np.max(np.abs(learned[:, 0] - ((yaw - 2) / 0.8 - yaw))) < 0.05


def test_integral_takes_out_the_offset_and_part_of_the_gain_error(load):
    g = run_loop(load, "{method: integral, gain: 5.0, engage_lap: 1}")
    before, after = g.get("fix.rms_before"), g.get("fix.rms_after")
    assert before == pytest.approx(3.03, abs=0.01)            # lap 0 ran uncorrected
    assert before / after >= 2.0                              # 3.03 -> 1.28 deg
    assert g.get("fix.lap_rms")[0] == g.get("fix.rms_before")


def test_integral_on_a_still_target_removes_the_error_entirely(load):
    g = load(LOOP.replace("FIX", "{method: integral, gain: 5.0}").replace("PLANT", LINEAR)
             .replace("{shape: circle, amplitude: 10, period: 2.0, repeat: true}", "{waypoints: [[0, 6, -4]]}"))
    for _ in range(100):
        g.tick(0.05)
    assert abs(g.get("dev.error_yaw")) < 1e-3 and abs(g.get("dev.error_pitch")) < 1e-3
    assert g.get("fix.correction_yaw") == pytest.approx((6 - 2) / 0.8 - 6, abs=1e-3)


def test_learning_through_a_first_order_lag(load):
    g = run_loop(load, "{method: learning, bins: 40}", LAG)
    assert g.get("fix.rms_before") / g.get("fix.rms_after") >= 20


def test_a_q_filter_still_learns_and_keeps_the_table_smooth(load):
    g = run_loop(load, "{method: learning, bins: 40, q_cutoff: 5}")
    assert g.get("fix.rms_before") / g.get("fix.rms_after") >= 20
    spectrum = np.abs(np.fft.rfft(g.get("fix.learned"), axis=0))
    assert np.all(spectrum[10:] < 1e-6 * spectrum.max())


def test_the_correction_is_clamped_and_does_not_wind_up(load):
    # a plant that moves a fifth of what it is told: the full correction would be 4 x the desired
    plant = LINEAR.replace("0.8 * u + 2", "0.2 * u").replace("0.8 * u - 1", "0.2 * u")
    for fix in ("{method: learning, max_correction: 3, bins: 40}", "{method: integral, max_correction: 3, gain: 20}"):
        g = run_loop(load, fix, plant, laps=4)
        assert g.get("fix.saturated")
        assert float(np.max(np.abs(g.get("fix.learned")))) <= 3.0
        series = g.get("dev.series")
        assert np.all(np.abs(series["actual_yaw"] / 0.2 - series["desired_yaw"]) <= 3.0 + 1e-9)


def test_a_bad_measurement_is_not_learned_from(load):
    g = load("""
        nodes:
          fix: {type: control.correct, params: {method: integral, gain: 1.0, max_error: 20, desired_yaw: 2.0,
                                                desired_pitch: 0.0, time: 0.0}}
        """)
    g.set("fix.desired_yaw", 2.0)
    g.set("fix.desired_pitch", 0.0)
    g.set("fix.actual_pitch", 0.0)
    warned = []
    for k, actual in enumerate([0.0, 1.0, float("nan"), 500.0, float("inf"), 1.0]):
        g.set("fix.actual_yaw", actual)
        g.set("fix.time", 0.1 * k)
        g.tick(0.1)
        warned.append(any("rejected" in w for w in g.status("fix").warnings))
    assert g.get("fix.rejected") == 3
    assert warned == [False, False, True, False, False, False]      # once per burst of bad ones
    # the first measurement answers no command; the two of 1.0 deg (error 1) each add 0.1 s x 1 deg
    assert g.get("fix.correction_yaw") == pytest.approx(0.2)
    assert "3 measurement(s) rejected" in g.get("fix.report")


@pytest.mark.parametrize("params, inputs, message", [
    ({"method": "learning", "learning_gain": 2.5}, {}, "L must be in (0, 2 / plant_gain) = (0, 2)"),
    ({"method": "learning", "learning_gain": 1.5, "plant_gain": 1.5}, {}, "= (0, 1.33333)"),
    ({"method": "learning"}, {"phase": None}, "the learning method needs the path's phase"),
    ({"method": "integral", "delay": 0}, {}, "param 'delay': expected >= 1"),
    ({"method": "integral"}, {"desired_yaw": float("nan")}, "the desired angles must be finite"),
])
def test_correct_errors_name_the_param_or_input(load, params, inputs, message):
    spec = {"desired_yaw": 1.0, "desired_pitch": 0.0, "time": 0.0, "phase": 0.0, **inputs}
    spec = {k: v for k, v in spec.items() if v is not None}
    g = load({"flowgraph": 1, "nodes": {"fix": {"type": "control.correct", "params": {**params, **spec}}}})
    g.solve()
    st_ = g.status("fix")
    assert st_.state == "error" and message in st_.message


def make_correct(**params) -> Correct:
    """A control.correct node outside a graph: its params' defaults, then these."""
    from flowgraph.node import node_type_from_class

    defaults = {k: v.default for k, v in node_type_from_class(Correct).params.items() if k != "method"}
    node = Correct("fix", {**defaults, **params})
    node.setup()
    return node


actual_values = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.none(), st.floats(-50, 50))


@settings(max_examples=60)
@given(st.sampled_from(("integral", "learning")),
       st.lists(st.tuples(st.floats(-90, 90), st.floats(-90, 90), actual_values, actual_values,
                          st.floats(0.0, 0.5), st.floats(-3.0, 3.0), st.booleans()), min_size=1, max_size=60),
       st.floats(0.0, 20.0), st.floats(0.1, 40.0))
def test_correct_property_commands_are_finite_and_within_the_clamp(method, steps, max_correction, gain):
    """Whatever arrives as a measurement (NaN, inf, huge, none), the command is finite and within
    max_correction of the desired."""
    fix = make_correct(method=method, max_correction=max_correction, gain=gain, bins=16, q_cutoff=3.0)
    t, lap = 0.0, 0
    for desired_yaw, desired_pitch, ay, ap, dt, phase, hold in steps:
        t += dt
        if phase < -2.5:
            lap += 1
        out = fix.compute(desired_yaw, desired_pitch, ay, ap, t, lap, phase % 1.0, hold)
        assert math.isfinite(out["yaw"]) and math.isfinite(out["pitch"])
        assert abs(out["yaw"] - desired_yaw) <= max_correction + 1e-9
        assert abs(out["pitch"] - desired_pitch) <= max_correction + 1e-9
        assert np.all(np.isfinite(out["learned"]))


def test_laps_are_counted_by_the_phase_wrapping_when_lap_is_not_wired():
    """A still target of 1 deg, a plant moving 0.8 of the command a compute later, the lap input left at 0."""
    fix = make_correct(method="learning", bins=4, learning_gain=0.8)
    command = None
    for k in range(12):                                      # three laps of four samples
        actual = None if command is None else 0.8 * command
        out = fix.compute(1.0, 0.0, actual, 0.0, 0.1 * k, 0, (k % 4) / 4, False)
        command = out["yaw"]
    # lap 0 uncorrected: 1 - 0.8 = 0.2; then each lap (1 - L g) = 0.36 times the one before
    assert out["laps"] == 2 and out["lap_rms"] == pytest.approx([0.2, 0.072, 0.02592])
    assert out["correction_yaw"] == pytest.approx(0.16 + 0.8 * 0.072)
    assert out["rms_before"] == pytest.approx(0.2) and out["rms_after"] == pytest.approx(0.072)


def test_learning_table_and_q_filter_by_hand():
    tab = LearningTable(bins=4, gain=0.5, limit=10.0)
    tab.learn(0.125, np.array([4.0, 0.0]))          # half to bin 0, half to bin 1
    tab.end_lap(applied=True)
    # bins 0 and 1 saw the error 4; bins 2 and 3 none: their update is interpolated round the lap (also 4)
    assert tab.at(0.0).tolist() == [2.0, 0.0] and tab.at(0.6).tolist() == [2.0, 0.0]
    table = np.column_stack([np.ones(8), np.cos(2 * np.pi * np.arange(8) / 8 * 2)])
    out = q_filter(table, 2.0)                        # harmonic 2 at the cutoff: -3 dB
    assert np.allclose(out[:, 0], 1.0) and np.allclose(out[:, 1], table[:, 1] / math.sqrt(2))


# ---------------------------------------------------------------------------------- the real physics
PHYSICS = """
    nodes:
      spine: {type: tensegrity.spine, params: {n: 3, m: 3}}
      form: {type: formfinding.adaptive_force_density, params: {prestress: 1.0}, in: {structure: spine.structure}}
      robot: {type: kinematics.robot, params: {travel: [-0.05, 0.05], pretension: 0.01}, in: {structure: form.result}}
      clock: {type: core.timer}
      path: {type: trajectory.path, params: {shape: circle, amplitude: 8, period: 2.0, repeat: true},
             in: {time: clock.elapsed}}
      fix:
        type: control.correct
        params: FIX
        in: {desired_yaw: path.yaw, desired_pitch: path.pitch, time: clock.elapsed, lap: path.lap, phase: path.phase,
             actual_yaw: {from: fk.alpha, delay: 1, initial: 0.0}, actual_pitch: {from: fk.beta, delay: 1, initial: 0.0}}
      ik:
        type: kinematics.realtime_ik
        doc: the model's IK, for the winder radius the command path uses
        params: {max_tilt: 14.0, rings: 4, directions: 10, checks: 8, refine: "off", cache: false}
        in: {robot: robot.robot, alpha: fix.yaw, beta: fix.pitch}
      command: {type: actuator.winder, params: {radius: 0.010}, in: {dL: ik.dL}}
      plant:
        type: actuator.winder
        doc: the model error, real drums of 8 mm and not 10 mm, so each tendon moves 0.8 of what was asked
        params: {radius: 0.008, mode: to_length}
        in: {steps: command.steps}
      fk: {type: kinematics.forward, in: {robot: robot.robot, dL: plant.dL}}
      dev:
        type: trajectory.deviation
        params: {path: FIGURE}
        in: {time: clock.elapsed, desired_yaw: path.yaw, desired_pitch: path.pitch, actual_yaw: fk.alpha,
             actual_pitch: fk.beta, lap: path.lap, command_yaw: fix.yaw, command_pitch: fix.pitch}
    """


@pytest.mark.slow
@pytest.mark.parametrize("fix, least", [
    ("{method: learning, engage_lap: 1}", 50.0),            # 1.62 -> 0.012 deg: 131x
    ("{method: integral, engage_lap: 1}", 1.3),             # 1.62 -> 1.04 deg: 1.6x
])
def test_correction_on_the_physics_with_a_wrong_winder_radius(load, tmp_path, fix, least):
    g = load(PHYSICS.replace("FIX", fix).replace("FIGURE", str(tmp_path / "physics")))
    for _ in range(TICKS_PER_LAP * 6):
        g.tick(0.05)
    before, after = g.get("fix.rms_before"), g.get("fix.rms_after")
    assert 1.0 < before < 2.5                                 # 20 % short of an 8 deg circle, uncorrected
    assert before / after >= least, g.get("fix.report")
    assert g.get("fix.laps") == 6 and not g.get("fix.saturated")
    assert all(st_.state == "ok" for st_ in (g.status("fk"), g.status("ik"), g.status("dev")))
    g.close()
    assert png_size(tmp_path / "physics.png")[0] > 1000
