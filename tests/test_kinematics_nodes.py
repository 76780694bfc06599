"""The physics-based kinematics and analysis nodes in graphs: what they compute is checked against the
model run directly (flowgraph_nodes.robot.equilibrium and .ik) and against the definitions (theta = dL / r,
steps per revolution); bad input stays on the node and names the port."""
from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np
import pytest

import flowgraph
from flowgraph.progress import Progress
from flowgraph_nodes.robot.equilibrium import RobotSolver
from flowgraph_nodes.robot.ik import inverse
from flowgraph_nodes.robot.model import TendonRobot
from flowgraph_nodes.structure.formfinding import adaptive_force_density
from flowgraph_nodes.structure.tensegrity import spine

HEAD = """
flowgraph: 1
nodes:
  spine: {type: tensegrity.spine, params: {n: 3, m: 3}}
  form: {type: formfinding.adaptive_force_density, params: {prestress: 1.0}, in: {structure: spine.structure}}
  robot:
    type: kinematics.robot
    params: {pretension: 0.005, travel: [-0.03, 0.03]}
    in: {structure: form.result}
"""


def run(text: str, tmp_path: Path | None = None, ticks: int = 1):
    if tmp_path is not None:
        p = tmp_path / "g.yaml"
        p.write_text(text)
        g = flowgraph.load(p)
    else:
        g = flowgraph.load(text)
    g.run(ticks=ticks)
    return g


@pytest.fixture(scope="module")
def model():
    st = adaptive_force_density(spine(3, 3), prestress=1.0).structure
    return TendonRobot.build(st, pretension=0.005, travel=(-0.03, 0.03))


def test_ik_target_to_steps_and_back(model):
    target = [0.008, 0.003, 0.085]
    g = run(HEAD + f"""
  ik: {{type: kinematics.simulated_ik, params: {{position_tolerance: 1.0e-6}}, in: {{robot: robot.robot, target: t.value}}}}
  t: {{type: core.value, params: {{value: {target}}}}}
  winder:
    type: actuator.winder
    params: {{radius: 0.01, steps_per_rev: 200, microsteps: 16, travel: [-0.03, 0.03]}}
    in: {{dL: ik.dL}}
  fwd: {{type: kinematics.forward, in: {{robot: robot.robot, dL: ik.dL}}}}
outputs: {{dL: ik.dL, ok: ik.reachable, err: ik.error, theta: winder.theta, steps: winder.steps, p: fwd.position,
          actual: winder.dL_actual}}
""")
    assert g.problems == {}
    out = g.outputs
    assert out["ok"] and out["err"] <= 1e-6
    dL = np.asarray(out["dL"])
    np.testing.assert_array_equal(out["steps"], np.round(dL / (2 * math.pi * 0.01) * 3200).astype(int))
    # theta = dL / r of what the steps realise, within half a step of the command
    np.testing.assert_allclose(out["theta"], np.asarray(out["steps"]) * 2 * math.pi / 3200, rtol=1e-12)
    np.testing.assert_allclose(out["actual"], np.asarray(out["theta"]) * 0.01, rtol=1e-12)
    assert np.abs(np.asarray(out["actual"]) - dL).max() <= 0.5 * 2 * math.pi * 0.01 / 3200 + 1e-15
    # kinematics.forward of the command, and the model run directly, put the end plate on the target
    np.testing.assert_allclose(out["p"], target, atol=1e-6)
    np.testing.assert_allclose(RobotSolver(model).solve(dL).pose.position, target, atol=1e-6)


def test_ik_warm_starts_tick_to_tick(model):
    g = run(HEAD + """
  clock: {type: core.timer}
  a: {type: core.expression, params: {expr: "10 * cos(n / 5)"}, in: {n: clock.ticks}}
  b: {type: core.expression, params: {expr: "10 * sin(n / 5)"}, in: {n: clock.ticks}}
  ik: {type: kinematics.simulated_ik, in: {robot: robot.robot, alpha: a.result, beta: b.result}}
outputs: {ok: ik.reachable, solves: ik.solves, alpha: ik.alpha, beta: ik.beta, a: a.result, b: b.result, dL: ik.dL}
""", ticks=1)
    solves, cold = [], []
    for _ in range(8):
        g.run(ticks=1)
        o = g.outputs
        assert o["ok"]
        assert o["alpha"] == pytest.approx(o["a"], abs=0.1) and o["beta"] == pytest.approx(o["b"], abs=0.1)
        assert np.mean(o["dL"]) == pytest.approx(-0.005, abs=1e-6)        # the stiffness state is kept
        solves.append(o["solves"])
        cold.append(inverse(RobotSolver(model), angles=np.radians([o["a"], o["b"]])).solves)
    assert sum(solves) < 0.8 * sum(cold)                # a small step from the last solution is cheaper


@pytest.mark.slow
def test_strain_sweep_writes_csv_and_figure(tmp_path):
    g = run(HEAD + """
  sweep:
    type: analysis.strain_sweep
    params: {alpha_range: [-10, 10, 3], beta_range: [0, 10, 2], path: out/s.csv, progress: "off"}
    in: {robot: robot.robot}
  plot: {type: plot.strain, params: {path: out/s, formats: [png], select: ["L*"]},
         in: {alpha: sweep.alpha, beta: sweep.beta, strains: sweep.strains, labels: sweep.labels}}
outputs: {file: sweep.file, figs: plot.files, strains: sweep.strains, labels: sweep.labels, dL: sweep.dL}
""", tmp_path)
    assert g.problems == {}
    rows = list(csv.reader(open(g.outputs["file"])))
    assert rows[0][:7] == ["alpha_deg", "beta_deg", "reachable", "angle_error_deg", "dL_L1_m", "dL_L2_m", "dL_L3_m"]
    assert rows[0][7:10] == ["eps_L1", "eps_L2", "eps_L3"] and rows[0][10].startswith("eps_horizontal_")
    assert len(rows) == 1 + 6 and all(r[2] == "1" for r in rows[1:])
    table = np.array(rows[1:], float)
    np.testing.assert_allclose(table[:, 7:], g.outputs["strains"], rtol=1e-8, atol=1e-12)
    assert Path(g.outputs["figs"][0]).read_bytes()[:4] == b"\x89PNG"


def test_stiffness_and_workspace_nodes_compare_states():
    g = run("""
flowgraph: 1
nodes:
  spine: {type: tensegrity.spine, params: {n: 3, m: 3}}
  form: {type: formfinding.adaptive_force_density, params: {prestress: 1.0}, in: {structure: spine.structure}}
  low: {type: kinematics.robot, params: {pretension: 0.002, travel: [-0.03, 0.03], name: low}, in: {structure: form.result}}
  high: {type: kinematics.robot, params: {pretension: 0.02, travel: [-0.03, 0.03], name: high}, in: {structure: form.result}}
  k_low: {type: analysis.stiffness, in: {robot: low.robot}}
  k_high: {type: analysis.stiffness, in: {robot: high.robot}}
  cmp: {type: analysis.compare_stiffness, in: {a: k_high.report, b: k_low.report}}
  w_low: {type: analysis.workspace, params: {directions: 6, steps: 3, progress: "off"}, in: {robot: low.robot}}
  w_high: {type: analysis.workspace, params: {directions: 6, steps: 3, progress: "off"}, in: {robot: high.robot}}
  range: {type: analysis.compare_workspace, in: {high: w_high.workspace, low: w_low.workspace}}
outputs: {ratio: cmp.ratio, table: cmp.table, stable: k_high.stable, C: k_high.compliance, K: k_high.end_stiffness,
          ranges: range.ratios, rtable: range.table, modes: k_high.modes}
""")
    assert g.problems == {}
    o = g.outputs
    assert o["stable"]
    np.testing.assert_allclose(np.asarray(o["K"]), 1 / np.diag(o["C"]))
    assert o["ratio"][0] > 1 and o["ratio"][1] > 1                     # pretension stiffens laterally
    assert all(r < 1 for r in o["ranges"])                              # and shrinks the range of motion
    assert "paper: ratio" in o["rtable"] and "0.71" in o["rtable"]
    modes = np.asarray(o["modes"])
    np.testing.assert_allclose(np.linalg.norm(modes.reshape(len(modes), -1), axis=1), 1.0)


@pytest.mark.parametrize("extra, port", [
    ("  ik: {type: kinematics.simulated_ik, params: {}, in: {robot: robot.robot, alpha: a.value}}\n"
     "  a: {type: core.value, params: {value: 5.0}}\n", "beta"),
    ("  ik: {type: kinematics.simulated_ik, in: {robot: robot.robot}}\n", "target"),
    ("  f: {type: kinematics.forward, in: {robot: robot.robot, dL: d.value}}\n"
     "  d: {type: core.value, params: {value: [0.0, 0.0]}}\n", "dL"),
    ("  bad: {type: kinematics.robot, params: {travel: [0.01, -0.01]}, in: {structure: form.result}}\n", "travel"),
])
def test_bad_input_stays_on_the_node_and_names_the_port(extra, port):
    g = run(HEAD + extra)
    bad = {nid: p for nid, p in g.problems.items() if p.state == "error"}
    assert len(bad) == 1
    (nid, p), = bad.items()
    assert f"'{port}'" in p.message
    # the rest of the graph still ran
    assert g.problems.get("robot") is None


def test_unreachable_target_warns_or_fails_as_asked():
    g = run(HEAD + """
  t: {type: core.value, params: {value: [0.0, 0.0, 0.3]}}
  ik: {type: kinematics.simulated_ik, in: {robot: robot.robot, target: t.value}}
  strict: {type: kinematics.simulated_ik, params: {on_unreachable: error}, in: {robot: robot.robot, target: t.value}}
outputs: {ok: ik.reachable, msg: ik.message}
""")
    assert g.outputs["ok"] is False and "unreachable" in g.outputs["msg"]
    assert any("unreachable" in w for w in g.problems["ik"].warnings)
    assert g.problems["strict"].state == "error" and "unreachable" in g.problems["strict"].message


def test_progress_bar_draws_on_a_terminal_and_logs_plain_lines_elsewhere():
    out = io.StringIO()
    with Progress(3, "sweep", stream=out, interval=0.0, tty=True) as bar:
        for _ in range(3):
            bar.update()
    text = out.getvalue()
    assert "\rsweep [" in text and "3/3" in text and text.endswith("\n")
    log = io.StringIO()
    with Progress(3, "sweep", stream=log) as bar:          # StringIO is not a terminal: one plain line at the end
        bar.update(3)
    assert "\r" not in log.getvalue() and log.getvalue().count("\n") == 1 and "3/3" in log.getvalue()
    off = io.StringIO()
    with Progress(3, "sweep", stream=off, enabled=False) as bar:
        bar.update(3)
    assert off.getvalue() == ""
