"""control.thermal_plot (nodes/control/thermal_plot.py): the thermal tracking figure.

A synthetic run (a scan, an approach, then a dither about a warm spot, 50 Hz ticks) drives the
node.  What the tests hold it to: a real PNG at close; a reading without a finite temperature, yaw
or pitch is not a sample (a missing off-axis angle is a gap, not a skip); a wrong kind of value is
an error naming its port; the image is written at the first sample, then at most once every
``every`` seconds of time, and at close.
"""
from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np
import pytest

from flowgraph_nodes.control.thermal_plot import mode_intervals, thermal_figure

DT = 0.02
PORTS = ("time", "yaw", "pitch", "temperature", "mode", "off_axis")


def png_size(path) -> tuple[int, int]:
    data = Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def synthetic(k: int) -> dict:
    """The k-th reading of a run: scan (0-4 s) out from the middle, approach (4-5 s), then track a spot at (12, 8)."""
    t = k * DT
    if t < 4.0:
        mode, yaw, pitch = "scan", 5 * t * math.cos(2 * t), 5 * t * math.sin(2 * t)
    elif t < 5.0:
        mode, yaw, pitch = "approach", 12.0 * (t - 4.0), 8.0 * (t - 4.0)
    else:
        mode = "track"
        yaw, pitch = 12.0 + 4 * math.cos(2 * math.pi * t), 8.0 + 4 * math.sin(2 * math.pi * t)
    off = math.hypot(yaw - 12.0, pitch - 8.0)
    temperature = 22.0 + 8.0 * math.exp(-off ** 2 / 800.0) + 0.05 * math.sin(37 * t)
    return {"time": t, "yaw": yaw, "pitch": pitch, "temperature": temperature, "mode": mode, "off_axis": off}


def plot_graph(load, tmp_path, **params):
    """The node with its inputs wired from core.value nodes (what arrives is not coerced by the port types)."""
    nodes = {f"v_{p}": {"type": "core.value", "params": {"value": None}} for p in PORTS}
    nodes["plot"] = {"type": "control.thermal_plot", "in": {p: f"v_{p}.value" for p in PORTS},
                     "params": {"path": str(tmp_path / "thermal"), **params}}
    return load({"flowgraph": 1, "nodes": nodes})


def feed(g, readings):
    for r in readings:
        for port, value in r.items():
            g.set(f"v_{port}.value", value)
        g.tick(DT)
        st_ = g.status("plot")
        assert st_.state == "ok", st_.message


def node_of(g):
    return g.scheduler.instances[g.scheduler.position["plot"]]


@pytest.fixture
def drawn(monkeypatch):
    """No drawing: the series each write would draw, in order."""
    from flowgraph_nodes.control import thermal_plot

    series = []
    monkeypatch.setattr(thermal_plot, "thermal_figure", lambda s, title, window: s)
    monkeypatch.setattr(thermal_plot, "save_figure", lambda s, path, formats: series.append(s) or [f"{path}.png"])
    return series


# --------------------------------------------------------------------------
# the image
# --------------------------------------------------------------------------

@pytest.mark.slow      # renders a figure (matplotlib): a second; CI runs it
def test_a_synthetic_run_gives_a_png_at_close(load, tmp_path, monkeypatch, drawn):
    g = plot_graph(load, tmp_path, every=100.0)
    feed(g, [synthetic(k) for k in range(400)])          # 8 s: written at the first sample only (not drawn here)
    assert g.get("plot.writes") == 1 and len(drawn) == 1
    monkeypatch.undo()                                   # the write at close is a real drawing, of the whole run
    g.close()
    assert g.status("plot").state == "ok", g.status("plot").message
    path = tmp_path / "thermal.png"
    assert node_of(g)._out.files == [str(path)] and node_of(g)._out.writes == 2
    assert path.stat().st_size > 20_000
    assert png_size(path) == (1440, 744)


def test_the_figure_marks_the_warmest_reading_and_the_tracked_centre_and_names_the_modes():
    rows = [synthetic(k) for k in range(400)]
    series = {p: [r[p] for r in rows] for p in PORTS}
    fig = thermal_figure(series, window=1.0)
    ax_map, ax_t, ax_o = fig.axes[:3]
    labels = [line.get_label() for line in ax_map.lines]
    assert labels[0] == "path reached"
    assert labels[1].startswith("warmest reading: 30.0") and labels[2].startswith("tracked centre")
    centre = ax_map.lines[2].get_xydata()[0]
    assert np.allclose(centre, (12.0, 8.0), atol=0.5)      # the dither's centre: a whole period averaged
    assert ax_t.get_ylabel() == "temperature (°C)" and ax_o.get_ylabel() == "off axis (deg)"
    assert "mean over the final 1 s: 4.00 deg" in ax_o.get_title()
    assert [t.get_text() for t in fig.legends[1].get_texts()] == ["scan", "approach", "track"]
    assert len(ax_t.patches) == 3                           # one band per run of a mode


def test_without_an_off_axis_angle_there_is_no_lower_panel_and_empty_series_draw():
    rows = [synthetic(k) for k in range(50)]
    series = {p: [r[p] for r in rows] for p in PORTS if p != "off_axis"}
    assert [ax.get_ylabel() for ax in thermal_figure(series).axes] == ["pitch beta (deg)", "temperature (°C)",
                                                                      "temperature (°C)"]
    empty = thermal_figure({"time": [], "yaw": [], "pitch": [], "temperature": [], "mode": []})
    assert len(empty.axes) == 2 and not empty.legends
    with pytest.raises(ValueError, match="series\\['yaw'\\]"):
        thermal_figure({"time": [0, 1], "yaw": [1.0]})


def test_mode_intervals_run_until_the_next_mode():
    assert mode_intervals([0, 1, 2, 3], ["scan", "track", "lost", "scan"]) == [
        ("scan", 0.0, 1.0), ("track", 1.0, 2.0), ("lost", 2.0, 3.0), ("scan", 3.0, 3.0)]


# --------------------------------------------------------------------------
# samples
# --------------------------------------------------------------------------

@pytest.mark.parametrize("bad", [
    {"temperature": math.nan}, {"temperature": None}, {"temperature": math.inf}, {"temperature": -300.0},
    {"yaw": math.nan}, {"pitch": None}, {"pitch": -math.inf}, {"yaw": [math.nan]},
])
def test_non_finite_readings_are_skipped(load, tmp_path, drawn, bad):
    g = plot_graph(load, tmp_path, every=100.0)
    readings = [synthetic(k) for k in range(100)]
    for k in range(10, 100, 3):
        readings[k] = {**readings[k], **bad}
    feed(g, readings)
    g.close()
    series = drawn[-1]
    assert len(series["time"]) == 100 - 30
    for name in ("time", "yaw", "pitch", "temperature"):
        assert np.all(np.isfinite(series[name])), name
    assert series["mode"][:3] == ["scan"] * 3


def test_a_missing_off_axis_angle_is_a_gap_and_a_missing_mode_is_blank(load, tmp_path, drawn):
    g = plot_graph(load, tmp_path, every=100.0)
    readings = [synthetic(k) for k in range(20)]
    readings[5] = {**readings[5], "off_axis": None, "mode": None}
    readings[6] = {**readings[6], "off_axis": math.nan}
    feed(g, readings)
    g.close()
    off = drawn[-1]["off_axis"]
    assert len(off) == 20 and np.isnan(off[5]) and np.isnan(off[6]) and np.isfinite(off[7])
    assert drawn[-1]["mode"][5] == ""


def test_only_the_newest_max_samples_are_kept(load, tmp_path, drawn):
    g = plot_graph(load, tmp_path, every=100.0, max_samples=50)
    feed(g, [synthetic(k) for k in range(120)])
    g.close()
    assert len(drawn[-1]["time"]) == 50 and drawn[-1]["time"][0] == pytest.approx(70 * DT)


# --------------------------------------------------------------------------
# bad input: an error naming the port
# --------------------------------------------------------------------------

@pytest.mark.parametrize("port, value", [
    ("mode", 3), ("mode", ["scan", "track"]), ("mode", True), ("temperature", "hot"), ("temperature", [1.0, 2.0]),
    ("yaw", {"a": 1}), ("pitch", True), ("time", "now"), ("off_axis", "far"),
])
def test_a_wrong_kind_of_input_is_an_error_naming_the_port(load, tmp_path, drawn, port, value):
    g = plot_graph(load, tmp_path, every=100.0)
    good = synthetic(0)
    feed(g, [good])
    g.set(f"v_{port}.value", value)
    g.tick(DT)
    st_ = g.status("plot")
    assert st_.state == "error" and f"input '{port}'" in st_.message, st_.message
    feed(g, [synthetic(1)])                              # and it recovers
    g.close()


@pytest.mark.parametrize("params, message", [
    ({"every": -1.0}, "param 'every'"), ({"window": 0.0}, "param 'window'"),
    ({"max_samples": 0}, "param 'max_samples'"), ({"formats": ["nope"]}, "unknown image format"),
])
def test_bad_params_are_errors(load, tmp_path, params, message):
    g = plot_graph(load, tmp_path, **params)
    g.tick(DT)
    assert g.status("plot").state == "error" and message in g.status("plot").message


# --------------------------------------------------------------------------
# when it writes
# --------------------------------------------------------------------------

@pytest.mark.parametrize("with_time", [True, False])
def test_every_limits_the_rewrites_to_the_first_sample_every_few_seconds_and_close(load, tmp_path, drawn,
                                                                                     with_time):
    g = plot_graph(load, tmp_path, every=2.0)
    readings = [synthetic(k) for k in range(500)]             # 10 s
    if not with_time:
        readings = [{p: v for p, v in r.items() if p != "time"} for r in readings]
    feed(g, readings)
    assert [s["time"][-1] for s in drawn] == pytest.approx([0.0, 2.0, 4.0, 6.0, 8.0])   # not every tick
    assert g.get("plot.writes") == 5
    g.close()
    assert len(drawn) == 6 and drawn[-1]["time"][-1] == pytest.approx(9.98) and len(drawn[-1]["time"]) == 500


def test_time_from_the_input_rules_the_rewrites(load, tmp_path, drawn):
    """A time input running 10x faster than the ticks: a write every 0.2 s of ticks."""
    g = plot_graph(load, tmp_path, every=2.0)
    feed(g, [{**synthetic(k), "time": 10 * k * DT} for k in range(100)])
    assert [s["time"][-1] for s in drawn] == pytest.approx([0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0, 16.0, 18.0])
    g.close()


def test_a_sample_waiting_is_written_once_the_inputs_stop_changing_for_every_seconds(load, tmp_path, drawn):
    g = plot_graph(load, tmp_path, every=1.0)
    feed(g, [synthetic(k) for k in range(30)])                # written at 0 s; 0.58 s waiting
    assert len(drawn) == 1
    for _ in range(60):                                       # 1.2 s of ticks with the same inputs
        g.tick(DT)
    assert len(drawn) == 2 and len(drawn[-1]["time"]) == 30   # the waiting samples, no repeated one
    for _ in range(100):
        g.tick(DT)
    assert len(drawn) == 2                                    # nothing new: no rewrite
    g.close()
    assert len(drawn) == 2


def test_nothing_is_written_without_a_sample(load, tmp_path, drawn):
    g = plot_graph(load, tmp_path)
    feed(g, [{**synthetic(k), "temperature": math.nan} for k in range(10)])
    g.close()
    assert drawn == [] and g.get("plot.writes") == 0 and g.get("plot.files") == [str(tmp_path / "thermal.png")]


@pytest.mark.slow
def test_in_the_background_the_last_run_is_written_at_close(load, tmp_path):
    from flowgraph_nodes.plot.background import ProcessWriter

    g = plot_graph(load, tmp_path, every=1.0, background=True)
    feed(g, [synthetic(k) for k in range(200)])
    node = node_of(g)
    assert isinstance(node._out._writer, ProcessWriter)
    g.close()
    assert g.status("plot").state == "ok", g.status("plot").message
    assert png_size(tmp_path / "thermal.png") == (1440, 744)
    assert node._out.writes >= 2 and node._out.files == [str(tmp_path / "thermal.png")]
