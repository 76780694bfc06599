"""Calibration (flowgraph_nodes.calibrate): the forward model against finite differences of full solves, the
fit against synthetic logs made at known parameters with noise of known sigma (recovered within 3 standard
errors and a stated tolerance; the standard errors consistent with the noise; the residual after at the
noise level), the identifiability warning, the log's error messages, the calibrated robot, the nodes in a
graph, and the range-of-motion fit (self-consistent recovery; the paper's numbers, slow)."""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import flowgraph
from flowgraph_nodes.calibrate.fit import fit_log, least_squares_fit, FreeParameter
from flowgraph_nodes.calibrate.log import read_log, write_log
from flowgraph_nodes.calibrate.model import ForwardModel, cable_EA
from flowgraph_nodes.calibrate.range_fit import RangeModel, fit_range
from flowgraph_nodes.calibrate.synthetic import (NOISE, NOMINAL_PRETENSION, TIP_LOAD, TRUTH, calibration_commands,
                                                 nominal_robot, paper_structure, synthetic_log)
from flowgraph_nodes.robot.equilibrium import RobotSolver, equilibrate
from flowgraph_nodes.robot.model import TendonRobot

ROOT = Path(__file__).resolve().parent.parent
FIVE = ["winder_radius", "pretension", "offset1", "offset2", "cable_EA"]
#: the tolerance of the recovery, beside "within 3 standard errors": relative for the radius, pretension and
#: cable EA, absolute for the offsets (m); 4 to 7 standard errors of this short log (24 rows of the 3-layer
#: spine: se 0.15 %, 0.3 %, 0.02 mm and 6 %; the 48 rows of graphs/calibrate.yaml's 7-layer spine give
#: 0.13 %, 0.14 %, 0.007 mm and 0.7 %)
TOLERANCE = {"winder_radius": 0.01, "pretension": 0.02, "offset1": 1e-4, "offset2": 1e-4, "cable_EA": 0.25}
WEIGHTS = dict(position_weight=1e-3 / NOISE["position"], angle_weight=1.0 / NOISE["angle"])   # 1 / sigma


@pytest.fixture(scope="module")
def structure():
    return paper_structure(3)          # the paper's spine with 3 layers: fast


@pytest.fixture(scope="module")
def robot(structure):
    return nominal_robot(structure)    # 20 mm pretension, the sensor's 0.1 N on the end plate


@pytest.fixture(scope="module")
def steps(robot):
    return calibration_commands(robot, directions=4)      # 3 levels x 4 directions x 2 magnitudes: 24 rows


@pytest.fixture(scope="module")
def fitted(robot, steps):
    log, true = synthetic_log(robot, steps, seed=0)
    model = ForwardModel(robot, steps)
    return fit_log(model, log, FIVE, **WEIGHTS), true


def test_the_model_jacobian_matches_finite_differences_of_full_solves(robot, steps):
    model = ForwardModel(robot, steps[::4])                # 6 rows
    names = model.names                                    # all six, tendon EA too
    v = model.full(TRUTH)
    J = model.jacobian(v, names)
    for c, n in enumerate(names):
        h = 1e-6 if "EA" not in n else 1e-4 * v[n]
        fd = (model.poses({**v, n: v[n] + h}) - model.poses({**v, n: v[n] - h})) / (2 * h)
        scale = np.abs(fd).max()
        assert scale > 0, n
        np.testing.assert_allclose(J[:, :, c], fd, atol=2e-4 * scale, err_msg=n)


def test_steps_to_tendon_lengths_and_the_offsets_zero_mean(robot, steps):
    model = ForwardModel(robot, steps, steps_per_turn=3200, winder_radius=0.01)
    d = model.dL({"winder_radius": 0.0105, "pretension": 0.021, "offset1": 0.001, "offset2": -0.0004})
    res = 2 * math.pi * 0.0105 / 3200
    np.testing.assert_allclose(d, steps * res - 0.021 + np.array([-0.0006, 0.001, -0.0004]), atol=1e-15)
    # the offsets change no tendon's mean: that is the pretension's alone (why they are fitted with zero mean)
    np.testing.assert_allclose(d.mean(1), steps.mean(1) * res - 0.021, atol=1e-15)
    with pytest.raises(ValueError, match="offset0 is minus the sum"):
        model.full({"offset1": 0.001, "offset0": 0.0})


def test_a_synthetic_log_is_recovered_within_three_standard_errors_and_the_tolerance(fitted):
    fit, _ = fitted
    assert fit.result.success and not fit.result.warnings
    for n in FIVE:
        err = fit.values[n] - TRUTH[n]
        assert abs(err) < 3 * fit.stderr[n], (n, err, fit.stderr[n])
        tol = TOLERANCE[n] * (abs(TRUTH[n]) if not n.startswith("offset") else 1.0)
        assert abs(err) < tol, (n, err, tol)
    # the derived offset: minus the others, its standard error propagated
    assert fit.values["offset0"] == pytest.approx(-(fit.values["offset1"] + fit.values["offset2"]))
    assert abs(fit.values["offset0"] - (-TRUTH["offset1"] - TRUTH["offset2"])) < 3 * fit.stderr["offset0"]


def test_the_residual_after_is_the_noise_and_before_is_far_above_it(fitted):
    fit, _ = fitted
    r = fit.result
    assert 0.8 < r.sigma < 1.2                      # weights of 1 / sigma: unit variance
    after, before = fit.rms("after"), fit.rms("before")
    assert after["position"] == pytest.approx(NOISE["position"] * 1e3, rel=0.25)     # mm
    assert after["angle"] == pytest.approx(NOISE["angle"], rel=0.25)                   # deg
    assert before["position"] > 5 * after["position"] and r.rms_before > 5 * r.rms_after
    table = fit.table(TRUTH)
    assert "winder_radius" in table and "offset0 *" in table and "error/se" in table and "residual RMS" in table


def test_the_standard_errors_are_the_noise_through_a_finite_difference_jacobian(robot, fitted):
    """s^2 (J^T J)^-1 with J by finite differences of full solves and s the true noise: the fit's errors."""
    fit, _ = fitted
    model = fit.model
    v = dict(fit.values)
    v.pop("offset0")
    cols = []
    for n in FIVE:
        h = 1e-6 if n != "cable_EA" else 1e-4 * v[n]
        d = (model.poses({**v, n: v[n] + h}) - model.poses({**v, n: v[n] - h})) / (2 * h)
        cols.append(d)
    to = np.array([1e3] * 3 + [math.degrees(1)] * 2) * np.array([WEIGHTS["position_weight"]] * 3
                                                                 + [WEIGHTS["angle_weight"]] * 2)
    J = np.stack([(c * to).reshape(-1) for c in cols], axis=1)
    expected = np.sqrt(np.diag(np.linalg.inv(J.T @ J)))          # sigma = 1 in weighted units
    got = np.array([fit.stderr[n] for n in FIVE])
    np.testing.assert_allclose(got, expected * fit.result.sigma, rtol=1e-3)   # the same J (analytic = FD)
    np.testing.assert_allclose(got, expected, rtol=0.2)                       # and s is the noise's sigma


def test_a_pair_the_log_cannot_tell_apart_is_named(structure):
    """Without a load only the ratio of cable to tendon EA shapes the equilibria: the pair is unidentifiable."""
    bare = nominal_robot(structure, tip_load=0.0)
    steps = calibration_commands(bare, directions=2, levels=(0.0, 0.01))
    log, _ = synthetic_log(bare, steps, truth={"winder_radius": 0.0101}, seed=1)
    fit = fit_log(ForwardModel(bare, steps), log, ["winder_radius", "cable_EA", "tendon_EA"], **WEIGHTS)
    groups = fit.result.unidentifiable
    assert any({"cable_EA", "tendon_EA"} <= set(g) for g in groups), groups
    assert fit.result.condition > 1e5
    (warning,) = [w for w in fit.result.warnings if "ill conditioned" in w]
    assert "cable_EA" in warning and "tendon_EA" in warning
    assert abs(fit.result.correlation[1, 2]) > 0.9999
    # what the log does determine is still determined: the drum, to 1 %
    se = fit.stderr["winder_radius"]
    assert se < 1e-4 and abs(fit.values["winder_radius"] - 0.0101) < 3 * se


def test_a_robust_loss_resists_outliers(fitted):
    """Three rows 3 mm off in x: a linear fit would move (first order) by (J^T J)^-1 J^T delta; soft_l1 by far less."""
    fit, _ = fitted
    pos = np.array(fit.log.positions)
    pos[[3, 10, 17], 0] += 0.003
    bad = replace(fit.log, positions=pos)
    delta = ((bad.measured() - fit.log.measured()) * fit.weights).reshape(-1)
    J = fit.result.jacobian                                    # of the residual: -d(model)/d(parameter)
    linear = np.linalg.solve(J.T @ J, -J.T @ delta)            # the linear fit's shift
    se = np.array([fit.stderr[n] for n in FIVE])
    robust = fit_log(fit.model, bad, FIVE, loss="soft_l1", f_scale=2.0, **WEIGHTS)
    moved = np.array([robust.values[n] - fit.values[n] for n in FIVE])
    assert np.sqrt(np.mean((linear / se) ** 2)) > 0.6                 # the outliers matter to a linear fit
    assert np.sqrt(np.mean((moved / se) ** 2)) < 0.5 * np.sqrt(np.mean((linear / se) ** 2))


def test_the_generic_fit_flags_a_parameter_without_effect():
    res = least_squares_fit(lambda v: np.array([v["a"] - 1.0, 2 * v["a"] - 2.0, 0.5]),
                            [FreeParameter("a", 0.0), FreeParameter("b", 0.0, -1, 1)])
    assert res.values["a"] == pytest.approx(1.0) and res.unidentifiable == [["b"]]
    assert math.isinf(res.stderr["b"]) and "b (it hardly moves the residuals)" in res.warnings[0]


@pytest.mark.parametrize("text, message", [
    ("time,steps0,steps1,steps2,yaw,pitch\n0,1,2,3,4.0,abc\n", "log.csv:2: column 6 (pitch): 'abc' is not a number"),
    ("time,steps0,steps1,steps2,yaw,pitch\n0,1,2,3,4,5\n1,1,2,3,4\n", "log.csv:3: 5 columns, the header has 6"),
    ("time,steps0,steps1,steps2,yaw,pitch\n\n0,1.5,2,3,4,5\n", "log.csv:3: column 2 (steps0): '1.5' is not a whole"),
    ("time,dL0,dL1,dL2,x,y,z\n0,0,0,0,nan,0,0\n", "log.csv:2: column 5 (x): 'nan' is not a finite number"),
    ("time,steps0,steps1,steps2,yaw\n", "log.csv:1: column pitch missing"),
    ("time,yaw,pitch\n0,1,2\n", "log.csv:1: no command columns"),
    ("steps0,steps2,yaw,pitch\n", "log.csv:1: the steps columns must be numbered from 0"),
    ("steps0,dL0,yaw,pitch\n", "log.csv:1: give the commands as steps0.. or as dL0.., not both"),
    ("time,steps0,steps0,yaw,pitch\n", "log.csv:1: column 3 (steps0) repeats column 2"),
    ("steps0,steps1,steps2,yaw,pitch\n", "log.csv: a header but no rows"),
    ("", "log.csv: empty"),
])
def test_a_bad_log_names_file_line_and_column(tmp_path, text, message):
    p = tmp_path / "log.csv"
    p.write_text(text)
    with pytest.raises(ValueError) as err:
        read_log(p)
    assert str(err.value) == str(p) + message[len("log.csv"):] or str(err.value).startswith(
        str(p) + message[len("log.csv"):])


def test_the_log_round_trips_and_ignores_other_columns(tmp_path):
    steps = np.array([[1, -2, 3], [0, 5, -5]])
    p = write_log(tmp_path / "sub" / "l.csv", steps, angles=[[1.0, 2.0], [3.0, 4.0]], positions=[[0.1, 0.2, 0.3]] * 2,
                  time=[0.0, 0.5])
    log = read_log(p)
    assert log.kind == "steps" and log.channels == ("x", "y", "z", "yaw", "pitch")
    np.testing.assert_array_equal(log.commands, steps)
    np.testing.assert_allclose(log.measured()[0], [100.0, 200.0, 300.0, 1.0, 2.0])
    q = tmp_path / "extra.csv"
    q.write_text("temperature,pitch,dL1,yaw,dL0\n21.5,2,0.001,1,-0.001\n")
    log = read_log(q)
    assert log.kind == "dL" and log.time is None and log.positions is None
    np.testing.assert_allclose(log.commands, [[-0.001, 0.001]])
    np.testing.assert_allclose(log.angles, [[1.0, 2.0]])


@pytest.mark.parametrize("zero", ["neutral", "taut"])
def test_the_calibrated_robot_has_the_model_pose_for_each_row(robot, steps, zero):
    rows = steps[::6]
    model = ForwardModel(robot, rows)
    poses = model.poses(TRUTH)
    cal = model.calibrated_robot(TRUTH, zero=zero)
    assert cable_EA(cal) == pytest.approx(TRUTH["cable_EA"])
    assert cal.pretension == pytest.approx(TRUTH["pretension"] if zero == "neutral" else robot.pretension)
    solver = RobotSolver(equilibrate(cal))
    for k, cmd in enumerate(model.row_commands(TRUTH, zero=zero)):
        np.testing.assert_allclose(solver.solve(cmd).pose_vector, poses[k], atol=1e-9)


def test_the_fit_node_in_a_graph(tmp_path, robot, steps, structure):
    """calibrate.fit with a log beside the graph: outputs, the table, the figure and the calibrated robot."""
    rows = steps[::2]
    log, _ = synthetic_log(robot, rows, seed=2)
    write_log(tmp_path / "data" / "log.csv", log.commands, angles=log.angles, positions=log.positions, time=log.time)
    (tmp_path / "g.yaml").write_text(f"""
flowgraph: 1
nodes:
  spine: {{type: tensegrity.spine, params: {{n: 3, m: 3, radius: 0.05, layer_height: 0.06}}}}
  form: {{type: formfinding.adaptive_force_density, params: {{prestress: 1.0}}, in: {{structure: spine.structure}}}}
  members: {{type: goals.from_structure, in: {{structure: form.result}}}}
  end_plate: {{type: core.value, params: {{value: {robot.end_plate.tolist()}}}}}
  weight: {{type: core.value, params: {{value: [0.0, 0.0, {-TIP_LOAD / 3!r}]}}}}
  sensor: {{type: goals.load, in: {{indices: end_plate.value, force: weight.value}}}}
  goals: {{type: goals.merge, in: {{goals1: members.goals, goals2: sensor.goal}}}}
  nominal:
    type: kinematics.robot
    params: {{pretension: 0.02, travel: [-0.06, 0.06]}}
    in: {{structure: form.result, goals: goals.goals}}
  fit:
    type: calibrate.fit
    params:
      log: data/log.csv
      fit: [winder_radius, offsets]
      initial: {{pretension: {TRUTH['pretension']}, cable_EA: {TRUTH['cable_EA']}}}
      position_weight: {WEIGHTS['position_weight']}
      angle_weight: {WEIGHTS['angle_weight']}
      truth: {{winder_radius: {TRUTH['winder_radius']}}}
    in: {{robot: nominal.robot}}
outputs: {{fitted: fit.fitted, stderr: fit.stderr, before: fit.residual_before, after: fit.residual_after,
          table: fit.table, robot: fit.calibrated, files: fit.files, corr: fit.correlation, names: fit.parameters,
          winder: fit.winder}}
""")
    g = flowgraph.load(tmp_path / "g.yaml")
    try:
        g.run(ticks=1)
        assert g.problems == {}
        o = g.outputs
    finally:
        g.close()
    assert o["names"] == ["winder_radius", "offset1", "offset2"] and np.asarray(o["corr"]).shape == (3, 3)
    assert abs(o["fitted"]["winder_radius"] - TRUTH["winder_radius"]) < 3 * o["stderr"]["winder_radius"]
    assert o["winder"] == o["fitted"]["winder_radius"] and o["fitted"]["cable_EA"] == TRUTH["cable_EA"]
    assert o["after"] < 1.3 < o["before"]
    assert "truth" in o["table"] and "10.2500" in o["table"]
    assert o["files"] == []                                   # no path: no figure
    cal = o["robot"]
    assert isinstance(cal, TendonRobot) and cal.neutral_points is not None
    assert cal.pretension == pytest.approx(TRUTH["pretension"])


@pytest.mark.slow      # renders a figure (matplotlib): a second; CI runs it
def test_the_figure_shows_every_channel_before_and_after(fitted, tmp_path):
    from flowgraph_nodes.calibrate.figure import calibration_figure
    from flowgraph_nodes.plot.output import save_figure

    fit, _ = fitted
    fig = calibration_figure(fit)
    titles = [ax.get_title() for ax in fig.axes]
    assert len(fig.axes) == 10 and titles[1].startswith("x residual: RMS") and titles[9].startswith("pitch residual")
    (png,) = save_figure(fig, tmp_path / "cal", ["png"])
    assert Path(png).read_bytes()[:4] == b"\x89PNG"


def test_a_bad_log_in_a_graph_is_the_node_error(tmp_path):
    (tmp_path / "log.csv").write_text("time,steps0,steps1,steps2,yaw,pitch\n0,1,2,3,x,5\n")
    (tmp_path / "g.yaml").write_text("""
flowgraph: 1
nodes:
  spine: {type: tensegrity.spine, params: {n: 3, m: 2}}
  form: {type: formfinding.adaptive_force_density, params: {prestress: 1.0}, in: {structure: spine.structure}}
  robot: {type: kinematics.robot, in: {structure: form.result}}
  fit: {type: calibrate.fit, params: {log: log.csv}, in: {robot: robot.robot}}
""")
    g = flowgraph.load(tmp_path / "g.yaml")
    try:
        g.run(ticks=1)
        p = g.problems["fit"]
    finally:
        g.close()
    assert p.state == "error" and f"{tmp_path / 'log.csv'}:2: column 5 (yaw): 'x' is not a number" in p.message


# ------------------------------------------------------------------------------------------ range of motion
@pytest.fixture(scope="module")
def states(structure):
    low = equilibrate(TendonRobot.build(structure, pretension=0.002, travel=(-0.02, 0.02), name="low"))
    high = equilibrate(TendonRobot.build(structure, pretension=0.015, travel=(-0.02, 0.02), name="high"))
    return low, high


def test_the_range_of_motion_node_recovers_the_travel_of_a_target(states, tmp_path):
    """A target made by the model itself at a known travel: calibrate.range_of_motion finds that travel."""
    low, high = states
    target = RangeModel(low, high, steps=1).numbers({"travel": 0.023})
    g = flowgraph.load("""
flowgraph: 1
nodes:
  spine: {type: tensegrity.spine, params: {n: 3, m: 3, radius: 0.05, layer_height: 0.06}}
  form: {type: formfinding.adaptive_force_density, params: {prestress: 1.0}, in: {structure: spine.structure}}
  low: {type: kinematics.robot, params: {pretension: 0.002, travel: [-0.02, 0.02], name: low}, in: {structure: form.result}}
  high: {type: kinematics.robot, params: {pretension: 0.015, travel: [-0.02, 0.02], name: high}, in: {structure: form.result}}
  rom:
    type: calibrate.range_of_motion
    params: {fit: [travel], steps: 1, target: %s}
    in: {low: low.robot, high: high.robot}
outputs: {table: rom.table, fitted: rom.fitted, errors: rom.errors, low: rom.calibrated_low, ws: rom.workspaces}
""" % {s: {k: float(v) for k, v in nums.items()} for s, nums in target.items()})
    try:
        g.run(ticks=1)
        assert g.problems == {}
        o = g.outputs
    finally:
        g.close()
    assert o["fitted"]["travel"] == pytest.approx(0.023, abs=1e-7)
    assert all(abs(e) < 1e-4 for nums in o["errors"].values() for e in nums.values())
    assert o["low"].travel == pytest.approx((-0.023, 0.023)) and o["low"].name == "low (calibrated)"
    assert [w["name"] for w in o["ws"]] == ["high (calibrated)", "low (calibrated)"]
    assert "paper" in o["table"] and "travel" in o["table"]


@pytest.mark.slow
def test_the_range_of_motion_fit_recovers_four_parameters_of_a_target(states):
    low, high = states
    truth = {"pretension_low": 0.003, "pretension_high": 0.017, "travel": 0.023, "tool_offset": 0.005}
    fit = fit_range(low, high, target=RangeModel(low, high).numbers(truth))
    for n, v in truth.items():
        assert fit.values[n] == pytest.approx(v, abs=1e-6), n
    assert fit.result.rms_after < 1e-6 and not fit.warnings


@pytest.mark.slow
def test_the_paper_range_of_motion_calibrated(request):
    """The paper's six numbers with the spine of graphs/stiffness_states.yaml: the closing note's table."""
    st = paper_structure()
    low = equilibrate(TendonRobot.build(st, pretension=0.005, travel=(-0.06, 0.06), name="low stiffness"))
    high = equilibrate(TendonRobot.build(st, pretension=0.045, travel=(-0.06, 0.06), name="high stiffness"))
    fit = fit_range(low, high)
    assert not fit.warnings
    err = fit.errors()
    assert max(abs(e) for nums in err.values() for e in nums.values()) < 6.0          # percent, every number
    assert fit.result.rms_after < 0.04 < 0.2 < fit.result.rms_before
    assert fit.values["travel"] == pytest.approx(0.1069, abs=5e-4)
    assert fit.values["pretension_high"] == pytest.approx(0.0892, abs=5e-4)
    # the coarse sampling gives the numbers of a fine one
    from flowgraph_nodes.robot.analysis import sample_workspace
    fine = sample_workspace(RobotSolver(fit.robots["low"]), directions=24, steps=10)
    assert fine.radius == pytest.approx(fit.after["low"]["radius"], abs=1e-6)
    assert fine.angle == pytest.approx(fit.after["low"]["angle"], abs=1e-4)


@pytest.mark.slow
def test_the_standard_errors_hold_over_noise_seeds(robot, steps):
    """Over 8 noise seeds the errors in standard errors, (fitted - truth) / se, have an RMS near 1."""
    model = ForwardModel(robot, steps)
    z = []
    for seed in range(8):
        log, _ = synthetic_log(robot, steps, seed=100 + seed)
        fit = fit_log(model, log, FIVE, **WEIGHTS)
        z.append([(fit.values[n] - TRUTH[n]) / fit.stderr[n] for n in FIVE])
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.6 < rms < 1.5, np.round(z, 2)


@pytest.mark.slow
def test_the_shipped_synthetic_log_is_what_the_generator_writes(tmp_path):
    from flowgraph_nodes.calibrate.synthetic import main

    assert main(["--out", str(tmp_path / "log.csv")]) == 0
    new, old = read_log(tmp_path / "log.csv"), read_log(ROOT / "graphs" / "data" / "calibrate_log.csv")
    np.testing.assert_array_equal(new.commands, old.commands)
    np.testing.assert_allclose(new.measured(), old.measured(), rtol=0, atol=1e-6)     # mm, deg


def test_the_graph_quotes_the_generator_truth():
    import yaml

    spec = yaml.safe_load((ROOT / "graphs" / "calibrate.yaml").read_text())
    nodes = spec["nodes"]
    fit = nodes["fit"]["params"]
    assert fit["truth"] == TRUTH
    assert nodes["weight"]["params"]["value"] == [0.0, 0.0, -TIP_LOAD / 3]
    assert nodes["nominal"]["params"]["pretension"] == NOMINAL_PRETENSION
    assert nodes["spine"]["params"] == {"n": 3, "m": 7, "radius": 0.05, "layer_height": 0.06}
    ends = TendonRobot.build(paper_structure()).end_plate
    assert sorted(ends.tolist()) == nodes["end_plate"]["params"]["value"]
    assert fit["position_weight"] == pytest.approx(1e-3 / NOISE["position"])
    assert fit["angle_weight"] == pytest.approx(1.0 / NOISE["angle"])


@pytest.mark.slow
def test_the_example_graph_recovers_the_truth_and_fits_the_paper(tmp_path):
    import shutil

    shutil.copy(ROOT / "graphs" / "calibrate.yaml", tmp_path / "calibrate.yaml")
    shutil.copytree(ROOT / "graphs" / "data", tmp_path / "data")
    g = flowgraph.load(tmp_path / "calibrate.yaml")
    try:
        g.run(ticks=1)
        assert g.problems == {}
        o = g.outputs
    finally:
        g.close()
    for n, v in TRUTH.items():
        assert abs(o["fitted"][n] - v) < 3 * o["stderr"][n], n
    assert o["residual_after"] == pytest.approx(1.0, abs=0.1) and o["residual_before"] > 5
    assert max(abs(e) for nums in o["range_errors"].values() for e in nums.values()) < 6.0
    assert Path(o["figure"][0]) == tmp_path / "out" / "calibrate.png"
