"""The tendon winder (nodes/actuator.py): Winder and the node actuator.winder.

Ground truth by hand: a drum of radius 10 mm on a 200-step motor at 16 microsteps has 3200 steps
per turn, and one turn winds 2 pi r = 62.83 mm, so a step is 19.635 um.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import flowgraph
from flowgraph import GraphValidationError
from flowgraph_nodes.robot.actuator import Winder

R = 0.01
STEP = 2 * math.pi * R / 3200


@pytest.fixture
def w():
    return Winder()


def test_one_revolution(w):
    assert w.steps_per_turn == 3200
    assert w.resolution == pytest.approx(STEP, rel=1e-15)
    wide = Winder(travel=(-1.0, 1.0))
    steps, clamped = wide.to_steps(2 * math.pi * R)
    assert int(steps) == 3200 and not clamped
    assert wide.to_length(3200) == pytest.approx(2 * math.pi * R, rel=1e-15)
    assert wide.angle(wide.to_length(3200)) == pytest.approx(2 * math.pi, rel=1e-15)


def test_theta_is_dL_over_r(w):
    dL = np.array([0.003, -0.0125, 0.0])
    np.testing.assert_allclose(w.angle(dL), dL / R, rtol=1e-15)
    assert Winder(radius=0.02).angle(0.02) == pytest.approx(1.0)


def test_sign_convention_positive_dL_is_positive_steps(w):
    steps, _ = w.to_steps([0.001, -0.001])
    assert steps.tolist() == [51, -51]          # 1 mm / 19.635 um = 50.93


def test_dL_to_steps_to_dL_within_half_a_step(w):
    dL = np.random.default_rng(0).uniform(-0.05, 0.05, (500, 3))
    steps, clamped = w.to_steps(dL)
    assert steps.dtype == np.int64 and steps.shape == (500, 3) and not clamped.any()
    assert np.max(np.abs(w.to_length(steps) - dL)) <= STEP / 2 * (1 + 1e-9)


def test_steps_to_dL_to_steps_is_exact(w):
    steps = np.arange(-2546, 2547)
    back, clamped = w.to_steps(w.to_length(steps))
    np.testing.assert_array_equal(back, steps)
    assert not clamped.any()


def test_clamping_at_the_limits(w):
    steps, clamped = w.to_steps([0.06, -0.07, 0.05, -0.05, 0.049])
    assert clamped.tolist() == [True, True, False, False, False]
    top = math.floor(0.05 / STEP)                 # 2546 steps = 49.99 mm: the last step inside travel
    assert steps.tolist()[:4] == [top, -top, top, -top]
    assert np.all(np.abs(w.to_length(steps)) <= 0.05)


def test_a_limit_on_a_whole_step_is_reachable():
    w = Winder(travel=(-100 * STEP, 100 * STEP))
    assert w.step_range == (-100, 100)
    assert w.to_steps(100 * STEP)[0] == 100


@pytest.mark.parametrize("kwargs, name", [
    ({"radius": 0.0}, "radius"), ({"radius": -0.01}, "radius"), ({"radius": math.nan}, "radius"),
    ({"steps_per_rev": 0}, "steps_per_rev"), ({"microsteps": 0}, "microsteps"), ({"microsteps": 1.5}, "microsteps"),
    ({"travel": (0.05, -0.05)}, "travel"), ({"travel": (0.0, 0.0)}, "travel"), ({"travel": (1.0,)}, "travel"),
])
def test_bad_parameters_are_rejected(kwargs, name):
    with pytest.raises(ValueError, match=name):
        Winder(**kwargs)


def test_non_finite_dL_is_an_error(w):
    with pytest.raises(ValueError, match="finite"):
        w.to_steps([0.0, math.nan, 0.0])


# ------------------------------------------------------------------------------------ the node
def test_node_round_trip_in_a_graph(load):
    g = load("""
        nodes:
          dl: {type: core.value, params: {value: [0.001, -0.002, 0.0]}}
          to: {type: actuator.winder, in: {dL: dl.value}}
          back: {type: actuator.winder, params: {mode: to_length}, in: {steps: to.steps}}
        """)
    g.solve()
    assert g.status("to").state == "ok" and g.status("to").warnings == []
    assert g.get("to.steps").tolist() == [51, -102, 0]
    np.testing.assert_allclose(g.get("to.dL_actual"), np.array([51, -102, 0]) * STEP, rtol=1e-15)
    np.testing.assert_allclose(g.get("to.theta"), g.get("to.dL_actual") / R, rtol=1e-15)
    assert g.get("to.clamped").tolist() == [False, False, False]
    np.testing.assert_allclose(g.get("back.dL"), g.get("to.dL_actual"), rtol=1e-15)
    np.testing.assert_allclose(g.get("back.theta"), g.get("back.dL") / R, rtol=1e-15)


def test_node_clamps_with_a_warning_per_tendon(load):
    g = load("""
        nodes:
          to: {type: actuator.winder, params: {dL: [0.0, 0.08, -0.06], travel: [-0.05, 0.05]}}
        """)
    g.solve()
    st = g.status("to")
    assert st.state == "ok"
    assert g.get("to.clamped").tolist() == [False, True, True]
    assert len(st.warnings) == 2
    assert "tendon 1" in st.warnings[0] and "0.08" in st.warnings[0] and "max 0.05" in st.warnings[0]
    assert "tendon 2" in st.warnings[1] and "-0.06" in st.warnings[1] and "min -0.05" in st.warnings[1]
    assert np.all(np.abs(g.get("to.dL_actual")) <= 0.05)


def test_node_error_mode_names_tendon_value_and_limit(load):
    g = load("""
        nodes:
          to: {type: actuator.winder, params: {dL: [0.0, 0.0, 0.07], on_limit: error}}
          after: {type: core.expression, params: {expr: "s * 2"}, in: {s: to.steps}}
        """)
    g.solve()
    st = g.status("to")
    assert st.state == "error" and st.message.startswith("ValueError: ")
    assert "tendon 2" in st.message and "0.07" in st.message and "max 0.05" in st.message
    assert g.status("after").state == "skipped"


@pytest.mark.parametrize("params, name", [
    ("{radius: 0}", "radius"), ("{steps_per_rev: 0}", "steps_per_rev"), ("{microsteps: -2}", "microsteps"),
    ("{travel: [0.05, -0.05]}", "travel"), ("{travel: [0.05]}", "travel"),
])
def test_node_bad_params_are_node_errors_naming_the_param(load, params, name):
    g = load(f"""
        nodes:
          to: {{type: actuator.winder, params: {params}}}
        """)
    g.solve()
    st = g.status("to")
    assert st.state == "error" and name in st.message


def test_node_bad_choices_are_load_errors():
    with pytest.raises(GraphValidationError, match="on_limit"):
        flowgraph.load("flowgraph: 1\nnodes:\n  w: {type: actuator.winder, params: {on_limit: ignore}}\n")
    with pytest.raises(GraphValidationError, match="steps"):     # to_steps has no input 'steps'
        flowgraph.load("flowgraph: 1\nnodes:\n  w: {type: actuator.winder, params: {steps: [1, 2, 3]}}\n")


def test_node_to_length_refuses_fractional_steps(load):
    g = load("""
        nodes:
          back: {type: actuator.winder, params: {mode: to_length, steps: [1.5, 0, 0]}}
        """)
    g.solve()
    assert g.status("back").state == "error" and "whole step" in g.status("back").message
