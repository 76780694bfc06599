"""control.adaptive_stiffness (nodes/control/stiffness.py) and control.force_plot (nodes/control/figures.py).

The numbers the tests hold the node to, with its defaults (50 Hz ticks):

* contact by distance or by tension mismatch switches the state on the 3rd consecutive contact
  tick (``enter_ticks``), back to free on the 25th consecutive free tick (``release_ticks``);
* a stale, nan or missing reading never switches, and a distance hovering at the threshold
  (+-10 mm, inside the 30 mm hysteresis) switches once, not at every crossing;
* the pretension command never changes faster than ``ramp`` (20 mm/s), whatever the time steps.
"""
from __future__ import annotations

import dataclasses
import math
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flowgraph_nodes.control.figures import contact_intervals, force_time_figure
from flowgraph_nodes.control.stiffness import relative_mismatch

DT = 0.02
MODEL = [0.266, 0.266, 0.266]          # the m = 3 spine at 10 mm pretension, free (physics, N)
PUSHED = [0.383, 0.201, 0.220]         # the same with 0.2 N sideways on the end plate


def yaml_value(v) -> str:
    if isinstance(v, float) and math.isinf(v):
        return ".inf" if v > 0 else "-.inf"
    return str(v) if isinstance(v, str) else repr(v)


def stiffness_graph(load, **params):
    body = ", ".join(f"{k}: {yaml_value(v)}" for k, v in params.items())
    return load(f"""
        nodes:
          s: {{type: control.adaptive_stiffness, params: {{{body}}}}}
        """)


def step(g, dt=DT, **inputs):
    for port, value in inputs.items():
        g.set(f"s.{port}", value)
    g.tick(dt)
    st = g.status("s")
    assert st.state == "ok", st.message
    return {k: g.get(f"s.{k}") for k in ("state", "pretension", "target", "reason", "switches", "ticks_since_switch",
                                         "contact", "mismatch")}


def png_size(path) -> tuple[int, int]:
    data = Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


# --------------------------------------------------------------------------
# switching
# --------------------------------------------------------------------------

def test_contact_by_distance_switches_on_the_third_tick_and_restores_on_the_25th_free_tick(load):
    g = stiffness_graph(load)
    for _ in range(10):
        out = step(g, distance=0.30)
    assert out["state"] == "free" and out["pretension"] == 0.045 and out["switches"] == 0
    states = [step(g, distance=0.08)["state"] for _ in range(5)]
    assert states == ["free", "free", "contact", "contact", "contact"]
    out = step(g, distance=0.08)
    assert out["reason"] == "distance" and out["target"] == 0.005 and out["contact"] and out["ticks_since_switch"] == 3
    states = [step(g, distance=0.30)["state"] for _ in range(26)]
    assert states.index("free") == 24                       # the 25th free tick
    out = step(g, distance=0.30)
    assert out["switches"] == 2 and out["reason"] == "" and out["target"] == 0.045


def test_out_of_range_is_free_and_brace_mode_stiffens_on_contact(load):
    g = stiffness_graph(load, mode="brace", enter_ticks=1, release_ticks=1)
    assert step(g, distance=0.0)["state"] == "free"          # 0: nothing in range
    out = step(g, distance=0.05)
    assert out["state"] == "contact" and out["target"] == 0.045
    assert step(g, distance=0.0)["state"] == "free"


def test_contact_by_tension_mismatch_switches_and_restores(load):
    g = stiffness_graph(load)
    for _ in range(5):
        out = step(g, distance=0.30, tensions_model=MODEL, tensions_measured=MODEL)
    assert out["state"] == "free" and out["mismatch"] == 0.0
    states = [step(g, distance=0.30, tensions_model=MODEL, tensions_measured=PUSHED)["state"] for _ in range(3)]
    assert states == ["free", "free", "contact"]
    out = step(g, distance=0.30, tensions_model=MODEL, tensions_measured=PUSHED)
    assert out["reason"] == "tension" and out["mismatch"] == pytest.approx(0.117 / 0.266)
    # still pushed but less: 0.2 > the release ratio 0.15, so still contact
    half = [0.32, 0.23, 0.25]
    assert relative_mismatch(np.array(half), np.array(MODEL), 0.1) > 0.15
    assert all(step(g, distance=0.30, tensions_model=MODEL, tensions_measured=half)["state"] == "contact"
               for _ in range(40))
    states = [step(g, distance=0.30, tensions_model=MODEL, tensions_measured=MODEL)["state"] for _ in range(25)]
    assert states.index("free") == 24


def test_either_kind_of_contact_holds_the_contact_state(load):
    """Free needs both kinds free: a touching end plate that the IR sensor reads as far (the Sharp's
    ambiguity below 10 cm) stays in contact by its tensions."""
    g = stiffness_graph(load, release_ticks=5)
    for _ in range(3):
        step(g, distance=0.05, tensions_model=MODEL, tensions_measured=MODEL)
    assert all(step(g, distance=0.40, tensions_model=MODEL, tensions_measured=PUSHED)["state"] == "contact"
               for _ in range(30))
    assert step(g)["reason"] == "tension"


# --------------------------------------------------------------------------
# stale and missing readings
# --------------------------------------------------------------------------

@pytest.mark.parametrize("inputs", [
    {"distance": 0.05, "stale": True},
    {"distance": math.nan},
    {"distance": -0.05},
    {"distance": 0.30, "stale": True, "tensions_model": MODEL, "tensions_measured": PUSHED},
    {"distance": math.nan, "tensions_model": MODEL, "tensions_measured": [0.383, math.nan, 0.22]},
    {"distance": math.nan, "tensions_model": [math.nan, 0.266, 0.266], "tensions_measured": PUSHED},
    {"distance": math.nan, "tensions_model": MODEL},                  # nothing measured
])
def test_stale_or_missing_readings_never_switch(load, inputs):
    g = stiffness_graph(load, enter_ticks=1)
    outs = [step(g, **inputs) for _ in range(50)]
    assert all(o["state"] == "free" and o["switches"] == 0 and o["pretension"] == 0.045 for o in outs)


def test_a_stale_reading_breaks_a_run_of_contact_ticks_and_cannot_release_either(load):
    g = stiffness_graph(load, release_ticks=3)
    for k in range(60):                        # contact, contact, stale, ...: never 3 in a row
        out = step(g, distance=0.05, stale=(k % 3 == 2))
        assert out["state"] == "free"
    for _ in range(3):
        out = step(g, distance=0.05, stale=False)
    assert out["state"] == "contact"
    for _ in range(60):                        # in contact, stale readings (even of far distances) release nothing
        out = step(g, distance=0.50, stale=True)
    assert out["state"] == "contact" and out["switches"] == 1


def test_a_distance_hovering_at_the_threshold_does_not_chatter(load):
    rng = np.random.default_rng(4)
    hover = 0.12 + rng.uniform(-0.01, 0.01, 600)        # +-10 mm about contact_distance, below release_distance
    g = stiffness_graph(load)
    outs = [step(g, distance=float(d)) for d in hover]
    assert outs[-1]["switches"] == 1 and outs[-1]["state"] == "contact"
    # the same readings without hysteresis or debouncing switch at nearly every crossing
    bare = stiffness_graph(load, release_distance=0.12, enter_ticks=1, release_ticks=1)
    assert [step(bare, distance=float(d)) for d in hover][-1]["switches"] > 100


# --------------------------------------------------------------------------
# the ramp
# --------------------------------------------------------------------------

@pytest.mark.parametrize("with_time", [True, False])
def test_the_ramp_bounds_the_pretension_rate(load, with_time):
    rng = np.random.default_rng(1)
    g = stiffness_graph(load, enter_ticks=1, release_ticks=1)
    t, prev, reached = 0.0, None, set()
    for k in range(800):
        dt = float(rng.choice([0.0, 0.005, 0.02, 0.1, 0.5]))
        t += dt
        contact = (k // 60) % 2 == 1
        out = step(g, dt=dt, distance=0.05 if contact else 0.3, **({"time": t} if with_time else {}))
        p = out["pretension"]
        assert 0.005 <= p <= 0.045
        if prev is not None:
            assert abs(p - prev) <= 0.02 * dt + 1e-12, (k, p, prev, dt)
        prev = p
        if p in (0.005, 0.045):
            reached.add(p)
    assert reached == {0.005, 0.045}                  # and it does get there


def test_a_time_that_jumps_back_or_is_nan_does_not_make_a_jump(load):
    g = stiffness_graph(load, enter_ticks=1)
    step(g, distance=0.3, time=100.0)
    out = step(g, distance=0.05, time=100.02)          # contact: ramp down
    assert out["pretension"] == pytest.approx(0.045 - 0.02 * 0.02)
    for t in (5.0, math.nan, math.inf, -1e308, 1e308):
        before = out["pretension"]
        out = step(g, dt=0.02, distance=0.05, time=t)
        assert abs(out["pretension"] - before) <= 0.02 * 0.02 + 1e-12


# --------------------------------------------------------------------------
# the physics: how big a push the default tension_ratio sees
# --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def spine_robot():
    import flowgraph
    g = flowgraph.load({"flowgraph": 1, "nodes": {
        "spine": {"type": "tensegrity.spine", "params": {"n": 3, "m": 3}},
        "form": {"type": "formfinding.adaptive_force_density", "params": {"prestress": 1.0},
                 "in": {"structure": "spine.structure"}},
        "robot": {"type": "kinematics.robot", "params": {"travel": [-0.05, 0.05], "pretension": 0.01},
                  "in": {"structure": "form.result"}}}})
    g.solve()
    return g.get("robot.robot")


@pytest.mark.slow
def test_a_sideways_push_on_the_end_plate_is_a_tension_mismatch_the_default_ratio_sees(spine_robot):
    """The measured tensions of the spine pushed sideways (a physics solve with a load on the end plate)
    against the free model's, at the tendon command of 10 mm pretension: 0.2 N is contact, 0.02 N not."""
    from flowgraph_nodes.robot.equilibrium import RobotSolver
    from flowgraph_nodes.solver.goals.load import Load

    robot = spine_robot
    command = np.full(3, -0.01)
    model = RobotSolver(robot).solve(command).tendon_tensions
    ratios = {}
    for push in (0.02, 0.2):
        force = np.zeros((len(robot.end_plate), 3))
        force[:, 0] = -push / len(robot.end_plate)
        pushed = dataclasses.replace(robot, goals=robot.goals + (Load(robot.end_plate, force),))
        measured = RobotSolver(pushed).solve(command).tendon_tensions
        ratios[push] = relative_mismatch(measured, model, 0.1)
    assert ratios[0.02] < 0.15 < 0.25 < ratios[0.2]


# --------------------------------------------------------------------------
# bad input: an error naming the port, or a finite command
# --------------------------------------------------------------------------

PORTS = ("distance", "stale", "tensions_model", "tensions_measured", "time")
numbers = st.floats(allow_nan=True, allow_infinity=True) | st.integers(-10 ** 400, 10 ** 400) | st.none()
vectors = st.none() | st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=4)
junk = st.text(max_size=5) | st.dictionaries(st.text(max_size=2), st.integers(), max_size=2) | \
    st.lists(st.text(max_size=2), min_size=1, max_size=3)


def wired_graph():
    """The node's inputs wired from core.value nodes: what arrives is not coerced by the port types."""
    import flowgraph
    nodes = {f"v_{p}": {"type": "core.value", "params": {"value": None}} for p in PORTS}
    nodes["s"] = {"type": "control.adaptive_stiffness", "in": {p: f"v_{p}.value" for p in PORTS}}
    return flowgraph.load({"flowgraph": 1, "nodes": nodes})


@given(st.lists(st.fixed_dictionaries({"distance": numbers, "stale": st.booleans() | numbers,
                                       "tensions_model": vectors, "tensions_measured": vectors, "time": numbers,
                                       "dt": st.sampled_from([0.0, 0.02, 1.0, math.inf, math.nan])}),
                min_size=1, max_size=12),
       st.lists(st.tuples(st.sampled_from(PORTS), junk), max_size=2))
def test_arbitrary_readings_never_raise_except_naming_a_port_and_never_give_a_non_finite_command(ticks, bad):
    g = wired_graph()
    try:
        for k, tick in enumerate(ticks):
            wrong = dict(bad) if k == len(ticks) - 1 else {}
            for port in PORTS:
                g.set(f"v_{port}.value", wrong.get(port, tick[port]))
            g.tick(tick["dt"])
            st_ = g.status("s")
            model, measured = tick["tensions_model"], tick["tensions_measured"]
            sizes_differ = bool(model) and bool(measured) and len(model) != len(measured)
            if st_.state == "error":
                named = [p for p in PORTS if f"input '{p}'" in st_.message]
                assert named, st_.message
                assert named[0] in wrong or (named[0] == "tensions_measured" and sizes_differ), st_.message
                continue
            assert st_.state == "ok" and not wrong and not sizes_differ, st_.message
            p = g.get("s.pretension")
            assert math.isfinite(p) and 0.005 <= p <= 0.045
            assert g.get("s.state") in ("free", "contact")
    finally:
        g.close()


@pytest.mark.parametrize("params, message", [
    ({"release_distance": 0.05}, "param 'release_distance'"),
    ({"ramp": 0.0}, "param 'ramp'"),
    ({"tension_release": 0.5}, "param 'tension_release'"),
    ({"enter_ticks": 0}, "param 'enter_ticks'"),
    ({"high": math.inf}, "param 'high'"),
])
def test_bad_params_are_errors_naming_the_param(load, params, message):
    g = stiffness_graph(load, **params)
    g.tick(DT)
    assert g.status("s").state == "error" and message in g.status("s").message


# --------------------------------------------------------------------------
# the force-over-time figure
# --------------------------------------------------------------------------

def scenario(load, tmp_path, seconds=10.0, every=2.0, extra=""):
    """An obstacle approaches, touches (the measured tensions rise), holds, and leaves; the
    history goes to control.force_plot."""
    g = load(f"""
        nodes:
          s: {{type: control.adaptive_stiffness}}
          plot:
            type: control.force_plot
            params: {{path: {str(tmp_path / "force_time")!r}, every: {every}{extra}}}
            in: {{history: s.history}}
        """)
    n = int(seconds / DT)
    for k in range(n):
        t = k * DT
        pre = g.get("s.pretension") if k else 0.045
        free = 0.10 + 5.5 * pre                               # a free tension per tendon, N (rises with pretension)
        model = free * np.array([1.06, 0.97, 0.97])           # bent a little toward tendon 1
        push = max(0.0, min(1.0, (t - 3.0) / 0.5)) * (1.0 - max(0.0, min(1.0, (t - 6.5) / 0.5)))
        measured = model + push * np.array([0.35, -0.12, -0.08]) + 0.004 * np.sin([7 * t, 9 * t, 11 * t])
        if t < 6.5:
            distance = 0.30 - 0.22 * max(0.0, min(1.0, (t - 2.0) / 1.2))
        else:
            distance = 0.08 + 0.2 * min(1.0, (t - 6.5) / 1.5)
        for port, v in (("distance", distance), ("tensions_model", model), ("tensions_measured", measured),
                        ("time", t)):
            g.set(f"s.{port}", v)
        g.tick(DT)
    return g


def test_force_plot_writes_at_first_then_every_few_seconds_of_ticks_and_at_close(load, tmp_path, monkeypatch):
    from flowgraph_nodes.control import figures

    written = []
    monkeypatch.setattr(figures, "force_time_figure", lambda history, labels, title: history)
    monkeypatch.setattr(figures, "save_figure",
                        lambda fig, path, formats: written.append(fig["time"][-1]) or [str(path)])
    g = scenario(load, tmp_path, seconds=10.0, every=2.0)
    assert g.status("plot").state == "ok", g.status("plot").message
    assert written == pytest.approx([0.0, 2.0, 4.0, 6.0, 8.0])      # 500 ticks, 5 writes: not every tick
    g.close()
    assert written[-1] == pytest.approx(9.98) and len(written) == 6   # and the whole history at close


@pytest.mark.slow      # renders a figure (matplotlib): a second; CI runs it
def test_force_plot_png_shows_the_touch_and_release(load, tmp_path):
    g = scenario(load, tmp_path, seconds=10.0, every=100.0)
    s = g.scheduler.instances[g.scheduler.position["s"]]
    assert s._switches == 2                                   # touched and released once
    history = g.get("s.history")
    on = history["time"][history["contact"]]
    assert 2.9 < on[0] < 3.3 and 6.5 < on[-1] < 8.0
    g.close()
    assert g.status("plot").state == "ok", g.status("plot").message
    path = tmp_path / "force_time.png"
    assert path.stat().st_size > 10_000
    assert png_size(path) == (900, 624)


@pytest.mark.slow
def test_force_plot_in_the_background_never_holds_up_a_tick_and_writes_the_last_history(load, tmp_path):
    import time

    from flowgraph_nodes.plot.background import ProcessWriter

    start = time.perf_counter()
    g = scenario(load, tmp_path, seconds=4.0, every=1.0, extra=", background: true")
    assert time.perf_counter() - start < 3.0          # 200 ticks; 4 drawings in the tick would take longer
    node = g.scheduler.instances[g.scheduler.position["plot"]]
    assert isinstance(node._out._writer, ProcessWriter)
    g.close()
    assert g.status("plot").state == "ok", g.status("plot").message
    assert png_size(tmp_path / "force_time.png") == (900, 624)
    assert node._out.writes >= 1 and node._out.files == [str(tmp_path / "force_time.png")]


def test_force_time_figure_shades_each_contact_and_puts_the_pretension_on_a_second_axis():
    t = np.arange(0, 4, 0.5)
    contact = np.array([0, 1, 1, 0, 0, 1, 0, 0], bool)
    history = {"time": t, "contact": contact, "pretension": np.full(t.size, 0.045), "target": np.full(t.size, 0.045),
               "tensions_model": np.ones((t.size, 3)), "tensions_measured": np.full((t.size, 3), np.nan),
               "distance": np.full(t.size, np.nan)}
    fig = force_time_figure(history, ["A", "B", "C"])
    ax, twin = fig.axes
    assert [line.get_label() for line in ax.lines] == ["A model", "B model", "C model"]   # no measured: none drawn
    assert len(ax.patches) == 2 and twin.get_ylabel() == "pretension (mm)"
    assert contact_intervals(t, contact) == [(0.5, 1.5), (2.5, 3.0)]


def test_force_plot_history_of_the_wrong_shape_is_an_error_naming_the_port(load, tmp_path):
    g = load(f"""
        nodes:
          plot:
            type: control.force_plot
            params: {{path: {str(tmp_path / "f")!r}, history: {{time: [0, 1], contact: [true]}}}}
        """)
    g.solve()
    st_ = g.status("plot")
    assert st_.state == "error" and "input 'history'" in st_.message
