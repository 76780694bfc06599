# Calibration: the model's unknown parameters fitted to recorded runs by least squares.
#  1. A recorded run (graphs/data/calibrate_log.csv: motor steps and measured pose, 48 rows) ->
#     calibrate.fit: winder radius, pretension, tendon routing offsets (zero mean) and the rubber
#     cables' EA, with standard errors, correlations and the residual before and after; the table
#     shows the values the log was made with beside the fit.  The log is synthetic, made by
#     `python -m flowgraph_nodes.calibrate.synthetic` (which rewrites it) at those values, with
#     0.2 mm / 0.1 deg of noise; the weights are 1 / those sigmas.  Writes out/calibrate.png
#     (measured vs model, before and after).
#  2. The paper's measured range of motion (low stiffness 310 mm reach, 175 mm working radius,
#     74 deg; high 220 mm, 70 mm, 38 deg) -> calibrate.range_of_motion: each state's pretension,
#     the winders' travel and the tool offset, least squares on the relative errors; the table
#     gives, per state and number, the paper's value and the model's before and after.
#   flowgraph run graphs/calibrate.yaml         (about 15 s on an idle 2-core machine, 2 to 3 s of it the
#                                               log fit, 7 s the range of motion, the rest start-up)
#   flowgraph run graphs/calibrate.yaml --set fit.fit=[winder_radius,pretension,offsets,cable_EA,tendon_EA]
#     (the tendons' EA too: about 420 +- 720 N, the log hardly sees it: 500 N tendons barely stretch)
# The spine is graphs/stiffness_states.yaml's (n = 3, 7 layers 60 mm apart).  The run was recorded
# at a medium stiffness state (20 mm of pretension, the motors zeroed there) with the sensor's
# weight, 0.1 N, on the end plate: its sag is what shows the cables' EA.
flowgraph: 1
name: calibrate
description: Fit winder radius, pretension, routing offsets and cable EA to a log; fit the range of motion to the paper's.
nodes:
  spine: {type: tensegrity.spine, params: {n: 3, m: 7, radius: 0.05, layer_height: 0.06}}
  form:
    type: formfinding.adaptive_force_density
    params: {prestress: 1.0}
    in: {structure: spine.structure}
  members: {type: goals.from_structure, in: {structure: form.result}}
  sensor:
    type: goals.load
    doc: the sensor's weight (10 g) shared by the end plate's nodes F01, F11, F21
    in: {indices: end_plate.value, force: weight.value}
  end_plate: {type: core.value, params: {value: [33, 34, 35]}}
  weight: {type: core.value, params: {value: [0.0, 0.0, -0.03333333333333333]}}
  goals: {type: goals.merge, in: {goals1: members.goals, goals2: sensor.goal}}
  nominal:
    type: kinematics.robot
    doc: the model before calibration (nominal pretension, EA and drum), at the log's stiffness state
    params: {name: medium stiffness, pretension: 0.02, travel: [-0.06, 0.06]}
    in: {structure: form.result, goals: goals.goals}
  fit:
    type: calibrate.fit
    params:
      log: data/calibrate_log.csv
      fit: [winder_radius, pretension, offsets, cable_EA]
      winder_radius: 0.01
      position_weight: 5.0
      angle_weight: 10.0
      truth: {winder_radius: 0.01025, pretension: 0.0215, offset1: 0.0008, offset2: -0.0005, cable_EA: 3.0}
      path: out/calibrate
      formats: [png]
    in: {robot: nominal.robot}
  fit_table: {type: core.print, params: {label: calibration to the log}, in: {value: fit.table}}
  low:
    type: kinematics.robot
    params: {name: low stiffness, pretension: 0.005, travel: [-0.06, 0.06]}
    in: {structure: form.result}
  high:
    type: kinematics.robot
    params: {name: high stiffness, pretension: 0.045, travel: [-0.06, 0.06]}
    in: {structure: form.result}
  range:
    type: calibrate.range_of_motion
    params: {fit: [pretension_low, pretension_high, travel, tool_offset], directions: 2, steps: 1}
    in: {low: low.robot, high: high.robot}
  range_table: {type: core.print, params: {label: range of motion vs the paper}, in: {value: range.table}}
outputs:
  fitted: fit.fitted
  stderr: fit.stderr
  residual_before: fit.residual_before
  residual_after: fit.residual_after
  figure: fit.files
  range_fitted: range.fitted
  range_errors: range.errors
run: {ticks: 1}
